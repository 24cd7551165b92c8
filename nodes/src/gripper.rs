//! The franka_gripper actions (`move`, `grasp`, `homing`) and `stop` service on the simulated
//! gripper, as franka_gripper gives them: one goal at a time (a new one preempts the old),
//! `current_width` feedback while the fingers move, and a result once they stop.

use crate::ros;
use reskill::hardware::Robot;
use reskill::sim::Sim;
use reskill_msgs::RosAction;
use reskill_msgs::builtin_interfaces::Time;
use reskill_msgs::franka_msgs::{
    GraspFeedback, GraspGoal, GraspResult, HomingFeedback, HomingResult, MoveFeedback, MoveGoal,
    MoveResult,
};
use ros2_client::action::{
    ActionServer, ActionServerQosPolicies, GetResultResponse, GoalId, GoalInfo, GoalStatusEnum,
    SendGoalResponse,
};
use ros2_client::action_msgs::{
    CancelGoalResponse, CancelGoalResponseEnum, GoalStatus, GoalStatusArray,
};
use ros2_client::{Node, RmwRequestId, ServiceMapping};

/// The Panda hand's limits (franka_gripper refuses goals outside them).
pub const MAX_WIDTH: f64 = 0.08;
pub const MAX_SPEED: f64 = 0.2;
pub const MAX_FORCE: f64 = 140.0;
/// Below this finger speed (m/s) for `SETTLE` the fingers count as stopped.
const STILL: f64 = 0.002;
const SETTLE: f64 = 0.05;

/// Which action a goal came in on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Move,
    Grasp,
    Homing,
}

/// What a goal asks of the fingers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    Move {
        width: f64,
        speed: f64,
    },
    Grasp {
        width: f64,
        inner: f64,
        outer: f64,
        speed: f64,
        force: f64,
    },
    Homing,
}

impl Command {
    pub fn kind(&self) -> Kind {
        match self {
            Command::Move { .. } => Kind::Move,
            Command::Grasp { .. } => Kind::Grasp,
            Command::Homing => Kind::Homing,
        }
    }
}

impl From<&MoveGoal> for Command {
    fn from(g: &MoveGoal) -> Self {
        Command::Move {
            width: g.width,
            speed: g.speed,
        }
    }
}

impl From<&GraspGoal> for Command {
    fn from(g: &GraspGoal) -> Self {
        Command::Grasp {
            width: g.width,
            inner: g.epsilon.inner,
            outer: g.epsilon.outer,
            speed: g.speed,
            force: g.force,
        }
    }
}

/// Why a goal is refused, or `None` when the hand can do it.
pub fn refusal(c: &Command) -> Option<String> {
    let check = |what: &str, v: f64, lo: f64, hi: f64, open: bool| {
        let ok = v.is_finite() && v <= hi && if open { v > lo } else { v >= lo };
        (!ok).then(|| {
            format!(
                "{what} {v} out of range ({}{lo}, {hi}]",
                if open { "(" } else { "[" }
            )
        })
    };
    match *c {
        Command::Move { width, speed } => check("width (m)", width, 0.0, MAX_WIDTH, false)
            .or_else(|| check("speed (m/s)", speed, 0.0, MAX_SPEED, true)),
        Command::Grasp {
            width,
            inner,
            outer,
            speed,
            force,
        } => check("width (m)", width, 0.0, MAX_WIDTH, false)
            .or_else(|| check("epsilon.inner (m)", inner, 0.0, MAX_WIDTH, false))
            .or_else(|| check("epsilon.outer (m)", outer, 0.0, MAX_WIDTH, false))
            .or_else(|| check("speed (m/s)", speed, 0.0, MAX_SPEED, true))
            .or_else(|| check("force (N)", force, 0.0, MAX_FORCE, true)),
        Command::Homing => None,
    }
}

/// The goal the fingers are working on.
#[derive(Clone, Debug)]
pub struct Active {
    pub id: GoalId,
    pub info: GoalInfo,
    pub command: Command,
    last_width: f64,
    still_for: f64,
}

