//! `reskill_sim`: the rapier door scene as a ROS 2 node that answers franka_ros2's names, so
//! that the same clients drive it or a real Panda. It steps the physics in sim time at
//! `real_time_factor` and publishes `/clock`; at `real_time_factor` 0 it runs as fast as its
//! commander keeps up (see [`Pace`]).

pub mod gripper;
mod schedule;
mod state;

pub use state::{ArmState, truth};

use crate::frames::{self, RobotFrames, Throttle};
use crate::markers;
use crate::ros;
use crate::ros::action::Goals;
use crate::ros::model_watch::advertise;
use crate::ros::params::{self, Declared, Get, Values};
use crate::ros::pose::{to_pose, unit};
use crate::ros::wake::{IDLE, Wake};
use anyhow::Context as _;
use gripper::{Active, Command, Kind, Outcome, Progress};
use nalgebra::{Isometry3, Quaternion, Translation3, Vector3};
use rand_chacha::ChaCha8Rng;
use reskill::config::SceneConfig;
use reskill::robot::episode::{episode_rng, sample_placement};
use reskill::robot::hardware::Robot;
use reskill::robot::perception::SimulatedEstimator;
use reskill::robot::sim::{Sim, panda::PANDA_URDF};
use reskill_msgs::builtin_interfaces::Time;
use reskill_msgs::franka_msgs::{Grasp, Homing, Move};
use reskill_msgs::geometry_msgs::{PoseStamped, PoseWithCovariance, PoseWithCovarianceStamped};
use reskill_msgs::reskill_msgs::{
    ResetEpisode, ResetEpisodeRequest, ResetEpisodeResponse, WorldState,
};
use reskill_msgs::rosgraph_msgs::Clock;
use reskill_msgs::sensor_msgs::JointState;
use reskill_msgs::std_msgs::{Header, StringMsg};
use reskill_msgs::std_srvs::{Trigger, TriggerResponse};
use reskill_msgs::tf2_msgs::TFMessage;
use reskill_msgs::visualization_msgs::MarkerArray;
use reskill_msgs::{RosService, RosType};
use ros2_client::action::{GoalId, GoalInfo, GoalStatusEnum};
use ros2_client::ros2::LogLevel;
use ros2_client::{
    Node, ParameterValue, Publisher, RmwRequestId, Server, ServiceMapping, Subscription,
};
use schedule::Schedule;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub const NODE: &str = "reskill_sim";

/// Farthest a commanded equilibrium pose may lie from the measured TCP (m): a farther one is
/// refused rather than pulling the arm across the workspace in one jump.
const MAX_POSE_JUMP: f64 = 0.25;
/// The Panda's reach from its shoulder (joint 2, 0.333 m above the base), with a margin (m).
const REACH: f64 = 0.9;
const SHOULDER_Z: f64 = 0.333;
/// How far ahead of sim time (ns) a lockstep commander may stamp a pose for it to be kept until
/// its stamp; one stamped farther ahead (another clock's) applies on arrival, as on the arm.
const MAX_LEAD_NS: i64 = 1_000_000_000;

