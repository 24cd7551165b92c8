//! `reskill_state_estimator`: the belief over the 18-D world state (`/reskill/belief`) from
//! proprioception (joint states, the TCP pose, the gripper's fingers) and the handle
//! observations, assembled as the in-process belief is (`Task::perceive`, `Sim::world_state`).
//!
//! The handle position is filtered by [`HandleFilter`] in one of two modes:
//! - `kalman`: a Kalman filter over a handle that stays where it is, but for a slow random walk
//!   (`process_noise`, m^2/s per axis) and what a robot action may move it (`action_noise`, m
//!   per axis, added at the end of every skill: turning the handle and pulling the door move
//!   the grasp point by centimetres). Each observation's covariance is its measurement noise
//!   (or `measurement_sigma` when set). Between actions its variance shrinks as sigma^2 / n.
//! - `protocol`: the evaluation protocol's estimator, in which a fresh estimate is made after
//!   every robot action with half the sigma of the one before. From perception of constant
//!   sigma the node gets that by averaging: after the k-th action the estimate is the mean of
//!   the first 4^k observations that follow (sigma / 2^k), held until the next action. A robot
//!   action is the end of a nominal or recovery skill on `/reskill/skill_events`; the start of
//!   a task restarts the count. Whoever decides on the belief waits for `observations` to reach
//!   4^`actions` (capped at `protocol_max_observations`, past which sigma stops halving).
//!
//! The rest of the state: joints and TCP position as measured, gripper = the sum of the finger
//! positions, `door_yaw` from the observation's orientation (perception reports the handle in
//! the door's frame), `tcp_roll` as `Sim::world_state` computes it from the TCP orientation in
//! that frame. The handle and hinge angles are tracked without door sensing, from what a real
//! cell has ([`door`]: the arm's kinematics while it holds the handle, the handle detector, the
//! door's behaviour, with the scene's door model); with `door_state_topic` set (a hinge encoder
//! and a handle tracker; in the sim, its ground truth `/reskill/sim/world_state` can stand in)
//! they come from it.
//!
//! For a viewer, the believed handle as a frame on `/tf` ([`frames::believed_handle`]) and its
//! covariance ellipsoid on `markers_topic` ([`markers::belief`]), at `view_rate` per second of
//! the beliefs' stamps.

pub mod door;
mod estimate;

pub use estimate::*;

use crate::frames::{self, Throttle};
use crate::markers;
use crate::ros;
use crate::ros::model_watch::{advertise, read_at_start, subscribe};
use crate::ros::params::{Get, Values};
use crate::ros::wake::{IDLE, Wake};
use reskill_msgs::RosType;
use reskill_msgs::builtin_interfaces::Time;
use reskill_msgs::geometry_msgs::{PoseStamped, PoseWithCovarianceStamped};
use reskill_msgs::reskill_msgs::{Belief, SkillEvent, WorldState};
use reskill_msgs::sensor_msgs::JointState;
use reskill_msgs::tf2_msgs::TFMessage;
use reskill_msgs::visualization_msgs::MarkerArray;
use ros2_client::ros2::LogLevel;
use ros2_client::{Node, Publisher, Subscription};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

pub const NODE: &str = "reskill_state_estimator";

pub struct EstimatorNode {
    node: Node,
    estimator: Estimator,
    joint_states: Subscription<JointState>,
    current_pose: Subscription<PoseStamped>,
    gripper: Subscription<JointState>,
    handle_pose: Subscription<PoseWithCovarianceStamped>,
    skill_events: Subscription<SkillEvent>,
    door_state: Option<Subscription<WorldState>>,
    belief: Publisher<Belief>,
    tf: Publisher<TFMessage>,
    markers: Publisher<MarkerArray>,
    view: Throttle,
    wake: Wake,
    /// The inputs refused so far, each logged the first time: a stream of bad input does not
    /// flood rosout.
    refused: std::collections::BTreeSet<&'static str>,
}