/// How a goal ended: status, success and error text.
#[derive(Clone, Debug, PartialEq)]
pub struct Ending {
    pub status: GoalStatusEnum,
    pub success: bool,
    pub error: String,
}

impl Active {
    /// Starts `command` on the simulated hand.
    pub fn start(sim: &mut Sim, id: GoalId, info: GoalInfo, command: Command) -> Self {
        match command {
            Command::Move { width, speed } => sim.gripper_move(width, speed),
            Command::Grasp {
                width,
                speed,
                force,
                ..
            } => sim.gripper_grasp(width, speed, force),
            Command::Homing => sim.gripper_move(MAX_WIDTH, 0.1),
        }
        Active {
            id,
            info,
            command,
            last_width: sim.gripper_width(),
            still_for: 0.0,
        }
    }

    /// After a physics step of `dt`: the ending once the fingers have stopped.
    pub fn step(&mut self, width: f64, dt: f64) -> Option<Ending> {
        let speed = (width - self.last_width).abs() / dt;
        self.last_width = width;
        self.still_for = if speed < STILL {
            self.still_for + dt
        } else {
            0.0
        };
        if self.still_for < SETTLE {
            return None;
        }
        let (success, error) = match self.command {
            Command::Move { width: target, .. } => reached(width, target),
            Command::Homing => reached(width, MAX_WIDTH),
            Command::Grasp {
                width: target,
                inner,
                outer,
                ..
            } => {
                if width >= target - inner && width <= target + outer {
                    (true, String::new())
                } else {
                    (
                        false,
                        format!("grasped width {width:.4} m is not {target} m (-{inner}/+{outer})"),
                    )
                }
            }
        };
        let status = if success {
            GoalStatusEnum::Succeeded
        } else {
            GoalStatusEnum::Aborted
        };
        Some(Ending {
            status,
            success,
            error,
        })
    }
}

fn reached(width: f64, target: f64) -> (bool, String) {
    if (width - target).abs() <= 0.002 {
        (true, String::new())
    } else {
        (
            false,
            format!("fingers stopped at {width:.4} m, short of {target} m"),
        )
    }
}

/// The result and feedback messages of each gripper action.
pub trait Outcome {
    fn result(success: bool, error: String) -> Self;
}
pub trait Progress {
    fn feedback(width: f64) -> Self;
}

macro_rules! gripper_messages {
    ($($result:ty, $feedback:ty);*) => {$(
        impl Outcome for $result {
            fn result(success: bool, error: String) -> Self { Self { success, error } }
        }
        impl Progress for $feedback {
            fn feedback(width: f64) -> Self { Self { current_width: width } }
        }
    )*};
}
gripper_messages!(MoveResult, MoveFeedback; GraspResult, GraspFeedback; HomingResult, HomingFeedback);

/// One of the gripper's action servers, with the goals it has ended.
pub struct Gripper<A: RosAction> {
    pub server: ActionServer<A::Goal, A::Result, A::Feedback>,
    /// Result requests waiting for their goal to end.
    waiting: Vec<(RmwRequestId, GoalId)>,
    /// Goals that ended, with their result (the last few, for late result requests).
    ended: Vec<(GoalInfo, GoalStatusEnum, A::Result)>,
}

fn action_qos() -> ActionServerQosPolicies {
    ActionServerQosPolicies {
        goal_service: ros::reliable(10),
        result_service: ros::reliable(10),
        cancel_service: ros::reliable(10),
        feedback_publisher: ros::reliable(10),
        status_publisher: ros::latched(),
    }
}

