//! The dry run's plan: a skill run on an arm that reaches every equilibrium pose it is sent,
//! starting where the real arm is. It keeps each pose as the skill would send it, and the first
//! one the arm's limits would refuse, instead of sending anything.

use crate::franka::Limits;
use crate::ros;
use nalgebra::Isometry3;
use reskill::robot::hardware::Robot;
use reskill::robot::kinematics::Joints;
use reskill_msgs::geometry_msgs::PoseStamped;
use reskill_msgs::nav_msgs::Path;
use reskill_msgs::std_msgs::Header;
use std::convert::Infallible;

/// The least time between two targets the limits measure speed over (s): the period the
/// executor streams targets at.
const STREAM_PERIOD: f64 = 0.02;

/// A planned arm. Time starts at 0 with the measured state.
pub(super) struct Planner<'a> {
    limits: &'a Limits,
    target: Isometry3<f64>,
    joints: Joints,
    width: f64,
    time: f64,
    target_time: f64,
    /// The targets of the skill being planned, with their time (s).
    poses: Vec<(f64, Isometry3<f64>)>,
    /// The first target refused: its time and why.
    refused: Option<(f64, String)>,
}

impl<'a> Planner<'a> {
    pub(super) fn new(limits: &'a Limits, tcp: Isometry3<f64>, joints: Joints, width: f64) -> Self {
        Planner {
            limits,
            target: tcp,
            joints,
            width,
            time: 0.0,
            target_time: 0.0,
            poses: vec![],
            refused: None,
        }
    }

    /// The skill planned since the last call, as a path in `frame` stamped from `start_ns` (the
    /// robot time the plan starts at), and the first refusal in it.
    pub(super) fn take_path(
        &mut self,
        frame: &str,
        start_ns: i64,
    ) -> (Path, Option<(f64, String)>) {
        let header = |t: f64| Header {
            stamp: ros::stamp(start_ns + (t * 1e9).round() as i64),
            frame_id: frame.to_string(),
        };
        let path = Path {
            header: header(self.poses.first().map_or(self.time, |p| p.0)),
            poses: self
                .poses
                .drain(..)
                .map(|(t, pose)| PoseStamped {
                    header: header(t),
                    pose: ros::pose::to_pose(&pose),
                })
                .collect(),
        };
        (path, self.refused.take())
    }

    /// The targets planned since the last call, and the waypoints among them: where the
    /// targets hold (the skill settles or switches the gripper there) and the last.
    pub(super) fn take_waypoints(&mut self) -> (Vec<Isometry3<f64>>, Vec<Isometry3<f64>>) {
        let poses: Vec<_> = self.poses.drain(..).collect();
        let mut waypoints: Vec<_> = poses
            .windows(2)
            .filter(|w| w[1].0 - w[0].0 > 1.5 * STREAM_PERIOD)
            .map(|w| w[0].1)
            .collect();
        waypoints.extend(poses.last().map(|p| p.1));
        self.refused = None;
        (poses.into_iter().map(|p| p.1).collect(), waypoints)
    }
}

