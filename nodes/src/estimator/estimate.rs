//! The estimator's core, with no DDS in it: the handle filter (`kalman` or `protocol`), the
//! belief assembled from proprioception and the handle observations, and the inputs applied in
//! stamp order with the joint states as the clock. The node feeds it what arrives; `reskill
//! replay` feeds it a bag's messages in publish order, and both make the same beliefs.

use super::door::{Angle, DoorModel, DoorTracker, Proprioception};
use crate::ros::params::{self, Declared, Get, Values};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use reskill::robot::world;
use reskill_msgs::builtin_interfaces::Time;
use reskill_msgs::geometry_msgs::{PoseStamped, PoseWithCovarianceStamped};
use reskill_msgs::reskill_msgs::{Belief, SkillEvent, WorldState};
use reskill_msgs::sensor_msgs::JointState;
use reskill_msgs::std_msgs::Header;
use ros2_client::ParameterValue;
use std::collections::{BTreeMap, VecDeque};

/// How the handle position is estimated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mode {
    Kalman,
    Protocol,
}

/// The handle position's estimate: mean and covariance from the observations.
#[derive(Clone, Debug)]
pub struct HandleFilter {
    mode: Mode,
    /// Random-walk variance per axis and second (m^2/s), in `kalman` mode.
    process_noise: f64,
    /// Variance per axis a robot action adds (m^2), in `kalman` mode.
    action_noise: f64,
    /// Observations averaged after an action at most, in `protocol` mode.
    max_window: u64,
    estimate: Option<(Vector3<f64>, Matrix3<f64>)>,
    last_ns: i64,
    /// In `protocol` mode, observations stamped before the last action (ns) are of the state
    /// before it: they do not count toward the estimate after it.
    since_ns: i64,
    /// The latest observations (`protocol`): one stamped after an action can arrive before the
    /// action's event does, and then counts once the event comes, whatever the arrival order.
    recent: VecDeque<(i64, Vector3<f64>, Matrix3<f64>)>,
    observations: u64,
    actions: u32,
    /// The stamp of the task's start the actions are counted from.
    task_ns: Option<i64>,
}

/// Observations `recent` holds.
const RECENT: usize = 64;

impl HandleFilter {
    pub fn new(mode: Mode, process_noise: f64, action_noise: f64, max_window: u64) -> Self {
        HandleFilter {
            mode,
            process_noise,
            action_noise,
            max_window: max_window.max(1),
            estimate: None,
            last_ns: 0,
            since_ns: i64::MIN,
            recent: VecDeque::new(),
            observations: 0,
            actions: 0,
            task_ns: None,
        }
    }

    /// Observations the current protocol estimate averages: 4^actions, capped.
    pub fn window(&self) -> u64 {
        4u64.saturating_pow(self.actions).min(self.max_window)
    }

    /// An observation `z` with covariance `r`, taken at `stamp_ns`.
    pub fn observe(&mut self, z: Vector3<f64>, r: Matrix3<f64>, stamp_ns: i64) {
        if self.mode == Mode::Protocol {
            if self.recent.len() == RECENT {
                self.recent.pop_front();
            }
            self.recent.push_back((stamp_ns, z, r));
        }
        self.apply(z, r, stamp_ns);
    }

    /// The estimate after the robot's action or task start at `since_ns`, from the observations
    /// already received that were taken since, in stamp order.
    fn start_window(&mut self) {
        self.estimate = None;
        self.observations = 0;
        let mut since: Vec<_> = self
            .recent
            .iter()
            .filter(|(t, ..)| *t >= self.since_ns)
            .copied()
            .collect();
        since.sort_by_key(|(t, ..)| *t);
        for (t, z, r) in since {
            self.apply(z, r, t);
        }
    }

    fn apply(&mut self, z: Vector3<f64>, r: Matrix3<f64>, stamp_ns: i64) {
        if self.mode == Mode::Protocol
            && (self.observations >= self.window() || stamp_ns < self.since_ns)
        {
            return;
        }
        let q = match self.mode {
            Mode::Kalman => self.process_noise * ((stamp_ns - self.last_ns).max(0) as f64 * 1e-9),
            Mode::Protocol => 0.0,
        };
        self.estimate = Some(match self.estimate {
            None => (z, r),
            Some((x, p)) => {
                let p = p + Matrix3::identity() * q;
                match (p + r).try_inverse() {
                    Some(s) => {
                        let k = p * s;
                        let i_k = Matrix3::identity() - k;
                        // Joseph form: stays symmetric and positive semi-definite.
                        (
                            x + k * (z - x),
                            i_k * p * i_k.transpose() + k * r * k.transpose(),
                        )
                    }
                    // Both exact: the observation is the handle.
                    None => (z, r),
                }
            }
        });
        self.last_ns = stamp_ns;
        self.observations += 1;
    }

    /// The robot acted (its action ended at `stamp_ns`): the handle may have moved (`kalman`),
    /// or the next estimate starts afresh, twice as precise (`protocol`).
    pub fn action(&mut self, stamp_ns: i64) {
        self.actions = self.actions.saturating_add(1);
        self.since_ns = stamp_ns;
        match self.mode {
            Mode::Kalman => {
                if let Some((_, p)) = &mut self.estimate {
                    *p += Matrix3::identity() * self.action_noise;
                }
            }
            Mode::Protocol => self.start_window(),
        }
    }

    /// A new task, started at `stamp_ns`: forget the handle and the actions.
    pub fn restart(&mut self, stamp_ns: i64) {
        self.since_ns = stamp_ns;
        self.actions = 0;
        self.task_ns = Some(stamp_ns);
        self.start_window();
    }

    pub fn estimate(&self) -> Option<(Vector3<f64>, Matrix3<f64>)> {
        self.estimate
    }

    pub fn observations(&self) -> u64 {
        self.observations
    }

    pub fn actions(&self) -> u32 {
        self.actions
    }

    /// The stamp of the task's start, once one has started.
    pub fn task_start(&self) -> Option<i64> {
        self.task_ns
    }
}

/// What a handle observation says.
#[derive(Clone, Copy, Debug)]
pub struct Observation {
    pub position: Vector3<f64>,
    pub covariance: Matrix3<f64>,
    /// The door frame's orientation (perception reports the handle in it).
    pub door: UnitQuaternion<f64>,
}

