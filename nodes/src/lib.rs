//! reskill's ROS 2 nodes: thin shells over the learning stack (`reskill`), wired to topics,
//! services and actions with ros2-client. `reskill_sim` stands in for the Panda behind
//! franka_ros2's names; [`franka::FrankaRobot`] drives any arm behind those names.

pub mod action;
pub mod bag;
pub mod classifier;
pub mod episode_bag;
pub mod episodes;
pub mod estimator;
pub mod evaluation_bag;
pub mod executor;
pub mod franka;
pub mod gripper;
pub mod launch;
pub mod model_watch;
pub mod monitor;
pub mod params;
pub mod play;
pub mod process;
pub mod record;
pub mod replay;
pub mod ros;
pub mod sim;
pub mod trainer;
