//! The franka_gripper actions (`move`, `grasp`, `homing`) and `stop` service on the simulated
//! gripper, as franka_gripper gives them: one goal at a time (a new one preempts the old),
//! `current_width` feedback while the fingers move, and a result once they stop.

use reskill::robot::hardware::Robot;
use reskill::robot::sim::Sim;
use reskill_msgs::franka_msgs::{
    GraspFeedback, GraspGoal, GraspResult, HomingFeedback, HomingResult, MoveFeedback, MoveGoal,
    MoveResult,
};
use ros2_client::action::{GoalId, GoalInfo, GoalStatusEnum};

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
            // franka_gripper closes until the force holds whatever is there: the goal's width
            // only judges the grasp (`step`). The in-process skills' grasp (width 0) drives alike.
            Command::Grasp { speed, force, .. } => sim.gripper_grasp(0.0, speed, force),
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