/// A handle observation, its covariance `measurement_sigma`^2 when that is positive, or why it
/// cannot be used.
pub fn observation(
    m: &PoseWithCovarianceStamped,
    measurement_sigma: f64,
) -> Result<Observation, String> {
    let p = &m.pose.pose.position;
    let o = &m.pose.pose.orientation;
    let z = Vector3::new(p.x, p.y, p.z);
    let q = Quaternion::new(o.w, o.x, o.y, o.z);
    if !z.iter().all(|v| v.is_finite()) || !q.coords.iter().all(|v| v.is_finite()) {
        return Err("not finite".into());
    }
    if (q.norm() - 1.0).abs() > 1e-3 {
        return Err(format!(
            "orientation is not a unit quaternion (norm {:.4})",
            q.norm()
        ));
    }
    let c = &m.pose.covariance;
    let r = if measurement_sigma > 0.0 {
        Matrix3::identity() * measurement_sigma.powi(2)
    } else {
        Matrix3::from_fn(|i, j| c[6 * i + j])
    };
    let symmetric = (r - r.transpose()).abs().max() <= 1e-12;
    if !r.iter().all(|v| v.is_finite())
        || !symmetric
        || r.symmetric_eigenvalues().iter().any(|&e| e < -1e-15)
    {
        return Err(
            "position covariance is not a finite symmetric positive semi-definite matrix".into(),
        );
    }
    Ok(Observation {
        position: z,
        covariance: r,
        door: crate::ros::pose::unit(q),
    })
}

/// The door's yaw about the vertical from its frame (x along the door, y up, z into it).
pub fn door_yaw(door: &UnitQuaternion<f64>) -> f64 {
    let into = door * Vector3::z();
    into.y.atan2(into.x)
}

/// The TCP's roll about the door normal relative to a level grasp, as `Sim::world_state`.
pub fn tcp_roll(door: &UnitQuaternion<f64>, tcp: &UnitQuaternion<f64>) -> f64 {
    let up_in_door = door.inverse() * (tcp * Vector3::y());
    (-up_in_door.x).atan2(up_in_door.y)
}

/// What the belief is made of, as last received.
#[derive(Clone, Debug, Default)]
pub struct Inputs {
    pub joints: Option<[f64; 7]>,
    pub gripper: Option<f64>,
    pub tcp: Option<(Vector3<f64>, UnitQuaternion<f64>)>,
    /// The latest observation's door orientation and its yaw variance.
    pub door: Option<(UnitQuaternion<f64>, f64)>,
    /// Handle and hinge angles from door sensing.
    pub door_angles: Option<(f64, f64)>,
}

/// The handle and hinge angles with their variances: from door sensing when a cell has it
/// (exact as far as the belief goes), else as tracked without it.
fn door_angles(inputs: &Inputs, tracked: (Angle, Angle)) -> (Angle, Angle) {
    match inputs.door_angles {
        Some((turn, hinge)) => {
            let sensed = |mean| Angle {
                mean,
                variance: 0.0,
            };
            (sensed(turn), sensed(hinge))
        }
        None => tracked,
    }
}

/// The most likely state and its variance per dimension, once every input has come.
pub fn assemble(
    inputs: &Inputs,
    handle: Option<(Vector3<f64>, Matrix3<f64>)>,
    tracked: (Angle, Angle),
) -> Option<([f64; world::DIM], [f64; world::DIM])> {
    let (joints, gripper, (tcp, tcp_rot), (door, yaw_var), (h, hc)) = (
        inputs.joints?,
        inputs.gripper?,
        inputs.tcp?,
        inputs.door?,
        handle?,
    );
    let mut s = [0.0; world::DIM];
    let mut v = [0.0; world::DIM];
    s[world::JOINTS..world::JOINTS + 7].copy_from_slice(&joints);
    s[world::GRIPPER] = gripper;
    s[world::TCP..world::TCP + 3].copy_from_slice(tcp.as_slice());
    s[world::HANDLE..world::HANDLE + 3].copy_from_slice(h.as_slice());
    for i in 0..3 {
        v[world::HANDLE + i] = hc[(i, i)];
    }
    let (turn, hinge) = door_angles(inputs, tracked);
    (s[world::HANDLE_ANGLE], v[world::HANDLE_ANGLE]) = (turn.mean, turn.variance);
    (s[world::HINGE_ANGLE], v[world::HINGE_ANGLE]) = (hinge.mean, hinge.variance);
    s[world::DOOR_YAW] = door_yaw(&door);
    v[world::DOOR_YAW] = yaw_var;
    s[world::TCP_ROLL] = tcp_roll(&door, &tcp_rot);
    Some((s, v))
}

/// The 7 arm joints of `m` by name (`{arm}_joint1..7`), or in order when it names none.
pub fn arm_joints(m: &JointState, names: &[String]) -> Result<[f64; 7], String> {
    let mut q = [0.0; 7];
    if m.name.is_empty() {
        if m.position.len() != 7 {
            return Err(format!("{} positions and no names", m.position.len()));
        }
        q.copy_from_slice(&m.position);
    } else {
        for (qi, name) in q.iter_mut().zip(names) {
            let i = m
                .name
                .iter()
                .position(|n| n == name)
                .ok_or_else(|| format!("no joint {name}"))?;
            *qi = *m
                .position
                .get(i)
                .ok_or_else(|| format!("no position for {name}"))?;
        }
    }
    if q.iter().any(|x| !x.is_finite()) {
        return Err("a joint position is not finite".into());
    }
    Ok(q)
}

/// The gripper opening: the sum of the finger positions.
pub fn gripper_opening(m: &JointState) -> Result<f64, String> {
    if m.position.is_empty() || m.position.iter().any(|x| !x.is_finite()) {
        return Err("no finite finger positions".into());
    }
    Ok(m.position.iter().sum())
}

/// The `estimator` parameter: `kalman` or `protocol` (the skill executor has it too, to wait
/// for the protocol's observations).
pub fn mode_parameter() -> Declared {
    Declared {
        name: "estimator",
        default: ParameterValue::String("kalman".into()),
        check: |v| match v {
            ParameterValue::String(s) if s == "kalman" || s == "protocol" => Ok(()),
            _ => Err("must be kalman or protocol".into()),
        },
    }
}

