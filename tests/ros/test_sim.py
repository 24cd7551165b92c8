"""reskill_sim from a real ROS 2 peer (rclpy, Jazzy, Fast DDS): the names, types, streams,
services, actions and parameters a franka_ros2 user would use, and how bad input is refused."""

import copy
import json
import math
import subprocess
import tempfile
import time

import pytest
import rclpy
from rclpy.action import ActionClient, get_action_names_and_types
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from builtin_interfaces.msg import Time
from franka_msgs.action import Grasp, Homing, Move
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from rcl_interfaces.msg import Log, Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from reskill_msgs.msg import WorldState
from reskill_msgs.srv import ResetEpisode
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

import yaml

from conftest import OTHER_DOMAIN, ROOT, Sim, python, wait_for

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope="module")
def sim(ros_domain):
    s = Sim(ros_domain, "--params", str(ROOT / "config" / "sim.yaml"))
    yield s
    assert s.stop() == 0, "reskill_sim did not stop cleanly on SIGTERM"


class Inbox:
    """The messages of one topic."""

    def __init__(self, node, ty, name, qos=RELIABLE):
        self.msgs = []
        self.sub = node.create_subscription(ty, name, self.msgs.append, qos)


def call(node, client, request, timeout=20.0):
    assert client.wait_for_service(timeout_sec=timeout), f"{client.srv_name} not served"
    future = client.call_async(request)
    wait_for(future.done, timeout, f"answer from {client.srv_name}", spin=node)
    return future.result()


def stamp_s(t):
    return t.sec + t.nanosec * 1e-9


def test_graph_has_the_node_and_every_name_with_its_type(rcl, sim):
    wait_for(lambda: "reskill_sim" in rcl.get_node_names(), what="node reskill_sim", spin=rcl)
    expected_topics = {
        "/franka/joint_states": "sensor_msgs/msg/JointState",
        "/franka_robot_state_broadcaster/current_pose": "geometry_msgs/msg/PoseStamped",
        "/franka_gripper/joint_states": "sensor_msgs/msg/JointState",
        "/cartesian_impedance_example_controller/equilibrium_pose": "geometry_msgs/msg/PoseStamped",
        "/clock": "rosgraph_msgs/msg/Clock",
        "/robot_description": "std_msgs/msg/String",
        "/reskill/perception/handle_pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
        "/reskill/sim/world_state": "reskill_msgs/msg/WorldState",
        "/joint_states": "sensor_msgs/msg/JointState",
        "/tf": "tf2_msgs/msg/TFMessage",
        "/tf_static": "tf2_msgs/msg/TFMessage",
    }

    def topics():
        pubs = dict(rcl.get_publisher_names_and_types_by_node("reskill_sim", "/"))
        subs = dict(rcl.get_subscriber_names_and_types_by_node("reskill_sim", "/"))
        both = {**pubs, **subs}
        return all(expected_topics[t] in both.get(t, []) for t in expected_topics) and both

    found = wait_for(topics, what="the sim's topics", spin=rcl)
    assert "/cartesian_impedance_example_controller/equilibrium_pose" in dict(
        rcl.get_subscriber_names_and_types_by_node("reskill_sim", "/")), found
    # The graph fills in endpoint by endpoint: wait for every service named, not the first.
    expected_services = ["/reskill/sim/reset", "/franka_gripper/stop", "/reskill_sim/get_parameters"]

    def services_found():
        found = dict(rcl.get_service_names_and_types_by_node("reskill_sim", "/"))
        return all(s in found for s in expected_services) and found

    services = wait_for(services_found, what="services", spin=rcl)
    assert services["/reskill/sim/reset"] == ["reskill_msgs/srv/ResetEpisode"]
    assert services["/franka_gripper/stop"] == ["std_srvs/srv/Trigger"]
    assert "rcl_interfaces/srv/GetParameters" in services["/reskill_sim/get_parameters"]
    actions = dict(wait_for(lambda: len(get_action_names_and_types(rcl)) >= 3 and
                            get_action_names_and_types(rcl), what="actions", spin=rcl))
    assert actions["/franka_gripper/grasp"] == ["franka_msgs/action/Grasp"]
    assert actions["/franka_gripper/move"] == ["franka_msgs/action/Move"]
    assert actions["/franka_gripper/homing"] == ["franka_msgs/action/Homing"]


def test_joint_states_come_in_sim_time_at_the_physics_rate(rcl, sim):
    joints = Inbox(rcl, JointState, "/franka/joint_states")
    clock = Inbox(rcl, Clock, "/clock")
    wait_for(lambda: len(joints.msgs) > 150 and clock.msgs, what="joint states", spin=rcl)
    names = joints.msgs[-1].name
    assert names == [f"panda_joint{i}" for i in range(1, 8)]
    stamps = [stamp_s(m.header.stamp) for m in joints.msgs[-100:]]
    steps = [b - a for a, b in zip(stamps, stamps[1:])]
    # 100 Hz physics, 10 ms apart in sim time, none lost.
    assert all(abs(s - 0.01) < 1e-6 for s in steps), steps
    assert abs(stamp_s(clock.msgs[-1].clock) - stamps[-1]) < 0.5
    # The clock at its default rate: every step.
    ticks = [stamp_s(m.clock) for m in clock.msgs[-50:]]
    assert len(ticks) > 20 and all(abs(b - a - 0.01) < 1e-6 for a, b in zip(ticks, ticks[1:]))
    rcl.destroy_subscription(joints.sub)
    rcl.destroy_subscription(clock.sub)


