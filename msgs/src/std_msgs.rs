//! std_msgs: the header of stamped messages, `String` and a marker's colour.

use serde::{Deserialize, Serialize};

use crate::builtin_interfaces::Time;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

// `Time` has no `Default`.
impl Default for Header {
    fn default() -> Self {
        Self {
            stamp: Time::ZERO,
            frame_id: String::new(),
        }
    }
}

/// std_msgs/String (named so as not to shadow `String`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}

/// A colour, each channel in [0, 1]; `a` = 1 is opaque.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRGBA {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub a: f32,
}

crate::messages!("std_msgs": Header = "Header", StringMsg = "String", ColorRGBA = "ColorRGBA");