/// The node's parameters, with franka_ros2's names as the defaults.
pub fn declared() -> Vec<Declared> {
    use ParameterValue::{Double, Integer, String as S};
    vec![
        Declared {
            name: "arm_id",
            default: S("panda".into()),
            check: |v| match v {
                ParameterValue::String(s)
                    if !s.is_empty()
                        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') =>
                {
                    Ok(())
                }
                _ => Err("must be a name of letters, digits and _ (franka_ros2's arm_id)".into()),
            },
        },
        Declared {
            name: "real_time_factor",
            default: Double(1.0),
            check: params::non_negative,
        },
        Declared {
            name: "lockstep_period",
            default: Double(0.02),
            check: params::non_negative,
        },
        Declared {
            name: "lockstep_timeout",
            default: Double(1.0),
            check: params::positive,
        },
        Declared {
            name: "perception_rate",
            default: Double(10.0),
            check: params::positive,
        },
        params::text("scene", ""),
        params::text("handle", ""),
        Declared {
            name: "seed",
            default: Integer(1),
            check: |v| match v {
                ParameterValue::Integer(i) if *i >= 0 => Ok(()),
                _ => Err("must be an integer >= 0".into()),
            },
        },
        Declared {
            name: "sigma",
            default: Double(-1.0),
            check: |v| match v {
                ParameterValue::Double(x) if x.is_finite() && *x <= 0.5 => Ok(()),
                _ => Err(
                    "must be a finite number of metres up to 0.5 (negative: the scene's)".into(),
                ),
            },
        },
        params::ros_name("joint_states_topic", "/franka/joint_states"),
        params::ros_name(
            "current_pose_topic",
            "/franka_robot_state_broadcaster/current_pose",
        ),
        params::ros_name(
            "desired_pose_topic",
            "/franka_robot_state_broadcaster/last_desired_pose",
        ),
        params::ros_name(
            "equilibrium_pose_topic",
            "/cartesian_impedance_example_controller/equilibrium_pose",
        ),
        params::ros_name("gripper_namespace", "/franka_gripper"),
        params::ros_name("robot_description_topic", "/robot_description"),
        Declared {
            name: "robot_state_publisher",
            default: ParameterValue::Boolean(true),
            check: params::any,
        },
        Declared {
            name: "state_publish_rate",
            default: Double(30.0),
            check: params::non_negative,
        },
        Declared {
            name: "clock_rate",
            default: Double(100.0),
            check: params::non_negative,
        },
        Declared {
            name: "arm_state_rate",
            default: Double(100.0),
            check: params::positive,
        },
        params::ros_name("merged_joint_states_topic", "/joint_states"),
        params::ros_name("tf_topic", "/tf"),
        params::ros_name("tf_static_topic", "/tf_static"),
        params::ros_name("door_markers_topic", "/reskill/markers/door"),
        params::ros_name("handle_pose_topic", "/reskill/perception/handle_pose"),
        params::ros_name("world_state_topic", "/reskill/sim/world_state"),
        params::ros_name("reset_service", "/reskill/sim/reset"),
    ]
}

/// Parameters that can change while the node runs; the rest are fixed at start.
fn live_check(name: &str, v: &ParameterValue) -> Result<(), String> {
    match name {
        "real_time_factor" | "lockstep_period" => params::non_negative(v),
        "lockstep_timeout" | "perception_rate" => params::positive(v),
        "use_sim_time" => Ok(()),
        _ => Err(format!(
            "{name} is read at start; restart the node to change it"
        )),
    }
}

/// The episode being simulated.
struct Episode {
    seed: u64,
    index: u64,
    handle: String,
    sigma: f64,
    rng: ChaCha8Rng,
    /// Sim time at the episode's start (ns): the clock never runs backwards across resets.
    start_ns: i64,
}

/// How the sim paces its steps.
///
/// At `real_time_factor` r > 0 a step of dt takes dt / r of wall time. At 0 it steps as fast as
/// it can, in lockstep with a commander that stamps its equilibrium poses with sim time: it
/// never steps past a command's stamp by `lockstep_period` or more until the next command
/// arrives, so a commander streaming targets at that period (as `FrankaRobot` does) sees every
/// state and has each target applied at the step it was meant for, like the in-process
/// simulator. A pose stamped ahead of sim time waits for its stamp ([`Schedule`]), and the sim
/// steps on to it: a commander that knows its targets ahead sends several periods at once.
/// With no commander current (none yet, or its last stamp older than two periods), or none
/// heard for `lockstep_timeout` of wall time, it runs in real time, as the arm would.
struct Pace {
    next_wall: Instant,
    /// Stamp of the last equilibrium pose (ns).
    last_command_ns: Option<i64>,
    waiting_since: Option<Instant>,
}

/// Where a lockstep sim stands with its commander.
#[derive(PartialEq)]
enum Commander {
    /// The last command is less than a period old: step.
    Ahead,
    /// It is current (less than two periods old) and a period old or older: wait for the next.
    Awaited,
    /// None yet, or too old: no commander.
    Absent,
}

impl Pace {
    /// The commander's standing at sim time `t_ns`, with lockstep period `period_ns`.
    fn commander(&self, t_ns: i64, period_ns: i64) -> Commander {
        match self.last_command_ns {
            Some(c) if c > t_ns - period_ns => Commander::Ahead,
            Some(c) if period_ns > 0 && c > t_ns - 2 * period_ns => Commander::Awaited,
            _ => Commander::Absent,
        }
    }
}