/// The node's parameters.
pub fn declared() -> Vec<Declared> {
    use ParameterValue::{Double, Integer, String as S};
    vec![
        params::text("arm_id", "panda"),
        mode_parameter(),
        Declared {
            name: "process_noise",
            default: Double(1e-6),
            check: params::non_negative,
        },
        Declared {
            name: "action_noise",
            default: Double(0.05),
            check: params::non_negative,
        },
        Declared {
            name: "measurement_sigma",
            default: Double(0.0),
            check: params::non_negative,
        },
        Declared {
            name: "protocol_max_observations",
            default: Integer(256),
            check: params::count,
        },
        Declared {
            name: "rate",
            default: Double(0.0),
            check: params::non_negative,
        },
        Declared {
            name: "reorder_window",
            default: Double(0.005),
            check: params::non_negative,
        },
        params::text("scene", ""),
        params::text("handle", ""),
        Declared {
            name: "door_state_topic",
            default: S(String::new()),
            check: params::optional_name,
        },
        params::ros_name("joint_states_topic", "/franka/joint_states"),
        params::ros_name(
            "current_pose_topic",
            "/franka_robot_state_broadcaster/current_pose",
        ),
        params::ros_name("gripper_joint_states_topic", "/franka_gripper/joint_states"),
        params::ros_name("handle_pose_topic", "/reskill/perception/handle_pose"),
        params::ros_name("skill_events_topic", "/reskill/skill_events"),
        params::ros_name("belief_topic", "/reskill/belief"),
        params::ros_name("tf_topic", "/tf"),
        params::ros_name("markers_topic", "/reskill/markers/belief"),
        Declared {
            name: "view_rate",
            default: Double(30.0),
            check: params::non_negative,
        },
    ]
}

/// An input of the estimator.
pub enum Input {
    Event(SkillEvent),
    Handle(Box<PoseWithCovarianceStamped>),
    Gripper(JointState),
    Pose(Box<PoseStamped>),
    Door(Box<WorldState>),
    Joints(JointState),
}

/// An input checked, as the estimator applies it.
enum Checked {
    Handle(Observation, f64),
    Gripper(f64),
    Pose(Vector3<f64>, UnitQuaternion<f64>),
    Door(f64, f64),
    /// A task's start, or a robot action (a skill's end).
    TaskStart,
    Action,
    Joints([f64; 7]),
}

impl Checked {
    /// Where it goes among inputs of one instant: what the robot and perception measured, the
    /// event the executor stamped with that instant, then the joint state that makes its belief.
    fn rank(&self) -> u8 {
        match self {
            Checked::Handle(..) => 0,
            Checked::Gripper(_) => 1,
            Checked::Pose(..) => 2,
            Checked::Door(..) => 3,
            Checked::TaskStart | Checked::Action => 4,
            Checked::Joints(_) => 5,
        }
    }
}

impl Input {
    /// What it is, as a refusal names it.
    fn what(&self) -> &'static str {
        match self {
            Input::Event(_) => "skill event",
            Input::Handle(_) => "handle observation",
            Input::Gripper(_) => "gripper joint state",
            Input::Pose(_) => "current pose",
            Input::Door(_) => "door state",
            Input::Joints(_) => "joint state",
        }
    }

    /// Its stamp (ns).
    pub fn stamp_ns(&self) -> i64 {
        self.header().stamp.to_nanos()
    }

    fn header(&self) -> &Header {
        match self {
            Input::Event(m) => &m.header,
            Input::Handle(m) => &m.header,
            Input::Gripper(m) => &m.header,
            Input::Pose(m) => &m.header,
            Input::Door(m) => &m.header,
            Input::Joints(m) => &m.header,
        }
    }
}

/// Puts `inputs` (each with the time it was published, ns: its writer's source timestamp) in
/// the order they were published, whichever topic each came on: the node takes what has
/// arrived so, and `reskill replay` a bag's messages.
pub fn in_publish_order(inputs: &mut [(i64, Input)]) {
    inputs.sort_by_key(|(t, _)| *t);
}

/// Inputs held for the clock at most: past it, the oldest is applied (a joint state stream
/// that stopped does not hold the rest for ever).
const HELD: usize = 10_000;
/// How far ahead of the joint states' latest stamp another input may be stamped (ns).
const AHEAD_OF_CLOCK_NS: i64 = 1_000_000_000;

