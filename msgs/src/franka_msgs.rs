//! franka_msgs, the gripper part: what franka_ros2's `franka_gripper` node serves as
//! `~/grasp`, `~/move` and `~/homing` (widths in m, speeds in m/s, force in N).

use serde::{Deserialize, Serialize};

use crate::RosAction;

/// A grasp succeeds when the width at rest lies in `[width - inner, width + outer]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GraspEpsilon {
    pub inner: f64,
    pub outer: f64,
}

crate::messages!("franka_msgs": GraspEpsilon = "GraspEpsilon");

/// franka_msgs/action/Grasp: close to `width` at `speed`, then hold with `force`.
pub struct Grasp;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GraspGoal {
    pub width: f64,
    pub epsilon: GraspEpsilon,
    pub speed: f64,
    pub force: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GraspResult {
    pub success: bool,
    pub error: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GraspFeedback {
    pub current_width: f64,
}

impl RosAction for Grasp {
    type Goal = GraspGoal;
    type Result = GraspResult;
    type Feedback = GraspFeedback;
    const PACKAGE: &'static str = "franka_msgs";
    const NAME: &'static str = "Grasp";
}

/// franka_msgs/action/Move: open or close to `width` at `speed`, without force control.
pub struct Move;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MoveGoal {
    pub width: f64,
    pub speed: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MoveResult {
    pub success: bool,
    pub error: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MoveFeedback {
    pub current_width: f64,
}

impl RosAction for Move {
    type Goal = MoveGoal;
    type Result = MoveResult;
    type Feedback = MoveFeedback;
    const PACKAGE: &'static str = "franka_msgs";
    const NAME: &'static str = "Move";
}

/// franka_msgs/action/Homing: open fully to calibrate the width.
pub struct Homing;

/// Empty in ROS: the field is rosidl's placeholder (see the crate docs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HomingGoal {
    pub structure_needs_at_least_one_member: u8,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HomingResult {
    pub success: bool,
    pub error: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HomingFeedback {
    pub current_width: f64,
}

impl RosAction for Homing {
    type Goal = HomingGoal;
    type Result = HomingResult;
    type Feedback = HomingFeedback;
    const PACKAGE: &'static str = "franka_msgs";
    const NAME: &'static str = "Homing";
}

crate::parts!(
    GraspGoal,
    GraspResult,
    GraspFeedback,
    MoveGoal,
    MoveResult,
    MoveFeedback,
    HomingGoal,
    HomingResult,
    HomingFeedback,
);