impl EstimatorNode {
    pub fn new(values: Values) -> anyhow::Result<Self> {
        let context = ros::context()?;
        let mut node = ros::node(&context, NODE, &values, read_at_start)?;
        let qos = ros::reliable(ros::JUDGING_DEPTH);
        let s = |n: &str| values.string(n);
        let mut joint_states = subscribe(
            &mut node,
            &s("joint_states_topic"),
            JointState::type_name(),
            qos.clone(),
        )?;
        let mut current_pose = subscribe(
            &mut node,
            &s("current_pose_topic"),
            PoseStamped::type_name(),
            qos.clone(),
        )?;
        let mut gripper = subscribe(
            &mut node,
            &s("gripper_joint_states_topic"),
            JointState::type_name(),
            qos.clone(),
        )?;
        let mut handle_pose = subscribe(
            &mut node,
            &s("handle_pose_topic"),
            PoseWithCovarianceStamped::type_name(),
            qos.clone(),
        )?;
        let mut skill_events = subscribe(
            &mut node,
            &s("skill_events_topic"),
            SkillEvent::type_name(),
            qos.clone(),
        )?;
        let mut door_state = match s("door_state_topic") {
            t if t.is_empty() => None,
            t => Some(subscribe(
                &mut node,
                &t,
                WorldState::type_name(),
                qos.clone(),
            )?),
        };
        let belief = advertise(&mut node, &s("belief_topic"), Belief::type_name(), qos)?;
        let tf = advertise(
            &mut node,
            &s("tf_topic"),
            TFMessage::type_name(),
            ros::reliable(100),
        )?;
        let markers = advertise(
            &mut node,
            &s("markers_topic"),
            MarkerArray::type_name(),
            ros::reliable(10),
        )?;
        ros::spin(&mut node)?;
        let mut wake = Wake::new()?;
        wake.watch(&mut joint_states)?;
        wake.watch(&mut current_pose)?;
        wake.watch(&mut gripper)?;
        wake.watch(&mut handle_pose)?;
        wake.watch(&mut skill_events)?;
        if let Some(door_state) = &mut door_state {
            wake.watch(door_state)?;
        }
        let me = EstimatorNode {
            node,
            estimator: Estimator::new(&values)?,
            joint_states,
            current_pose,
            gripper,
            handle_pose,
            skill_events,
            door_state,
            belief,
            tf,
            markers,
            view: Throttle::new(values.double("view_rate")),
            wake,
            refused: Default::default(),
        };
        me.log(
            LogLevel::Info,
            &format!(
                "estimating in {} mode; handle and hinge angles {}",
                values.string("estimator"),
                match values.string("door_state_topic") {
                    t if t.is_empty() => "tracked from the arm and the detector".to_string(),
                    t => format!("from {t}"),
                }
            ),
        );
        Ok(me)
    }

    fn log(&self, level: LogLevel, msg: &str) {
        ros::log(&self.node, Time::now(), level, msg);
    }

    fn refuse(&mut self, what: &'static str, why: String) {
        if self.refused.insert(what) {
            self.log(LogLevel::Warn, &format!("{what} refused: {why}"));
        }
    }

    /// Runs until `stop` is set (SIGINT or SIGTERM).
    pub fn run(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        while !stop.load(Ordering::Relaxed) {
            if !self.serve() {
                // Until an input comes or a held instant's wait is over.
                let release = self.estimator.next_release_ns().map_or(IDLE, |at| {
                    Duration::from_nanos((at - ros::now_ns()).max(0) as u64)
                });
                self.wake.wait(release.min(IDLE));
            }
        }
        self.log(LogLevel::Info, "stopping");
        Ok(())
    }

    /// Takes what has arrived, in the order it was published; whether anything had.
    fn serve(&mut self) -> bool {
        let mut inputs = Vec::new();
        let published = |info: &ros2_client::MessageInfo| {
            info.source_timestamp()
                .map_or_else(ros::now_ns, |t| t.to_nanos())
        };
        // The clock first: what was published before the joint states taken has arrived by the
        // time the other topics are read.
        while let Ok(Some((m, i))) = self.joint_states.take() {
            inputs.push((published(&i), Input::Joints(m)));
        }
        while let Ok(Some((m, i))) = self.skill_events.take() {
            inputs.push((published(&i), Input::Event(m)));
        }
        while let Ok(Some((m, i))) = self.handle_pose.take() {
            inputs.push((published(&i), Input::Handle(Box::new(m))));
        }
        while let Ok(Some((m, i))) = self.gripper.take() {
            inputs.push((published(&i), Input::Gripper(m)));
        }
        while let Ok(Some((m, i))) = self.current_pose.take() {
            inputs.push((published(&i), Input::Pose(Box::new(m))));
        }
        if let Some(door_state) = &self.door_state {
            while let Ok(Some((m, i))) = door_state.take() {
                inputs.push((published(&i), Input::Door(Box::new(m))));
            }
        }
        in_publish_order(&mut inputs);
        let (beliefs, refused) = self.estimator.take_arrived(&inputs, ros::now_ns());
        for (what, why) in refused {
            self.refuse(what, why);
        }
        self.publish(beliefs);
        !inputs.is_empty()
    }

    fn publish(&mut self, beliefs: Vec<Belief>) {
        for b in beliefs {
            if self.view.due(b.header.stamp.to_nanos()) {
                let _ = self.tf.publish(TFMessage {
                    transforms: vec![frames::believed_handle(&b)],
                });
                let _ = self.markers.publish(markers::belief(&b));
            }
            let _ = self.belief.publish(b);
        }
    }
}
