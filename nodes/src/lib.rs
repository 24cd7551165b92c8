//! reskill's ROS 2 nodes: thin shells over the learning stack (`reskill`), wired to topics,
//! services and actions with ros2-client. A module per node (`sim`, `estimator`, `monitor`,
//! `classifier`, `executor`, `trainer`), the bags and their tools (`bag`), the frames a viewer
//! draws (`frames`), the ROS plumbing they share (`ros`), the `Robot` trait over franka_ros2's
//! names (`franka`) and the launcher (`launch`). `reskill_sim` stands in for the Panda behind franka_ros2's names;
//! [`franka::FrankaRobot`] drives any arm behind those names.

pub mod bag;
pub mod classifier;
pub mod estimator;
pub mod executor;
pub mod frames;
pub mod franka;
pub mod judge;
pub mod launch;
pub mod markers;
pub mod monitor;
pub mod ros;
pub mod sim;
pub mod trainer;
pub mod view;
