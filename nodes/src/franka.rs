//! The `Robot` trait over DDS, through franka_ros2's names only: the equilibrium pose out;
//! joint states, the current pose and the gripper's joint states in; the gripper's `move`,
//! `grasp` and `homing` actions. Time is the robot's clock (the stamps of its state), so the same
//! skill code drives the in-process simulator, `reskill_sim` or a real Panda under franka_ros2.
//!
//! It behaves as a real arm needs: an equilibrium pose outside the workspace box or moving faster
//! than the limits is refused (the arm holds and the skill ends with the reason), a state stream
//! that stops holds the arm, and a grasp is judged as franka_gripper judges it, its result kept
//! as information about the grasp.

use crate::ros;
use crate::ros::pose::unit;
use crate::ros::stamps::Admission;
use nalgebra::{Isometry3, Quaternion, Translation3, Vector3};
use reskill::robot::hardware::{Robot, RobotError};
use reskill::robot::kinematics::{self, Joints};
use reskill_msgs::franka_msgs::{
    Grasp, GraspEpsilon, GraspGoal, Homing, HomingGoal, Move, MoveGoal,
};
use reskill_msgs::geometry_msgs::PoseStamped;
use reskill_msgs::sensor_msgs::JointState;
use reskill_msgs::std_msgs::Header;
use reskill_msgs::{RosAction, RosType};
use ros2_client::action::{ActionClient, ActionClientQosPolicies, GoalId};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::service::RmwRequestId;
use ros2_client::{Node, Publisher, ServiceMapping, Subscription};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Where the arm's names are (franka_ros2's defaults).
#[derive(Clone, Debug)]
pub struct Names {
    pub arm_id: String,
    pub joint_states: String,
    pub current_pose: String,
    pub equilibrium_pose: String,
    pub gripper: String,
}

impl Default for Names {
    fn default() -> Self {
        Names {
            arm_id: "panda".into(),
            joint_states: "/franka/joint_states".into(),
            current_pose: "/franka_robot_state_broadcaster/current_pose".into(),
            equilibrium_pose: "/cartesian_impedance_example_controller/equilibrium_pose".into(),
            gripper: "/franka_gripper".into(),
        }
    }
}

/// What the arm may be sent, in `{arm_id}_link0`: a target outside the box, or one moving
/// faster than the speeds, is refused.
#[derive(Clone, Debug)]
pub struct Limits {
    /// m/s
    pub max_speed: f64,
    /// rad/s
    pub max_angular_speed: f64,
    pub workspace_min: Vector3<f64>,
    pub workspace_max: Vector3<f64>,
    /// How long (wall time) the state streams may stop before the arm counts as lost.
    pub state_timeout: Duration,
}

/// How a grasp is judged, as franka_gripper judges it: the fingers close until they hold with
/// the force, and the grasp holds if their final width is within `[width - epsilon.inner,
/// width + epsilon.outer]`.
#[derive(Clone, Debug)]
pub struct GraspCheck {
    pub width: f64,
    pub epsilon: GraspEpsilon,
}

impl Default for Limits {
    /// The Panda's reach above its base's plane, and speeds under its Cartesian limits (1.7 m/s,
    /// 2.5 rad/s) with room above what the skills and the learned recoveries ask (measured
    /// 0.40 m/s and 1.7 rad/s): a lab sets its cell's box.
    fn default() -> Self {
        Limits {
            max_speed: 1.0,
            max_angular_speed: 2.5,
            workspace_min: Vector3::new(-0.9, -0.9, 0.0),
            workspace_max: Vector3::new(0.9, 0.9, 1.4),
            state_timeout: Duration::from_secs(5),
        }
    }
}

impl Limits {
    /// Why `target` may not be sent `dt` seconds after `last` was, with the arm measured at
    /// `tcp`, if it may not: outside the workspace box, or faster than the limits from where the
    /// arm was told to be or is, whichever is nearer (a target moving back toward the measured
    /// pose lowers the controller's force, whatever its speed).
    pub fn refusal(
        &self,
        target: &Isometry3<f64>,
        last: &Isometry3<f64>,
        tcp: &Isometry3<f64>,
        dt: f64,
    ) -> Option<String> {
        let t = target.translation.vector;
        if (0..3).any(|k| t[k] < self.workspace_min[k] || t[k] > self.workspace_max[k]) {
            let v = |v: &Vector3<f64>| format!("[{:.3}, {:.3}, {:.3}]", v.x, v.y, v.z);
            return Some(format!(
                "equilibrium pose refused: {} m is outside the workspace box {} to {} (workspace_min, workspace_max)",
                v(&t),
                v(&self.workspace_min),
                v(&self.workspace_max)
            ));
        }
        let nearer = |f: fn(&Isometry3<f64>, &Isometry3<f64>) -> f64| {
            f(target, last).min(f(target, tcp)) / dt
        };
        let speed = nearer(|a, b| (a.translation.vector - b.translation.vector).norm());
        let turn = nearer(|a, b| a.rotation.angle_to(&b.rotation));
        if speed > self.max_speed {
            return Some(format!(
                "equilibrium pose refused: it moves at {speed:.2} m/s, faster than max_speed {} m/s",
                self.max_speed
            ));
        }
        if turn > self.max_angular_speed {
            return Some(format!(
                "equilibrium pose refused: it turns at {turn:.2} rad/s, faster than max_angular_speed {} rad/s",
                self.max_angular_speed
            ));
        }
        None
    }
}