pub struct SimNode {
    node: Node,
    scene: SceneConfig,
    sim: Sim,
    episode: Episode,
    steps: i64,
    dt_ns: i64,
    frame_id: String,
    joint_names: Vec<String>,
    finger_names: Vec<String>,
    joint_states: Publisher<JointState>,
    current_pose: Publisher<PoseStamped>,
    desired_pose: Publisher<PoseStamped>,
    gripper_states: Publisher<JointState>,
    clock: Publisher<Clock>,
    handle_pose: Publisher<PoseWithCovarianceStamped>,
    world_state: Publisher<WorldState>,
    _robot_description: Publisher<StringMsg>,
    /// franka_bringup's joint_state_publisher and robot_state_publisher, unless switched off
    /// (`robot_state_publisher: false`, where the real ones run).
    robot_state: Option<(RobotFrames, Publisher<JointState>)>,
    tf: Publisher<TFMessage>,
    _tf_static: Option<Publisher<TFMessage>>,
    /// The door's solids, latched: sent again at every reset (a new handle has its own).
    door_markers: Publisher<MarkerArray>,
    /// When the next merged state and frames are due.
    view: Throttle,
    /// When the next `/clock` is due: every node's spinner subscribes to it, so in lockstep a
    /// clock at every step was a third of the samples sent.
    clock_due: Throttle,
    /// `arm_state_rate`, and when the arm's next state (with the truth of its instant) is due:
    /// the arm's streams go to two nodes each, so in lockstep they are most of the samples sent.
    arm_rate: f64,
    arm_due: Throttle,
    equilibrium: Subscription<PoseStamped>,
    reset: Server<ResetEpisodeRequest, ResetEpisodeResponse>,
    stop: Server<<Trigger as RosService>::Request, TriggerResponse>,
    grasp: Goals<Grasp>,
    moves: Goals<Move>,
    homing: Goals<Homing>,
    active: Option<(Kind, Active)>,
    /// Wakes the loop when a command, a request or a goal arrives; when it last served them.
    wake: Wake,
    served: Instant,
    pace: Pace,
    /// The lockstep commander's poses stamped ahead, each applied at the step of its stamp.
    scheduled: Schedule<PoseStamped>,
    next_perception_ns: i64,
}

fn publisher<M: serde::Serialize>(
    node: &mut Node,
    topic: &ros2_client::dds::rustdds::Topic,
    qos: Option<ros2_client::QosProfile>,
) -> anyhow::Result<Publisher<M>> {
    node.create_publisher(topic, qos)
        .map_err(|e| anyhow::anyhow!("publisher: {e:?}"))
}

