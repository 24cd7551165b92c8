//! tf2_msgs: the frames of `/tf` and `/tf_static`. The package is not among the ROS 2 wheels,
//! so `msgs/tf2_msgs` stands in for it with Jazzy's definition, unchanged.

use serde::{Deserialize, Serialize};

use crate::geometry_msgs::TransformStamped;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    pub transforms: Vec<TransformStamped>,
}

crate::messages!("tf2_msgs": TFMessage = "TFMessage");