def test_robot_description_is_latched_and_parses_in_urdfdom(rcl, sim):
    desc = Inbox(rcl, String, "/robot_description", LATCHED)
    wait_for(lambda: desc.msgs, what="/robot_description", spin=rcl)
    urdf = desc.msgs[0].data
    assert "panda_link0" in urdf and "panda_hand_tcp" in urdf
    with tempfile.NamedTemporaryFile("w", suffix=".urdf") as f:
        f.write(urdf)
        f.flush()
        out = subprocess.run(["check_urdf", f.name], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Successfully Parsed XML" in out.stdout


def test_reset_gives_the_episode_and_refuses_an_unknown_handle(rcl, sim):
    reset = rcl.create_client(ResetEpisode, "/reskill/sim/reset")
    a = call(rcl, reset, ResetEpisode.Request(seed=3, episode=7, handle="", sigma=0.02))
    assert a.success, a.message
    assert list(a.state.names)[:2] == ["q1", "q2"] and len(a.state.state) == 18
    assert (a.state.seed, a.state.episode, a.state.handle) == (3, 7, "lever1")
    assert not a.state.door_open
    b = call(rcl, reset, ResetEpisode.Request(seed=3, episode=7, handle="lever1", sigma=0.02))
    handle = slice(11, 14)
    assert list(b.state.state)[handle] == list(a.state.state)[handle]
    c = call(rcl, reset, ResetEpisode.Request(seed=3, episode=8, handle="", sigma=0.02))
    assert list(c.state.state)[handle] != list(a.state.state)[handle]
    bad = call(rcl, reset, ResetEpisode.Request(seed=1, episode=0, handle="doorknob", sigma=0.02))
    assert not bad.success and "unknown handle `doorknob`" in bad.message, bad.message
    nan = call(rcl, reset, ResetEpisode.Request(seed=1, episode=0, handle="", sigma=math.nan))
    assert not nan.success and "sigma" in nan.message
    rcl.destroy_client(reset)


def run_goal(rcl, client, goal, timeout=20.0):
    assert client.wait_for_server(timeout_sec=timeout), "gripper action not served"
    feedback = []
    sent = client.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback))
    wait_for(sent.done, timeout, "goal response", spin=rcl)
    handle = sent.result()
    if not handle.accepted:
        return None, feedback
    result = handle.get_result_async()
    wait_for(result.done, timeout, "goal result", spin=rcl)
    return result.result().result, feedback


def test_gripper_actions_give_feedback_and_results(rcl, sim):
    move = ActionClient(rcl, Move, "/franka_gripper/move")
    result, feedback = run_goal(rcl, move, Move.Goal(width=0.03, speed=0.1))
    assert result.success, result.error
    assert feedback and all(0.0 <= f.current_width <= 0.081 for f in feedback)
    assert abs(feedback[-1].current_width - 0.03) < 0.003
    homing = ActionClient(rcl, Homing, "/franka_gripper/homing")
    result, feedback = run_goal(rcl, homing, Homing.Goal())
    assert result.success and abs(feedback[-1].current_width - 0.08) < 0.003
    grasp = ActionClient(rcl, Grasp, "/franka_gripper/grasp")
    goal = Grasp.Goal(width=0.0, speed=0.1, force=30.0)
    goal.epsilon.inner, goal.epsilon.outer = 0.005, 0.005
    result, feedback = run_goal(rcl, grasp, goal)
    # Nothing between the fingers: they close to zero width, within the epsilon of 0.
    assert result.success, result.error
    # Out of the hand's range: rejected, the reason on rosout.
    log = Inbox(rcl, Log, "/rosout")
    rejected, _ = run_goal(rcl, grasp, Grasp.Goal(width=0.02, speed=0.1, force=500.0))
    assert rejected is None
    wait_for(lambda: any("gripper goal refused: force" in m.msg for m in log.msgs),
             what="the refusal on /rosout", spin=rcl)
    rejected, _ = run_goal(rcl, move, Move.Goal(width=0.2, speed=0.1))
    assert rejected is None
    stop = rcl.create_client(Trigger, "/franka_gripper/stop")
    assert call(rcl, stop, Trigger.Request()).success
    for c in (move, homing, grasp):
        c.destroy()