impl SimNode {
    pub fn new(values: Values) -> anyhow::Result<Self> {
        let scene_file = match values.string("scene") {
            s if s.is_empty() => SceneConfig::default_file(),
            s => s.into(),
        };
        let scene = SceneConfig::load(&scene_file)?;
        let handle = match values.string("handle") {
            h if h.is_empty() => scene.default_handle.clone(),
            h => h,
        };
        let sigma = match values.double("sigma") {
            s if s < 0.0 => scene.perception.sigma,
            s => s,
        };
        let arm = values.string("arm_id");
        let context = ros::context()?;
        let mut node = ros::node(&context, NODE, &values, live_check)?;
        let t = |n: &str, ty| -> anyhow::Result<_> { Ok((ros::name(&values.string(n))?, ty)) };
        let topic =
            |node: &mut Node, n: &str, ty| -> anyhow::Result<ros2_client::dds::rustdds::Topic> {
                let (name, ty) = t(n, ty)?;
                node.create_topic(&name, ty, &ros::reliable(10))
                    .map_err(|e| anyhow::anyhow!("topic {n}: {e:?}"))
            };
        let js = topic(&mut node, "joint_states_topic", JointState::type_name())?;
        let joint_states = publisher(&mut node, &js, None)?;
        let cp = topic(&mut node, "current_pose_topic", PoseStamped::type_name())?;
        let current_pose = publisher(&mut node, &cp, None)?;
        let dp = topic(&mut node, "desired_pose_topic", PoseStamped::type_name())?;
        let desired_pose = publisher(&mut node, &dp, None)?;
        let ns = values.string("gripper_namespace");
        let gs_topic = node
            .create_topic(
                &ros::name(&format!("{ns}/joint_states"))?,
                JointState::type_name(),
                &ros::reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("gripper joint states: {e:?}"))?;
        let gripper_states = publisher(&mut node, &gs_topic, None)?;
        let clock_topic = node
            .create_topic(
                &ros::name("/clock")?,
                Clock::type_name(),
                &ros::reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("/clock: {e:?}"))?;
        let clock = publisher(&mut node, &clock_topic, None)?;
        let hp = topic(
            &mut node,
            "handle_pose_topic",
            PoseWithCovarianceStamped::type_name(),
        )?;
        let handle_pose = publisher(&mut node, &hp, None)?;
        let ws = topic(&mut node, "world_state_topic", WorldState::type_name())?;
        let world_state = publisher(&mut node, &ws, None)?;
        let (rd_name, rd_ty) = t("robot_description_topic", StringMsg::type_name())?;
        let rd = node
            .create_topic(&rd_name, rd_ty, &ros::latched())
            .map_err(|e| anyhow::anyhow!("robot description: {e:?}"))?;
        let robot_description = publisher(&mut node, &rd, Some(ros::latched()))?;
        // The URDF names the links panda_*; franka_ros2 prefixes them with arm_id.
        let urdf = PANDA_URDF.replace("\"panda_", &format!("\"{arm}_"));
        let tf_topic = |node: &mut Node, n: &str, qos| {
            advertise::<TFMessage>(node, &values.string(n), TFMessage::type_name(), qos)
        };
        let tf = tf_topic(&mut node, "tf_topic", ros::reliable(100))?;
        let (robot_state, tf_static) = if values.boolean("robot_state_publisher") {
            let frames = RobotFrames::from_urdf(&urdf).map_err(|e| anyhow::anyhow!("{e}"))?;
            let merged = topic(
                &mut node,
                "merged_joint_states_topic",
                JointState::type_name(),
            )?;
            let merged = publisher(&mut node, &merged, None)?;
            let tf_static = tf_topic(&mut node, "tf_static_topic", ros::latched())?;
            tf_static
                .publish(TFMessage {
                    transforms: frames.fixed(ros::stamp(0)),
                })
                .map_err(|e| anyhow::anyhow!("tf_static: {e:?}"))?;
            (Some((frames, merged)), Some(tf_static))
        } else {
            (None, None)
        };
        let door_markers = advertise::<MarkerArray>(
            &mut node,
            &values.string("door_markers_topic"),
            MarkerArray::type_name(),
            ros::latched(),
        )?;
        let eq = topic(
            &mut node,
            "equilibrium_pose_topic",
            PoseStamped::type_name(),
        )?;
        let mut equilibrium = node
            .create_subscription(&eq, Some(ros::reliable(100)))
            .map_err(|e| anyhow::anyhow!("equilibrium pose: {e:?}"))?;
        let mut wake = Wake::new()?;
        wake.watch(&mut equilibrium)?;
        let mut reset = node
            .create_server(
                ServiceMapping::Enhanced,
                &ros::name(&values.string("reset_service"))?,
                &ResetEpisode::type_name(),
                ros::reliable(10),
                ros::reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("reset service: {e:?}"))?;
        let mut stop = node
            .create_server(
                ServiceMapping::Enhanced,
                &ros::name(&format!("{ns}/stop"))?,
                &Trigger::type_name(),
                ros::reliable(10),
                ros::reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("stop service: {e:?}"))?;
        let mut grasp = Goals::new(&mut node, &format!("{ns}/grasp"))?;
        let mut moves = Goals::new(&mut node, &format!("{ns}/move"))?;
        let mut homing = Goals::new(&mut node, &format!("{ns}/homing"))?;
        wake.watch(&mut reset)?;
        wake.watch(&mut stop)?;
        grasp.watch(&mut wake)?;
        moves.watch(&mut wake)?;
        homing.watch(&mut wake)?;
        ros::spin(&mut node)?;
        robot_description
            .publish(StringMsg { data: urdf })
            .map_err(|e| anyhow::anyhow!("robot description: {e:?}"))?;
        let seed = values.integer("seed") as u64;
        let (sim, episode) = start_episode(&scene, seed, 0, &handle, sigma, 0)?;
        let dt_ns = (scene.physics.dt * 1e9).round() as i64;
        let mut me = SimNode {
            node,
            scene,
            sim,
            episode,
            steps: 0,
            dt_ns,
            frame_id: format!("{arm}_link0"),
            joint_names: (1..=7).map(|i| format!("{arm}_joint{i}")).collect(),
            finger_names: (1..=2).map(|i| format!("{arm}_finger_joint{i}")).collect(),
            joint_states,
            current_pose,
            desired_pose,
            gripper_states,
            clock,
            handle_pose,
            world_state,
            _robot_description: robot_description,
            robot_state,
            tf,
            _tf_static: tf_static,
            door_markers,
            view: Throttle::new(values.double("state_publish_rate")),
            clock_due: Throttle::new(values.double("clock_rate")),
            arm_rate: values.double("arm_state_rate"),
            arm_due: Throttle::new(values.double("arm_state_rate")),
            equilibrium,
            reset,
            stop,
            grasp,
            moves,
            homing,
            active: None,
            wake,
            served: Instant::now(),
            pace: Pace {
                next_wall: Instant::now(),
                last_command_ns: None,
                waiting_since: None,
            },
            scheduled: Schedule::default(),
            next_perception_ns: 0,
        };
        me.publish_state();
        me.publish_door();
        me.perceive();
        me.log(
            LogLevel::Info,
            &format!(
                "simulating a {arm} at the {} door (handle {}, sigma {} m), real_time_factor {}",
                "rapier",
                me.episode.handle,
                me.episode.sigma,
                me.real_time_factor()
            ),
        );
        Ok(me)
    }

