"""The learning nodes from a real ROS 2 peer (rclpy): reskill_state_estimator on reskill_sim's
streams, reskill_precondition_monitor and reskill_failure_classifier with a tiny model trained
first by the CLI, a model reloaded while they run (and a corrupt one refused), the protocol
estimator's sigma halving per robot action, and nodes without a model or with bad parameters."""

import hashlib
import json
import math
import subprocess

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from rcl_interfaces.msg import Log, Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from reskill_msgs.msg import Belief, FailureMode, ModelInfo, SkillEvent, SymbolicState
from reskill_msgs.srv import ClassifyFailure
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from conftest import BIN, OTHER_DOMAIN, ROOT, Sim, start, wait_for

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
ROSOUT = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
NODES = str(ROOT / "config" / "nodes.yaml")
NAMES = ["q1", "q2", "q3", "q4", "q5", "q6", "q7", "gripper", "tcp_x", "tcp_y", "tcp_z",
         "handle_x", "handle_y", "handle_z", "handle_angle", "hinge_angle", "door_yaw", "tcp_roll"]
PRECONDITIONS = ["ReachAndGraspHandle", "RotateHandle", "PullHandle", "goal"]


class Node(Sim):
    """A node process (stopped as the sim is) whose stderr goes to a file in `log_dir`."""

    def __init__(self, domain, log_dir, exe, *args):
        self.log = log_dir / f"{exe}-{len(list(log_dir.iterdir()))}.log"
        with open(self.log, "w") as err:
            self.proc = start([str(BIN / exe), *args], domain, stdout=subprocess.DEVNULL,
                              stderr=err)

    def stderr(self):
        return self.log.read_text()


class Inbox:
    def __init__(self, node, ty, name, qos=RELIABLE):
        self.msgs = []
        self.sub = node.create_subscription(ty, name, self.msgs.append, qos)

    def after(self, rcl, n=1, what="messages", timeout=20.0):
        """The messages once `n` more have come."""
        k = len(self.msgs)
        wait_for(lambda: len(self.msgs) >= k + n, timeout, what, spin=rcl)
        return self.msgs[k:]


def call(rcl, client, request, timeout=20.0):
    assert client.wait_for_service(timeout_sec=timeout), f"{client.srv_name} not served"
    future = client.call_async(request)
    wait_for(future.done, timeout, f"answer from {client.srv_name}", spin=rcl)
    return future.result()


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("learning_nodes")


