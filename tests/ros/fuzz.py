"""A seeded fuzzer over DDS for the node set that `reskill launch` starts: random and malformed
messages, service requests, parameters, goals and cancels on every input of every node (NaN,
infinities, huge and negative numbers, empty and very long strings, unknown names, wrong frames,
out-of-order, duplicate and future stamps, goal storms, cancels of unknown goals), after a
phase of current poses off the joint states while a task starts and is cancelled.

`Fuzzer.run` sends them, bounded in count and time, and returns what came of them; `Storm.problems`
lists every broken promise: an input left unanswered, a refusal without a reason, an equilibrium
pose of the executor outside its workspace box or faster than its speed limit, the arm leaving
the Panda's reach. Those two are judged from a bag that `reskill record` writes of the sim's TCP
and the equilibrium poses during the storm: the lockstep sim sends thousands of samples a second,
more than an rclpy callback takes, and a reader that falls behind loses them for good (a silent
reader stops holding a reliable writer). `tests/ros/test_fuzz.py` runs it at a small size and
then checks that every node still runs and a normal goal succeeds; `benches/fuzz.py` runs it at a
large one."""

import bisect
import math
import os
import random
import signal
import struct
import subprocess
import time
import uuid
from collections import Counter

import rclpy
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.action import ActionClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from action_msgs.srv import CancelGoal
from builtin_interfaces.msg import Time
from franka_msgs.action import Grasp, Homing, Move
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from rcl_interfaces.msg import Log, Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from reskill_msgs.action import ExecuteTask, TrainRecoveries
from reskill_msgs.msg import Belief, FailureMode, ModelInfo, SkillEvent, SymbolicState, WorldState
from reskill_msgs.srv import ClassifyFailure, LoadModel, ResetEpisode
from sensor_msgs.msg import JointState

from conftest import BIN, recording, start

RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
NODES = ["reskill_sim", "reskill_state_estimator", "reskill_precondition_monitor",
         "reskill_failure_classifier", "reskill_skill_executor", "reskill_recovery_trainer"]
EQUILIBRIUM = "/cartesian_impedance_example_controller/equilibrium_pose"
CURRENT_POSE = "/franka_robot_state_broadcaster/current_pose"
JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
STRATEGIES = ["learned", "learned+heuristics", "retry", "recover-to-prev", "recover-to-start",
              "learned-to-prev", "learned-to-start", "no-recovery", "open-loop"]
# The Panda's reach from its shoulder (nodes/src/sim/mod.rs), which the TCP never leaves.
SHOULDER_Z, REACH = 0.333, 0.9
# The oldest sample of the sim's TCP that still tells where the arm was at a target's instant
# (s): two of its steps at 100 Hz.
TCP_KNOWN = 0.02
NASTY = [math.nan, math.inf, -math.inf, 1e308, -1e308, -1.0, 0.0, 5e-324, 1e9, -1e9]
TEXTS = ["", " ", "x" * 70000, "ünïcødé ✓", "../../../etc/passwd", "/nonexistent/model.json",
         "learned", "lever2", "panda_link0", "\t\n", "relative/name", "/reskill/model"]


class Storm:
    """What one storm sent and what came of it."""

    def __init__(self):
        self.sent = Counter()       # inputs per kind
        self.refused = Counter()    # refusals (with their reason) per kind
        self.accepted = Counter()   # goals and parameters taken
        self.problems = []          # broken promises, each a sentence
        self.disagreeing = 0        # current poses sent off the joint states during a task
        self.commands = 0           # the executor's equilibrium poses recorded
        self.tcps = 0               # the sim's current poses recorded
        self.largest_step = 0.0     # m between two of them
        self.elapsed = 0.0

    def problem(self, what):
        if len(self.problems) < 50:
            self.problems.append(what)

    def summary(self):
        return {"inputs": sum(self.sent.values()), "by kind": dict(sorted(self.sent.items())),
                "refused": dict(sorted(self.refused.items())),
                "accepted": dict(sorted(self.accepted.items())),
                "disagreeing current poses": self.disagreeing,
                "executor commands": self.commands,
                "sim TCPs recorded": self.tcps,
                "largest executor step (m)": round(self.largest_step, 4),
                "seconds": round(self.elapsed, 1), "problems": self.problems}