    fn real_time_factor(&self) -> f64 {
        self.live("real_time_factor", 1.0)
    }

    fn live(&self, name: &str, default: f64) -> f64 {
        match self.node.get_parameter(name) {
            Some(ParameterValue::Double(x)) => x,
            _ => default,
        }
    }

    /// Logs to rosout, stamped in sim time when the node uses it (`use_sim_time`), as every
    /// other stamp of this node is.
    fn log(&self, level: LogLevel, msg: &str) {
        let stamp = match self.node.get_parameter("use_sim_time") {
            Some(ParameterValue::Boolean(true)) => ros::stamp(self.now_ns()),
            _ => Time::now(),
        };
        ros::log(&self.node, stamp, level, msg);
    }

    fn now_ns(&self) -> i64 {
        self.episode.start_ns + self.steps * self.dt_ns
    }

    fn header(&self) -> Header {
        Header {
            stamp: ros::stamp(self.now_ns()),
            frame_id: self.frame_id.clone(),
        }
    }

    /// Runs until `stop` is set (SIGINT or SIGTERM).
    pub fn run(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        while !stop.load(Ordering::Relaxed) {
            // Every IDLE too: a reader whose take ended on a sample that did not decode may
            // hold another behind it, which no new notification announces.
            if self.wake.arrived() || self.served.elapsed() > IDLE {
                self.served = Instant::now();
                self.serve();
            }
            if self.may_step() {
                self.step();
            }
        }
        self.log(LogLevel::Info, "stopping");
        Ok(())
    }

    /// Whether the sim stops at this instant for its lockstep commander's next command.
    fn awaits_command(&self) -> bool {
        let period = (self.live("lockstep_period", 0.02) * 1e9) as i64;
        self.real_time_factor() == 0.0
            && self.pace.commander(self.now_ns(), period) == Commander::Awaited
    }

    /// Whether to step now; when not, sleeps until something arrives or it is time to.
    fn may_step(&mut self) -> bool {
        let mut rtf = self.real_time_factor();
        let now = Instant::now();
        if rtf == 0.0 {
            let period = (self.live("lockstep_period", 0.02) * 1e9) as i64;
            let commander = self.pace.commander(self.now_ns(), period);
            if commander == Commander::Ahead {
                self.pace.waiting_since = None;
                return true;
            }
            if commander == Commander::Awaited {
                let since = *self.pace.waiting_since.get_or_insert(now);
                let timeout = Duration::from_secs_f64(self.live("lockstep_timeout", 1.0));
                if now - since <= timeout {
                    // Woken by the next command, a request or a goal.
                    self.wake.wait((since + timeout - now).min(IDLE));
                    return false;
                }
                // The commander went quiet: run on rather than hang.
                self.pace.last_command_ns = None;
                self.pace.waiting_since = None;
            }
            // No commander: run in real time, as the arm would, until one commands.
            rtf = 1.0;
        }
        let period = Duration::from_secs_f64(self.scene.physics.dt / rtf);
        if now < self.pace.next_wall {
            self.wake.wait(self.pace.next_wall - now);
            return false;
        }
        // Far behind (a stall, lockstep, or the factor changed): resume from now, not in a burst.
        self.pace.next_wall = if now > self.pace.next_wall + 10 * period {
            now + period
        } else {
            self.pace.next_wall + period
        };
        true
    }

    fn step(&mut self) {
        if let Some(cmd) = self.scheduled.due(self.now_ns()) {
            self.apply(&cmd);
        }
        self.sim.step();
        self.steps += 1;
        let width = self.sim.gripper_width();
        let dt = self.scene.physics.dt;
        if let Some((kind, active)) = &mut self.active {
            let (kind, id) = (*kind, active.id);
            let ending = active.step(width, dt);
            if self.steps % 5 == 0 || ending.is_some() {
                self.feedback(kind, id, width);
            }
            if let Some(e) = ending {
                self.end_active(e.status, e.success, e.error);
            }
        }
        self.publish_state();
        if self.now_ns() >= self.next_perception_ns {
            self.perceive();
        }
    }