/// The joint states taken lately, with their stamps (ns), oldest first: what the current poses
/// are checked against.
#[derive(Default)]
struct RecentJoints(VecDeque<(i64, Joints)>);

impl RecentJoints {
    fn push(&mut self, ns: i64, q: Joints) {
        if self.0.len() == JOINTS_KEPT {
            self.0.pop_front();
        }
        self.0.push_back((ns, q));
    }

    /// Whether a current pose stamped `ns` at `at` lies where the joint states of its instant
    /// (the nearest kept) put the TCP; true while there are none to tell.
    fn agree(&self, ns: i64, at: &Vector3<f64>) -> bool {
        let nearest = self.0.iter().min_by_key(|(t, _)| (t - ns).unsigned_abs());
        nearest.is_none_or(|(_, q)| {
            (kinematics::tcp_pose(q).translation.vector - at).norm() <= POSE_AGREEMENT
        })
    }
}

/// A current pose as it came, before it is checked against the joint states.
struct PoseSample {
    ns: i64,
    at: Vector3<f64>,
    rotation: Quaternion<f64>,
    finite: bool,
}

/// The current poses checked against the joint states of their instants: a pose that came
/// before its instant's joint states waits for them, so which poses count, and the path they
/// trace, do not hang on which of the two streams' samples arrived first.
#[derive(Default)]
struct PoseCheck {
    joints: RecentJoints,
    unchecked: VecDeque<PoseSample>,
    /// Poses refused for disagreeing with the joint states.
    disagreeing: u64,
}

impl PoseCheck {
    fn joint_state(&mut self, ns: i64, q: Joints) {
        self.joints.push(ns, q);
    }

    fn came(&mut self, pose: PoseSample) {
        self.unchecked.push_back(pose);
    }

    /// The next pose, in the order they came, that agrees with its instant's joint states; none
    /// while the next waits for them (at most `POSE_WAIT_NS` ahead, `JOINTS_KEPT` poses deep).
    fn next(&mut self) -> Option<PoseSample> {
        loop {
            let pose = self.unchecked.front()?;
            let waits = self.joints.0.back().is_some_and(|(latest, _)| {
                (1..=POSE_WAIT_NS).contains(&(pose.ns - latest))
                    && self.unchecked.len() <= JOINTS_KEPT
            });
            if waits {
                return None;
            }
            let pose = self.unchecked.pop_front()?;
            if !pose.finite || self.joints.agree(pose.ns, &pose.at) {
                return Some(pose);
            }
            self.disagreeing += 1;
        }
    }
}

/// A state stream's rate in robot time, from the stamps since counting began.
#[derive(Clone, Copy, Debug, Default)]
struct Rate {
    count: u64,
    first_ns: i64,
    last_ns: i64,
}

impl Rate {
    fn tick(&mut self, ns: i64) {
        if self.count == 0 {
            self.first_ns = ns;
        }
        self.count += 1;
        self.last_ns = ns;
    }

    /// Messages per second of robot time (0 with fewer than two).
    fn hz(&self) -> f64 {
        let span = (self.last_ns - self.first_ns) as f64 * 1e-9;
        if self.count < 2 || span <= 0.0 {
            0.0
        } else {
            (self.count - 1) as f64 / span
        }
    }
}

/// How far a current pose may lie from the TCP that the joint states of its instant put it at
/// (m): franka_ros2 computes both from the same joints, so a pose farther off is not the arm's.
const POSE_AGREEMENT: f64 = 0.01;
/// The longest time (ns) one equilibrium pose may take to reach from the last one or the TCP.
const MAX_COMMAND_DT_NS: i64 = 100_000_000;
/// How many joint states are kept to check the current poses against.
const JOINTS_KEPT: usize = 256;
/// How far ahead of the latest joint state (ns) a current pose waits for the joint states of its
/// instant: one further ahead is of another clock, and is checked at once.
const POSE_WAIT_NS: i64 = 1_000_000_000;

