//! The paper's hand-engineered recoveries, as skills like any other (so they drive the same
//! `Robot` code): recover-to-start opens the gripper and moves straight back to the start pose;
//! recover-to-prev moves straight to a state of the failed skill's precondition, drawn from its
//! D+ in the current handle estimate's frame, opening or closing the gripper to match; retry runs
//! the failed nominal skill again. None uses a learned recovery; recover-to-prev uses the
//! precondition's D+, as the paper defines it. The skill graph can hold each as an edge out of a
//! failure mode, so value iteration weighs them against the learned recoveries.

use crate::method::features;
use crate::method::precondition::{Chain, Precondition};
use crate::robot::hardware::Robot;
use crate::robot::skills::{CLOSED_BELOW, Frame, Skill, Waypoint};
use crate::robot::task::{Belief, Task};
use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A hand-engineered recovery, ordered as the skill graph breaks a tie between them: the one
/// that needs least of the state first (recover-to-start needs nothing of it; recover-to-prev
/// the precondition and the handle estimate; retry the failed skill to work from where it
/// failed).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Heuristic {
    /// Open the gripper and straight back to the start pose.
    RecoverToStart,
    /// Straight to a state of the failed skill's precondition.
    RecoverToPrev,
    /// The failed nominal skill again.
    Retry,
}

impl Heuristic {
    pub const ALL: [Heuristic; 3] = [
        Heuristic::RecoverToStart,
        Heuristic::RecoverToPrev,
        Heuristic::Retry,
    ];

    /// Its own validation stream per failure mode (fixed, whatever the order above).
    pub fn stream(self) -> u64 {
        match self {
            Heuristic::Retry => 0,
            Heuristic::RecoverToPrev => 1,
            Heuristic::RecoverToStart => 2,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Heuristic::Retry => "retry",
            Heuristic::RecoverToPrev => "recover-to-prev",
            Heuristic::RecoverToStart => "recover-to-start",
        }
    }

    /// The precondition it aims for after nominal skill `failed` failed (the goal is
    /// `failed + 1` when the last skill is retried).
    pub fn target(self, failed: usize) -> usize {
        match self {
            Heuristic::Retry => failed + 1,
            Heuristic::RecoverToPrev => failed,
            Heuristic::RecoverToStart => 0,
        }
    }

    /// Runs it on `robot` from `belief` after nominal skill `failed` failed (`rng`: the draw of
    /// recover-to-prev's target).
    pub fn run<R: Robot + ?Sized, G: Rng + ?Sized>(
        self,
        task: &Task,
        robot: &mut R,
        chain: &Chain,
        failed: usize,
        belief: &Belief,
        rng: &mut G,
    ) -> Result<(), R::Error> {
        match self {
            Heuristic::Retry => task.run_nominal(robot, failed, belief),
            Heuristic::RecoverToPrev => {
                recover_to_precondition(task, robot, &chain.preconditions[failed], belief, rng)
                    .map(|_| ())
            }
            Heuristic::RecoverToStart => recover_to_start(task, robot),
        }
    }
}

/// Draws from D+ before recover-to-prev settles for its mean.
const DRAWS: usize = 100;

/// Straight from `tcp` to `target` (both in the base frame). Closed fingers open where they are
/// first: neither a release nor a fresh grasp can start from them.
fn straight_to(name: &str, tcp: &Isometry3<f64>, gripper_closed: bool, target: Waypoint) -> Skill {
    let mut waypoints = Vec::with_capacity(2);
    if gripper_closed {
        waypoints.push(Waypoint {
            pose: *tcp,
            close_gripper: false,
        });
    }
    waypoints.push(target);
    Skill {
        name: name.to_string(),
        frame: Frame::Base,
        waypoints,
    }
}

/// recover-to-start from the TCP pose `tcp` (base frame) to the start pose `start`.
pub fn to_start(tcp: &Isometry3<f64>, gripper_width: f64, start: &Isometry3<f64>) -> Skill {
    let target = Waypoint {
        pose: *start,
        close_gripper: false,
    };
    straight_to(
        "recover-to-start",
        tcp,
        gripper_width < CLOSED_BELOW,
        target,
    )
}