    fn feedback(&self, kind: Kind, id: GoalId, width: f64) {
        match kind {
            Kind::Move => self.moves.feedback(id, Progress::feedback(width)),
            Kind::Grasp => self.grasp.feedback(id, Progress::feedback(width)),
            Kind::Homing => self.homing.feedback(id, Progress::feedback(width)),
        }
    }

    fn end_active(&mut self, status: GoalStatusEnum, success: bool, error: String) {
        if let Some((kind, active)) = self.active.take() {
            match kind {
                Kind::Move => self
                    .moves
                    .end(active.info, status, Outcome::result(success, error)),
                Kind::Grasp => self
                    .grasp
                    .end(active.info, status, Outcome::result(success, error)),
                Kind::Homing => {
                    self.homing
                        .end(active.info, status, Outcome::result(success, error))
                }
            }
        }
    }

    /// Publishes what is due at this instant: the view, the arm's state streams with the truth
    /// (at `arm_state_rate`, and whenever a lockstep sim stops for its commander's next command,
    /// whose wait is for this instant's state), and the clock.
    fn publish_state(&mut self) {
        let now = self.now_ns();
        let view = self.view.due(now);
        let arm_due = self.arm_due.due(now) || self.awaits_command();
        if view || arm_due {
            self.publish_arm(view, arm_due);
        }
        if self.clock_due.due(now) {
            let _ = self.clock.publish(Clock {
                clock: ros::stamp(now),
            });
        }
    }

    /// The arm's state streams (`streams`) and what a viewer draws of it (`view`), at this step.
    fn publish_arm(&self, view: bool, streams: bool) {
        let header = self.header();
        let arm = ArmState::of(&self.sim, &self.joint_names, &self.finger_names, &header);
        if view {
            self.publish_view(&arm, header.stamp);
        }
        if streams {
            let _ = self.joint_states.publish(arm.joints);
            let _ = self.gripper_states.publish(arm.fingers);
            let _ = self.current_pose.publish(arm.tcp);
            let _ = self.desired_pose.publish(PoseStamped {
                header: header.clone(),
                pose: to_pose(&self.sim.tcp_target()),
            });
            let _ = self.world_state.publish(self.truth(header));
        }
    }

    /// What a viewer draws: the merged joint states with the arm's frames (when this node stands
    /// in for the bring-up's state publishers) and the door's frames.
    fn publish_view(&self, arm: &ArmState, stamp: Time) {
        let mut transforms = Vec::new();
        if let Some((frames, merged)) = &self.robot_state {
            let state = frames::merge_joint_states(&arm.joints, &arm.fingers);
            transforms = frames.moving(&state);
            let _ = merged.publish(state);
        }
        let (panel, handle) = self.sim.door_poses();
        transforms.extend(frames::door(
            &self.frame_id,
            stamp,
            &self.sim.door_frame(),
            &panel,
            &handle,
        ));
        let _ = self.tf.publish(TFMessage { transforms });
    }

    fn publish_door(&self) {
        let (panel, handle) = self.sim.door_shapes();
        let _ = self
            .door_markers
            .publish(markers::door(self.header().stamp, &panel, &handle));
    }

    fn truth(&self, header: Header) -> WorldState {
        truth(
            &self.sim,
            header,
            &self.episode.handle,
            self.episode.seed,
            self.episode.index,
        )
    }

    /// Publishes a handle observation: the grasp point with N(0, sigma^2) noise per axis, in the
    /// door's orientation (which perception gets exactly), drawn from the episode's stream.
    fn perceive(&mut self) {
        let estimator = SimulatedEstimator::new(self.episode.sigma);
        let p = estimator.estimate(&self.sim.handle_position(), &mut self.episode.rng);
        let pose = to_pose(&Isometry3::from_parts(
            Translation3::from(p),
            self.sim.door_frame().rotation,
        ));
        let var = self.episode.sigma.powi(2);
        let mut covariance = [0.0; 36];
        for i in 0..3 {
            covariance[7 * i] = var;
        }
        let _ = self.handle_pose.publish(PoseWithCovarianceStamped {
            header: self.header(),
            pose: PoseWithCovariance { pose, covariance },
        });
        let period = (1e9 / self.live("perception_rate", 10.0)) as i64;
        self.next_perception_ns = self.now_ns() + period.max(self.dt_ns);
    }