/// The least rates (Hz of robot time) the pre-flight accepts of the state streams: the arm's
/// (joint states, current pose) and the gripper's.
#[derive(Clone, Copy, Debug)]
pub struct MinRates {
    pub arm: f64,
    pub gripper: f64,
}

/// How long the gripper's homing may take (wall time): on a Panda the fingers close and open
/// fully, a few seconds.
const HOMING_TIMEOUT: Duration = Duration::from_secs(30);

/// The grasp's tolerance either way (m) unless a node is told otherwise: a hand closed on the
/// handle is within it, one that closed on nothing (about 0 m) is not.
pub const GRASP_EPSILON: f64 = 0.01;

impl GraspCheck {
    /// The handle's thickness within `epsilon` (m) either way.
    pub fn handle(handle: &reskill::config::HandleVariant, epsilon: f64) -> Self {
        GraspCheck {
            width: handle.thickness,
            epsilon: GraspEpsilon {
                inner: epsilon,
                outer: epsilon,
            },
        }
    }
}

type GripperClient<A> =
    ActionClient<<A as RosAction>::Goal, <A as RosAction>::Result, <A as RosAction>::Feedback>;

/// An arm behind franka_ros2's names.
pub struct FrankaRobot {
    joint_names: Vec<String>,
    equilibrium: Publisher<PoseStamped>,
    joint_states: Subscription<JointState>,
    current_pose: Subscription<PoseStamped>,
    gripper_states: Subscription<JointState>,
    grasp: GripperClient<Grasp>,
    moves: GripperClient<Move>,
    homing: GripperClient<Homing>,
    limits: Limits,
    grasp_check: GraspCheck,
    /// The result of the latest grasp, asked for once the gripper took the goal.
    grasp_result: Option<RmwRequestId>,
    /// Why the latest grasp did not hold, once its result said so.
    grasp_missed: Option<String>,
    frame_id: String,
    /// What came on the state streams that this arm could not take (other joint names, another
    /// frame): the pre-flight's evidence.
    joint_names_seen: Vec<String>,
    pose_frame_seen: Option<String>,
    /// The latest state and its stamps (ns).
    joints: Joints,
    joints_ns: i64,
    tcp: Isometry3<f64>,
    tcp_ns: i64,
    width: f64,
    width_ns: i64,
    target: Isometry3<f64>,
    /// When the target was set (robot time, ns): its speed is measured from there.
    target_ns: i64,
    last_command_ns: i64,
    /// Distance the TCP travelled by its measured poses (m): the task's cost.
    path_length: f64,
    /// How often the held target is sent again while time passes (ns): a lockstep sim paces
    /// itself by these, and an impedance controller expects a stream anyway.
    period_ns: i64,
    /// How far ahead of the arm's state targets may be sent (ns; [`FrankaRobot::set_lead`]).
    lead_ns: i64,
    /// The robot time the next command is for while commands run ahead of the state.
    ahead_ns: i64,
    /// How long without state before the link counts as lost.
    timeout: Duration,
    /// A refused target or a gripper goal that could not be sent: the skill ends with it.
    error: Option<String>,
    /// Whether anything is sent to the arm and the gripper (not in a dry run: time passes as the
    /// state streams tell, and a gripper goal is an error).
    commands: bool,
    /// The state streams' rates (joint states, current pose, gripper), from [`FrankaRobot::count_rates`].
    rates: [Rate; 3],
    /// Which of their samples were taken, in the same order.
    admission: [Admission; 3],
    poses: PoseCheck,
    /// Wakes the waits when state arrives.
    poll: Poll,
    events: Events,
}

fn sub<M: 'static>(
    node: &mut Node,
    topic: &ros2_client::dds::rustdds::Topic,
) -> anyhow::Result<Subscription<M>> {
    node.create_subscription(topic, Some(ros::reliable(1000)))
        .map_err(|e| anyhow::anyhow!("subscription: {e:?}"))
}

fn client_qos() -> ActionClientQosPolicies {
    ActionClientQosPolicies {
        goal_service: ros::reliable(10),
        result_service: ros::reliable(10),
        cancel_service: ros::reliable(10),
        feedback_subscription: ros::reliable(10),
        status_subscription: ros::latched(),
    }
}