@pytest.fixture(scope="module")
def model(work):
    """A tiny model, trained once for the module by the CLI (about 20 s)."""
    out = work / "model.json"
    done = subprocess.run([str(BIN / "reskill"), "train", "--config",
                           str(ROOT / "tests" / "data" / "train-tiny.yaml"), "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def rosout(rcl):
    """Everything logged on /rosout from the module's start (subscribed before any node)."""
    return Inbox(rcl, Log, "/rosout", ROSOUT)


@pytest.fixture(scope="module")
def nodes(ros_domain, rcl, rosout, model, work):
    logs = work / "logs"
    logs.mkdir()
    procs = [Sim(ros_domain, "--params", str(ROOT / "config" / "sim.yaml"))]
    procs += [Node(ros_domain, logs, exe, "--params", NODES, "--ros-args", "-p",
                   f"model:={model}")
              for exe in ["reskill_precondition_monitor", "reskill_failure_classifier"]]
    procs.append(Node(ros_domain, logs, "reskill_state_estimator", "--params", NODES))
    yield procs
    for p in procs:
        assert p.proc.poll() is None, f"{p.proc.args[0]} died"
        p.stop()


def sha256(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def said(rosout, rcl, node, text, timeout=20.0):
    """Waits for `node` to log a message containing `text` on /rosout; returns it."""
    def found():
        return next((m for m in rosout.msgs if m.name == node and text in m.msg), None)
    return wait_for(found, timeout, f"{node} saying {text!r} on /rosout", spin=rcl)


def test_the_belief_has_the_18_named_finite_dimensions(rcl, nodes):
    beliefs = Inbox(rcl, Belief, "/reskill/belief")
    b = beliefs.after(rcl, 20, "beliefs")[-1]
    assert list(b.names) == NAMES
    assert all(math.isfinite(x) for x in b.state) and all(v >= 0 for v in b.variance)
    assert b.header.frame_id == "panda_link0" and b.observations >= 1
    # The filter's handle variance: sigma^2 / n of the sim's perception (sigma 0.02 m), and a
    # little more from the process noise.
    assert b.variance[11] == pytest.approx(0.02 ** 2 / b.observations, rel=0.1)
    assert b.variance[11] >= 0.02 ** 2 / b.observations
    assert b.handle_covariance[0] == b.variance[11]
    assert 0.5 < b.state[11] < 0.75 and 0.7 < b.state[13] < 0.9
    # At the start pose the gripper is open (the sum of both fingers).
    assert b.state[7] == pytest.approx(0.08, abs=0.002)
    rcl.destroy_subscription(beliefs.sub)


def test_the_believed_handle_is_a_frame_at_the_beliefs_handle(rcl, nodes):
    """For a viewer: /tf carries `believed_handle` in the belief's frame, at the belief's handle
    position and stamp, 30 a second of the beliefs' stamps (they come at the sim's 100)."""
    beliefs = Inbox(rcl, Belief, "/reskill/belief", QoSProfile(depth=1000,
                                                             reliability=ReliabilityPolicy.RELIABLE))
    tf = Inbox(rcl, TFMessage, "/tf")
    beliefs.after(rcl, 300, "beliefs", timeout=30)
    by_stamp = {(b.header.stamp.sec, b.header.stamp.nanosec): b for b in beliefs.msgs}
    believed = [t for m in tf.msgs for t in m.transforms if t.child_frame_id == "believed_handle"]
    matched = [(t, by_stamp[(t.header.stamp.sec, t.header.stamp.nanosec)]) for t in believed
               if (t.header.stamp.sec, t.header.stamp.nanosec) in by_stamp]
    assert len(matched) >= 50, f"{len(matched)} believed handle frames at a belief's stamp"
    for t, b in matched:
        assert t.header.frame_id == "panda_link0"
        v = t.transform.translation
        assert (v.x, v.y, v.z) == tuple(b.state[11:14])
    stamps = [t.header.stamp.sec + t.header.stamp.nanosec * 1e-9 for t, _ in matched]
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert 27.0 < rate < 33.0, f"believed handle frames at {rate:.1f} a second of sim time"
    rcl.destroy_subscription(beliefs.sub)
    rcl.destroy_subscription(tf.sub)


def test_the_belief_and_the_preconditions_are_drawn(rcl, nodes):
    """The belief's marker is its handle's 2-sigma ellipsoid: at the belief's handle, with the
    covariance's eigenvectors as axes and 4 standard deviations across each; the monitor's are
    each precondition's probability as published in the symbolic state of the same stamp."""
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    beliefs = Inbox(rcl, Belief, "/reskill/belief", reliable)
    states = Inbox(rcl, SymbolicState, "/reskill/symbolic_state", reliable)
    drawn = Inbox(rcl, MarkerArray, "/reskill/markers/belief")
    judged = Inbox(rcl, MarkerArray, "/reskill/markers/preconditions")
    beliefs.after(rcl, 300, "beliefs", timeout=30)
    by_stamp = {key(b.header.stamp): b for b in beliefs.msgs}
    pairs = [(m.markers[0], by_stamp[key(m.markers[0].header.stamp)]) for m in drawn.msgs
             if key(m.markers[0].header.stamp) in by_stamp]
    assert len(pairs) >= 20, f"{len(pairs)} belief markers at a belief's stamp"
    for e, b in pairs:
        assert (e.type, e.header.frame_id) == (Marker.SPHERE, "panda_link0")
        p = e.pose.position
        assert (p.x, p.y, p.z) == pytest.approx(tuple(b.state[11:14]), abs=1e-9)
        cov = np.array(b.handle_covariance).reshape(3, 3)
        q = e.pose.orientation
        axes = rotation(q.x, q.y, q.z, q.w)
        widths = np.array([e.scale.x, e.scale.y, e.scale.z])
        # The covariance in the marker's axes is diagonal with (width / 4)^2 on it.
        inside = axes.T @ cov @ axes
        # (A width is at least 1 mm, so that a certain belief still shows.)
        expected = np.where(widths > 1e-3, widths / 4, 0.0)
        assert np.allclose(np.diag(inside), expected ** 2, rtol=1e-6, atol=1e-7), (inside, widths)
        assert np.allclose(inside - np.diag(np.diag(inside)), 0, atol=1e-10)
    states_at = {key(s.header.stamp): s for s in states.msgs}
    texts = [(m, states_at[key(m.markers[0].header.stamp)]) for m in judged.msgs
             if key(m.markers[0].header.stamp) in states_at]
    assert texts, "precondition markers at a symbolic state's stamp"
    for m, s in texts:
        lines = [t.text for t in m.markers[:len(s.names)]]
        assert lines == [f"{n}: {p:.2f}" for n, p in zip(s.names, s.probability)]
    for inbox in (beliefs, states, drawn, judged):
        rcl.destroy_subscription(inbox.sub)


def key(stamp):
    return stamp.sec, stamp.nanosec


def rotation(x, y, z, w):
    """The rotation matrix of a unit quaternion."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_the_symbolic_state_has_the_models_preconditions(rcl, nodes):
    states = Inbox(rcl, SymbolicState, "/reskill/symbolic_state")
    s = states.after(rcl, 10, "symbolic states")[-1]
    assert list(s.names) == PRECONDITIONS
    assert len(s.probability) == len(s.holds) == 4
    assert all(0.0 <= p <= 1.0 for p in s.probability)
    assert list(s.holds) == [p >= 0.5 for p in s.probability]
    # At the sim's start pose the first skill can start; no failure.
    assert s.holds[0] and s.applicable_skill == 0 and not s.failure, s
    assert len(s.model_sha256) == 64
    rcl.destroy_subscription(states.sub)


def test_parameters_are_read_at_start(rcl, nodes):
    setp = rcl.create_client(SetParameters, "/reskill_state_estimator/set_parameters")
    rate = Parameter(name="rate", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                      double_value=5.0))
    r = call(rcl, setp, SetParameters.Request(parameters=[rate])).results[0]
    assert not r.successful and "restart the node" in r.reason, r.reason
    rcl.destroy_client(setp)


def latest_belief(rcl):
    beliefs = Inbox(rcl, Belief, "/reskill/belief")
    b = beliefs.after(rcl, 1, "a belief")[-1]
    rcl.destroy_subscription(beliefs.sub)
    return b


def missed_grasp(belief):
    """The belief's state with the gripper closed on nothing 4 cm above the handle (as the
    missed grasps that training discovers)."""
    s = list(belief.state)
    s[7] = 0.0
    s[8:11] = [s[11] + 0.01, s[12] - 0.02, s[13] + 0.04]
    return s


def test_classify_failure_answers_and_refuses_nan(rcl, nodes, model):
    classify = rcl.create_client(ClassifyFailure, "/reskill/classify_failure")
    b = latest_belief(rcl)
    # A failure the model's training discovered: no precondition of that model holds there.
    discovered = json.loads(model.read_text())["state"]["discovery"]["failures"][0]["state"]
    a = call(rcl, classify, ClassifyFailure.Request(state=discovered))
    assert a.success, a.message
    assert a.is_failure and 0 <= a.mode < len(a.posterior)
    assert sum(a.posterior) == pytest.approx(1.0) and a.posterior[a.mode] == max(a.posterior)
    ok = call(rcl, classify, ClassifyFailure.Request(state=list(b.state)))
    assert ok.success and not ok.is_failure
    bad = list(b.state)
    bad[3] = math.nan
    r = call(rcl, classify, ClassifyFailure.Request(state=bad))
    assert not r.success and r.mode == -1
    assert "q4" in r.message and "finite" in r.message, r.message
    rcl.destroy_client(classify)


def test_a_failure_state_gets_its_mode_published(rcl, nodes):
    modes = Inbox(rcl, FailureMode, "/reskill/failure_mode")
    pub = rcl.create_publisher(SymbolicState, "/reskill/symbolic_state", RELIABLE)
    b = latest_belief(rcl)
    judged = SymbolicState(header=b.header, names=PRECONDITIONS, probability=[0.0] * 4,
                           holds=[False] * 4, applicable_skill=-1, failure=True,
                           state=missed_grasp(b))
    wait_for(lambda: pub.get_subscription_count() >= 1, what="the classifier's subscription",
             spin=rcl)
    pub.publish(judged)
    m = wait_for(lambda: next((m for m in modes.msgs if list(m.state) == list(judged.state)),
                              None), what="the failure mode of the published state", spin=rcl)
    assert sum(m.posterior) == pytest.approx(1.0) and m.posterior[m.mode] == max(m.posterior)
    assert m.header.stamp == b.header.stamp and len(m.model_sha256) == 64
    rcl.destroy_publisher(pub)
    rcl.destroy_subscription(modes.sub)


def test_models_are_reloaded_while_running_and_a_corrupt_one_is_refused(rcl, rosout, nodes,
                                                                        model, work):
    classify = rcl.create_client(ClassifyFailure, "/reskill/classify_failure")
    announce = rcl.create_publisher(ModelInfo, "/reskill/model", LATCHED)
    states = Inbox(rcl, SymbolicState, "/reskill/symbolic_state")
    state = missed_grasp(latest_belief(rcl))

    def judged_by(sha):
        """The classifier's answer on `state` and a symbolic state, both from the model `sha`."""
        wait_for(lambda: any(m.model_sha256 == sha for m in states.msgs), 20,
                 f"a symbolic state from model {sha[:12]}", spin=rcl)
        a = call(rcl, classify, ClassifyFailure.Request(state=state))
        assert a.success, a.message
        return a, next(m for m in states.msgs if m.model_sha256 == sha)

    first = sha256(model)
    before, _ = judged_by(first)
    # Another model (the tiny profile at another seed: other preconditions, other failure modes),
    # announced with its hash: both nodes judge by it from then on.
    other = work / "model-seed-2.json"
    done = subprocess.run([str(BIN / "reskill"), "train", "--config",
                           str(ROOT / "tests" / "data" / "train-tiny.yaml"), "--seed", "2",
                           "--out", str(other)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    second = sha256(other)
    assert second != first
    announce.publish(ModelInfo(path=str(other), sha256=second, profile="tiny", loaded=True))
    for node in ["reskill_precondition_monitor", "reskill_failure_classifier"]:
        said(rosout, rcl, node, f"model loaded: {other}")
    after, symbolic = judged_by(second)
    modes = len(json.loads(other.read_text())["state"]["failure_modes"]["gmm"]["weights"])
    assert len(after.posterior) == modes
    assert list(after.posterior) != list(before.posterior), (before.posterior, after.posterior)
    assert list(symbolic.names) == PRECONDITIONS
    # Its file with another hash announced: refused naming both hashes, the model kept.
    announce.publish(ModelInfo(path=str(other), sha256="0" * 64, profile="tiny", loaded=True))
    for node in ["reskill_precondition_monitor", "reskill_failure_classifier"]:
        said(rosout, rcl, node, f"its sha256 is {second}, announced {'0' * 64}")
    corrupt = work / "corrupt.json"
    corrupt.write_text('{"format": "reskill-model", "version": 2, "complete": true}')
    announce.publish(ModelInfo(path=str(corrupt), profile="tiny", loaded=True))
    for node in ["reskill_precondition_monitor", "reskill_failure_classifier"]:
        wait_for(lambda: any(m.name == node and "corrupt.json" in m.msg and
                             f"keeping {other}" in m.msg for m in rosout.msgs), 20,
                 f"{node} refusing corrupt.json", spin=rcl)
    # Both still judge by the model they had.
    n = len(states.msgs)
    wait_for(lambda: len(states.msgs) >= n + 5, 20, "symbolic states", spin=rcl)
    assert all(m.model_sha256 == second for m in states.msgs[n:])
    assert list(call(rcl, classify, ClassifyFailure.Request(state=state)).posterior) == \
        list(after.posterior)
    rcl.destroy_subscription(states.sub)
    rcl.destroy_publisher(announce)
    rcl.destroy_client(classify)


def test_the_protocol_estimator_halves_sigma_per_robot_action(rcl, nodes, ros_domain, work):
    p = Node(ros_domain, work / "logs", "reskill_state_estimator", "--params", NODES,
             "--ros-args", "-p", "estimator:=protocol", "-p", "belief_topic:=/protocol/belief",
             "-p", "skill_events_topic:=/protocol/skill_events")
    beliefs = Inbox(rcl, Belief, "/protocol/belief")
    events = rcl.create_publisher(SkillEvent, "/protocol/skill_events", RELIABLE)
    try:
        wait_for(lambda: events.get_subscription_count() > 0, what="the estimator's events",
                 spin=rcl)
        sigma = 0.02
        for k in range(3):
            # A fresh estimate averages 4^k observations (10 per second from the sim).
            def settled():
                return next((b for b in beliefs.msgs[-5:]
                             if b.actions == k and b.observations == 4 ** k), None)
            b = wait_for(settled, 20, f"the estimate after {k} actions", spin=rcl)
            assert math.sqrt(b.variance[11]) == pytest.approx(sigma / 2 ** k, rel=1e-6)
            events.publish(SkillEvent(kind=SkillEvent.KIND_NOMINAL, skill="ReachAndGraspHandle",
                                      start=False, failure_mode=-1, target=-1, outcome="done"))
        events.publish(SkillEvent(kind=SkillEvent.KIND_TASK, skill="learned", start=True,
                                  failure_mode=-1, target=-1))
        wait_for(lambda: beliefs.msgs[-1].actions == 0, what="the count restarting", spin=rcl)
    finally:
        rcl.destroy_publisher(events)
        rcl.destroy_subscription(beliefs.sub)
        p.stop()


def test_nodes_without_a_model_start_and_say_so(rcl, rosout, nodes, ros_domain, work):
    # On names of their own, so the nodes with a model keep theirs.
    classifier = Node(ros_domain, work / "logs", "reskill_failure_classifier", "--ros-args",
                      "-p", "classify_service:=/nomodel/classify_failure",
                      "-p", "symbolic_state_topic:=/nomodel/symbolic_state",
                      "-p", "model_topic:=/nomodel/model")
    monitor = Node(ros_domain, work / "logs", "reskill_precondition_monitor", "--ros-args",
                   "-p", "symbolic_state_topic:=/nomodel/symbolic_state",
                   "-p", "model_topic:=/nomodel/model")
    try:
        said(rosout, rcl, "reskill_failure_classifier", "no model loaded")
        said(rosout, rcl, "reskill_precondition_monitor",
             "no model loaded: no symbolic state is published")
        classify = rcl.create_client(ClassifyFailure, "/nomodel/classify_failure")
        r = call(rcl, classify, ClassifyFailure.Request(state=[0.0] * 18))
        assert not r.success and r.message == "no model loaded"
        rcl.destroy_client(classify)
        assert classifier.proc.poll() is None and monitor.proc.poll() is None
    finally:
        classifier.stop()
        monitor.stop()


@pytest.mark.parametrize("exe,arg,expected", [
    ("reskill_state_estimator", "estimator:=magic", "kalman or protocol"),
    ("reskill_state_estimator", "belief_topic:=belief", "absolute ROS name"),
    ("reskill_precondition_monitor", "model:=/nonexistent/model.json", "cannot read"),
])
def test_bad_parameters_are_refused_at_start(ros_domain, work, exe, arg, expected):
    n = Node(ros_domain + OTHER_DOMAIN, work, exe, "--ros-args", "-p", arg)
    assert n.proc.wait(timeout=20) == 2
    err = n.stderr()
    assert expected in err and "panicked" not in err, err
