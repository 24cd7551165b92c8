//! The executor's pre-flight, before its first task: the arm's state streams are there with the
//! `arm_id`'s joint names and base frame, the gripper's too, and the handle detector reports in
//! that frame. (That a controller takes the equilibrium pose is checked on every goal, from the
//! node's graph.) It names everything missing or mismatched at once.

use crate::franka::{FrankaRobot, Names};
use crate::ros;
use reskill::robot::hardware::Robot;
use reskill_msgs::RosType;
use reskill_msgs::geometry_msgs::PoseWithCovarianceStamped;
use ros2_client::{Node, Subscription};
use std::time::{Duration, Instant};

/// The robot time the arm holds per wait for the detector (s).
const HOLD_STEP: f64 = 0.02;

pub(super) struct Preflight {
    names: Names,
    detector_topic: String,
    detector: Subscription<PoseWithCovarianceStamped>,
}

impl Preflight {
    pub(super) fn new(
        node: &mut Node,
        names: Names,
        detector_topic: String,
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
            detector_topic,
            detector,
        })
    }

    /// What is wrong with the cell, waiting up to `timeout` (wall time) for each stream; empty
    /// when nothing is. The arm holds while the detector is awaited.
    pub(super) fn check(&mut self, robot: &mut FrankaRobot, timeout: Duration) -> Vec<String> {
        let connected = robot.connect(timeout).is_ok();
        let mut found = robot.mismatches(&self.names);
        let frame = format!("{}_link0", self.names.arm_id);
        let deadline = Instant::now() + timeout;
        let mut frames_seen = None;
        loop {
            while let Ok(Some((m, _))) = self.detector.take() {
                if m.header.frame_id == frame {
                    return found;
                }
                frames_seen = Some(m.header.frame_id);
            }
            if Instant::now() > deadline {
                break;
            }
            // A lockstep sim's detector reports as its time passes, and time passes as the arm
            // is commanded: hold it.
            if !connected || robot.advance(HOLD_STEP).is_err() {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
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
        found
    }
}