def test_gripper_goals_out_of_range_are_refused_and_a_new_goal_preempts(rcl, sim):
    move = ActionClient(rcl, Move, "/franka_gripper/move")
    grasp = ActionClient(rcl, Grasp, "/franka_gripper/grasp")
    # Transient local: the refusals logged before this subscription matched come too.
    log = Inbox(rcl, Log, "/rosout", QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                                               durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def grasp_goal(inner=0.005, outer=0.005, speed=0.1):
        g = Grasp.Goal(width=0.02, speed=speed, force=30.0)
        g.epsilon.inner, g.epsilon.outer = inner, outer
        return g
    bad = [(move, Move.Goal(width=0.03, speed=0.5), "speed (m/s) 0.5"),
           (move, Move.Goal(width=0.03, speed=0.0), "speed (m/s) 0"),
           (move, Move.Goal(width=0.03, speed=math.nan), "speed (m/s) NaN"),
           (grasp, grasp_goal(inner=-0.01), "epsilon.inner (m) -0.01"),
           (grasp, grasp_goal(outer=math.inf), "epsilon.outer (m) inf"),
           (grasp, grasp_goal(speed=-1.0), "speed (m/s) -1")]
    for client, goal, reason in bad:
        rejected, _ = run_goal(rcl, client, goal)
        assert rejected is None, reason
        wait_for(lambda: any(f"gripper goal refused: {reason} out of range" in m.msg
                             for m in log.msgs),
                 what=f"the refusal of {reason} on /rosout", spin=rcl)
    # From open, a slow close, then a new goal while it runs: the first ends aborted, saying why.
    opened, _ = run_goal(rcl, move, Move.Goal(width=0.08, speed=0.1))
    assert opened.success, opened.error
    feedback = []
    sent = move.send_goal_async(Move.Goal(width=0.0, speed=0.005),
                                feedback_callback=lambda f: feedback.append(f))
    wait_for(sent.done, 20, "the slow goal's response", spin=rcl)
    slow = sent.result()
    assert slow.accepted
    wait_for(lambda: feedback, 20, "the slow goal's feedback", spin=rcl)
    result, _ = run_goal(rcl, move, Move.Goal(width=0.08, speed=0.1))
    assert result.success, result.error
    ended = slow.get_result_async()
    wait_for(ended.done, 20, "the slow goal's result", spin=rcl)
    assert ended.result().status == 6  # ABORTED
    assert not ended.result().result.success
    assert "preempted by a new gripper goal" in ended.result().result.error
    for c in (move, grasp):
        c.destroy()


def latest_pose(rcl, inbox):
    n = len(inbox.msgs)
    wait_for(lambda: len(inbox.msgs) > n, what="current pose", spin=rcl)
    return inbox.msgs[-1].pose


def test_the_tcp_settles_on_a_published_equilibrium_pose(rcl, sim):
    pose = Inbox(rcl, PoseStamped, "/franka_robot_state_broadcaster/current_pose")
    log = Inbox(rcl, Log, "/rosout", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                               durability=DurabilityPolicy.TRANSIENT_LOCAL))
    pub = rcl.create_publisher(PoseStamped, "/cartesian_impedance_example_controller/equilibrium_pose", RELIABLE)
    wait_for(lambda: pub.get_subscription_count() > 0, what="the sim's subscription", spin=rcl)
    start = latest_pose(rcl, pose)
    target = PoseStamped()
    target.header.frame_id = "panda_link0"
    target.pose = copy.deepcopy(start)
    target.pose.position.x += 0.04
    target.pose.position.z -= 0.03
    pub.publish(target)

    def settled():
        p = pose.msgs[-1].pose.position
        err = math.dist((p.x, p.y, p.z), (target.pose.position.x, target.pose.position.y,
                                          target.pose.position.z))
        return err < 0.005
    wait_for(settled, timeout=10, what="the TCP within 5 mm of the target", spin=rcl)
    # NaN, outside the workspace, a jump across it: refused on rosout (stamped in sim time,
    # since the node is told to use it); the controller keeps the last good target and the arm
    # stays on it.
    setp = rcl.create_client(SetParameters, "/reskill_sim/set_parameters")
    on = Parameter(name="use_sim_time", value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                             bool_value=True))
    assert call(rcl, setp, SetParameters.Request(parameters=[on])).results[0].successful
    desired = Inbox(rcl, PoseStamped, "/franka_robot_state_broadcaster/last_desired_pose")
    here = latest_pose(rcl, pose)
    doubled = copy.deepcopy(here.orientation)
    doubled.x, doubled.y, doubled.z, doubled.w = (2 * v for v in (doubled.x, doubled.y,
                                                                  doubled.z, doubled.w))
    for bad, orientation in [((math.nan, 0.0, 0.5), here.orientation),
                             ((3.0, 0.0, 0.5), here.orientation),
                             ((here.position.x, 0.5, here.position.z), here.orientation),
                             ((here.position.x, here.position.y, here.position.z), doubled)]:
        m = PoseStamped()
        m.header.frame_id = "panda_link0"
        m.pose.position.x, m.pose.position.y, m.pose.position.z = bad
        m.pose.orientation = orientation
        pub.publish(m)
    wait_for(lambda: sum("equilibrium pose refused" in m.msg for m in log.msgs) >= 4,
             what="four refusals on /rosout", spin=rcl)
    refusals = [m for m in log.msgs if "equilibrium pose refused" in m.msg]
    reasons = " ".join(m.msg for m in refusals)
    assert "not finite" in reasons and "workspace" in reasons and "in steps of" in reasons
    assert "not a unit quaternion (norm 2.0000)" in reasons, reasons
    # Sim time started at 0 with this node; wall time is decades of seconds past that.
    assert all(stamp_s(m.stamp) < 1e6 for m in refusals)
    n = len(desired.msgs)
    wait_for(lambda: len(desired.msgs) > n + 20, what="desired poses", spin=rcl)
    d = desired.msgs[-1].pose.position
    assert (d.x, d.y, d.z) == (target.pose.position.x, target.pose.position.y,
                               target.pose.position.z)
    assert settled()
    rcl.destroy_publisher(pub)