impl FrankaRobot {
    /// An arm that is sent commands unless `commands` is false (a dry run).
    pub fn new(
        node: &mut Node,
        names: &Names,
        limits: Limits,
        grasp_check: GraspCheck,
        commands: bool,
    ) -> anyhow::Result<Self> {
        let topic = |node: &mut Node, name: &str, ty| {
            node.create_topic(&ros::name(name)?, ty, &ros::reliable(10))
                .map_err(|e| anyhow::anyhow!("topic {name}: {e:?}"))
        };
        let eq = topic(node, &names.equilibrium_pose, PoseStamped::type_name())?;
        // Deep enough for a lead's worth of poses sent at once (a second at 50 Hz).
        let equilibrium = node
            .create_publisher(&eq, Some(ros::reliable(100)))
            .map_err(|e| anyhow::anyhow!("publisher: {e:?}"))?;
        let js = topic(node, &names.joint_states, JointState::type_name())?;
        let joint_states = sub(node, &js)?;
        let cp = topic(node, &names.current_pose, PoseStamped::type_name())?;
        let current_pose = sub(node, &cp)?;
        let gs = topic(
            node,
            &format!("{}/joint_states", names.gripper),
            JointState::type_name(),
        )?;
        let mut gripper_states = sub(node, &gs)?;
        let mut joint_states = joint_states;
        let mut current_pose = current_pose;
        let poll = Poll::new()?;
        let registry = poll.registry();
        registry.register(&mut joint_states, Token(0), Interest::READABLE)?;
        registry.register(&mut current_pose, Token(1), Interest::READABLE)?;
        registry.register(&mut gripper_states, Token(2), Interest::READABLE)?;
        let action = |name: &str| ros::name(&format!("{}/{name}", names.gripper));
        let grasp = node
            .create_action_client(
                ServiceMapping::Enhanced,
                &action("grasp")?,
                &Grasp::type_name(),
                client_qos(),
            )
            .map_err(|e| anyhow::anyhow!("grasp action client: {e:?}"))?;
        let moves = node
            .create_action_client(
                ServiceMapping::Enhanced,
                &action("move")?,
                &Move::type_name(),
                client_qos(),
            )
            .map_err(|e| anyhow::anyhow!("move action client: {e:?}"))?;
        let homing = node
            .create_action_client(
                ServiceMapping::Enhanced,
                &action("homing")?,
                &Homing::type_name(),
                client_qos(),
            )
            .map_err(|e| anyhow::anyhow!("homing action client: {e:?}"))?;
        Ok(FrankaRobot {
            joint_names: (1..=7)
                .map(|i| format!("{}_joint{i}", names.arm_id))
                .collect(),
            equilibrium,
            joint_states,
            current_pose,
            gripper_states,
            grasp,
            moves,
            homing,
            timeout: limits.state_timeout,
            limits,
            grasp_check,
            grasp_result: None,
            grasp_missed: None,
            frame_id: format!("{}_link0", names.arm_id),
            joint_names_seen: vec![],
            pose_frame_seen: None,
            joints: [0.0; 7],
            joints_ns: -1,
            tcp: Isometry3::identity(),
            tcp_ns: -1,
            width: 0.0,
            width_ns: -1,
            target: Isometry3::identity(),
            target_ns: 0,
            last_command_ns: i64::MIN / 2,
            path_length: 0.0,
            period_ns: 20_000_000,
            lead_ns: 0,
            ahead_ns: i64::MIN,
            error: None,
            commands,
            rates: [Rate::default(); 3],
            admission: [Admission::default(); 3],
            poses: PoseCheck::default(),
            poll,
            events: Events::with_capacity(8),
        })
    }

    /// Robot time (ns): the stamp up to which every state stream has arrived.
    pub fn now_ns(&self) -> i64 {
        self.joints_ns.min(self.tcp_ns).min(self.width_ns)
    }

    /// Sends the targets of a stretch of control periods up to `lead` ahead of the arm's state,
    /// rather than each when the state of its instant has come: for `reskill_sim` in lockstep,
    /// which keeps a pose stamped ahead until its stamp, so several periods go per round trip.
    /// A real arm's controller applies each pose on arrival: there the lead must be 0.
    pub fn set_lead(&mut self, lead: Duration) {
        self.lead_ns = lead.as_nanos().min(i64::MAX as u128) as i64;
    }

    /// The robot time a command is for: the state's, or ahead of it while the targets are sent
    /// ahead.
    pub fn command_ns(&self) -> i64 {
        self.now_ns().max(self.ahead_ns)
    }

    /// Waits until the arm's state has reached the commands sent ahead: before the state is
    /// read, an event is stamped or a gripper goal is sent.
    pub fn catch_up(&mut self) -> Result<(), RobotError> {
        if self.ahead_ns > self.now_ns() {
            self.wait_for_state(self.ahead_ns)?;
        }
        self.ahead_ns = i64::MIN;
        Ok(())
    }

