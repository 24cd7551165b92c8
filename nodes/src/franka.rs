//! The `Robot` trait over DDS, through franka_ros2's names only: the equilibrium pose out;
//! joint states, the current pose and the gripper's joint states in; the gripper's `move` and
//! `grasp` actions. Time is the robot's clock (the stamps of its state), so the same skill code
//! drives the in-process simulator, `reskill_sim` or a real Panda under franka_ros2.

use crate::ros;
use crate::ros::pose::unit;
use nalgebra::{Isometry3, Quaternion, Translation3};
use reskill::robot::hardware::{Robot, RobotError};
use reskill::robot::kinematics::Joints;
use reskill_msgs::franka_msgs::{Grasp, GraspEpsilon, GraspGoal, Move, MoveGoal};
use reskill_msgs::geometry_msgs::PoseStamped;
use reskill_msgs::sensor_msgs::JointState;
use reskill_msgs::std_msgs::Header;
use reskill_msgs::{RosAction, RosType};
use ros2_client::action::{ActionClient, ActionClientQosPolicies};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::{Node, Publisher, ServiceMapping, Subscription};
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

/// The grasp's tolerance: the skills close on whatever is between the fingers.
const EPSILON: GraspEpsilon = GraspEpsilon {
    inner: 0.08,
    outer: 0.08,
};