    /// Takes every pending command, request and goal.
    fn serve(&mut self) {
        while let Ok(Some((cmd, _))) = self.equilibrium.take() {
            self.command(cmd);
        }
        while let Ok(Some((id, req))) = self.reset.receive_request() {
            let resp = self.reset_episode(&req);
            let _ = self.reset.send_response(id, resp);
        }
        while let Ok(Some((id, _))) = self.stop.receive_request() {
            let width = self.sim.gripper_width();
            self.sim.gripper_move(width, gripper::MAX_SPEED);
            let was = self.active.is_some();
            self.end_active(
                GoalStatusEnum::Aborted,
                false,
                "stopped by /franka_gripper/stop".into(),
            );
            let message = if was {
                "stopped the gripper goal"
            } else {
                "gripper holds"
            };
            let _ = self.stop.send_response(
                id,
                TriggerResponse {
                    success: true,
                    message: message.into(),
                },
            );
        }
        self.serve_goals();
    }

    /// An equilibrium pose: applied now, or in lockstep, when stamped ahead of sim time, kept
    /// for its stamp. Either way the stamp paces a lockstep sim.
    fn command(&mut self, cmd: PoseStamped) {
        let stamp = cmd.header.stamp.to_nanos();
        let ahead = stamp - self.now_ns();
        if self.real_time_factor() == 0.0 && ahead > 0 && ahead <= MAX_LEAD_NS {
            self.scheduled.keep(stamp, cmd);
        } else {
            self.scheduled.supersede(stamp);
            if !self.apply(&cmd) {
                return;
            }
        }
        if stamp > 0 {
            self.pace.last_command_ns = Some(stamp);
        }
    }

    /// Sets the arm's target to `cmd` unless it is refused; whether it was set.
    fn apply(&mut self, cmd: &PoseStamped) -> bool {
        if let Some(why) = self.refusal(cmd) {
            self.log(LogLevel::Warn, &format!("equilibrium pose refused: {why}"));
            return false;
        }
        let o = &cmd.pose.orientation;
        let p = &cmd.pose.position;
        let q = Quaternion::new(o.w, o.x, o.y, o.z);
        self.sim.set_tcp_target(Isometry3::from_parts(
            Translation3::new(p.x, p.y, p.z),
            unit(q),
        ));
        true
    }