def test_parameters_get_set_and_refuse(rcl, sim):
    get = rcl.create_client(GetParameters, "/reskill_sim/get_parameters")
    got = call(rcl, get, GetParameters.Request(names=["real_time_factor", "arm_id"]))
    assert got.values[0].double_value == 1.0
    assert got.values[1].string_value == "panda"
    names = call(rcl, rcl.create_client(ListParameters, "/reskill_sim/list_parameters"),
                 ListParameters.Request()).result.names
    assert "equilibrium_pose_topic" in names and "use_sim_time" in names
    setp = rcl.create_client(SetParameters, "/reskill_sim/set_parameters")

    def param(name, **value):
        return Parameter(name=name, value=ParameterValue(**value))

    r = call(rcl, setp, SetParameters.Request(parameters=[
        param("real_time_factor", type=ParameterType.PARAMETER_DOUBLE, double_value=2.0),
        param("real_time_factor", type=ParameterType.PARAMETER_DOUBLE, double_value=-1.0),
        param("arm_id", type=ParameterType.PARAMETER_STRING, string_value="fr3"),
    ]))
    assert r.results[0].successful
    assert not r.results[1].successful and ">= 0" in r.results[1].reason
    assert not r.results[2].successful and "restart" in r.results[2].reason
    got = call(rcl, get, GetParameters.Request(names=["real_time_factor"]))
    assert got.values[0].double_value == 2.0
    call(rcl, setp, SetParameters.Request(parameters=[
        param("real_time_factor", type=ParameterType.PARAMETER_DOUBLE, double_value=1.0)]))


def test_world_state_and_perception_decode(rcl, sim):
    truth = Inbox(rcl, WorldState, "/reskill/sim/world_state")
    seen = Inbox(rcl, PoseWithCovarianceStamped, "/reskill/perception/handle_pose")
    wait_for(lambda: truth.msgs and seen.msgs, what="world state and perception", spin=rcl)
    w = truth.msgs[-1]
    assert list(w.names) == ["q1", "q2", "q3", "q4", "q5", "q6", "q7", "gripper", "tcp_x",
                             "tcp_y", "tcp_z", "handle_x", "handle_y", "handle_z", "handle_angle",
                             "hinge_angle", "door_yaw", "tcp_roll"]
    assert all(math.isfinite(x) for x in w.state)
    assert 0.5 < w.state[11] < 0.75 and 0.7 < w.state[13] < 0.9
    h = seen.msgs[-1]
    assert h.header.frame_id == "panda_link0"
    assert abs(h.pose.covariance[0] - 0.02 ** 2) < 1e-12
    assert math.dist((h.pose.pose.position.x, h.pose.pose.position.y, h.pose.pose.position.z),
                     tuple(w.state[11:14])) < 0.15