    /// [`FrankaRobot::catch_up`] for a gripper goal; when the state does not come, the skill
    /// ends with why.
    fn caught_up(&mut self) -> bool {
        match self.catch_up() {
            Ok(()) => true,
            Err(e) => {
                let why = match e {
                    RobotError::Link(why) => why,
                    e => e.to_string(),
                };
                self.error = self.error.take().or(Some(why));
                false
            }
        }
    }

    /// Takes every state message that has arrived.
    fn drain(&mut self) {
        while let Ok(Some((m, _))) = self.joint_states.take() {
            let mut q = [0.0; 7];
            let mut found = 0;
            for (i, name) in self.joint_names.iter().enumerate() {
                if let Some(p) = m
                    .name
                    .iter()
                    .position(|n| n == name)
                    .and_then(|k| m.position.get(k))
                {
                    q[i] = *p;
                    found += 1;
                }
            }
            if found == 7 {
                let ns = m.header.stamp.to_nanos();
                if self.admission[0].admit(ns, q.iter().all(|v| v.is_finite())) {
                    self.joints = q;
                    self.joints_ns = ns;
                    self.rates[0].tick(ns);
                    self.poses.joint_state(ns, q);
                }
            } else {
                self.joint_names_seen = m.name;
            }
        }
        while let Ok(Some((m, _))) = self.current_pose.take() {
            if m.header.frame_id != self.frame_id {
                self.pose_frame_seen = Some(m.header.frame_id);
                continue;
            }
            let p = &m.pose.position;
            let o = &m.pose.orientation;
            let values = [p.x, p.y, p.z, o.x, o.y, o.z, o.w];
            let norm = (o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w).sqrt();
            self.poses.came(PoseSample {
                ns: m.header.stamp.to_nanos(),
                at: Vector3::new(p.x, p.y, p.z),
                rotation: Quaternion::new(o.w, o.x, o.y, o.z),
                finite: values.iter().all(|v| v.is_finite()) && (norm - 1.0).abs() < 1e-3,
            });
        }
        self.check_poses();
        while let Ok(Some((m, _))) = self.gripper_states.take() {
            let width: f64 = m.position.iter().take(2).sum();
            let ns = m.header.stamp.to_nanos();
            let finite = m.position.len() >= 2 && width.is_finite();
            if self.admission[2].admit(ns, finite) {
                self.width = width;
                self.width_ns = ns;
                self.rates[2].tick(ns);
            }
        }
        if let Some(req) = self.grasp_result
            && let Ok(Some((_, r))) = self.grasp.receive_result(req)
        {
            self.grasp_result = None;
            if !r.success {
                self.grasp_missed = Some(r.error);
            }
        }
    }

    /// Takes the current poses checked against their instants' joint states.
    fn check_poses(&mut self) {
        while let Some(pose) = self.poses.next() {
            if !self.admission[1].admit(pose.ns, pose.finite) {
                continue;
            }
            let tcp = Isometry3::from_parts(Translation3::from(pose.at), unit(pose.rotation));
            if self.tcp_ns >= 0 {
                self.path_length += (tcp.translation.vector - self.tcp.translation.vector).norm();
            }
            self.tcp = tcp;
            self.tcp_ns = pose.ns;
            self.rates[1].tick(pose.ns);
        }
    }

    /// Waits until every state stream has reached `t_ns`.
    pub fn wait_for_state(&mut self, t_ns: i64) -> Result<(), RobotError> {
        self.wait_for_state_within(t_ns, self.timeout)
    }

    /// [`FrankaRobot::wait_for_state`] for at most `timeout`.
    fn wait_for_state_within(&mut self, t_ns: i64, timeout: Duration) -> Result<(), RobotError> {
        let start = Instant::now();
        loop {
            self.drain();
            if self.now_ns() >= t_ns {
                return Ok(());
            }
            if start.elapsed() > timeout {
                return Err(RobotError::Link(format!(
                    "no robot state up to t = {:.3} s for {:?} (latest joint state {:.3} s, pose {:.3} s, gripper {:.3} s){}",
                    t_ns as f64 * 1e-9,
                    timeout,
                    self.joints_ns as f64 * 1e-9,
                    self.tcp_ns as f64 * 1e-9,
                    self.width_ns as f64 * 1e-9,
                    self.refusals()
                )));
            }
            // Woken by the next state sample; the bound keeps the timeout checked.
            let _ = self
                .poll
                .poll(&mut self.events, Some(Duration::from_millis(2)));
        }
    }