/// An arm behind franka_ros2's names.
pub struct FrankaRobot {
    joint_names: Vec<String>,
    equilibrium: Publisher<PoseStamped>,
    joint_states: Subscription<JointState>,
    current_pose: Subscription<PoseStamped>,
    gripper_states: Subscription<JointState>,
    grasp: ActionClient<GraspGoal, <Grasp as RosAction>::Result, <Grasp as RosAction>::Feedback>,
    moves: ActionClient<MoveGoal, <Move as RosAction>::Result, <Move as RosAction>::Feedback>,
    frame_id: String,
    /// The latest state and its stamps (ns).
    joints: Joints,
    joints_ns: i64,
    tcp: Isometry3<f64>,
    tcp_ns: i64,
    width: f64,
    width_ns: i64,
    target: Isometry3<f64>,
    last_command_ns: i64,
    /// Distance the TCP travelled by its measured poses (m): the task's cost.
    path_length: f64,
    /// How often the held target is sent again while time passes (ns): a lockstep sim paces
    /// itself by these, and an impedance controller expects a stream anyway.
    period_ns: i64,
    /// How long without state before the link counts as lost.
    timeout: Duration,
    error: Option<String>,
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
    pub fn new(node: &mut Node, names: &Names) -> anyhow::Result<Self> {
        let topic = |node: &mut Node, name: &str, ty| {
            node.create_topic(&ros::name(name)?, ty, &ros::reliable(10))
                .map_err(|e| anyhow::anyhow!("topic {name}: {e:?}"))
        };
        let eq = topic(node, &names.equilibrium_pose, PoseStamped::type_name())?;
        let equilibrium = node
            .create_publisher(&eq, None)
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
            frame_id: format!("{}_link0", names.arm_id),
            joints: [0.0; 7],
            joints_ns: -1,
            tcp: Isometry3::identity(),
            tcp_ns: -1,
            width: 0.0,
            width_ns: -1,
            target: Isometry3::identity(),
            last_command_ns: i64::MIN / 2,
            path_length: 0.0,
            period_ns: 20_000_000,
            timeout: Duration::from_secs(5),
            error: None,
            poll,
            events: Events::with_capacity(8),
        })
    }

    /// Robot time (ns): the stamp up to which every state stream has arrived.
    pub fn now_ns(&self) -> i64 {
        self.joints_ns.min(self.tcp_ns).min(self.width_ns)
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
                self.joints = q;
                self.joints_ns = m.header.stamp.to_nanos();
            }
        }
        while let Ok(Some((m, _))) = self.current_pose.take() {
            let p = &m.pose.position;
            let o = &m.pose.orientation;
            let tcp = Isometry3::from_parts(
                Translation3::new(p.x, p.y, p.z),
                unit(Quaternion::new(o.w, o.x, o.y, o.z)),
            );
            if self.tcp_ns >= 0 {
                self.path_length += (tcp.translation.vector - self.tcp.translation.vector).norm();
            }
            self.tcp = tcp;
            self.tcp_ns = m.header.stamp.to_nanos();
        }
        while let Ok(Some((m, _))) = self.gripper_states.take() {
            self.width = m.position.iter().take(2).sum();
            self.width_ns = m.header.stamp.to_nanos();
        }
    }

    /// Waits until every state stream has reached `t_ns`.
    pub fn wait_for_state(&mut self, t_ns: i64) -> Result<(), RobotError> {
        let start = Instant::now();
        loop {
            self.drain();
            if self.now_ns() >= t_ns {
                return Ok(());
            }
            if start.elapsed() > self.timeout {
                return Err(RobotError::Link(format!(
                    "no robot state up to t = {:.3} s for {:?} (latest joint state {:.3} s, pose {:.3} s, gripper {:.3} s)",
                    t_ns as f64 * 1e-9,
                    self.timeout,
                    self.joints_ns as f64 * 1e-9,
                    self.tcp_ns as f64 * 1e-9,
                    self.width_ns as f64 * 1e-9
                )));
            }
            // A wake-up can be missed between a drain and the wait: never sleep long on one.
            let _ = self
                .poll
                .poll(&mut self.events, Some(Duration::from_millis(2)));
        }
    }

    fn publish_target(&mut self) {
        let now = self.now_ns();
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
        self.last_command_ns = now;
    }

    /// Sends a gripper goal and waits for the hand to accept it, so that it takes effect at the
    /// robot time it was sent.
    fn gripper_goal<
        G: ros2_client::Message + Clone + 'static,
        R: ros2_client::Message + Clone + 'static,
        F: ros2_client::Message + 'static,
    >(
        client: &ActionClient<G, R, F>,
        goal: G,
        what: &str,
        timeout: Duration,
    ) -> Option<String> {
        let Ok((req, _)) = client.send_goal(goal) else {
            return Some(format!("{what} goal could not be sent"));
        };
        let start = Instant::now();
        while start.elapsed() < timeout {
            match client.receive_goal_response(req) {
                Ok(Some(r)) if r.accepted => return None,
                Ok(Some(_)) => return Some(format!("{what} goal rejected by the gripper")),
                Ok(None) => std::thread::sleep(Duration::from_micros(20)),
                Err(e) => return Some(format!("{what} goal: {e:?}")),
            }
        }
        Some(format!("no answer to the {what} goal within {timeout:?}"))
    }

    /// Distance the TCP travelled since the last [`FrankaRobot::hold`] (m).
    pub fn path_length(&self) -> f64 {
        self.path_length
    }

    /// Holds the arm where it is now and starts counting its path afresh: for a new episode,
    /// a stop, or a robot whose clock started again.
    pub fn hold(&mut self) {
        self.drain();
        self.target = self.tcp;
        self.path_length = 0.0;
        self.last_command_ns = i64::MIN / 2;
        if self.now_ns() >= 0 {
            self.publish_target();
        }
    }

    /// The latest state is current once every stream has a stamp.
    pub fn connect(&mut self, timeout: Duration) -> Result<(), RobotError> {
        let saved = self.timeout;
        self.timeout = timeout;
        let r = self.wait_for_state(0);
        self.timeout = saved;
        self.target = self.tcp;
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
        self.target = target;
        self.publish_target();
    }

    fn gripper_move(&mut self, width: f64, speed: f64) {
        let goal = MoveGoal { width, speed };
        self.error =
            self.error
                .take()
                .or(Self::gripper_goal(&self.moves, goal, "move", self.timeout));
    }

    fn gripper_grasp(&mut self, width: f64, speed: f64, force: f64) {
        let goal = GraspGoal {
            width,
            epsilon: EPSILON,
            speed,
            force,
        };
        self.error =
            self.error
                .take()
                .or(Self::gripper_goal(&self.grasp, goal, "grasp", self.timeout));
    }

    fn advance(&mut self, duration: f64) -> Result<(), RobotError> {
        if let Some(e) = self.error.take() {
            return Err(RobotError::Link(e));
        }
        let deadline = self.now_ns() + (duration * 1e9).round() as i64;
        loop {
            let now = self.now_ns();
            if now >= deadline {
                return Ok(());
            }
            if now >= self.last_command_ns + self.period_ns {
                self.publish_target();
            }
            self.wait_for_state(now + 1)?;
        }
    }

    fn time(&self) -> f64 {
        self.now_ns() as f64 * 1e-9
    }
}