def rotate(q, v):
    """The vector v rotated by the unit quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    tx, ty, tz = 2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])
    return (v[0] + w * tx + y * tz - z * ty, v[1] + w * ty + z * tx - x * tz,
            v[2] + w * tz + x * ty - y * tx)


def multiply(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def compose(edges, base, tip):
    """The pose (position, quaternion) of `tip` in `base` through the TF edges {child: msg}."""
    position, rotation = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    frame = tip
    while frame != base:
        assert frame in edges, f"no transform to {frame} on the way to {base}"
        t = edges[frame].transform
        q = (t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)
        moved = rotate(q, position)
        position = (moved[0] + t.translation.x, moved[1] + t.translation.y,
                    moved[2] + t.translation.z)
        rotation = multiply(q, rotation)
        frame = edges[frame].header.frame_id
    return position, rotation


def key(stamp):
    return (stamp.sec, stamp.nanosec)


def test_the_tf_tree_gives_the_current_pose_the_merged_joint_states_and_the_door(rcl, sim):
    """As a Panda's bring-up gives them: /tf_static and /tf composed along the URDF equal the
    current pose at 100 instants while the arm moves, /joint_states merges the arm's and the
    fingers' joints at 30 Hz of their stamps, and the door's frames carry the handle."""
    tf = Inbox(rcl, TFMessage, "/tf")
    static = Inbox(rcl, TFMessage, "/tf_static", LATCHED)
    pose = Inbox(rcl, PoseStamped, "/franka_robot_state_broadcaster/current_pose",
                 QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE))
    truth = Inbox(rcl, WorldState, "/reskill/sim/world_state",
                  QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE))
    merged = Inbox(rcl, JointState, "/joint_states")
    pub = rcl.create_publisher(PoseStamped,
                               "/cartesian_impedance_example_controller/equilibrium_pose", RELIABLE)
    wait_for(lambda: pub.get_subscription_count() > 0 and static.msgs,
             what="the sim's subscription and /tf_static", spin=rcl)
    start = latest_pose(rcl, pose)
    t0 = time.monotonic()
    while time.monotonic() < t0 + 5.0:  # a 3 cm circle in 2.5 s, twice
        phase = 2 * math.pi * (time.monotonic() - t0) / 2.5
        target = PoseStamped()
        target.header.frame_id = "panda_link0"
        target.pose = copy.deepcopy(start)
        target.pose.position.y += 0.03 * math.sin(phase)
        target.pose.position.z += 0.03 * (math.cos(phase) - 1)
        pub.publish(target)
        rclpy.spin_once(rcl, timeout_sec=0.02)
    rcl.destroy_publisher(pub)

    fixed = {t.child_frame_id: t for m in static.msgs for t in m.transforms}
    assert {c: t.header.frame_id for c, t in fixed.items()} == {
        "panda_link8": "panda_link7", "panda_hand": "panda_link8",
        "panda_hand_tcp": "panda_hand"}
    poses = {key(m.header.stamp): m.pose for m in pose.msgs}
    arm = [m for m in tf.msgs if any(t.child_frame_id == "panda_link1" for t in m.transforms)]
    matched = [m for m in arm if key(m.transforms[0].header.stamp) in poses]
    assert len(matched) >= 100, f"{len(matched)} /tf instants with a current pose"
    tcp_path = []
    for m in matched[-100:]:
        edges = dict(fixed, **{t.child_frame_id: t for t in m.transforms})
        position, rotation = compose(edges, "panda_link0", "panda_hand_tcp")
        p = poses[key(m.transforms[0].header.stamp)]
        assert math.dist(position, (p.position.x, p.position.y, p.position.z)) < 0.001
        o = p.orientation
        dot = abs(sum(a * b for a, b in zip(rotation, (o.x, o.y, o.z, o.w))))
        assert 2 * math.acos(min(1.0, dot)) < 0.01
        tcp_path.append(position)
    spread = max(math.dist(a, b) for a in tcp_path for b in tcp_path)
    assert spread > 0.02, f"the arm moved {spread * 1000:.1f} mm over the sampled instants"

    names = [f"panda_joint{i}" for i in range(1, 8)] + ["panda_finger_joint1",
                                                          "panda_finger_joint2"]
    assert merged.msgs and all(list(m.name) == names and len(m.position) == 9
                               for m in merged.msgs)
    span = stamp_s(merged.msgs[-1].header.stamp) - stamp_s(merged.msgs[0].header.stamp)
    rate = (len(merged.msgs) - 1) / span
    assert len(merged.msgs) > 100 and 29.0 < rate < 31.0, f"{len(merged.msgs)} at {rate:.1f} Hz"

    lever = next(h for h in yaml.safe_load((ROOT / "config" / "scene.yaml").read_text())["handles"]
                 if h["name"] == "lever1")
    grasp = (-lever["grasp_offset"], 0.0, -lever["standoff"])
    states = {key(w.header.stamp): w.state for w in truth.msgs}
    doors = [m for m in tf.msgs if key(m.transforms[-1].header.stamp) in states]
    assert doors, "door frames at the instants of the ground truth"
    for m in doors[-20:]:
        edges = {t.child_frame_id: t for t in m.transforms}
        assert {c: edges[c].header.frame_id for c in ("door", "door_panel", "door_handle")} == {
            "door": "panda_link0", "door_panel": "door", "door_handle": "door_panel"}
        position, rotation = compose(edges, "panda_link0", "door_handle")
        moved = rotate(rotation, grasp)
        handle = tuple(a + b for a, b in zip(position, moved))
        assert math.dist(handle, states[key(m.transforms[-1].header.stamp)][11:14]) < 0.001


def test_the_door_markers_are_its_solids_in_its_frames(rcl, sim):
    """Latched for a viewer that joins late: the panel's box in `door_panel` with the scene's
    width, height and thickness, hinged where the scene says, and the lever's grip in
    `door_handle` with the handle's length, thickness and depth at its standoff."""
    markers = Inbox(rcl, MarkerArray, "/reskill/markers/door", LATCHED)
    wait_for(lambda: markers.msgs, what="the door's markers", spin=rcl)
    by_frame = {}
    for m in markers.msgs[-1].markers:
        assert (m.ns, m.action, m.frame_locked) == ("door", Marker.ADD, True)
        by_frame.setdefault(m.header.frame_id, []).append(m)
    assert set(by_frame) == {"door_panel", "door_handle"}, set(by_frame)
    scene = yaml.safe_load((ROOT / "config" / "scene.yaml").read_text())
    door = scene["door"]
    (panel,) = [m for m in by_frame["door_panel"] if m.type == Marker.CUBE]
    assert (panel.scale.x, panel.scale.y, panel.scale.z) == pytest.approx(
        (door["width"], door["height"], door["thickness"]), abs=1e-6)
    # The panel's hinge edge at hub_from_hinge from the handle axis, its bottom hub_height below.
    p = panel.pose.position
    assert p.x - door["width"] / 2 == pytest.approx(-door["hub_from_hinge"], abs=1e-6)
    assert p.y - door["height"] / 2 == pytest.approx(-door["hub_height"], abs=1e-6)
    lever = next(h for h in scene["handles"] if h["name"] == "lever1")
    grips = [m for m in by_frame["door_handle"] if m.type == Marker.CUBE]
    assert len(grips) == 1 and len(by_frame["door_handle"]) == 2, by_frame["door_handle"]
    g = grips[0]
    assert (g.scale.x, g.scale.y, g.scale.z) == pytest.approx(
        (lever["length"], lever["thickness"], lever["depth"]), abs=1e-6)
    assert g.pose.position.z == pytest.approx(-lever["standoff"], abs=1e-6)