impl<A: RosAction> Gripper<A>
where
    A::Result: Outcome,
    A::Feedback: Progress,
{
    pub fn new(node: &mut Node, ns: &str, action: &str) -> anyhow::Result<Self> {
        let server = node
            .create_action_server(
                ServiceMapping::Enhanced,
                &ros::name(&format!("{ns}/{action}"))?,
                &A::type_name(),
                action_qos(),
            )
            .map_err(|e| anyhow::anyhow!("action {ns}/{action}: {e:?}"))?;
        Ok(Gripper {
            server,
            waiting: vec![],
            ended: vec![],
        })
    }

    pub fn respond(&self, id: RmwRequestId, accepted: bool, stamp: Time) {
        let _ = self
            .server
            .send_goal_response(id, SendGoalResponse { accepted, stamp });
    }

    pub fn feedback(&self, goal: GoalId, width: f64) {
        let _ = self
            .server
            .send_feedback(goal, A::Feedback::feedback(width));
    }

    pub fn end(&mut self, info: GoalInfo, status: GoalStatusEnum, success: bool, error: String) {
        let result = A::Result::result(success, error);
        self.ended.push((info, status, result));
        if self.ended.len() > 16 {
            self.ended.remove(0);
        }
        self.answer_waiting();
        self.statuses(None);
    }

    fn answer_waiting(&mut self) {
        let ended = &self.ended;
        let server = &self.server;
        self.waiting.retain(|(req, goal)| {
            match ended.iter().find(|(info, ..)| info.goal_id == *goal) {
                Some((_, status, result)) => {
                    let _ = server.send_result(
                        *req,
                        GetResultResponse {
                            status: *status,
                            result: result.clone(),
                        },
                    );
                    false
                }
                None => true,
            }
        });
    }

    /// Answers cancel requests (true when one names the `active` goal) and takes result
    /// requests, answering those whose goal has ended.
    pub fn serve(&mut self, active: Option<&GoalInfo>) -> bool {
        let mut cancel = false;
        while let Ok(Some((req, c))) = self.server.receive_cancel_request() {
            let hit = active.filter(|info| cancel_names(&c, &info.goal_id));
            let (return_code, goals_canceling) = match hit {
                Some(info) => (CancelGoalResponseEnum::None, vec![info.clone()]),
                None => (CancelGoalResponseEnum::UnknownGoal, vec![]),
            };
            cancel |= hit.is_some();
            let _ = self.server.send_cancel_response(
                req,
                CancelGoalResponse {
                    return_code,
                    goals_canceling,
                },
            );
        }
        while let Ok(Some((req, r))) = self.server.receive_result_request() {
            self.waiting.push((req, r.goal_id));
        }
        self.answer_waiting();
        cancel
    }

    pub fn statuses(&self, active: Option<&GoalInfo>) {
        let mut status_list: Vec<GoalStatus> = self
            .ended
            .iter()
            .map(|(info, status, _)| GoalStatus {
                goal_info: info.clone(),
                status: *status,
            })
            .collect();
        if let Some(info) = active {
            status_list.push(GoalStatus {
                goal_info: info.clone(),
                status: GoalStatusEnum::Executing,
            });
        }
        let _ = self
            .server
            .send_goal_statuses(GoalStatusArray { status_list });
    }
}

/// Whether a cancel request names `goal` (or every goal).
fn cancel_names(request: &impl serde::Serialize, goal: &GoalId) -> bool {
    // The request's fields are private to ros2-client; its serde form is not.
    let Ok(r) = serde_json::to_value(request) else {
        return false;
    };
    let id = &r["goal_info"]["goal_id"];
    serde_json::to_value(goal).is_ok_and(|g| *id == g)
        || serde_json::to_value(GoalId::ZERO).is_ok_and(|z| *id == z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goals_outside_the_hands_limits_are_refused_with_the_field() {
        let r = refusal(&Command::Move {
            width: 0.09,
            speed: 0.1,
        })
        .unwrap();
        assert!(r.contains("width"), "{r}");
        let r = refusal(&Command::Move {
            width: f64::NAN,
            speed: 0.1,
        })
        .unwrap();
        assert!(r.contains("NaN"), "{r}");
        let g = |force| Command::Grasp {
            width: 0.02,
            inner: 0.005,
            outer: 0.005,
            speed: 0.1,
            force,
        };
        assert!(refusal(&g(200.0)).unwrap().contains("force"));
        assert!(refusal(&g(0.0)).unwrap().contains("force"));
        assert_eq!(refusal(&g(30.0)), None);
        assert_eq!(
            refusal(&Command::Move {
                width: 0.0,
                speed: 0.05
            }),
            None
        );
    }
}
