//! `reskill record`: the node set's topics over DDS into a rosbag2 MCAP bag ([`crate::bag`]).
//! Each message is taken as its type and written back in CDR, which for a given type is one
//! byte string, so the bag holds what was sent; log time is when it arrived here, publish time
//! its writer's source timestamp. The bag is flushed (its chunk closed) every second, so a
//! recorder that dies leaves a bag whose completed chunks read.

use crate::bag::{BagError, BagWriter, Qos, cdr};
use crate::ros;
use crate::ros::model_watch::subscribe;
use reskill_msgs::RosType;
use reskill_msgs::geometry_msgs::{PoseStamped, PoseWithCovarianceStamped};
use reskill_msgs::reskill_msgs::{
    Belief, FailureMode, ModelInfo, SkillEvent, SymbolicState, TrainingProgress, WorldState,
};
use reskill_msgs::rosgraph_msgs::Clock;
use reskill_msgs::sensor_msgs::JointState;
use reskill_msgs::std_msgs::StringMsg;
use reskill_msgs::tf2_msgs::TFMessage;
use reskill_msgs::visualization_msgs::MarkerArray;
use ros2_client::Node;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What a subscription yields: the message in CDR and its source timestamp (ns).
type Take = Box<dyn FnMut() -> Option<(Vec<u8>, Option<i64>)>>;

/// The topics `reskill record` knows: the node set's and the arm's (franka_ros2's names), and
/// what a viewer draws (the robot model, the frames and the markers).
pub const TOPICS: [(&str, &str, Qos); 22] = [
    (
        "/franka/joint_states",
        "sensor_msgs/msg/JointState",
        Qos::Reliable,
    ),
    (
        "/franka_robot_state_broadcaster/current_pose",
        "geometry_msgs/msg/PoseStamped",
        Qos::Reliable,
    ),
    (
        "/franka_gripper/joint_states",
        "sensor_msgs/msg/JointState",
        Qos::Reliable,
    ),
    (
        "/cartesian_impedance_example_controller/equilibrium_pose",
        "geometry_msgs/msg/PoseStamped",
        Qos::Reliable,
    ),
    (
        "/reskill/perception/handle_pose",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        Qos::Reliable,
    ),
    (
        "/reskill/sim/world_state",
        "reskill_msgs/msg/WorldState",
        Qos::Reliable,
    ),
    ("/reskill/belief", "reskill_msgs/msg/Belief", Qos::Reliable),
    (
        "/reskill/symbolic_state",
        "reskill_msgs/msg/SymbolicState",
        Qos::Reliable,
    ),
    (
        "/reskill/failure_mode",
        "reskill_msgs/msg/FailureMode",
        Qos::Reliable,
    ),
    (
        "/reskill/skill_events",
        "reskill_msgs/msg/SkillEvent",
        Qos::Reliable,
    ),
    ("/reskill/model", "reskill_msgs/msg/ModelInfo", Qos::Latched),
    (
        "/reskill/training_progress",
        "reskill_msgs/msg/TrainingProgress",
        Qos::Reliable,
    ),
    ("/clock", "rosgraph_msgs/msg/Clock", Qos::Reliable),
    ("/joint_states", "sensor_msgs/msg/JointState", Qos::Reliable),
    ("/robot_description", "std_msgs/msg/String", Qos::Latched),
    ("/tf", "tf2_msgs/msg/TFMessage", Qos::Reliable),
    ("/tf_static", "tf2_msgs/msg/TFMessage", Qos::Latched),
    (
        "/reskill/markers/door",
        "visualization_msgs/msg/MarkerArray",
        Qos::Latched,
    ),
    (
        "/reskill/markers/belief",
        "visualization_msgs/msg/MarkerArray",
        Qos::Reliable,
    ),
    (
        "/reskill/markers/preconditions",
        "visualization_msgs/msg/MarkerArray",
        Qos::Reliable,
    ),
    (
        "/reskill/markers/failure_mode",
        "visualization_msgs/msg/MarkerArray",
        Qos::Reliable,
    ),
    (
        "/reskill/markers/waypoints",
        "visualization_msgs/msg/MarkerArray",
        Qos::Reliable,
    ),
];

/// Something to do with a message type known at run time only by its name: see [`with_type`].
pub trait ForType {
    type Out;
    fn run<M: Serialize + DeserializeOwned + RosType + 'static>(self) -> Self::Out;
}