SWITCHED_OFF = """
import json, time, rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage
rclpy.init()
n = rclpy.create_node("frames_peer")
children = set()
n.create_subscription(TFMessage, "/tf", lambda m: children.update(
    t.child_frame_id for t in m.transforms), 100)
end = time.monotonic() + 20
while time.monotonic() < end and "door_handle" not in children:
    rclpy.spin_once(n, timeout_sec=0.05)
end = time.monotonic() + 1
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.05)
topics = dict(n.get_topic_names_and_types())
print(json.dumps({"children": sorted(children), "topics": sorted(topics)}), flush=True)
"""


def seen_with(ros_domain, peer_script, *overrides, timeout=40):
    """What an rclpy peer running `peer_script` printed (JSON) of a sim with `overrides` of its
    parameters, on a domain of its own."""
    domain = ros_domain + OTHER_DOMAIN
    args = [a for o in overrides for a in ("-p", o)]
    s = Sim(domain, "--params", str(ROOT / "config" / "sim.yaml"), "--ros-args", *args)
    try:
        p = python(peer_script, domain)
        out, err = p.communicate(timeout=timeout)
        assert p.returncode == 0, err
        return json.loads(out)
    finally:
        assert s.stop() == 0


LOCKSTEP = ("real_time_factor:=0.0", "lockstep_period:=0.02")


def test_the_bring_up_publishers_switch_off_and_leave_the_door(ros_domain):
    """With robot_state_publisher:=false (where franka_bringup's own run) the sim publishes
    neither /joint_states nor the arm's frames, and still the door's."""
    seen = seen_with(ros_domain, SWITCHED_OFF, "robot_state_publisher:=false")
    assert seen["children"] == ["door", "door_handle", "door_panel"], seen
    assert "/joint_states" not in seen["topics"] and "/tf_static" not in seen["topics"]
    assert "/franka/joint_states" in seen["topics"], seen


CLOCK_PEER = """
import json, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
rclpy.init()
n = rclpy.create_node("clock_peer")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
seen = {"clock": [], "joints": []}
s = lambda t: t.sec + 1e-9 * t.nanosec
n.create_subscription(Clock, "/clock", lambda m: seen["clock"].append(s(m.clock)), qos)
n.create_subscription(JointState, "/franka/joint_states",
                      lambda m: seen["joints"].append(s(m.header.stamp)), qos)
end = time.monotonic() + 20
while time.monotonic() < end and len(seen["clock"]) < 12:
    rclpy.spin_once(n, timeout_sec=0.05)
print(json.dumps(seen), flush=True)
"""


def test_the_clock_goes_at_its_rate_and_the_state_at_every_step(ros_domain):
    """clock_rate:=10: /clock 100 ms apart in sim time, the joint states still at every 10 ms
    step."""
    seen = seen_with(ros_domain, CLOCK_PEER, "clock_rate:=10.0")
    ticks, joints = seen["clock"][2:], seen["joints"][-100:]
    assert len(ticks) >= 8, seen["clock"]
    assert all(abs(b - a - 0.1) < 1e-6 for a, b in zip(ticks, ticks[1:])), ticks
    assert len(joints) > 50 and all(abs(b - a - 0.01) < 1e-6 for a, b in zip(joints, joints[1:]))


ARM_RATE_PEER = """
import json, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PoseStamped
from reskill_msgs.msg import WorldState
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
rclpy.init()
n = rclpy.create_node("arm_rate_peer")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
s = lambda t: t.sec + 1e-9 * t.nanosec
seen = {"clock": []}
n.create_subscription(Clock, "/clock", lambda m: seen["clock"].append(s(m.clock)), qos)
for key, ty, topic in [("joints", JointState, "/franka/joint_states"),
                       ("fingers", JointState, "/franka_gripper/joint_states"),
                       ("pose", PoseStamped, "/franka_robot_state_broadcaster/current_pose"),
                       ("truth", WorldState, "/reskill/sim/world_state")]:
    seen[key] = []
    n.create_subscription(ty, topic, lambda m, k=key: seen[k].append(s(m.header.stamp)), qos)
end = time.monotonic() + 20
while time.monotonic() < end and min(len(v) for v in seen.values()) < 60:
    rclpy.spin_once(n, timeout_sec=0.05)
print(json.dumps(seen), flush=True)
"""


def test_the_arms_state_goes_at_its_rate_and_the_clock_at_its_own(ros_domain):
    """arm_state_rate:=50 (the evaluation's): the arm's three state streams and the truth 20 ms
    apart in sim time, at the same instants, and /clock still at every 10 ms step."""
    seen = seen_with(ros_domain, ARM_RATE_PEER, "arm_state_rate:=50.0")
    instants = {}
    for key in ("joints", "fingers", "pose", "truth"):
        xs = seen[key][-40:]
        assert len(xs) == 40 and all(abs(b - a - 0.02) < 1e-6 for a, b in zip(xs, xs[1:])), \
            (key, xs)
        instants[key] = {round(x, 6) for x in xs}
    shared = set.intersection(*instants.values())
    assert len(shared) >= 30, instants
    ticks = seen["clock"][-40:]
    assert len(ticks) == 40 and all(abs(b - a - 0.01) < 1e-6 for a, b in zip(ticks, ticks[1:]))