def number(rng, sane=(-2.0, 2.0)):
    return rng.choice(NASTY) if rng.random() < 0.6 else rng.uniform(*sane)


def text(rng):
    return rng.choice(TEXTS) if rng.random() < 0.8 else "".join(
        rng.choice("abc/_-.:0 ") for _ in range(rng.randrange(1, 40)))


def brief(msg):
    """A message's fields, long strings cut, for a problem's sentence."""
    return {k: (v[:40] + f"...({len(v)})" if isinstance(v, str) and len(v) > 40 else v)
            for k, v in ((k, getattr(msg, k)) for k in msg.get_fields_and_field_types())
            if isinstance(v, (str, int, float, bool))}


def stamp(rng, now_s):
    """A stamp near the robot's time, or a stale, future, duplicate or malformed one."""
    s = rng.choice([now_s, now_s - 10.0, now_s + 1e5, 0.0, now_s - 1e-3, 2.0 ** 31 - 1])
    sec = max(-2 ** 31, min(2 ** 31 - 1, int(math.floor(s))))
    nanosec = rng.choice([int((s - math.floor(s)) * 1e9) % 1000000000, 0, 999999999, 2 ** 32 - 1])
    return Time(sec=sec, nanosec=nanosec)


class Fuzzer:
    """An rclpy node's publishers, clients and watches on the node set's inputs."""

    def __init__(self, node, seed):
        self.node = node
        self.rng = random.Random(seed)
        self.disagreeing_rng = random.Random(f"{seed} disagreeing")  # leaves the storm's draws be
        self.storm = Storm()
        self.now_s = 0.0          # the robot's time, from the state streams
        self.tcp = [0.4, 0.0, 0.4]
        self.joints = [0.0] * 7
        self.own_stamps = set()   # (sec, nanosec) of every stamp this fuzzer sent
        self.own_poses = set()    # `pose_key` of its equilibrium and current poses
        self.executor_poses = []  # (stamp s, [x, y, z]) of everyone else's, from the bag
        self.tcps = []            # (stamp s, [x, y, z]) of the sim's current poses, from the bag
        self.rosout = []
        self.pending = []         # (kind, future, check)
        self.goals = []           # (kind, goal response future, the goal in brief)
        self.results = []         # (kind, goal handle, result future) of the accepted goals
        self.saved = {}           # node -> [Parameter] as they were before the storm
        n = node
        self.pub = {
            EQUILIBRIUM: n.create_publisher(PoseStamped, EQUILIBRIUM, RELIABLE),
            "/franka/joint_states": n.create_publisher(JointState, "/franka/joint_states",
                                                       RELIABLE),
            "/franka_gripper/joint_states": n.create_publisher(
                JointState, "/franka_gripper/joint_states", RELIABLE),
            CURRENT_POSE: n.create_publisher(PoseStamped, CURRENT_POSE, RELIABLE),
            "/reskill/perception/handle_pose": n.create_publisher(
                PoseWithCovarianceStamped, "/reskill/perception/handle_pose", RELIABLE),
            "/reskill/skill_events": n.create_publisher(SkillEvent, "/reskill/skill_events",
                                                        RELIABLE),
            "/reskill/belief": n.create_publisher(Belief, "/reskill/belief", RELIABLE),
            "/reskill/symbolic_state": n.create_publisher(SymbolicState,
                                                          "/reskill/symbolic_state", RELIABLE),
            "/reskill/failure_mode": n.create_publisher(FailureMode, "/reskill/failure_mode",
                                                        RELIABLE),
            "/reskill/sim/world_state": n.create_publisher(WorldState, "/reskill/sim/world_state",
                                                           RELIABLE),
        }
        # Latched, as the nodes take announcements; destroyed after the storm, so that the last
        # junk one does not outlive it.
        self.model_pub = n.create_publisher(ModelInfo, "/reskill/model", LATCHED)
        self.reset = n.create_client(ResetEpisode, "/reskill/sim/reset")
        self.classify = n.create_client(ClassifyFailure, "/reskill/classify_failure")
        self.load = n.create_client(LoadModel, "/reskill/load_model")
        self.params = {x: n.create_client(SetParameters, f"/{x}/set_parameters") for x in NODES}
        deep = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        qos = dict(goal_service_qos_profile=deep, result_service_qos_profile=deep,
                   cancel_service_qos_profile=deep)
        self.actions = {
            "execute_task": ActionClient(n, ExecuteTask, "/reskill/execute_task", **qos),
            "train_recoveries": ActionClient(n, TrainRecoveries, "/reskill/train_recoveries",
                                             **qos),
            "gripper move": ActionClient(n, Move, "/franka_gripper/move", **qos),
            "gripper grasp": ActionClient(n, Grasp, "/franka_gripper/grasp", **qos),
            "gripper homing": ActionClient(n, Homing, "/franka_gripper/homing", **qos),
        }
        self.cancels = {k: n.create_client(CancelGoal, f"{a._action_name}/_action/cancel_goal")
                        for k, a in self.actions.items()}
        n.create_subscription(JointState, "/franka/joint_states", self.on_joints, RELIABLE)
        n.create_subscription(PoseStamped, CURRENT_POSE, self.on_tcp, RELIABLE)
        n.create_subscription(Log, "/rosout", self.rosout.append,
                              QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    # --- watches ------------------------------------------------------------------------------

    def on_joints(self, m):
        own = (m.header.stamp.sec, m.header.stamp.nanosec) in self.own_stamps
        if not own and list(m.name[:7]) == JOINTS and len(m.position) >= 7:
            self.joints = list(m.position[:7])
            self.now_s = max(self.now_s, m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)

    def on_tcp(self, m):
        """Where the arm is, near enough for the junk "TCP held" (this callback may lag)."""
        if (m.header.stamp.sec, m.header.stamp.nanosec) not in self.own_stamps:
            p = m.pose.position
            self.tcp = [p.x, p.y, p.z]

    def record(self, bag):
        """Starts `reskill record` of the sim's TCP and the equilibrium poses into `bag`, and
        waits until it subscribes to both."""
        topics = [CURRENT_POSE, EQUILIBRIUM]
        recorder = start([str(BIN / "reskill"), "record", "--out", str(bag), "--topics",
                          ",".join(topics)], os.environ["ROS_DOMAIN_ID"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 30
        while not recording(self.node, topics):
            assert recorder.poll() is None, recorder.stderr.read()
            assert time.monotonic() < deadline, "reskill record did not subscribe in 30 s"
            rclpy.spin_once(self.node, timeout_sec=0.05)
        return recorder

    def read_record(self, bag):
        """Takes the sim's TCPs and everyone else's equilibrium poses from the recorded bag."""
        with open(bag, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, _, m in reader.iter_decoded_messages(topics=[CURRENT_POSE,
                                                                         EQUILIBRIUM]):
                t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                p = m.pose.position
                if self.pose_key(m) in self.own_poses:
                    continue
                if channel.topic == EQUILIBRIUM:
                    self.executor_poses.append((t, [p.x, p.y, p.z]))
                else:
                    self.tcps.append((t, [p.x, p.y, p.z]))
                    if math.dist([p.x, p.y, p.z], [0.0, 0.0, SHOULDER_Z]) > REACH or p.z < 0.0:
                        self.storm.problem("the TCP left the Panda's reach: "
                                           f"[{p.x:.3f}, {p.y:.3f}, {p.z:.3f}]")

    @staticmethod
    def pose_key(m):
        """What tells a PoseStamped apart in the bag, as bytes (NaN is not equal to itself): not
        its stamp, which the recorder's stamp type writes normalised (nanosec < 10^9)."""
        p, o = m.pose.position, m.pose.orientation
        return m.header.frame_id, struct.pack("7d", p.x, p.y, p.z, o.x, o.y, o.z, o.w)

    # --- inputs -------------------------------------------------------------------------------

    def header(self, frame=None):
        h = PoseStamped().header
        h.stamp = stamp(self.rng, self.now_s)
        self.own_stamps.add((h.stamp.sec, h.stamp.nanosec))
        h.frame_id = frame if frame is not None else self.rng.choice(
            ["panda_link0", "panda_link0", "", "world", "panda_hand", text(self.rng)])
        return h

    def pose(self, msg):
        """Fills `msg.pose` (a Pose) with a malformed or a harmless one (the TCP held)."""
        p, o, r = msg.pose.position, msg.pose.orientation, self.rng
        kind = r.randrange(6)
        p.x, p.y, p.z = self.tcp
        o.x, o.y, o.z, o.w = 1.0, 0.0, 0.0, 0.0
        if kind == 0:
            p.x, p.y, p.z = (number(r) for _ in range(3))
        elif kind == 1:
            o.x, o.y, o.z, o.w = (number(r, (-1, 1)) for _ in range(4))
        elif kind == 2:
            o.x, o.y, o.z, o.w = 2.0, 0.0, 0.0, 0.0  # a doubled quaternion
        elif kind == 3:
            p.x, p.y, p.z = r.uniform(-2, 2), r.uniform(-2, 2), r.uniform(-1, 2)  # afar
        elif kind == 4:
            p.z += r.choice([0.3, -0.3, 1.0])  # a jump
        # kind 5: the TCP held, with whatever stamp and frame the header got.

    def send_topic(self):
        r = self.rng
        topic = r.choice(list(self.pub))
        pub = self.pub[topic]
        if topic in (EQUILIBRIUM, CURRENT_POSE):
            m = PoseStamped(header=self.header())
            self.pose(m)
            self.own_poses.add(self.pose_key(m))
        elif topic.endswith("joint_states"):
            m = JointState(header=self.header(""))
            arm = topic == "/franka/joint_states"
            names = (JOINTS if arm else ["panda_finger_joint1", "panda_finger_joint2"])[:]
            if r.random() < 0.3:
                names = r.choice([names[::-1], names[:3], names + names, [text(r)] * 3, []])
            m.name = names
            base = self.joints if arm else [0.02, 0.02]
            k = r.choice([len(names), len(names), 0, 1, 20])
            m.position = [base[i % len(base)] if r.random() < 0.5 else number(r)
                          for i in range(k)]
            m.velocity = [number(r) for _ in range(r.choice([0, k, 3]))]
        elif topic == "/reskill/perception/handle_pose":
            m = PoseWithCovarianceStamped(header=self.header())
            self.pose(m.pose)
            m.pose.covariance = [number(r, (0, 1e-3)) for _ in range(36)]
        elif topic == "/reskill/skill_events":
            m = SkillEvent(header=self.header(""), kind=r.choice(["task", "nominal", "recovery",
                                                                  text(r)]),
                           skill=r.choice(["ReachAndGraspHandle", "RotateHandle", "PullHandle",
                                           text(r)]),
                           start=r.random() < 0.5, failure_mode=r.choice([-1, 0, 99, -2 ** 31]),
                           target=r.choice([-1, 0, 3, 2 ** 31 - 1]), outcome=text(r))
        elif topic == "/reskill/belief":
            m = Belief(header=self.header(""))
            m.names = [r.choice(["q1", "tcp_x", "hinge_angle", text(r)]) for _ in range(18)]
            m.state = [number(r) for _ in range(18)]
            m.variance = [number(r, (0, 1e-3)) for _ in range(18)]
            m.handle_covariance = [number(r, (0, 1e-3)) for _ in range(9)]
            m.observations = r.choice([0, 1, 2 ** 32 - 1])
            m.actions = r.choice([0, 3, 2 ** 32 - 1])
        elif topic == "/reskill/symbolic_state":
            n = r.choice([0, 1, 4, 50])
            m = SymbolicState(header=self.header(""),
                              names=[text(r) for _ in range(r.choice([n, 4]))],
                              probability=[number(r, (0, 1)) for _ in range(r.choice([n, 3]))],
                              holds=[r.random() < 0.5 for _ in range(r.choice([n, 2]))],
                              applicable_skill=r.choice([-1, 0, 2, 3, 99, -2 ** 31]),
                              goal=r.random() < 0.5, failure=r.random() < 0.5,
                              state=[number(r) for _ in range(18)],
                              model_sha256=r.choice(["", "0" * 64, text(r)]))
        elif topic == "/reskill/failure_mode":
            m = FailureMode(header=self.header(""), mode=r.choice([-1, 0, 5, 1000, -2 ** 31]),
                            posterior=[number(r, (0, 1)) for _ in range(r.choice([0, 3, 8, 100]))],
                            state=[number(r) for _ in range(18)],
                            model_sha256=r.choice(["", "0" * 64, text(r)]))
        else:  # the sim's world state: the judge's, but a node must not trip on it either
            m = WorldState(header=self.header(""), names=[text(r) for _ in range(18)],
                           state=[number(r) for _ in range(18)], seed=r.choice([0, 2 ** 64 - 1]),
                           episode=r.choice([0, 7]), handle=text(r), door_open=r.random() < 0.5)
        pub.publish(m)
        self.storm.sent[f"message {topic}"] += 1

    def send_model(self):
        r = self.rng
        m = ModelInfo(path=r.choice(["/nonexistent/model.json", "", "relative.json", text(r),
                                     "/dev/null", "/proc/self/status"]),
                      sha256=r.choice(["", "0" * 64, text(r)]), profile=text(r),
                      vof=number(r), failure_modes=r.choice([0, 7, 2 ** 32 - 1]),
                      loaded=r.random() < 0.7)
        self.model_pub.publish(m)
        self.storm.sent["message /reskill/model"] += 1

    def call(self, kind, client, request, check):
        self.pending.append((kind, client.call_async(request), check))
        self.storm.sent[kind] += 1

    def send_request(self):
        r = self.rng
        which = r.randrange(4)
        if which == 0:  # every reset sent is malformed: a valid one would move the arm at once
            req = ResetEpisode.Request(seed=r.choice([0, 2 ** 64 - 1]), episode=r.randrange(99))
            bad = r.randrange(3)
            req.handle = text(r) if bad == 0 else r.choice(["", "lever"])
            req.sigma = r.choice([math.nan, math.inf, 0.6, 1e308]) if bad else number(r)
            if bad == 0 and req.handle in ("", "lever", "lever2"):
                req.handle = "doorknob"
            self.call("service /reskill/sim/reset", self.reset, req,
                      lambda a: None if not a.success and a.message else
                      f"reset {req.handle[:40]!r} sigma {req.sigma}: "
                      f"success {a.success}, message {a.message[:80]!r}")
        elif which == 1:
            req = ClassifyFailure.Request(state=[number(r) for _ in range(18)])
            finite = all(math.isfinite(x) for x in req.state)
            self.call("service /reskill/classify_failure", self.classify, req,
                      lambda a: None if a.success or a.message else
                      f"classify_failure refused without a reason (finite state: {finite})")
        elif which == 2:
            req = LoadModel.Request(path=r.choice(["/nonexistent/model.json", "", "relative.json",
                                                   text(r), "/dev/null", "/proc/self/status",
                                                   "/"]))
            self.call("service /reskill/load_model", self.load, req,
                      lambda a: None if not a.success and a.message else
                      f"load_model {req.path[:40]!r}: success {a.success}, "
                      f"message {a.message[:80]!r}")
        else:
            self.send_parameters()

    def send_parameters(self):
        r = self.rng
        node = r.choice(NODES)
        known = self.saved.get(node, [])
        params = []
        for _ in range(r.choice([1, 1, 3, 30])):
            name = r.choice([p.name for p in known] + [text(r), "use_sim_time"]) if known else \
                text(r)
            v = ParameterValue()
            t = r.choice([ParameterType.PARAMETER_BOOL, ParameterType.PARAMETER_INTEGER,
                          ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_STRING,
                          ParameterType.PARAMETER_DOUBLE_ARRAY, ParameterType.PARAMETER_NOT_SET])
            v.type = t
            if t == ParameterType.PARAMETER_BOOL:
                v.bool_value = r.random() < 0.5
            elif t == ParameterType.PARAMETER_INTEGER:
                v.integer_value = r.choice([0, -1, 2 ** 63 - 1, -2 ** 63, 3])
            elif t == ParameterType.PARAMETER_DOUBLE:
                v.double_value = number(r, (-5, 5))
            elif t == ParameterType.PARAMETER_STRING:
                v.string_value = text(r)
            elif t == ParameterType.PARAMETER_DOUBLE_ARRAY:
                v.double_array_value = [number(r) for _ in range(r.choice([0, 2, 3, 4]))]
            params.append(Parameter(name=name, value=v))

        def check(a):
            if len(a.results) != len(params):
                return f"set_parameters on {node}: {len(a.results)} results for {len(params)}"
            for p, res in zip(params, a.results):
                if res.successful:
                    self.storm.accepted[f"parameter {node}"] += 1
                elif not res.reason:
                    return f"set_parameters on {node} refused {p.name[:30]!r} without a reason"
            return None
        self.call(f"parameters {node}", self.params[node],
                  SetParameters.Request(parameters=params), check)

    def send_goal(self):
        r = self.rng
        kind = r.choice(list(self.actions))
        if kind == "execute_task":
            # The arm is never reset by a storm's goal (that moves it at once): the goal runs
            # from where the arm is, on whatever the fuzzer publishes meanwhile.
            goal = ExecuteTask.Goal(strategy=r.choice(STRATEGIES + [text(r)]),
                                    max_skills=r.choice([0, 1, 2 ** 32 - 1]), reset=False,
                                    seed=r.choice([0, 2 ** 64 - 1]), episode=r.randrange(9),
                                    handle=r.choice(["", text(r)]), sigma=number(r),
                                    bag=r.choice(["", "", text(r), "/nonexistent/dir/x.mcap"]))
        elif kind == "train_recoveries":
            # Every profile is one that cannot be read, so no storm's goal trains for minutes.
            goal = TrainRecoveries.Goal(profile=r.choice(["/nonexistent.yaml", text(r) + ".yaml",
                                                          "/dev/null", "/proc/self/status"]),
                                        allocator=r.choice(["", "metareskill", text(r)]),
                                        budget=r.choice([0, 1, 2 ** 32 - 1]),
                                        seed=r.choice([-1, 0, 2 ** 63 - 1]),
                                        resume=r.random() < 0.3, out=text(r))
        elif kind == "gripper move":
            goal = Move.Goal(width=number(r, (0, 0.08)), speed=number(r, (0, 0.2)))
        elif kind == "gripper grasp":
            goal = Grasp.Goal(width=number(r, (0, 0.08)), speed=number(r, (0, 0.2)),
                              force=number(r, (0, 70)))
            goal.epsilon.inner, goal.epsilon.outer = number(r, (0, 0.01)), number(r, (0, 0.01))
        else:
            goal = Homing.Goal()
        for _ in range(r.choice([1, 1, 1, 8])):
            self.send(kind, goal)

    def send(self, kind, goal):
        sent = self.actions[kind].send_goal_async(goal)
        # As a client does: ask for the result once the goal is accepted.
        sent.add_done_callback(lambda f, kind=kind: f.result().accepted and self.results.append(
            (kind, f.result(), f.result().get_result_async())))
        self.goals.append((kind, sent, brief(goal)))
        self.storm.sent[f"goal {kind}"] += 1

    def send_disagreeing_poses(self, seconds):
        """Current poses stamped as the arm's own, in its frame, well formed, but up to a metre
        from where the joint states put the TCP, while a task (open loop, from where the arm
        is) starts, runs and is cancelled: the executor holds the arm where it believes the TCP
        is at each, so it must not take them for its TCP."""
        end = time.monotonic() + seconds
        goal = cancelled = None
        while time.monotonic() < end:
            left = end - time.monotonic()
            if goal is None and left < 0.75 * seconds:
                goal = self.actions["execute_task"].send_goal_async(
                    ExecuteTask.Goal(strategy="open-loop", reset=False))
            elif goal is not None and goal.done() and not cancelled and left < 0.25 * seconds:
                cancelled = goal.result().cancel_goal_async()
            m = PoseStamped()
            m.header.frame_id = "panda_link0"
            # Up to half a second on from the stream as this node last saw it: ahead of the
            # arm's own samples, as a stream's next one is (the lockstep sim runs on meanwhile).
            t = round((self.now_s + self.disagreeing_rng.uniform(0.3, 0.95)) * 1e9)
            m.header.stamp = Time(sec=t // 1000000000, nanosec=t % 1000000000)
            self.own_stamps.add((m.header.stamp.sec, m.header.stamp.nanosec))
            p = m.pose.position
            p.x, p.y, p.z = (c + self.disagreeing_rng.choice([-0.3, 0.3, 1.0]) for c in self.tcp)
            m.pose.orientation.x = 1.0
            self.own_poses.add(self.pose_key(m))
            self.pub[CURRENT_POSE].publish(m)
            self.storm.disagreeing += 1
            self.spin(0.005)
        if goal is None or not goal.done() or not goal.result().accepted or cancelled is None:
            self.storm.problem("the open-loop task under disagreeing poses was not accepted")
            return
        result = goal.result().get_result_async()
        end = time.monotonic() + 30
        while not result.done() and time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.01)

    def send_cancel(self):
        kind = self.rng.choice(list(self.cancels))
        req = CancelGoal.Request()
        req.goal_info.goal_id.uuid = list(uuid.UUID(int=self.rng.getrandbits(128)).bytes)
        req.goal_info.stamp = stamp(self.rng, self.now_s)
        self.call(f"cancel of an unknown {kind} goal", self.cancels[kind], req,
                  lambda a: None if a.return_code == CancelGoal.Response.ERROR_UNKNOWN_GOAL_ID
                  else f"a cancel of an unknown {kind} goal answered {a.return_code}")

    # --- the storm ----------------------------------------------------------------------------

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.001)

    def save_parameters(self):
        """Each node's parameters as they are, to put back after the storm."""
        for x in NODES:
            lister = self.node.create_client(ListParameters, f"/{x}/list_parameters")
            getter = self.node.create_client(GetParameters, f"/{x}/get_parameters")
            names = self.answer(lister, ListParameters.Request()).result.names
            values = self.answer(getter, GetParameters.Request(names=names)).values
            self.saved[x] = [Parameter(name=n, value=v) for n, v in zip(names, values)]

    def restore_parameters(self):
        for x, params in self.saved.items():
            a = self.answer(self.params[x], SetParameters.Request(parameters=params))
            for p, res in zip(params, a.results):
                if not res.successful and "read only" not in res.reason \
                        and "at start" not in res.reason:
                    self.storm.problem(f"{x} refused its own {p.name} back: {res.reason}")

    def answer(self, client, request, timeout=20.0):
        assert client.wait_for_service(timeout_sec=timeout), f"{client.srv_name} not served"
        f = client.call_async(request)
        end = time.monotonic() + timeout
        while not f.done() and time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.01)
        assert f.done(), f"no answer from {client.srv_name} in {timeout} s"
        return f.result()

    def run(self, count, seconds, bag, rate=200.0):
        """Sends `count` inputs at about `rate` a second, within `seconds`; then waits for every
        answer and result, cancels what still runs, puts the parameters back and checks, with
        the commands and the TCP recorded meanwhile into `bag`."""
        began = time.monotonic()
        for a in self.actions.values():
            assert a.wait_for_server(timeout_sec=20), f"{a._action_name} not served"
        recorder = self.record(bag)
        try:
            self.save_parameters()
            self.spin(0.5)
            self.send_disagreeing_poses(2.0)
            senders = [(self.send_topic, 10), (self.send_model, 1), (self.send_request, 4),
                       (self.send_goal, 2), (self.send_cancel, 1)]
            weights = [w for _, w in senders]
            for i in range(count):
                if time.monotonic() - began > seconds:
                    break
                self.rng.choices(senders, weights)[0][0]()
                self.spin(1.0 / rate)
            self.settle(began + seconds + 60)
            self.node.destroy_publisher(self.model_pub)
            self.restore_parameters()
        finally:
            recorder.send_signal(signal.SIGINT)
            _, err = recorder.communicate(timeout=30)
        assert recorder.returncode == 0, err
        self.read_record(bag)
        self.check_commands()
        self.storm.elapsed = time.monotonic() - began
        return self.storm

    def settle(self, deadline):
        """Every request answered and every goal ended (those still running are cancelled)."""
        def settled():
            return all(f.done() for _, f, _ in self.pending) and \
                all(g.done() for _, g, _ in self.goals)
        while not settled() and time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=0.01)
        for kind, f, check in self.pending:
            if not f.done():
                self.storm.problem(f"{kind}: no answer")
                continue
            why = check(f.result())
            if why:
                self.storm.problem(why)
            elif not kind.startswith("parameters"):
                self.storm.refused[kind] += 1
        for kind, g, what in self.goals:
            if not g.done():
                self.storm.problem(f"goal {kind}: no response to {what}")
            elif g.result().accepted:
                self.storm.accepted[f"goal {kind}"] += 1
            else:
                self.storm.refused[f"goal {kind}"] += 1
        for kind, h, _ in self.results:
            h.cancel_goal_async()
        results = [(kind, r) for kind, _, r in self.results]
        end = time.monotonic() + 60
        while not all(r.done() for _, r in results) and time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.01)
        for kind, r in results:
            if not r.done():
                self.storm.problem(f"goal {kind}: no result 60 s after its cancel")
                continue
            res = r.result()
            reason = getattr(res.result, "message", getattr(res.result, "error", None))
            if res.status != 4 and reason == "" and kind not in ("gripper homing",):
                self.storm.problem(f"goal {kind} ended with status {res.status} and no reason")
        # A rejected goal's reason is on /rosout: the goal response has no field for it.
        for kind, node, said in [("execute_task", "reskill_skill_executor", "task goal refused"),
                                 ("train_recoveries", "reskill_recovery_trainer",
                                  "training goal refused"),
                                 ("gripper move", "reskill_sim", "gripper goal refused"),
                                 ("gripper grasp", "reskill_sim", "gripper goal refused")]:
            if self.storm.refused[f"goal {kind}"] and not any(
                    m.name == node and m.level >= 30 and m.msg.startswith(said)
                    for m in self.rosout):
                self.storm.problem(f"{node} rejected {kind} goals and logged no reason")

    def check_commands(self):
        """The executor's equilibrium poses: inside its workspace box, within its speed limit."""
        ex = {p.name: p.value for p in self.saved["reskill_skill_executor"]}
        lo, hi = ex["workspace_min"].double_array_value, ex["workspace_max"].double_array_value
        speed = ex["max_speed"].double_value
        self.storm.commands = len(self.executor_poses)
        self.storm.tcps = len(self.tcps)
        for t, p in self.executor_poses:
            if not all(lo[k] - 1e-6 <= p[k] <= hi[k] + 1e-6 for k in range(3)):
                self.storm.problem(f"the executor commanded {p} outside its box {lo}..{hi}")
        # A held target is sent again every period: a step is measured from the last target
        # that differed, over the robot time since it was set.
        # The TCP at a target's instant: the sim's latest pose stamped by then (by stamp, not by
        # arrival: one topic's samples may come after another's), if it is that recent.
        self.tcps.sort()
        stamps = [t for t, _ in self.tcps]

        def tcp_at(t):
            k = bisect.bisect_right(stamps, t) - 1
            return self.tcps[k][1] if k >= 0 and t - stamps[k] <= TCP_KNOWN else None

        t0, p0 = self.executor_poses[0] if self.executor_poses else (0.0, None)
        for t1, p1 in self.executor_poses[1:]:
            if p1 == p0:
                continue
            # The executor's own rule (nodes/src/franka.rs, Limits::refusal) with the TCP as the
            # sim measured it, not as junk on its stream said: a target no farther from the last
            # one or from the arm than max_speed allows over the robot time since the last one,
            # at least a 50 Hz period and at most 0.1 s (MAX_COMMAND_DT_NS). The executor takes
            # a current pose that agrees with the joint states within 1 cm (POSE_AGREEMENT):
            # one the fuzzer sent as the TCP held may be that far off.
            step = math.dist(p0, p1)
            reach = speed * min(max(t1 - t0, 0.02), 0.1) + 0.012
            if step > reach:
                tcp = tcp_at(t1)
                if tcp is None:
                    self.storm.problem(f"no TCP of the sim recorded by {t1:.3f} s, where the "
                                       f"executor's target moved {step:.3f} m")
                    t0, p0 = t1, p1
                    continue
                step = min(step, math.dist(tcp, p1))
            self.storm.largest_step = max(self.storm.largest_step, step)
            if step > reach:
                self.storm.problem(f"the executor's target jumped {step:.3f} m in "
                                   f"{t1 - t0:.4f} s (max_speed {speed} m/s)")
            t0, p0 = t1, p1
