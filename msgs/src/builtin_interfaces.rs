//! builtin_interfaces: ros2-client's wire `Time` (`int32 sec`, `uint32 nanosec`), and `Duration`.

use serde::{Deserialize, Serialize};

pub use ros2_client::builtin_interfaces::Time;

// ros2-client implements `Message` for `Time` only in its wire form; `Time` is a field here.
impl crate::RosType for Time {
    const PACKAGE: &'static str = "builtin_interfaces";
    const NAME: &'static str = "Time";
}

/// A span of time; a marker's lifetime.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

crate::messages!("builtin_interfaces": Duration = "Duration");
