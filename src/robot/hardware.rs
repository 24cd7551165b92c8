//! The robot interface the skills drive: measured state, a task-space target and the gripper.
//! The in-process simulator implements it; over DDS the node set implements it against
//! franka_ros2's topics and actions.

use crate::robot::kinematics::Joints;
use nalgebra::Isometry3;

/// A failure of a robot over a link to it.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("robot: {0}")]
    Link(String),
    /// Whoever drives the robot asked it to stop where it is.
    #[error("stopped before the skill's end")]
    Stopped,
}

/// What a skill needs of a robot arm with a parallel gripper.
pub trait Robot {
    /// What can go wrong while time passes (`Infallible` for the in-process simulator).
    type Error: std::error::Error;
    /// Measured TCP pose in the base frame.
    fn tcp_pose(&self) -> Isometry3<f64>;
    /// Measured arm joint angles (rad).
    fn joints(&self) -> Joints;
    /// Measured finger opening (m).
    fn gripper_width(&self) -> f64;
    /// Sets the equilibrium pose the task-space controller tracks.
    fn set_tcp_target(&mut self, target: Isometry3<f64>);
    /// Moves the fingers to an opening `width` (m) at `speed` (m/s).
    fn gripper_move(&mut self, width: f64, speed: f64);
    /// Closes on an object of about `width` (m) at `speed` (m/s), holding it with `force` (N).
    fn gripper_grasp(&mut self, width: f64, speed: f64, force: f64);
    /// Lets `duration` seconds pass while the controllers run.
    fn advance(&mut self, duration: f64) -> Result<(), Self::Error>;
    /// Robot time (s).
    fn time(&self) -> f64;
}