/// An input refused: what it was, and what was wrong with it.
pub type Refusal = (&'static str, String);

/// A measured stream: its latest stamp, the spacing of its last two and when the latest came
/// (ns).
#[derive(Clone, Copy, Debug)]
struct Stream {
    latest_ns: i64,
    spacing_ns: i64,
    came_ns: i64,
}

impl Default for Stream {
    fn default() -> Self {
        Stream {
            latest_ns: i64::MIN,
            spacing_ns: i64::MAX,
            came_ns: i64::MIN,
        }
    }
}

impl Stream {
    fn saw(&mut self, stamp: i64, now_ns: i64) {
        if stamp > self.latest_ns {
            self.spacing_ns = stamp.saturating_sub(self.latest_ns);
            self.latest_ns = stamp;
        }
        self.came_ns = now_ns;
    }

    /// Whether its sample of `clock` is still on its way: it comes at least once a `period`
    /// and came since `since`. DDS delivers a writer's samples in order, so once that sample
    /// has come, so has every earlier one.
    fn owes(&self, clock: i64, period: i64, since: i64) -> bool {
        self.came_ns >= since && self.spacing_ns <= period && self.latest_ns < clock
    }
}

/// The estimator without DDS: its inputs as messages, a belief per joint state (at most one
/// per `rate` period). Inputs are applied in the order of their stamps, the joint states
/// being the clock: once a joint state of a later instant has come, an instant's inputs are
/// waited for `reorder_window` more (DDS may deliver messages of different topics in another
/// order than they were published), and up to ten times that while a stream that comes as often
/// as the joint states lacks its sample of the later instant (a busy machine delays some topics
/// more than others), so a belief holds everything measured at its instant and before. What
/// comes after that is applied as it comes. The node feeds it what arrives when
/// it arrives, `reskill replay` a bag's messages when they were published, and both make the
/// same beliefs.
pub struct Estimator {
    filter: HandleFilter,
    door: DoorTracker,
    inputs: Inputs,
    /// Inputs waiting for the clock, by (stamp, rank, arrival).
    held: BTreeMap<(i64, u8, u64), Checked>,
    arrivals: u64,
    /// The latest joint state's stamp; when (ns, of the time inputs are taken at) the clock
    /// passed which stamp, not yet released; what is released is before `released_ns`.
    clock_ns: Option<i64>,
    passes: VecDeque<(i64, i64)>,
    released_ns: i64,
    /// The measured streams (by [`Checked::rank`]): what each has delivered.
    streams: [Stream; 4],
    window_ns: i64,
    joint_names: Vec<String>,
    measurement_sigma: f64,
    period_ns: i64,
    last_ns: Option<i64>,
    frame_id: String,
}

impl Estimator {
    /// The estimator with `values`' parameters; the scene file or handle they name may be wrong.
    pub fn new(values: &Values) -> anyhow::Result<Self> {
        let mode = match values.string("estimator").as_str() {
            "protocol" => Mode::Protocol,
            _ => Mode::Kalman,
        };
        let arm = values.string("arm_id");
        let rate = values.double("rate");
        let task = params::task(values, &values.string("handle"))?;
        let door = DoorTracker::new(DoorModel {
            door: task.scene.door,
            handle: task.handle,
            empty_width: task.scene.gripper.empty_width,
        });
        Ok(Estimator {
            door,
            filter: HandleFilter::new(
                mode,
                values.double("process_noise"),
                values.double("action_noise").powi(2),
                values.integer("protocol_max_observations") as u64,
            ),
            inputs: Inputs::default(),
            held: BTreeMap::new(),
            arrivals: 0,
            clock_ns: None,
            passes: VecDeque::new(),
            released_ns: i64::MIN,
            streams: Default::default(),
            window_ns: (values.double("reorder_window") * 1e9) as i64,
            joint_names: (1..=7).map(|i| format!("{arm}_joint{i}")).collect(),
            measurement_sigma: values.double("measurement_sigma"),
            period_ns: if rate > 0.0 { (1e9 / rate) as i64 } else { 0 },
            last_ns: None,
            frame_id: format!("{arm}_link0"),
        })
    }

    /// Takes `input`, come at `now_ns` after what was taken before: the beliefs let out by then,
    /// and what was wrong with `input` if it is refused.
    pub fn take(&mut self, input: &Input, now_ns: i64) -> (Vec<Belief>, Option<Refusal>) {
        let mut made = self.tick(now_ns);
        let refused = self.hold(input, now_ns, &mut made).err();
        made.extend(self.tick(now_ns));
        (made, refused)
    }

    /// Takes `inputs` (in publish order), all of which had come by `now_ns`: the beliefs let out
    /// then, and the inputs refused. Each is held before any wait ends: the node cannot tell
    /// when each came, and on a busy machine it may read them well after they did.
    pub fn take_arrived(
        &mut self,
        inputs: &[(i64, Input)],
        now_ns: i64,
    ) -> (Vec<Belief>, Vec<Refusal>) {
        let mut made = Vec::new();
        let refused = inputs
            .iter()
            .filter_map(|(_, input)| self.hold(input, now_ns, &mut made).err())
            .collect();
        made.extend(self.tick(now_ns));
        (made, refused)
    }

    /// Holds `input` until its instant's wait ends, or applies it if that is over, into `made`.
    fn hold(&mut self, input: &Input, now_ns: i64, made: &mut Vec<Belief>) -> Result<(), Refusal> {
        let checked = self.check(input).map_err(|why| (input.what(), why))?;
        let Some(checked) = checked else {
            return Ok(());
        };
        let stamp = input.stamp_ns();
        let is_clock = matches!(checked, Checked::Joints(_));
        if !is_clock && self.clock_ns.is_some_and(|c| stamp - c > AHEAD_OF_CLOCK_NS) {
            // It would be held, and counted in every observation window, until the clock got
            // there: a stamp from another clock, not from this robot's.
            return Err((
                input.what(),
                format!(
                    "stamped {:.3} s ahead of the joint states",
                    (stamp - self.clock_ns.unwrap_or(stamp)) as f64 * 1e-9
                ),
            ));
        }
        if let Input::Pose(m) = input
            && !m.header.frame_id.is_empty()
        {
            self.frame_id.clone_from(&m.header.frame_id);
        }
        if is_clock && self.clock_ns.is_some_and(|c| stamp < c) {
            // The clock went back (a new sim): what is held belongs to the time before.
            made.extend(self.finish());
            self.released_ns = i64::MIN;
            self.clock_ns = None;
            self.streams = Default::default();
        }
        if let Some(stream) = self.streams.get_mut(usize::from(checked.rank())) {
            stream.saw(stamp, now_ns);
        }
        if !is_clock && stamp < self.released_ns {
            // Late: its instant's belief is out.
            self.apply(stamp, checked, made);
        } else {
            self.arrivals += 1;
            self.held
                .insert((stamp, checked.rank(), self.arrivals), checked);
        }
        if is_clock && self.clock_ns.is_none_or(|c| stamp > c) {
            self.clock_ns = Some(stamp);
            self.passes.push_back((now_ns, stamp));
        }
        while self.held.len() > HELD {
            if let Some(((t, ..), c)) = self.held.pop_first() {
                self.apply(t, c, made);
            }
        }
        Ok(())
    }

    /// The beliefs whose inputs have been waited for long enough at `now_ns`.
    pub fn tick(&mut self, now_ns: i64) -> Vec<Belief> {
        let mut made = Vec::new();
        while let Some(&(at, clock)) = self.passes.front() {
            if now_ns < at.saturating_add(self.wait_ns(at, clock)) {
                break;
            }
            self.passes.pop_front();
            self.release(clock, &mut made);
        }
        made
    }

    /// When (ns, of the time inputs are taken at) the next held instant's wait is over.
    pub fn next_release_ns(&self) -> Option<i64> {
        self.passes
            .front()
            .map(|&(at, clock)| at.saturating_add(self.wait_ns(at, clock)))
    }

    /// How long the instant that ends at `clock` waits after the clock passed it (`at`): the
    /// reorder window, or while a stream as frequent as the clock still owes its sample of
    /// `clock`, up to ten of them (a stream that has not come for that long has stopped).
    fn wait_ns(&self, at: i64, clock: i64) -> i64 {
        let longest = self.window_ns.saturating_mul(10);
        let since = at.saturating_sub(longest);
        let period = clock.saturating_sub(self.released_ns);
        if self.released_ns > i64::MIN && self.streams.iter().any(|s| s.owes(clock, period, since))
        {
            longest
        } else {
            self.window_ns
        }
    }

    /// Everything held, applied: the end of a bag.
    pub fn finish(&mut self) -> Vec<Belief> {
        let mut made = Vec::new();
        self.passes.clear();
        self.release(i64::MAX, &mut made);
        made
    }

    /// What `input` says, checked; `None` for an event that is not a robot action.
    fn check(&self, input: &Input) -> Result<Option<Checked>, String> {
        Ok(Some(match input {
            Input::Event(e) if e.is_task_start() => Checked::TaskStart,
            Input::Event(e) if e.is_action() => Checked::Action,
            Input::Event(_) => return Ok(None),
            Input::Handle(m) => Checked::Handle(
                observation(m, self.measurement_sigma)?,
                m.pose.covariance[35],
            ),
            Input::Gripper(m) => Checked::Gripper(gripper_opening(m)?),
            Input::Pose(m) => {
                let (p, o) = (&m.pose.position, &m.pose.orientation);
                let q = Quaternion::new(o.w, o.x, o.y, o.z);
                let t = Vector3::new(p.x, p.y, p.z);
                if !(t.iter().chain(q.coords.iter()).all(|v| v.is_finite()) && q.norm() > 0.5) {
                    return Err("not a finite pose".into());
                }
                Checked::Pose(t, crate::ros::pose::unit(q))
            }
            Input::Door(w) => {
                let (a, h) = (w.state[world::HANDLE_ANGLE], w.state[world::HINGE_ANGLE]);
                if !(a.is_finite() && h.is_finite()) {
                    return Err("the handle or hinge angle is not finite".into());
                }
                Checked::Door(a, h)
            }
            Input::Joints(m) => Checked::Joints(arm_joints(m, &self.joint_names)?),
        }))
    }

    /// Applies what is held stamped before `until`, in order.
    fn release(&mut self, until: i64, made: &mut Vec<Belief>) {
        self.released_ns = self.released_ns.max(until);
        while let Some(entry) = self.held.first_entry() {
            if entry.key().0 >= until {
                break;
            }
            let ((t, ..), c) = entry.remove_entry();
            self.apply(t, c, made);
        }
    }

    fn apply(&mut self, stamp_ns: i64, input: Checked, made: &mut Vec<Belief>) {
        match input {
            Checked::Handle(o, yaw_var) => {
                self.filter.observe(o.position, o.covariance, stamp_ns);
                self.door.door_rotation(o.door);
                self.inputs.door = Some((o.door, yaw_var));
            }
            Checked::Gripper(g) => self.inputs.gripper = Some(g),
            Checked::Pose(t, r) => self.inputs.tcp = Some((t, r)),
            Checked::Door(a, h) => self.inputs.door_angles = Some((a, h)),
            Checked::TaskStart => {
                self.filter.restart(stamp_ns);
                self.door.restart(stamp_ns);
            }
            Checked::Action => self.filter.action(stamp_ns),
            Checked::Joints(q) => {
                self.inputs.joints = Some(q);
                if let (Some((tcp, tcp_rotation)), Some(gripper)) =
                    (self.inputs.tcp, self.inputs.gripper)
                {
                    let handle = self.filter.estimate();
                    let arm = Proprioception {
                        tcp,
                        tcp_rotation,
                        gripper,
                    };
                    self.door.update(&arm, handle.as_ref(), stamp_ns);
                }
                made.extend(self.belief(stamp_ns));
            }
        }
    }

    /// The belief at the joint state stamped `ns`, unless one came less than a period before or
    /// an input has not come yet.
    fn belief(&mut self, ns: i64) -> Option<Belief> {
        if self
            .last_ns
            .is_some_and(|last| ns >= last && ns - last < self.period_ns)
        {
            return None;
        }
        let handle = self.filter.estimate();
        let (state, variance) = assemble(&self.inputs, handle, self.door.angles())?;
        self.last_ns = Some(ns);
        let hc = handle.map(|(_, c)| c).unwrap_or_default();
        let mut handle_covariance = [0.0; 9];
        for i in 0..3 {
            for j in 0..3 {
                handle_covariance[3 * i + j] = hc[(i, j)];
            }
        }
        Some(Belief {
            header: Header {
                stamp: Time::from_nanos(ns),
                frame_id: self.frame_id.clone(),
            },
            names: world::NAMES.map(str::to_string),
            state,
            variance,
            handle_covariance,
            observations: self.filter.observations().min(u32::MAX as u64) as u32,
            actions: self.filter.actions(),
            task_start: Time::from_nanos(self.filter.task_start().unwrap_or(0)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use reskill::robot::perception::SimulatedEstimator;

    const SIGMA: f64 = 0.02;

    fn r() -> Matrix3<f64> {
        Matrix3::identity() * SIGMA * SIGMA
    }

    #[test]
    fn the_kalman_variance_shrinks_as_one_over_n() {
        let mut f = HandleFilter::new(Mode::Kalman, 0.0, 0.0, 1);
        let z = Vector3::new(0.6, 0.0, 0.8);
        for n in 1..=50u32 {
            f.observe(z, r(), n as i64 * 100_000_000);
            let (_, p) = f.estimate().unwrap();
            let expected = SIGMA * SIGMA / n as f64;
            assert!((p[(0, 0)] / expected - 1.0).abs() < 1e-9, "n {n}");
        }
        // Process noise, or an action's, lets it follow a handle that moved (turned, pulled).
        let follow = |q: f64, action: f64| {
            let mut f = HandleFilter::new(Mode::Kalman, q, action, 1);
            for n in 0..100 {
                if n == 50 {
                    f.action(0);
                }
                let z = if n < 50 { z } else { z + Vector3::x() * 0.03 };
                f.observe(z, r(), n * 100_000_000);
            }
            f.estimate().unwrap().0.x
        };
        assert!(follow(0.0, 0.0) < 0.616);
        assert!(follow(1e-3, 0.0) > 0.629);
        assert!(follow(0.0, 0.05f64.powi(2)) > 0.629);
    }

    #[test]
    fn protocol_mode_halves_sigma_per_action() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let perception = SimulatedEstimator::new(SIGMA);
        let truth = Vector3::new(0.6, 0.05, 0.8);
        let mut f = HandleFilter::new(Mode::Protocol, 1e-3, 1e-3, 256);
        let mut t = 0;
        for k in 0..4u32 {
            assert_eq!(f.actions(), k);
            assert_eq!(f.window(), 4u64.pow(k));
            // Twice the window: the estimate is held once it has its observations.
            for _ in 0..2 * f.window() {
                t += 1;
                f.observe(perception.estimate(&truth, &mut rng), r(), t);
            }
            let (_, p) = f.estimate().unwrap();
            let sigma = p[(0, 0)].sqrt();
            assert!(
                (sigma * 2f64.powi(k as i32) / SIGMA - 1.0).abs() < 1e-9,
                "k {k}: {sigma}"
            );
            t += 1;
            f.action(t);
            assert!(f.estimate().is_none(), "a fresh estimate after an action");
        }
        f.restart(t + 1);
        assert_eq!((f.actions(), f.window()), (0, 1));
    }

    #[test]
    fn an_observation_that_overtakes_the_actions_event_counts_after_the_action() {
        let mut f = HandleFilter::new(Mode::Protocol, 0.0, 0.0, 256);
        let (before, after) = (Vector3::new(0.6, 0.0, 0.8), Vector3::new(0.7, 0.0, 0.8));
        f.observe(before, r(), 10);
        // The action ends at 20; observations taken at 25 and 30 arrive before its event.
        f.observe(after, r(), 25);
        f.observe(after + Vector3::new(0.0, 0.02, 0.0), r(), 30);
        f.action(20);
        let (x, _) = f.estimate().unwrap();
        assert_eq!(f.observations(), 2);
        assert!(
            (x - (after + Vector3::new(0.0, 0.01, 0.0))).norm() < 1e-12,
            "{x}"
        );
        // A task started later forgets them.
        f.restart(40);
        assert!(f.estimate().is_none() && f.observations() == 0);
    }

    #[test]
    fn protocol_estimates_have_the_protocols_spread() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        // The sim's perception: constant sigma.
        let perception = SimulatedEstimator::new(SIGMA);
        let truth = Vector3::new(0.6, 0.05, 0.8);
        let mut errors = vec![Vec::new(); 3];
        for _ in 0..2000 {
            let mut f = HandleFilter::new(Mode::Protocol, 0.0, 0.0, 256);
            for e in errors.iter_mut() {
                for n in 0..f.window() {
                    f.observe(perception.estimate(&truth, &mut rng), r(), n as i64);
                }
                e.push(f.estimate().unwrap().0.x - truth.x);
                f.action(0);
            }
        }
        for (k, e) in errors.iter().enumerate() {
            let sd = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
            let expected = SIGMA / 2f64.powi(k as i32);
            assert!((sd / expected - 1.0).abs() < 0.08, "k {k}: sd {sd}");
        }
    }

    #[test]
    fn the_door_angles_match_the_sims() {
        let facing =
            UnitQuaternion::from_basis_unchecked(&[Vector3::y(), Vector3::z(), Vector3::x()]);
        let yaw = 0.1;
        let door = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * facing;
        assert!((door_yaw(&door) - yaw).abs() < 1e-12);
        assert!(
            (door.angle_to(&reskill::method::features::door_rotation(yaw))).abs() < 1e-12,
            "the features' door frame"
        );
        // A TCP rolled by 0.3 rad about the door normal.
        let normal = nalgebra::Unit::new_normalize(door * Vector3::z());
        let tcp = UnitQuaternion::from_axis_angle(&normal, 0.3) * door;
        assert!((tcp_roll(&door, &tcp) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn the_state_waits_for_every_input_and_takes_sensed_angles_over_tracked_ones() {
        let mut inputs = Inputs {
            joints: Some([0.1; 7]),
            gripper: Some(0.08),
            tcp: Some((Vector3::new(0.4, 0.0, 0.6), UnitQuaternion::identity())),
            door: None,
            door_angles: None,
        };
        let handle = Some((Vector3::new(0.6, 0.0, 0.8), r()));
        let tracked = |mean, variance| Angle { mean, variance };
        let tracked = (tracked(0.5, 0.04), tracked(0.25, 0.09));
        assert!(assemble(&inputs, handle, tracked).is_none());
        inputs.door = Some((UnitQuaternion::identity(), 0.0));
        let (s, v) = assemble(&inputs, handle, tracked).unwrap();
        assert_eq!(&s[11..14], &[0.6, 0.0, 0.8]);
        assert_eq!((s[world::HINGE_ANGLE], v[world::HINGE_ANGLE]), (0.25, 0.09));
        assert_eq!(
            (s[world::HANDLE_ANGLE], v[world::HANDLE_ANGLE]),
            (0.5, 0.04)
        );
        assert_eq!(v[world::HANDLE], SIGMA * SIGMA);
        inputs.door_angles = Some((0.2, 0.1));
        let (s, v) = assemble(&inputs, handle, tracked).unwrap();
        assert_eq!((s[world::HANDLE_ANGLE], v[world::HANDLE_ANGLE]), (0.2, 0.0));
        assert_eq!((s[world::HINGE_ANGLE], v[world::HINGE_ANGLE]), (0.1, 0.0));
    }

    /// The inputs of `ticks` 10 ms instants of an arm moving in x, with a handle observation,
    /// a gripper reading and door sensing each, and a skill's end at the 5th; each published at
    /// its instant (ms of wall time = ms of robot time).
    fn instants(ticks: i64) -> Vec<(i64, Input)> {
        let header = |t: i64| Header {
            stamp: Time::from_nanos(t),
            frame_id: String::new(),
        };
        let mut out = Vec::new();
        for k in 0..ticks {
            let t = 10_000_000 * k;
            let x = 0.4 + 0.001 * k as f64;
            let mut pose = PoseStamped {
                header: header(t),
                ..Default::default()
            };
            pose.pose.position.x = x;
            pose.pose.orientation.w = 1.0;
            let mut handle = PoseWithCovarianceStamped {
                header: header(t),
                ..Default::default()
            };
            handle.pose.pose.position.x = 0.6 + 0.01 * (k % 3) as f64;
            handle.pose.pose.orientation.w = 1.0;
            for i in [0, 7, 14] {
                handle.pose.covariance[i] = SIGMA * SIGMA;
            }
            let mut door = WorldState {
                header: header(t),
                ..Default::default()
            };
            door.state[world::HINGE_ANGLE] = 0.01 * k as f64;
            let joints = |position: Vec<f64>| JointState {
                header: header(t),
                position,
                ..Default::default()
            };
            out.push((t, Input::Joints(joints(vec![x; 7]))));
            out.push((t + 1, Input::Gripper(joints(vec![0.04, 0.04]))));
            out.push((t + 2, Input::Pose(Box::new(pose))));
            out.push((t + 3, Input::Door(Box::new(door))));
            out.push((t + 4, Input::Handle(Box::new(handle))));
            if k == 5 {
                let e = SkillEvent {
                    header: header(t),
                    kind: SkillEvent::KIND_NOMINAL.into(),
                    start: false,
                    ..Default::default()
                };
                out.push((t + 5, Input::Event(e)));
            }
        }
        out
    }

    fn estimator(mode: &str) -> Estimator {
        let mut values: Values = declared()
            .into_iter()
            .map(|d| (d.name.to_string(), d.default))
            .collect();
        values.insert("estimator".into(), ParameterValue::String(mode.into()));
        Estimator::new(&values).unwrap()
    }

    fn run(e: &mut Estimator, inputs: &[(i64, Input)]) -> Vec<Belief> {
        let mut made: Vec<Belief> = Vec::new();
        for (arrived, input) in inputs {
            let (beliefs, refused) = e.take(input, *arrived);
            assert_eq!(refused, None);
            made.extend(beliefs);
        }
        made.extend(e.finish());
        made
    }

    #[test]
    fn a_belief_holds_its_instant_whichever_order_dds_delivers_in() {
        for mode in ["kalman", "protocol"] {
            let published = instants(12);
            let in_order = run(&mut estimator(mode), &published);
            assert_eq!(in_order.len(), 12, "{mode}: a belief per joint state");
            // Each belief has the arm of its own instant (joints and TCP together).
            for (k, b) in in_order.iter().enumerate() {
                let x = 0.4 + 0.001 * k as f64;
                assert_eq!((b.state[0], b.state[world::TCP]), (x, x), "{mode} {k}");
                assert_eq!(b.state[world::HINGE_ANGLE], 0.01 * k as f64);
                assert_eq!(b.actions, u32::from(k >= 5));
            }
            // Each instant's messages delivered in reverse, the joint state first, and 2 ms
            // late: within the reorder window, the same beliefs.
            let mut shuffled: Vec<(i64, Input)> = Vec::new();
            for chunk in published.chunk_by(|a, b| a.0 / 10_000_000 == b.0 / 10_000_000) {
                for (t, input) in chunk.iter().rev() {
                    shuffled.push((t + 2_000_000, clone(input)));
                }
            }
            let mut e = estimator(mode);
            assert_eq!(run(&mut e, &shuffled), in_order, "{mode}");
            // Each pose delivered after the next instant's joint state, within the window.
            let mut slow: Vec<(i64, Input)> = published
                .iter()
                .map(|(t, i)| {
                    (
                        t + if matches!(i, Input::Pose(_)) {
                            11_000_000
                        } else {
                            0
                        },
                        clone(i),
                    )
                })
                .collect();
            slow.sort_by_key(|(t, _)| *t);
            assert_eq!(run(&mut estimator(mode), &slow), in_order, "{mode}");
            // Past the window, a late pose cannot be in its instant's belief.
            let mut late: Vec<(i64, Input)> =
                published.iter().map(|(t, i)| (*t, clone(i))).collect();
            let pose = late
                .iter()
                .position(|(t, i)| *t > 30_000_000 && matches!(i, Input::Pose(_)))
                .unwrap();
            late[pose].0 += 50_000_000;
            late.sort_by_key(|(t, _)| *t);
            let made = run(&mut estimator(mode), &late);
            assert_ne!(made, in_order, "{mode}");
            // A new sim's clock starts again (at 0, after 5 s): its inputs are still ordered in
            // their window, each belief holding the arm of its instant.
            let mut e = estimator(mode);
            let before: Vec<(i64, Input)> = instants(100)
                .into_iter()
                .map(|(t, i)| (t + 5_000_000_000, i))
                .collect();
            run(&mut e, &before);
            let again = run(&mut e, &slow);
            assert_eq!(again.len(), 12, "{mode}");
            for (k, b) in again.iter().enumerate() {
                let x = 0.4 + 0.001 * k as f64;
                assert_eq!((b.state[0], b.state[world::TCP]), (x, x), "{mode} {k}");
            }
        }
    }

    #[test]
    fn what_had_come_when_the_node_read_is_held_before_any_wait_ends() {
        let published = instants(12);
        let in_order = run(&mut estimator("protocol"), &published);
        // The node reads what comes as it comes until 30 ms, then, busy, next at 80 ms: by then
        // instant 2's pose (published at 22 ms, come late) and everything published since.
        let is_late = |t: i64, i: &Input| t == 20_000_002 && matches!(i, Input::Pose(_));
        let read = |take_arrived: bool| {
            let mut e = estimator("protocol");
            let mut made = Vec::new();
            let mut batch = Vec::new();
            for (t, input) in &published {
                if *t <= 30_000_000 && !is_late(*t, input) {
                    made.extend(e.take(input, *t).0);
                } else if *t < 80_000_000 {
                    batch.push((*t, clone(input)));
                }
            }
            if take_arrived {
                let (beliefs, refused) = e.take_arrived(&batch, 80_000_000);
                assert!(refused.is_empty());
                made.extend(beliefs);
            } else {
                for (_, input) in &batch {
                    made.extend(e.take(input, 80_000_000).0);
                }
            }
            for (t, input) in published.iter().filter(|(t, _)| *t >= 80_000_000) {
                made.extend(e.take(input, *t).0);
            }
            made.extend(e.finish());
            made
        };
        assert_eq!(read(true), in_order);
        // Taken one by one, instant 2's wait is over before its pose is taken.
        assert_ne!(read(false), in_order);
    }

    #[test]
    fn a_stream_as_frequent_as_the_clock_is_waited_for_past_the_window() {
        let published = instants(12);
        let in_order = run(&mut estimator("protocol"), &published);
        // From instant 3 on, the gripper readings and the poses come 25 ms late (a busy machine
        // delays some topics more than others), each stream in its order: past the 5 ms
        // window, within ten.
        let delayed = |t: i64, i: &Input| {
            let late = t >= 30_000_000 && matches!(i, Input::Gripper(_) | Input::Pose(_));
            t + if late { 25_000_000 } else { 0 }
        };
        let mut slow: Vec<(i64, Input)> = published
            .iter()
            .map(|(t, i)| (delayed(*t, i), clone(i)))
            .collect();
        slow.sort_by_key(|(t, _)| *t);
        assert_eq!(run(&mut estimator("protocol"), &slow), in_order);
        // A stream that stops holds the instants for ten windows at most: the door's sensing
        // stops after instant 4, and by the last input as many beliefs are out as without
        // the stop.
        let out = |inputs: &[(i64, Input)]| {
            let mut e = estimator("protocol");
            let made: usize = inputs.iter().map(|(t, i)| e.take(i, *t).0.len()).sum();
            made
        };
        let stopped: Vec<(i64, Input)> = instants(30)
            .into_iter()
            .filter(|(t, i)| *t < 50_000_000 || !matches!(i, Input::Door(_)))
            .collect();
        assert_eq!(out(&stopped), out(&instants(30)));
    }

    #[test]
    fn a_refused_input_keeps_the_beliefs_let_out_when_it_came() {
        let mut e = estimator("protocol");
        let published = instants(2);
        for (t, input) in &published {
            assert_eq!(e.take(input, *t), (vec![], None));
        }
        let mut pose = PoseStamped::default();
        pose.header.stamp = Time::from_nanos(15_000_000);
        pose.pose.position.x = f64::NAN;
        let (made, refused) = e.take(&Input::Pose(Box::new(pose)), 20_000_000);
        assert_eq!(made.len(), 1, "instant 0's belief");
        assert_eq!(refused.map(|r| r.1), Some("not a finite pose".to_string()));
    }

    #[test]
    fn the_next_release_is_when_the_held_instants_window_ends() {
        let mut e = estimator("kalman");
        assert_eq!(e.next_release_ns(), None);
        // Instant 0's inputs as they were published, then instant 1's joint state (10 ms on),
        // which starts instant 0's reorder window.
        let published = instants(2);
        let next = published
            .iter()
            .position(|(t, i)| *t >= 10_000_000 && matches!(i, Input::Joints(_)))
            .unwrap();
        for (arrived, input) in &published[..=next] {
            assert_eq!(e.take(input, *arrived), (vec![], None));
        }
        let ends = 10_000_000 + e.window_ns;
        assert_eq!(e.next_release_ns(), Some(ends));
        assert!(e.tick(ends - 1).is_empty());
        assert_eq!(e.tick(ends).len(), 1, "instant 0's belief");
        assert_eq!(e.next_release_ns(), None);
    }

    #[test]
    fn a_belief_names_the_task_its_counts_are_from() {
        // A fresh estimator, and a task's start event that arrives 30 ms after its instant
        // (40 ms): the beliefs already out name no task, the later ones this task.
        let start = 40_000_000;
        let mut inputs = instants(12);
        let event = SkillEvent {
            header: Header {
                stamp: Time::from_nanos(start),
                frame_id: String::new(),
            },
            kind: SkillEvent::KIND_TASK.into(),
            start: true,
            ..Default::default()
        };
        inputs.push((start + 30_000_000, Input::Event(event)));
        inputs.sort_by_key(|(t, _)| *t);
        let made = run(&mut estimator("protocol"), &inputs);
        let named: Vec<(i64, i64)> = made
            .iter()
            .map(|b| (b.header.stamp.to_nanos(), b.task_start.to_nanos()))
            .collect();
        // Released before the event came (the window is 5 ms): of no task, stamped 40 and 50.
        assert!(named.contains(&(start, 0)), "{named:?}");
        let (of_task, _): (Vec<_>, Vec<_>) = named.iter().partition(|(_, task)| *task == start);
        assert!(of_task.len() >= 5, "{named:?}");
        assert!(of_task.iter().all(|(t, _)| *t > start), "{named:?}");
        assert!(named.iter().all(|(_, task)| [0, start].contains(task)));
    }

    fn clone(input: &Input) -> Input {
        match input {
            Input::Event(m) => Input::Event(m.clone()),
            Input::Handle(m) => Input::Handle(m.clone()),
            Input::Gripper(m) => Input::Gripper(m.clone()),
            Input::Pose(m) => Input::Pose(m.clone()),
            Input::Door(m) => Input::Door(m.clone()),
            Input::Joints(m) => Input::Joints(m.clone()),
        }
    }

    #[test]
    fn bad_observations_are_refused() {
        let mut m = PoseWithCovarianceStamped::default();
        m.pose.pose.position.x = f64::NAN;
        assert!(observation(&m, 0.0).unwrap_err().contains("not finite"));
        m.pose.pose.position.x = 0.5;
        m.pose.covariance[0] = -1.0;
        assert!(observation(&m, 0.0).unwrap_err().contains("positive"));
        // A measurement sigma stands in for the message's covariance.
        assert_eq!(observation(&m, 0.01).unwrap().covariance[(0, 0)], 1e-4);
        m.pose.pose.orientation.w = 2.0;
        assert!(observation(&m, 0.01).unwrap_err().contains("unit"));
    }
}
