//! reskill's ROS 2 wire types, for [`ros2_client`].
//!
//! One module per ROS package, one Rust type per message (and per request, response, goal,
//! result and feedback), with the fields of the `.msg`, `.srv` and `.action` files in the same
//! order: serde's field order is the CDR layout. `reskill_msgs` and the `franka_msgs` and
//! `tf2_msgs` stand-ins are defined by the interface packages beside this crate
//! (`msgs/reskill_msgs`, `msgs/franka_msgs`, `msgs/tf2_msgs`); the others mirror the standard Jazzy definitions. `tests/interfaces.rs`
//! checks both against the definition files.
//!
//! [`RosType`], [`RosService`] and [`RosAction`] carry each interface's ROS name, so node code
//! names a topic's type as `PoseStamped::type_name()` rather than by string. There is no ROS
//! runtime here: nodes live in `nodes/`.
//!
//! An interface section with no fields (an empty request or goal) has the
//! `structure_needs_at_least_one_member: u8` field that rosidl adds: an empty struct would
//! serialize to nothing, which rclpy drops.

use ros2_client::{ActionTypeName, Message, MessageTypeName, ServiceTypeName};

pub mod builtin_interfaces;
pub mod franka_msgs;
pub mod geometry_msgs;
pub mod nav_msgs;
pub mod reskill_msgs;
pub mod rosgraph_msgs;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod std_srvs;
pub mod tf2_msgs;
pub mod visualization_msgs;

/// A message type and its ROS name `PACKAGE/msg/NAME`.
pub trait RosType {
    const PACKAGE: &'static str;
    const NAME: &'static str;

    fn type_name() -> MessageTypeName {
        MessageTypeName::new(Self::PACKAGE, Self::NAME)
    }
}

/// A service, `PACKAGE/srv/NAME`, and its two message types.
pub trait RosService {
    type Request: Message + Clone + 'static;
    type Response: Message + Clone + 'static;
    const PACKAGE: &'static str;
    const NAME: &'static str;

    fn type_name() -> ServiceTypeName {
        ServiceTypeName::new(Self::PACKAGE, Self::NAME)
    }
}

/// An action, `PACKAGE/action/NAME`, and its three message types.
pub trait RosAction {
    type Goal: Message + Clone + 'static;
    type Result: Message + Clone + Default + 'static;
    type Feedback: Message + Clone + 'static;
    const PACKAGE: &'static str;
    const NAME: &'static str;

    fn type_name() -> ActionTypeName {
        ActionTypeName::new(Self::PACKAGE, Self::NAME)
    }
}

/// `impl Message` and [`RosType`] for message types of one package.
macro_rules! messages {
    ($package:literal: $($ty:ident = $name:literal),+ $(,)?) => {$(
        impl ros2_client::Message for $ty {}
        impl $crate::RosType for $ty {
            const PACKAGE: &'static str = $package;
            const NAME: &'static str = $name;
        }
    )+};
}

/// `impl Message` for the parts of services and actions, which have no name of their own.
macro_rules! parts {
    ($($ty:ident),+ $(,)?) => {$(impl ros2_client::Message for $ty {})+};
}

pub(crate) use {messages, parts};