impl Robot for Planner<'_> {
    type Error = Infallible;

    fn tcp_pose(&self) -> Isometry3<f64> {
        self.target
    }

    fn joints(&self) -> Joints {
        self.joints
    }

    fn gripper_width(&self) -> f64 {
        self.width
    }

    fn set_tcp_target(&mut self, target: Isometry3<f64>) {
        let dt = (self.time - self.target_time).max(STREAM_PERIOD);
        if self.refused.is_none()
            && let Some(why) = self.limits.refusal(&target, &self.target, &self.target, dt)
        {
            self.refused = Some((self.time, why));
        }
        // A held target is sent again as the same pose: the path keeps it once.
        if self.poses.last().is_none_or(|(_, p)| *p != target) {
            self.poses.push((self.time, target));
        }
        self.target = target;
        self.target_time = self.time;
    }

    fn gripper_move(&mut self, width: f64, _speed: f64) {
        self.width = width;
    }

    fn gripper_grasp(&mut self, width: f64, _speed: f64, _force: f64) {
        self.width = width;
    }

    fn advance(&mut self, duration: f64) -> Result<(), Infallible> {
        self.time += duration;
        Ok(())
    }

    fn time(&self) -> f64 {
        self.time
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use reskill::config::SceneConfig;
    use reskill::robot::episode::episode_rng;
    use reskill::robot::skills::SkillSet;
    use reskill::robot::task::Belief;
    use reskill::robot::task::Task;

    /// The task and the exact belief at an episode's start.
    fn task() -> (Task, Belief) {
        let scene = SceneConfig::load(&SceneConfig::default_file()).unwrap();
        let skills = SkillSet::load(&SkillSet::default_file(), &scene).unwrap();
        let handle = scene.handles[0].clone();
        let task = Task {
            scene,
            skills,
            handle,
        };
        let sim = task.new_sim(&mut episode_rng(1, 0)).unwrap();
        let belief = task.exact(&sim);
        (task, belief)
    }

    #[test]
    fn a_planned_reach_ends_on_the_believed_handle_and_sends_nothing_twice() {
        let (task, belief) = task();
        let limits = Limits::default();
        let start = task.start_pose();
        let mut plan = Planner::new(&limits, start, task.scene.start_joints, 0.08);
        let Ok(()) = task.run_nominal(&mut plan, 0, &belief);
        let (path, refused) = plan.take_path("panda_link0", 5_000_000_000);
        assert!(refused.is_none(), "{refused:?}");
        assert!(path.poses.len() > 10);
        assert!(path.poses.windows(2).all(|w| w[0].pose != w[1].pose));
        assert!(
            path.poses
                .iter()
                .all(|p| p.header.frame_id == "panda_link0")
        );
        let stamps: Vec<i64> = path
            .poses
            .iter()
            .map(|p| p.header.stamp.to_nanos())
            .collect();
        assert!(stamps[0] >= 5_000_000_000 && stamps.windows(2).all(|w| w[0] < w[1]));
        // Reach-and-grasp ends holding the handle: the last target is the believed grasp pose.
        let last = path.poses.last().unwrap().pose.position;
        let grasp = belief.frame * task.skills.nominal[0].waypoints.last().unwrap().pose;
        let end = Vector3::new(last.x, last.y, last.z);
        assert!((end - grasp.translation.vector).norm() < 1e-9);
        assert!(
            plan.gripper_width() < 0.01,
            "the fingers close on the handle"
        );
    }

    #[test]
    fn a_plan_outside_the_workspace_or_too_fast_is_refused_with_the_limit() {
        let (task, belief) = task();
        let start = task.start_pose();
        // A box 1 cm around the start: the reach leaves it.
        let boxed = Limits {
            workspace_min: start.translation.vector.add_scalar(-0.01),
            workspace_max: start.translation.vector.add_scalar(0.01),
            ..Limits::default()
        };
        let mut plan = Planner::new(&boxed, start, task.scene.start_joints, 0.08);
        let Ok(()) = task.run_nominal(&mut plan, 0, &belief);
        let (path, refused) = plan.take_path("panda_link0", 0);
        let (_, why) = refused.expect("a reach out of the box is refused");
        assert!(why.contains("workspace box"), "{why}");
        assert!(
            !path.poses.is_empty(),
            "the path is planned whole all the same"
        );
        let slow = Limits {
            max_speed: 0.01,
            ..Limits::default()
        };
        let mut plan = Planner::new(&slow, start, task.scene.start_joints, 0.08);
        let Ok(()) = task.run_nominal(&mut plan, 0, &belief);
        let (_, why) = plan.take_path("panda_link0", 0).1.expect("too fast");
        assert!(why.contains("max_speed"), "{why}");
    }
}