LOCKSTEP_SLOW_ARM = """
import json, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PoseStamped
rclpy.init()
n = rclpy.create_node("slow_arm_commander")
qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
poses = []
n.create_subscription(PoseStamped, "/franka_robot_state_broadcaster/current_pose",
                      poses.append, qos)
pub = n.create_publisher(PoseStamped,
                         "/cartesian_impedance_example_controller/equilibrium_pose", qos)
while not (poses and pub.get_subscription_count() > 0):
    rclpy.spin_once(n, timeout_sec=0.05)
# As the executor does: a command stamped with each state as it arrives.
stamps, start = [], time.monotonic()
while len(stamps) < 40 and time.monotonic() < start + 30:
    m = poses[-1]
    stamps.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)
    pub.publish(m)
    seen = len(poses)
    while len(poses) == seen and time.monotonic() < start + 30:
        rclpy.spin_once(n, timeout_sec=0.005)
print(json.dumps({"stamps": stamps, "wall": time.monotonic() - start}), flush=True)
"""


def test_a_lockstep_commander_gets_the_state_it_waits_for_whatever_the_arms_rate(ros_domain):
    """In lockstep with arm_state_rate:=10, below the commander's rate: the sim stops a lockstep
    period past each command and sends that instant's state, so a commander that answers each
    state is never starved (without it, each wait would last the lockstep timeout)."""
    r = seen_with(ros_domain, LOCKSTEP_SLOW_ARM, *LOCKSTEP, "lockstep_timeout:=1.0",
                  "arm_state_rate:=10.0", timeout=60)
    steps = [b - a for a, b in zip(r["stamps"][5:], r["stamps"][6:])]
    assert len(steps) >= 30 and all(abs(d - 0.02) < 1e-6 for d in steps), r
    # 40 round trips, none of them waiting out the lockstep timeout.
    assert r["wall"] < 10, r


LOCKSTEP_PLAN = """
import json, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PoseStamped
rclpy.init()
n = rclpy.create_node("lockstep_planner")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
poses, desired = [], []
n.create_subscription(PoseStamped, "/franka_robot_state_broadcaster/current_pose",
                      poses.append, qos)
n.create_subscription(PoseStamped, "/franka_robot_state_broadcaster/last_desired_pose",
                      desired.append, qos)
pub = n.create_publisher(PoseStamped,
                         "/cartesian_impedance_example_controller/equilibrium_pose", qos)
ns = lambda t: t.sec * 10**9 + t.nanosec

def spin(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(n, timeout_sec=0.005)

while not (poses and pub.get_subscription_count() > 0):
    rclpy.spin_once(n, timeout_sec=0.05)
# A command at the sim's latest state: it stops a period on, for the next (again until it has,
# should the state have been a period old).
for _ in range(20):
    pub.publish(poses[-1])
    spin(0.3)
    start = poses[-1]
    spin(0.2)
    if poses[-1].header.stamp == start.header.stamp:
        break
t0, x0 = ns(start.header.stamp), start.pose.position.x
# Ten control periods at once, each 4 mm along x, stamped 20 ms apart from t0.
for k in range(10):
    m = PoseStamped()
    m.header.frame_id = "panda_link0"
    t = t0 + 20_000_000 * k
    m.header.stamp.sec, m.header.stamp.nanosec = t // 10**9, t % 10**9
    m.pose.position.y, m.pose.position.z = start.pose.position.y, start.pose.position.z
    m.pose.position.x = x0 + 0.004 * k
    m.pose.orientation = start.pose.orientation
    pub.publish(m)
spin(1.0)
print(json.dumps({"t0": t0, "x0": x0,
                  "desired": [(ns(m.header.stamp), m.pose.position.x) for m in desired],
                  "last": ns(poses[-1].header.stamp)}), flush=True)
"""