    /// The state samples refused so far, for an error about the streams (empty when none).
    fn refusals(&self) -> String {
        if self.poses.disagreeing == 0 && self.admission.iter().all(|a| a.refused() == 0) {
            return String::new();
        }
        let [j, p, g] = self.admission.map(|a| {
            format!(
                "{} stale, {} future-stamped, {} malformed",
                a.stale, a.future, a.malformed
            )
        });
        format!(
            "; samples refused: joint states {j}; pose {p}, {} away from the joint states' TCP; gripper {g}",
            self.poses.disagreeing
        )
    }

    fn publish_target(&mut self) {
        let now = self.command_ns();
        self.last_command_ns = now;
        if !self.commands {
            return;
        }
        let msg = PoseStamped {
            header: Header {
                stamp: ros::stamp(now),
                frame_id: self.frame_id.clone(),
            },
            pose: crate::ros::pose::to_pose(&self.target),
        };
        if self.equilibrium.publish(msg).is_err() {
            self.error = Some("equilibrium pose could not be sent".into());
        }
    }

    /// Sends a gripper goal and waits for the hand to accept it, so that it takes effect at the
    /// robot time it was sent.
    fn gripper_goal<
        G: ros2_client::Message + Clone + 'static,
        R: ros2_client::Message + Clone + 'static,
        F: ros2_client::Message + 'static,
    >(
        &self,
        client: &ActionClient<G, R, F>,
        goal: G,
        what: &str,
    ) -> Result<GoalId, String> {
        if !self.commands {
            return Err(format!("a dry run sends no {what} goal"));
        }
        let timeout = self.timeout;
        let Ok((req, goal_id)) = client.send_goal(goal) else {
            return Err(format!("{what} goal could not be sent"));
        };
        let start = Instant::now();
        while start.elapsed() < timeout {
            match client.receive_goal_response(req) {
                Ok(Some(r)) if r.accepted => return Ok(goal_id),
                Ok(Some(_)) => return Err(format!("{what} goal rejected by the gripper")),
                Ok(None) => std::thread::sleep(Duration::from_micros(20)),
                Err(e) => return Err(format!("{what} goal: {e:?}")),
            }
        }
        Err(format!("no answer to the {what} goal within {timeout:?}"))
    }

    /// Why the latest grasp did not hold, once franka_gripper's result has said so (taken).
    pub fn take_grasp_missed(&mut self) -> Option<String> {
        self.drain();
        self.grasp_missed.take()
    }

    /// Homes the gripper (franka_gripper's `homing`: the fingers open fully to calibrate the
    /// width), holding the arm while it runs.
    pub fn home(&mut self) -> Result<(), RobotError> {
        self.catch_up()?;
        let goal = HomingGoal::default();
        let goal_id = self
            .gripper_goal(&self.homing, goal, "homing")
            .map_err(RobotError::Link)?;
        let req = self
            .homing
            .request_result(goal_id)
            .map_err(|e| RobotError::Link(format!("homing result: {e:?}")))?;
        let start = Instant::now();
        while start.elapsed() < HOMING_TIMEOUT {
            let result = self.homing.receive_result(req);
            if let Some((_, r)) =
                result.map_err(|e| RobotError::Link(format!("homing result: {e:?}")))?
            {
                return if r.success {
                    Ok(())
                } else {
                    Err(RobotError::Link(format!("homing failed: {}", r.error)))
                };
            }
            // In step with the state: how far robot time runs hangs on when the result comes.
            self.advance(0.02)?;
            self.catch_up()?;
        }
        Err(RobotError::Link(format!(
            "no homing result within {HOMING_TIMEOUT:?}"
        )))
    }

    /// What the state streams show that does not fit this arm: the pre-flight's findings.
    pub fn mismatches(&self, names: &Names) -> Vec<String> {
        let mut found = vec![];
        if self.joints_ns < 0 && !self.joint_names_seen.is_empty() {
            found.push(format!(
                "joint states on {} name {}, not {}_joint1..7 (arm_id {})",
                names.joint_states,
                self.joint_names_seen.join(", "),
                names.arm_id,
                names.arm_id
            ));
        }
        if let Some(frame) = self.pose_frame_seen.as_ref().filter(|_| self.tcp_ns < 0) {
            found.push(format!(
                "the current pose on {} is in frame {frame:?}, not {:?} (arm_id {})",
                names.current_pose, self.frame_id, names.arm_id
            ));
        }
        for (ns, what, topic) in [
            (self.joints_ns, "joint states", names.joint_states.clone()),
            (self.tcp_ns, "current pose", names.current_pose.clone()),
            (
                self.width_ns,
                "gripper joint states",
                format!("{}/joint_states", names.gripper),
            ),
        ] {
            if ns < 0 && !found.iter().any(|f| f.contains(topic.as_str())) {
                found.push(format!("no {what} on {topic}"));
            }
        }
        found
    }

