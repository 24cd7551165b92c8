//! builtin_interfaces: ros2-client's wire `Time` (`int32 sec`, `uint32 nanosec`).

pub use ros2_client::builtin_interfaces::Time;

// ros2-client implements `Message` for `Time` only in its wire form; `Time` is a field here.
impl crate::RosType for Time {
    const PACKAGE: &'static str = "builtin_interfaces";
    const NAME: &'static str = "Time";
}
