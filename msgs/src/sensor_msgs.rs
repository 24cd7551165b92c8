//! sensor_msgs: joint states, and the compressed image a marker's texture field holds.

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

/// An encoded image (`format` "png", "jpeg"); markers carry an empty one.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

crate::messages!("sensor_msgs": JointState = "JointState", CompressedImage = "CompressedImage");