    /// Starts counting the state streams' rates afresh.
    pub fn count_rates(&mut self) {
        self.drain();
        self.rates = [Rate::default(); 3];
    }

    /// The state streams slower than `min` since [`FrankaRobot::count_rates`], in robot time.
    pub fn slow_streams(&self, names: &Names, min: MinRates) -> Vec<String> {
        let gripper = format!("{}/joint_states", names.gripper);
        [
            (&names.joint_states, min.arm, "min_state_rate"),
            (&names.current_pose, min.arm, "min_state_rate"),
            (&gripper, min.gripper, "min_gripper_rate"),
        ]
        .into_iter()
        .zip(self.rates)
        .filter(|((_, least, _), rate)| rate.count > 0 && rate.hz() < *least)
        .map(|((topic, least, param), rate)| {
            format!(
                "{topic} comes at {:.1} Hz of robot time, slower than {least} Hz ({param})",
                rate.hz()
            )
        })
        .collect()
    }

    /// Why `target` may not be sent, if it may not (see [`Limits::refusal`]). The time it may
    /// take to get there is at least one control period and at most `MAX_COMMAND_DT`, so that
    /// robot time that jumped (a state stream's clock) cannot make a long step look slow.
    fn refusal(&self, target: &Isometry3<f64>) -> Option<String> {
        let dt = (self.command_ns() - self.target_ns).clamp(self.period_ns, MAX_COMMAND_DT_NS)
            as f64
            * 1e-9;
        self.limits.refusal(target, &self.target, &self.tcp, dt)
    }

    /// Distance the TCP travelled since the last [`FrankaRobot::hold`] (m).
    pub fn path_length(&self) -> f64 {
        self.path_length
    }

    /// Holds the arm where it is now and starts counting its path afresh: for a new episode,
    /// a stop, or a robot whose clock started again.
    pub fn hold(&mut self) {
        // A lockstep sim runs on through the targets sent ahead of the state: the arm holds where
        // they leave it, not back where the state last was. It runs them faster than real time,
        // so the state is waited for no longer than the lead: a sim that stopped (a lost link)
        // does not hold up the goal's end.
        if self.ahead_ns > self.now_ns() {
            let lead = Duration::from_nanos(self.lead_ns.max(0) as u64);
            let _ = self.wait_for_state_within(self.ahead_ns, self.timeout.min(lead));
        }
        self.ahead_ns = i64::MIN;
        self.drain();
        // A grasp of an earlier episode says nothing of the next.
        self.grasp_result = None;
        self.grasp_missed = None;
        self.target = self.tcp;
        self.target_ns = self.now_ns();
        self.path_length = 0.0;
        self.last_command_ns = i64::MIN / 2;
        if self.now_ns() >= 0 {
            self.publish_target();
        }
    }

    /// The latest state is current once every stream has a stamp.
    pub fn connect(&mut self, timeout: Duration) -> Result<(), RobotError> {
        let r = self.wait_for_state_within(0, timeout);
        self.ahead_ns = i64::MIN;
        self.target = self.tcp;
        self.target_ns = self.now_ns();
        r
    }
}

impl Robot for FrankaRobot {
    type Error = RobotError;

    fn tcp_pose(&self) -> Isometry3<f64> {
        self.tcp
    }

    fn joints(&self) -> Joints {
        self.joints
    }

    fn gripper_width(&self) -> f64 {
        self.width
    }

    fn set_tcp_target(&mut self, target: Isometry3<f64>) {
        if self.error.is_some() {
            return;
        }
        if let Some(why) = self.refusal(&target) {
            self.error = Some(why);
            return;
        }
        self.target = target;
        self.target_ns = self.command_ns();
        self.publish_target();
    }

    fn gripper_move(&mut self, width: f64, speed: f64) {
        if !self.caught_up() {
            return;
        }
        let goal = MoveGoal { width, speed };
        self.grasp_result = None;
        let sent = self.gripper_goal(&self.moves, goal, "move");
        self.error = self.error.take().or(sent.err());
    }

    /// The fingers close until they hold with `force`, as franka_gripper's grasp does; the goal
    /// names the width the handle should leave between them (the skills' `width`, 0, is where
    /// the in-process simulator drives the fingers), so its result says whether they hold it.
    fn gripper_grasp(&mut self, _width: f64, speed: f64, force: f64) {
        if !self.caught_up() {
            return;
        }
        let goal = GraspGoal {
            width: self.grasp_check.width,
            epsilon: self.grasp_check.epsilon,
            speed,
            force,
        };
        self.grasp_result = None;
        match self.gripper_goal(&self.grasp, goal, "grasp") {
            Ok(goal_id) => match self.grasp.request_result(goal_id) {
                Ok(req) => self.grasp_result = Some(req),
                Err(e) => self.error = Some(format!("grasp result: {e:?}")),
            },
            Err(why) => self.error = self.error.take().or(Some(why)),
        }
    }

