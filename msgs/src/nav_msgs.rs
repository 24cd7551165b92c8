//! nav_msgs: a path of poses (the executor's dry run publishes the skills' waypoints as one).

use serde::{Deserialize, Serialize};

use crate::geometry_msgs::PoseStamped;
use crate::std_msgs::Header;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub header: Header,
    pub poses: Vec<PoseStamped>,
}

crate::messages!("nav_msgs": Path = "Path");
