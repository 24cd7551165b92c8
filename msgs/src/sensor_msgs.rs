//! sensor_msgs: joint states.

use serde::{Deserialize, Serialize};

use crate::std_msgs::Header;

/// Joint positions (rad or m), velocities and efforts, by name; any of the three may be empty.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

crate::messages!("sensor_msgs": JointState = "JointState");
