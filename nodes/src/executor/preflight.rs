//! The executor's pre-flight, before its first task: the arm's state streams are there with the
//! `arm_id`'s joint names and base frame, their types and rates, the gripper's too, and the
//! handle detector reports in that frame. (That a controller takes the equilibrium pose is
//! checked on every goal, from the node's graph.) It names everything missing or mismatched at
//! once.

use crate::franka::{FrankaRobot, MinRates, Names};
use crate::ros;
use reskill::robot::hardware::Robot;
use reskill_msgs::RosType;
use reskill_msgs::geometry_msgs::{PoseStamped, PoseWithCovarianceStamped};
use reskill_msgs::sensor_msgs::JointState;
use ros2_client::{Context, Node, Subscription};
use std::time::{Duration, Instant};

/// The robot time the arm holds per wait (s).
const HOLD_STEP: f64 = 0.02;

/// The robot time the state streams' rates are measured over (s).
const RATE_WINDOW: f64 = 0.5;

pub(super) struct Preflight {
    names: Names,
    rates: MinRates,
    context: Context,
    detector_topic: String,
    detector: Subscription<PoseWithCovarianceStamped>,
}

impl Preflight {
    pub(super) fn new(
        node: &mut Node,
        context: Context,
        names: Names,
        detector_topic: String,
        rates: MinRates,
    ) -> anyhow::Result<Self> {
        let topic = node
            .create_topic(
                &ros::name(&detector_topic)?,
                PoseWithCovarianceStamped::type_name(),
                &ros::reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("topic {detector_topic}: {e:?}"))?;
        let detector = node
            .create_subscription(&topic, Some(ros::reliable(10)))
            .map_err(|e| anyhow::anyhow!("subscription {detector_topic}: {e:?}"))?;
        Ok(Preflight {
            names,
            rates,
            context,
            detector_topic,
            detector,
        })
    }

    /// What is wrong with the cell, waiting up to `timeout` (wall time) for each stream; empty
    /// when nothing is. The arm holds while the rates are measured and the detector awaited.
    pub(super) fn check(&mut self, robot: &mut FrankaRobot, timeout: Duration) -> Vec<String> {
        let connected = robot.connect(timeout).is_ok();
        let mut found = robot.mismatches(&self.names);
        found.extend(self.other_types());
        let frame = format!("{}_link0", self.names.arm_id);
        let deadline = Instant::now() + timeout;
        let mut frames_seen = None;
        let mut detected = false;
        robot.count_rates();
        let rated = robot.time() + RATE_WINDOW;
        while Instant::now() < deadline && !(detected && robot.time() >= rated) {
            while let Ok(Some((m, _))) = self.detector.take() {
                if m.header.frame_id == frame {
                    detected = true;
                } else {
                    frames_seen = Some(m.header.frame_id);
                }
            }
            // A lockstep sim's streams come as its time passes, and time passes as the arm is
            // commanded: hold it, in step with the state (the detector reports in wall time).
            let held = robot.advance(HOLD_STEP).and_then(|()| robot.catch_up());
            if !connected || held.is_err() {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        if connected {
            found.extend(robot.slow_streams(&self.names, self.rates));
        }
        if !detected {
            found.push(match frames_seen {
                Some(f) => format!(
                    "the handle detector on {} reports in frame {f:?}, not {frame:?}",
                    self.detector_topic
                ),
                None => format!(
                    "the handle detector on {} has not reported within {timeout:?}",
                    self.detector_topic
                ),
            });
        }
        found
    }

    /// The streams published as another type than the executor reads (DDS matches a reader
    /// only with writers of its type, so such a stream looks silent).
    fn other_types(&self) -> Vec<String> {
        let n = &self.names;
        let gripper = format!("{}/joint_states", n.gripper);
        [
            (&n.joint_states, JointState::type_name()),
            (&n.current_pose, PoseStamped::type_name()),
            (&gripper, JointState::type_name()),
            (&self.detector_topic, PoseWithCovarianceStamped::type_name()),
        ]
        .into_iter()
        .filter_map(|(topic, want)| {
            let want = format!("{}/msg/{}", want.package_name(), want.type_name());
            let others: Vec<String> = ros::published_types(&self.context, topic)
                .into_iter()
                .filter(|t| *t != want)
                .collect();
            (!others.is_empty())
                .then(|| format!("{topic} is published as {}, not {want}", others.join(", ")))
        })
        .collect()
    }
}