def test_a_lockstep_pose_stamped_ahead_applies_at_its_stamp(ros_domain):
    """A commander that sends ten control periods at once, stamped ahead: the sim steps through
    them without waiting, applies each at the step of its stamp, and stops a period past the
    last."""
    r = seen_with(ros_domain, LOCKSTEP_PLAN, *LOCKSTEP, "lockstep_timeout:=5.0", timeout=60)
    t0, period = r["t0"], 20_000_000
    assert r["last"] == t0 + 10 * period, r
    during = [(t, x) for t, x in r["desired"] if t0 < t <= t0 + 10 * period]
    assert len(during) == 20, r
    for t, x in during:
        # The target in effect over the step that ended at t: the last stamped before t.
        k = -(-(t - t0) // period) - 1
        assert abs(x - (r["x0"] + 0.004 * k)) < 1e-9, (t - t0, x, k)


def test_a_malformed_params_file_is_refused_naming_it(ros_domain, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("reskill_sim:\n  ros__parameters:\n    real_time_factor: fast\n")
    s = Sim(ros_domain + OTHER_DOMAIN, "--params", str(bad))
    code = s.proc.wait(timeout=20)
    err = s.proc.stderr.read()
    assert code == 2 and "real_time_factor" in err and "bad.yaml" in err, err
    assert "panicked" not in err


VANISHING_CLIENT = """
import rclpy, time
from rclpy.action import ActionClient
from franka_msgs.action import Move
from sensor_msgs.msg import JointState
rclpy.init()
n = rclpy.create_node("vanishing_client")
n.create_subscription(JointState, "/franka/joint_states", lambda m: None, 10)
c = ActionClient(n, Move, "/franka_gripper/move")
c.wait_for_server(timeout_sec=20)
f = c.send_goal_async(Move.Goal(width=0.0, speed=0.01))
while not f.done():
    rclpy.spin_once(n, timeout_sec=0.05)
print("accepted" if f.result().accepted else "rejected", flush=True)
time.sleep(30)
"""


def test_a_client_vanishing_mid_goal_is_survived(rcl, sim, ros_domain):
    move = ActionClient(rcl, Move, "/franka_gripper/move")
    assert move.wait_for_server(timeout_sec=20)
    result, _ = run_goal(rcl, move, Move.Goal(width=0.08, speed=0.1))
    assert result.success
    arrivals = []
    joints = rcl.create_subscription(JointState, "/franka/joint_states",
                                     lambda m: arrivals.append(time.monotonic()), RELIABLE)
    wait_for(lambda: len(arrivals) > 20, what="joint states", spin=rcl)
    client = python(VANISHING_CLIENT, ros_domain)
    assert client.stdout.readline().strip() == "accepted"
    client.kill()
    client.wait()
    # The killed process stays matched until its participant's lease runs out (20 s), its
    # reliable readers silent: the streams must flow on meanwhile.
    killed = time.monotonic()
    while time.monotonic() < killed + 6:
        rclpy.spin_once(rcl, timeout_sec=0.01)
    after = [t for t in arrivals if t > killed]
    assert after and after[-1] > killed + 5.5, "the joint states stopped after the kill"
    gap = max(b - a for a, b in zip([killed] + after, after))
    assert gap < 1.5, f"the joint states stopped for {gap:.2f} s after the kill"
    rcl.destroy_subscription(joints)
    # The gripper's goal ran on, and the next client is served.
    result, feedback = run_goal(rcl, move, Move.Goal(width=0.05, speed=0.1))
    assert result.success and abs(feedback[-1].current_width - 0.05) < 0.003
    assert sim.proc.poll() is None
    move.destroy()


@pytest.mark.parametrize("override, needle", [
    ("sigma:=.nan", "sigma"),
    ("real_time_factor:=-2.0", "real_time_factor"),
    ("clock_rate:=-10.0", "clock_rate"),
    ("arm_state_rate:=0.0", "arm_state_rate"),
    ("arm_id:=pan/da", "arm_id"),
    ("equilibrium_pose_topic:=relative/name", "absolute ROS name"),
    ("handle:=doorknob", "unknown handle `doorknob`"),
])
def test_bad_parameters_stop_the_node_with_the_reason(ros_domain, override, needle):
    s = Sim(ros_domain + OTHER_DOMAIN, "--ros-args", "-p", override)
    code = s.proc.wait(timeout=20)
    err = s.proc.stderr.read()
    assert code == 2 and needle in err, err
    assert "panicked" not in err


LOCKSTEP_COMMANDER = """
import json, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
rclpy.init()
n = rclpy.create_node("lockstep_commander")
qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
got = {}
n.create_subscription(Clock, "/clock", lambda m: got.__setitem__("clock", m.clock), qos)
n.create_subscription(PoseStamped, "/franka_robot_state_broadcaster/current_pose",
                      lambda m: got.__setitem__("pose", m.pose), qos)
pub = n.create_publisher(PoseStamped,
                         "/cartesian_impedance_example_controller/equilibrium_pose", qos)

def spin(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(n, timeout_sec=0.005)

def now():
    return got["clock"].sec + 1e-9 * got["clock"].nanosec

while not ("clock" in got and "pose" in got and pub.get_subscription_count() > 0):
    rclpy.spin_once(n, timeout_sec=0.05)

def command():
    m = PoseStamped()
    m.header.frame_id = "panda_link0"
    m.header.stamp = got["clock"]
    m.pose = got["pose"]
    pub.publish(m)
    return now()

# Lockstep: a command at the sim's time each round; then a pause shorter than the timeout.
for _ in range(50):
    stamp = command()
    spin(0.01)
last = command()
spin(0.5)
paused = now()
# Silent past the timeout: real time again.
spin(1.5)
t0, w0 = now(), time.monotonic()
spin(2.0)
print(json.dumps({"last_stamp": last, "after_pause": paused,
                  "real_rate": (now() - t0) / (time.monotonic() - w0)}), flush=True)
"""


def test_lockstep_holds_at_the_commanders_stamp_and_falls_back_to_real_time(ros_domain):
    r = seen_with(ros_domain, LOCKSTEP_COMMANDER, *LOCKSTEP, "lockstep_timeout:=1.0", timeout=60)
    # Half a second of wall time without a command: the sim stays within a period of it.
    assert 0 <= r["after_pause"] - r["last_stamp"] <= 0.02 + 0.01 + 1e-9, r
    # A second without one: it runs as the arm would, at real time.
    assert 0.8 < r["real_rate"] < 1.2, r