/// `f` run with the Rust type of the ROS type `ty` (`pkg/msg/Type`), if reskill has it.
pub fn with_type<F: ForType>(ty: &str, f: F) -> Option<F::Out> {
    Some(match ty {
        "sensor_msgs/msg/JointState" => f.run::<JointState>(),
        "geometry_msgs/msg/PoseStamped" => f.run::<PoseStamped>(),
        "geometry_msgs/msg/PoseWithCovarianceStamped" => f.run::<PoseWithCovarianceStamped>(),
        "reskill_msgs/msg/WorldState" => f.run::<WorldState>(),
        "reskill_msgs/msg/Belief" => f.run::<Belief>(),
        "reskill_msgs/msg/SymbolicState" => f.run::<SymbolicState>(),
        "reskill_msgs/msg/FailureMode" => f.run::<FailureMode>(),
        "reskill_msgs/msg/SkillEvent" => f.run::<SkillEvent>(),
        "reskill_msgs/msg/ModelInfo" => f.run::<ModelInfo>(),
        "reskill_msgs/msg/TrainingProgress" => f.run::<TrainingProgress>(),
        "rosgraph_msgs/msg/Clock" => f.run::<Clock>(),
        "std_msgs/msg/String" => f.run::<StringMsg>(),
        "tf2_msgs/msg/TFMessage" => f.run::<TFMessage>(),
        "visualization_msgs/msg/MarkerArray" => f.run::<MarkerArray>(),
        _ => return None,
    })
}

/// The QoS a recorder subscribes and a player publishes with.
pub fn profile(qos: Qos) -> ros2_client::QosProfile {
    match qos {
        Qos::Reliable => ros::reliable(10_000),
        Qos::Latched => ros::latched(),
    }
}

/// A subscription to a topic that yields each message in CDR.
struct Tap<'a> {
    node: &'a mut Node,
    topic: &'a str,
    qos: Qos,
}

impl ForType for Tap<'_> {
    type Out = anyhow::Result<Take>;

    fn run<M: Serialize + DeserializeOwned + RosType + 'static>(self) -> Self::Out {
        let sub = subscribe::<M>(self.node, self.topic, M::type_name(), profile(self.qos))?;
        Ok(Box::new(move || {
            let (m, info) = sub.take().ok()??;
            let bytes = cdr(&m).ok()?;
            Some((bytes, info.source_timestamp().map(|t| t.to_nanos())))
        }))
    }
}

fn take_for(node: &mut Node, topic: &str, ty: &str, qos: Qos) -> anyhow::Result<Take> {
    with_type(ty, Tap { node, topic, qos })
        .unwrap_or_else(|| Err(anyhow::anyhow!("{topic}: no recorder for type {ty}")))
}

/// The known topics named in `wanted` (all when empty), or which one is not known.
pub fn select(wanted: &[String]) -> anyhow::Result<Vec<(&'static str, &'static str, Qos)>> {
    if wanted.is_empty() {
        return Ok(TOPICS.to_vec());
    }
    wanted
        .iter()
        .map(|w| {
            TOPICS
                .iter()
                .find(|(t, ..)| t == w)
                .copied()
                .ok_or_else(|| {
                    let known: Vec<_> = TOPICS.iter().map(|(t, ..)| *t).collect();
                    anyhow::anyhow!(
                        "--topics: {w} is not a topic reskill records (it records {})",
                        known.join(", ")
                    )
                })
        })
        .collect()
}

/// Subscriptions to the topics a bag records, on their own node: they drain into a
/// [`Recording`] when there is one, and are dropped when not. The last message of each latched
/// topic is kept: a latched topic sends once, and every bag started later must still hold it
/// (a viewer without `/tf_static` has no robot).
pub struct Recorder {
    node: Node,
    taps: Vec<Take>,
    latched: Vec<bool>,
    last: Vec<Option<(Vec<u8>, u64)>>,
}

impl Recorder {
    pub fn new(name: &str, topics: &[(&'static str, &'static str, Qos)]) -> anyhow::Result<Self> {
        let context = ros::context()?;
        let mut node = ros::node(&context, name, &Default::default(), |_, _| Ok(()))?;
        ros::spin(&mut node)?;
        let mut taps = Vec::new();
        for &(topic, ty, qos) in topics {
            taps.push(take_for(&mut node, topic, ty, qos)?);
        }
        Ok(Recorder {
            node,
            taps,
            latched: topics.iter().map(|t| t.2 == Qos::Latched).collect(),
            last: vec![None; topics.len()],
        })
    }

    /// Writes into a bag just started what each latched topic last sent.
    pub fn write_latched(&self, into: &mut Recording) -> anyhow::Result<()> {
        let log = ros::now_ns().max(0) as u64;
        for (i, last) in self.last.iter().enumerate() {
            if let Some((cdr, publish)) = last {
                into.bag.write(into.channels[i], log, *publish, cdr)?;
                into.counts[i] += 1;
            }
        }
        Ok(())
    }