/// The waypoint a state with features `x` asks for, in the handle frame the features are
/// measured in: the TCP at its offset from the handle, level but for its roll about the door
/// normal, and the gripper closed if the fingers are.
pub fn waypoint_of(x: &DVector<f64>) -> Waypoint {
    let o = features::TCP_OFFSET;
    Waypoint {
        pose: Isometry3::from_parts(
            Translation3::new(x[o], x[o + 1], x[o + 2]),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), x[features::TCP_ROLL]),
        ),
        close_gripper: x[features::GRIPPER] < CLOSED_BELOW,
    }
}

/// recover-to-prev toward `rho` (the failed skill's precondition) from the TCP pose `tcp`;
/// `handle` is the current handle estimate's frame (door orientation, origin at the believed
/// grasp point). Returns the skill and the target it draws (base frame).
pub fn to_precondition<R: Rng + ?Sized>(
    rho: &Precondition,
    handle: &Isometry3<f64>,
    tcp: &Isometry3<f64>,
    gripper_width: f64,
    rng: &mut R,
) -> (Skill, Waypoint) {
    let w = waypoint_of(&rho.draw_where_it_holds(DRAWS, rng));
    let target = Waypoint {
        pose: handle * w.pose,
        close_gripper: w.close_gripper,
    };
    let skill = straight_to("recover-to-prev", tcp, gripper_width < CLOSED_BELOW, target);
    (skill, target)
}

/// Runs recover-to-start on `robot`: opens the gripper and moves straight back to the task's
/// start pose.
pub fn recover_to_start<R: Robot + ?Sized>(task: &Task, robot: &mut R) -> Result<(), R::Error> {
    let skill = to_start(&robot.tcp_pose(), robot.gripper_width(), &task.start_pose());
    task.run_unanchored(robot, &skill)
}

/// Runs recover-to-prev on `robot`: moves straight to a state drawn from `rho` (the failed
/// skill's precondition) in the believed handle's frame. Returns the target (base frame).
pub fn recover_to_precondition<R: Robot + ?Sized, G: Rng + ?Sized>(
    task: &Task,
    robot: &mut R,
    rho: &Precondition,
    belief: &Belief,
    rng: &mut G,
) -> Result<Waypoint, R::Error> {
    let (skill, target) = to_precondition(
        rho,
        &belief.current_handle_frame(),
        &robot.tcp_pose(),
        robot.gripper_width(),
        rng,
    );
    task.run_unanchored(robot, &skill)?;
    Ok(target)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_fingers_open_where_they_are_before_the_move() {
        let tcp = Isometry3::translation(0.5, 0.0, 0.8);
        let start = Isometry3::translation(0.3, 0.0, 0.6);
        let closed = to_start(&tcp, 0.0, &start);
        assert_eq!(closed.frame, Frame::Base);
        assert_eq!(closed.waypoints.len(), 2);
        assert_eq!(closed.waypoints[0].pose, tcp);
        assert!(closed.waypoints.iter().all(|w| !w.close_gripper));
        assert_eq!(closed.waypoints[1].pose, start);
        let open = to_start(&tcp, 0.08, &start);
        assert_eq!(open.waypoints, vec![closed.waypoints[1]]);
    }

    #[test]
    fn a_feature_vector_becomes_its_tcp_offset_roll_and_gripper() {
        let x = DVector::from_vec(vec![0.01, -0.02, 0.03, 0.02, 0.0, 0.0, 0.5]);
        let w = waypoint_of(&x);
        assert!((w.pose.translation.vector - Vector3::new(0.01, -0.02, 0.03)).norm() < 1e-12);
        let up = w.pose.rotation * Vector3::y();
        assert!(
            ((-up.x).atan2(up.y) - 0.5).abs() < 1e-12,
            "roll as the state measures it"
        );
        assert!(w.close_gripper);
        let mut open = x.clone();
        open[features::GRIPPER] = 0.08;
        assert!(!waypoint_of(&open).close_gripper);
    }
}