    fn advance(&mut self, duration: f64) -> Result<(), RobotError> {
        if let Some(e) = self.error.take() {
            return Err(RobotError::Link(e));
        }
        let deadline = self.command_ns() + (duration * 1e9).round() as i64;
        loop {
            let t = self.command_ns();
            if t >= deadline {
                return Ok(());
            }
            if t >= self.last_command_ns + self.period_ns {
                self.publish_target();
            }
            if self.lead_ns > 0 {
                // A lockstep sim steps a period on each command: the next is for a period on,
                // and waits only for the state to come within the lead of it.
                self.ahead_ns = t + self.period_ns;
                self.wait_for_state(self.ahead_ns - self.lead_ns)?;
            } else {
                self.wait_for_state(t + 1)?;
            }
        }
    }

    fn time(&self) -> f64 {
        self.now_ns() as f64 * 1e-9
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_current_pose_agrees_only_with_the_joint_states_of_its_instant() {
        let mut recent = RecentJoints::default();
        let tcp = |q: &Joints| kinematics::tcp_pose(q).translation.vector;
        let here = [0.1, -1.0, -0.2, -2.4, 0.0, 3.0, -0.9];
        let there = [0.3, -0.7, -0.2, -2.2, 0.0, 3.1, -0.9];
        assert!(
            recent.agree(0, &Vector3::new(9.0, 9.0, 9.0)),
            "none to tell yet"
        );
        recent.push(0, here);
        recent.push(10_000_000, there);
        assert!((tcp(&here) - tcp(&there)).norm() > 0.05);
        // Its own instant's TCP within the tolerance, not another's, nor 0.3 m off.
        let off = |v: Vector3<f64>, d: f64| v + Vector3::new(0.0, 0.0, d);
        assert!(recent.agree(1_000_000, &off(tcp(&here), 0.008)));
        assert!(!recent.agree(1_000_000, &off(tcp(&here), 0.012)));
        assert!(!recent.agree(1_000_000, &tcp(&there)));
        assert!(recent.agree(9_000_000, &tcp(&there)));
        assert!(!recent.agree(9_000_000, &off(tcp(&there), 0.3)));
        // Ahead of every joint state: the latest's.
        assert!(recent.agree(600_000_000, &tcp(&there)));
        assert!(!recent.agree(600_000_000, &off(tcp(&there), -0.3)));
        // The oldest go once JOINTS_KEPT are kept.
        for k in 1..=JOINTS_KEPT as i64 {
            recent.push(10_000_000 * (k + 1), there);
        }
        assert!(!recent.agree(0, &tcp(&here)));
    }

    #[test]
    fn a_current_pose_that_comes_before_its_joint_states_waits_for_them() {
        let tcp = |q: &Joints| kinematics::tcp_pose(q).translation.vector;
        let here = [0.1, -1.0, -0.2, -2.4, 0.0, 3.0, -0.9];
        let there = [0.3, -0.7, -0.2, -2.2, 0.0, 3.1, -0.9];
        let pose = |ns, q: &Joints| PoseSample {
            ns,
            at: tcp(q),
            rotation: Quaternion::identity(),
            finite: true,
        };
        let mut check = PoseCheck::default();
        let next = |check: &mut PoseCheck| check.next().map(|p| p.ns);
        check.joint_state(0, here);
        check.came(pose(0, &here));
        assert_eq!(next(&mut check), Some(0));
        // The arm moved farther than the agreement allows within a period, and the poses of the
        // next two instants came before their joint states: they wait, in order.
        check.came(pose(20_000_000, &there));
        check.came(pose(40_000_000, &there));
        assert_eq!(next(&mut check), None);
        check.joint_state(20_000_000, there);
        assert_eq!(next(&mut check), Some(20_000_000));
        assert_eq!(next(&mut check), None);
        check.joint_state(40_000_000, there);
        assert_eq!(next(&mut check), Some(40_000_000));
        assert_eq!(check.disagreeing, 0);
        // A pose of another clock, far ahead, is checked at once: it lies off the latest joints.
        check.came(pose(5_000_000_000, &here));
        assert_eq!(next(&mut check), None);
        assert_eq!(check.disagreeing, 1);
        assert!(check.unchecked.is_empty());
    }
}