    /// The topics of `topics` no publisher of which is known yet.
    pub fn unpublished(&self, topics: &[&str]) -> Vec<String> {
        topics
            .iter()
            .filter(|t| self.node.publisher_count(t) == 0)
            .map(|t| t.to_string())
            .collect()
    }

    /// Takes everything that has arrived, into `into` when recording; whether anything had.
    pub fn drain(&mut self, mut into: Option<&mut Recording>) -> anyhow::Result<bool> {
        let any = self.take(|i, cdr, log, publish| {
            if let Some(r) = into.as_deref_mut() {
                r.bag.write(r.channels[i], log, publish, cdr)?;
                r.counts[i] += 1;
            }
            Ok(())
        })?;
        if let Some(r) = into
            && r.flushed.elapsed() > Duration::from_secs(1)
        {
            r.bag.flush()?;
            r.flushed = Instant::now();
        }
        Ok(any)
    }

    /// Hands `each` everything that has arrived: the topic's index, the message in CDR, its
    /// arrival and its publish time (ns); whether anything had.
    pub fn take(
        &mut self,
        mut each: impl FnMut(usize, &[u8], u64, u64) -> anyhow::Result<()>,
    ) -> anyhow::Result<bool> {
        let mut any = false;
        for (i, take) in self.taps.iter_mut().enumerate() {
            while let Some((cdr, sent)) = take() {
                any = true;
                let log = ros::now_ns().max(0) as u64;
                let publish = sent.map_or(log, |t| t.max(0) as u64);
                each(i, &cdr, log, publish)?;
                if self.latched[i] {
                    self.last[i] = Some((cdr, publish));
                }
            }
        }
        Ok(any)
    }

    /// What each latched topic last sent, by topic index.
    pub fn latched(&self) -> impl Iterator<Item = (usize, &[u8])> {
        self.last
            .iter()
            .enumerate()
            .filter_map(|(i, l)| l.as_ref().map(|(cdr, _)| (i, cdr.as_slice())))
    }
}

/// One bag being recorded: its writer, a channel per topic of the recorder, the counts.
pub struct Recording {
    bag: BagWriter,
    topics: Vec<&'static str>,
    channels: Vec<u16>,
    counts: Vec<u64>,
    flushed: Instant,
}

impl Recording {
    /// A new bag at `out` for `topics`, in the order a [`Recorder`] of them has.
    pub fn create(
        out: &Path,
        topics: &[(&'static str, &'static str, Qos)],
    ) -> anyhow::Result<Self> {
        let mut bag = BagWriter::create(out)?;
        let mut channels = Vec::new();
        for &(topic, ty, qos) in topics {
            channels.push(bag.add_topic(topic, ty, qos)?);
        }
        Ok(Recording {
            bag,
            topics: topics.iter().map(|t| t.0).collect(),
            counts: vec![0; channels.len()],
            channels,
            flushed: Instant::now(),
        })
    }

    /// A fact about the whole bag, in its metadata's `custom_data`.
    pub fn set_custom(&mut self, key: &str, value: &str) {
        self.bag.set_custom(key, value);
    }

    /// Writes the metadata and the summary; the count of messages per topic.
    pub fn finish(self) -> anyhow::Result<Vec<(&'static str, u64)>> {
        self.bag
            .finish()
            .map_err(|e: BagError| anyhow::anyhow!(e))?;
        Ok(self.topics.into_iter().zip(self.counts).collect())
    }
}

/// How long a recorder stopped still takes what arrives.
const STOP_GRACE: Duration = Duration::from_millis(100);

/// Records `topics` into `out` until `stop` is set or `duration` has passed (and
/// [`STOP_GRACE`] more); the count of messages per topic.
pub fn record(
    out: &Path,
    topics: &[(&'static str, &'static str, Qos)],
    duration: Option<Duration>,
    stop: &AtomicBool,
) -> anyhow::Result<Vec<(&'static str, u64)>> {
    // The bag first: a path that cannot be written is said before DDS starts.
    let mut recording = Recording::create(out, topics)?;
    let mut recorder = Recorder::new("reskill_record", topics)?;
    let started = Instant::now();
    while !stop.load(Ordering::Relaxed) && duration.is_none_or(|d| started.elapsed() < d) {
        if !recorder.drain(Some(&mut recording))? {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    // What was sent before the stop may still be on its way (a busy machine delays the
    // readers): it is taken for STOP_GRACE more.
    let stopped = Instant::now();
    while stopped.elapsed() < STOP_GRACE {
        if !recorder.drain(Some(&mut recording))? {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    recording.finish()
}