    /// Why an equilibrium pose is unsafe or malformed, if it is.
    fn refusal(&self, cmd: &PoseStamped) -> Option<String> {
        let p = &cmd.pose.position;
        let o = &cmd.pose.orientation;
        let values = [p.x, p.y, p.z, o.x, o.y, o.z, o.w];
        if values.iter().any(|v| !v.is_finite()) {
            return Some(format!(
                "not finite: position [{}, {}, {}], orientation [{}, {}, {}, {}]",
                p.x, p.y, p.z, o.x, o.y, o.z, o.w
            ));
        }
        let norm = (o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w).sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            return Some(format!(
                "orientation is not a unit quaternion (norm {norm:.4})"
            ));
        }
        let f = &cmd.header.frame_id;
        if !(f.is_empty() || *f == self.frame_id) {
            return Some(format!(
                "frame `{f}`: expected `{}` (the base frame)",
                self.frame_id
            ));
        }
        let target = Vector3::new(p.x, p.y, p.z);
        if (target - Vector3::new(0.0, 0.0, SHOULDER_Z)).norm() > REACH || p.z < 0.0 {
            return Some(format!(
                "[{:.3}, {:.3}, {:.3}] is outside the Panda's workspace",
                p.x, p.y, p.z
            ));
        }
        let tcp = self.sim.measured_tcp().translation.vector;
        let jump = (target - tcp).norm();
        if jump > MAX_POSE_JUMP {
            return Some(format!(
                "{jump:.3} m from the TCP: move in steps of at most {MAX_POSE_JUMP} m"
            ));
        }
        None
    }

    fn reset_episode(&mut self, req: &ResetEpisodeRequest) -> ResetEpisodeResponse {
        let handle = if req.handle.is_empty() {
            self.scene.default_handle.clone()
        } else {
            req.handle.clone()
        };
        let sigma = if req.sigma < 0.0 {
            self.scene.perception.sigma
        } else {
            req.sigma
        };
        let refuse = |message: String, me: &Self| {
            me.log(LogLevel::Warn, &format!("reset refused: {message}"));
            ResetEpisodeResponse {
                success: false,
                message,
                state: me.truth(me.header()),
            }
        };
        if !(sigma.is_finite() && sigma <= 0.5) {
            return refuse(
                format!(
                    "sigma {} must be a finite number of metres up to 0.5 (negative: the scene's)",
                    req.sigma
                ),
                self,
            );
        }
        let start_ns = self.now_ns() + self.dt_ns;
        match start_episode(&self.scene, req.seed, req.episode, &handle, sigma, start_ns) {
            Err(e) => refuse(e.to_string(), self),
            Ok((sim, episode)) => {
                self.end_active(
                    GoalStatusEnum::Aborted,
                    false,
                    "the episode was reset".into(),
                );
                self.sim = sim;
                self.episode = episode;
                self.steps = 0;
                self.scheduled.clear();
                // A lockstep commander's next episode starts where this reset left it.
                if self.pace.last_command_ns.is_some() {
                    self.pace.last_command_ns =
                        Some(start_ns - (self.live("lockstep_period", 0.02) * 1e9) as i64);
                }
                // The arm's schedule starts with the episode, on the commander's grid.
                self.arm_due = Throttle::new(self.arm_rate);
                self.publish_state();
                self.publish_door();
                self.perceive();
                ResetEpisodeResponse {
                    success: true,
                    message: String::new(),
                    state: self.truth(self.header()),
                }
            }
        }
    }

    fn serve_goals(&mut self) {
        let stamp = ros::stamp(self.now_ns());
        let mut incoming: Vec<(Kind, RmwRequestId, GoalId, Command)> = vec![];
        while let Ok(Some((id, g))) = self.moves.server.receive_goal() {
            incoming.push((Kind::Move, id, g.goal_id, Command::from(&g.goal)));
        }
        while let Ok(Some((id, g))) = self.grasp.server.receive_goal() {
            incoming.push((Kind::Grasp, id, g.goal_id, Command::from(&g.goal)));
        }
        while let Ok(Some((id, g))) = self.homing.server.receive_goal() {
            incoming.push((Kind::Homing, id, g.goal_id, Command::Homing));
        }
        for (kind, req, goal_id, command) in incoming {
            let server_respond = |me: &Self, ok| match kind {
                Kind::Move => me.moves.respond(req, ok, stamp),
                Kind::Grasp => me.grasp.respond(req, ok, stamp),
                Kind::Homing => me.homing.respond(req, ok, stamp),
            };
            if let Some(why) = gripper::refusal(&command) {
                self.log(LogLevel::Warn, &format!("gripper goal refused: {why}"));
                server_respond(self, false);
                continue;
            }
            self.end_active(
                GoalStatusEnum::Aborted,
                false,
                "preempted by a new gripper goal".into(),
            );
            server_respond(self, true);
            let info = GoalInfo { goal_id, stamp };
            self.active = Some((
                kind,
                Active::start(&mut self.sim, goal_id, info.clone(), command),
            ));
            match kind {
                Kind::Move => self.moves.statuses(Some(&info)),
                Kind::Grasp => self.grasp.statuses(Some(&info)),
                Kind::Homing => self.homing.statuses(Some(&info)),
            }
        }
        for kind in [Kind::Move, Kind::Grasp, Kind::Homing] {
            self.serve_cancel_and_results(kind);
        }
    }

    fn serve_cancel_and_results(&mut self, kind: Kind) {
        let active = self
            .active
            .as_ref()
            .filter(|(k, _)| *k == kind)
            .map(|(_, a)| a.info.clone());
        let cancel = match kind {
            Kind::Move => self.moves.serve(active.as_ref()),
            Kind::Grasp => self.grasp.serve(active.as_ref()),
            Kind::Homing => self.homing.serve(active.as_ref()),
        };
        if cancel {
            // Cancelling stops the fingers where they are, as franka_gripper does.
            let width = self.sim.gripper_width();
            self.sim.gripper_move(width, gripper::MAX_SPEED);
            self.end_active(GoalStatusEnum::Canceled, false, "canceled".into());
        }
    }
}

/// Episode `index` of a run seeded `seed`: the same door placement and perception draws as the
/// in-process rollout's (`episode::run_open_loop`).
fn start_episode(
    scene: &SceneConfig,
    seed: u64,
    index: u64,
    handle: &str,
    sigma: f64,
    start_ns: i64,
) -> anyhow::Result<(Sim, Episode)> {
    let Some(variant) = scene.handle(handle) else {
        let known: Vec<&str> = scene.handles.iter().map(|h| h.name.as_str()).collect();
        anyhow::bail!("unknown handle `{handle}` (known: {})", known.join(", "));
    };
    let mut rng = episode_rng(seed, index);
    let placement = sample_placement(scene, &mut rng);
    let sim = Sim::new(scene, variant, placement).context("building the scene")?;
    Ok((
        sim,
        Episode {
            seed,
            index,
            handle: handle.to_string(),
            sigma,
            rng,
            start_ns,
        },
    ))
}
