//! The evaluation's judge: whether an episode through the node set really opened the door,
//! from the sim's ground truth (`/reskill/sim/world_state`) at the robot time the executor ended
//! the task (its task event on `/reskill/skill_events`). Only the judge reads the ground truth;
//! no node that decides does.

use crate::ros;
use crate::ros::model_watch::subscribe;
use reskill_msgs::RosType;
use reskill_msgs::reskill_msgs::{SkillEvent, WorldState};
use ros2_client::{Node, Subscription};
use std::time::{Duration, Instant};

pub struct Judge {
    truth: Subscription<WorldState>,
    events: Subscription<SkillEvent>,
    /// The robot time (ns) the last task ended at, once its event has come.
    ended_ns: Option<i64>,
}

impl Judge {
    pub fn new(node: &mut Node) -> anyhow::Result<Self> {
        Ok(Judge {
            truth: subscribe(
                node,
                "/reskill/sim/world_state",
                WorldState::type_name(),
                ros::reliable(1000),
            )?,
            events: subscribe(
                node,
                "/reskill/skill_events",
                SkillEvent::type_name(),
                ros::reliable(100),
            )?,
            ended_ns: None,
        })
    }

    /// Forgets what came before the next episode.
    pub fn clear(&mut self) {
        while let Ok(Some(_)) = self.truth.take() {}
        while let Ok(Some(_)) = self.events.take() {}
        self.ended_ns = None;
    }

    /// Whether the door was open when the episode's task ended: waits (up to `timeout`) for
    /// the task's end event, then for the ground truth of that instant.
    pub fn door_open(&mut self, timeout: Duration) -> anyhow::Result<bool> {
        let deadline = Instant::now() + timeout;
        loop {
            while let Ok(Some((e, _))) = self.events.take() {
                if e.kind == SkillEvent::KIND_TASK && !e.start {
                    self.ended_ns = Some(e.header.stamp.to_nanos());
                }
            }
            if let Some(end) = self.ended_ns {
                while let Ok(Some((w, _))) = self.truth.take() {
                    if w.header.stamp.to_nanos() >= end {
                        return Ok(w.door_open);
                    }
                }
            }
            anyhow::ensure!(
                Instant::now() < deadline,
                "no {} within {timeout:?}: is reskill_sim up?",
                if self.ended_ns.is_some() {
                    "ground truth (/reskill/sim/world_state) of the task's end"
                } else {
                    "task end on /reskill/skill_events"
                }
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}
