"""The whole node set from rclpy, started by `reskill launch` (the sim in lockstep): the graph
with its types; /reskill/execute_task with no model (open-loop runs, the rest is refused with
the reason), with an exact estimate (feedback names the three nominal skills, skill events
frame each), cancelled (the arm holds where it was), with bad goals, after a client vanished
and after the sim was killed mid-goal (launch restarts it); a tiny model trained through
/reskill/train_recoveries that the executor then runs with, without a restart; a corrupt model
refused while the executor keeps its own; an episode recorded by `reskill record` and one by the
goal's own bag (with the robot model, the frames and the markers a viewer draws), both replayed
through the model; an episode seen live through launch's Foxglove WebSocket (--view); the
trainer killed mid-training, restarted by launch, and a resume goal ending with the model of an
uninterrupted run."""

import json
import math
import os
import signal
import socket
import struct
import subprocess
import threading
import time

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.action import ActionClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from geometry_msgs.msg import PoseStamped
from reskill_msgs.action import ExecuteTask, TrainRecoveries
from rcl_interfaces.msg import Log
from reskill_msgs.msg import Belief, ModelInfo, SkillEvent, WorldState
from reskill_msgs.srv import LoadModel
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.serialization import deserialize_message, serialize_message
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray
from websockets.sync.client import connect

from conftest import (BIN, DOMAINS, OTHER_DOMAIN, ROOT, child_of, foxglove_channels, peer, python,
                      recording, result_of, send, start, wait_for)

TINY = str(ROOT / "tests" / "data" / "train-tiny.yaml")
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
NOMINAL = ["ReachAndGraspHandle", "RotateHandle", "PullHandle"]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


VIEW_PORT = free_port()
NODES = ["reskill_sim", "reskill_state_estimator", "reskill_precondition_monitor",
         "reskill_failure_classifier", "reskill_skill_executor", "reskill_recovery_trainer"]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("executor")


@pytest.fixture(scope="module")
def launch(ros_domain, work):
    """`reskill launch` with no model, the sim in lockstep (config/evaluation.yaml), serving the
    view to Foxglove on VIEW_PORT."""
    p = start([str(BIN / "reskill"), "launch", "--logs", str(work / "logs"), "--params",
               str(ROOT / "config" / "evaluation.yaml"), "--view", str(VIEW_PORT)], ros_domain,
              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    line = p.stdout.readline()
    assert "up and matched" in line and "no model loaded" in line, line
    yield p
    assert p.poll() is None, "reskill launch died"
    p.send_signal(signal.SIGINT)
    rest, _ = p.communicate(timeout=20)
    assert p.returncode == 0 and "stopping the nodes" in rest, rest


@pytest.fixture(scope="module")
def rcl(launch):
    yield from peer("reskill_test_peer")


def task(strategy, sigma=0.0, episode=0, **kw):
    return ExecuteTask.Goal(strategy=strategy, reset=True, seed=7, episode=episode, sigma=sigma,
                            **kw)


def test_the_whole_graph_is_visible_with_its_types(rcl, launch):
    names = wait_for(lambda: (lambda n: n if set(NODES) <= n else None)(
        set(rcl.get_node_names())), what="every node", spin=rcl)
    assert set(NODES) <= names
    want = {
        "/franka/joint_states": "sensor_msgs/msg/JointState",
        "/reskill/perception/handle_pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
        "/reskill/belief": "reskill_msgs/msg/Belief",
        "/reskill/symbolic_state": "reskill_msgs/msg/SymbolicState",
        "/reskill/failure_mode": "reskill_msgs/msg/FailureMode",
        "/reskill/skill_events": "reskill_msgs/msg/SkillEvent",
        "/reskill/model": "reskill_msgs/msg/ModelInfo",
        "/reskill/training_progress": "reskill_msgs/msg/TrainingProgress",
        "/cartesian_impedance_example_controller/equilibrium_pose": "geometry_msgs/msg/PoseStamped",
        "/joint_states": "sensor_msgs/msg/JointState",
        "/tf": "tf2_msgs/msg/TFMessage",
        "/tf_static": "tf2_msgs/msg/TFMessage",
        "/reskill/markers/door": "visualization_msgs/msg/MarkerArray",
        "/reskill/markers/belief": "visualization_msgs/msg/MarkerArray",
        "/reskill/markers/preconditions": "visualization_msgs/msg/MarkerArray",
        "/reskill/markers/failure_mode": "visualization_msgs/msg/MarkerArray",
        "/reskill/markers/waypoints": "visualization_msgs/msg/MarkerArray",
    }
    # The actions' hidden topics, with the action types.
    want["/reskill/execute_task/_action/feedback"] = "reskill_msgs/action/ExecuteTask_FeedbackMessage"
    want["/reskill/train_recoveries/_action/feedback"] = \
        "reskill_msgs/action/TrainRecoveries_FeedbackMessage"

    def all_there():
        types = dict(rcl.get_topic_names_and_types())
        return all(want[t] in types.get(t, []) for t in want)
    wait_for(all_there, what="every topic with its type", spin=rcl)


def test_all_the_executors_parameters_come_in_one_reply(rcl, launch):
    """`ros2 param dump`'s request: one reply of every parameter, which goes in fragments."""
    lister = rcl.create_client(ListParameters, "/reskill_skill_executor/list_parameters")
    getter = rcl.create_client(GetParameters, "/reskill_skill_executor/get_parameters")
    for c in (lister, getter):
        assert c.wait_for_service(timeout_sec=20), c.srv_name
    names = result(rcl, lister.call_async(ListParameters.Request())).result.names
    reply = result(rcl, getter.call_async(GetParameters.Request(names=names)))
    assert len(serialize_message(reply)) > 1500 and len(reply.values) == len(names) > 30
    values = dict(zip(names, reply.values))
    assert values["arm_id"].string_value == "panda"
    assert values["workspace_max"].double_array_value.tolist() != []
    # The same client is answered afterwards (a lost fragmented reply once blocked the rest).
    again = result(rcl, getter.call_async(GetParameters.Request(names=["arm_id"])))
    assert again.values[0].string_value == "panda"


def result(rcl, future, timeout=20):
    wait_for(future.done, timeout, "a reply", spin=rcl)
    return future.result()


def test_without_a_model_open_loop_runs_and_the_rest_is_refused(rcl, executor):
    r = result_of(rcl, send(rcl, executor, task("learned")))
    assert r.status == 6 and not r.result.success  # ABORTED
    assert "no model is loaded" in r.result.message, r.result.message
    r = result_of(rcl, send(rcl, executor, task("open-loop")))
    assert r.status == 4 and r.result.success, r.result.message  # SUCCEEDED
    assert list(r.result.skills) == NOMINAL and r.result.model_sha256 == ""


def test_an_exact_estimate_opens_the_door_naming_each_skill(rcl, executor):
    events, beliefs, truths = [], [], []
    sub = rcl.create_subscription(SkillEvent, "/reskill/skill_events", events.append, RELIABLE)
    tracked = rcl.create_subscription(Belief, "/reskill/belief", beliefs.append, DEEP)
    truth = rcl.create_subscription(WorldState, "/reskill/sim/world_state", truths.append, DEEP)
    wait_for(lambda: all(x.get_publisher_count() > 0 for x in (sub, tracked, truth)), 20,
             "the executor, estimator and sim matched", spin=rcl)
    feedback = []
    r = result_of(rcl, send(rcl, executor, task("open-loop"),
                            lambda m: feedback.append(m.feedback)))
    assert r.status == 4 and r.result.success, r.result.message
    assert "door is open" in r.result.message
    assert 0.3 < r.result.cost_m < 1.0, r.result.cost_m
    wait_for(lambda: len(feedback) == 3, 5, "three feedbacks", spin=rcl)
    assert [f.skill for f in feedback] == NOMINAL
    assert all("open-loop" in f.reason and f.failure_mode == -1 for f in feedback)
    wait_for(lambda: any(e.kind == "task" and not e.start for e in events), 10,
             "the task's end event", spin=rcl)
    framed = [(e.kind, e.skill, e.start) for e in events]
    assert framed[0] == ("task", "open-loop", True) and framed[-1] == ("task", "open-loop", False)
    assert framed[1:-1] == [("nominal", s, b) for s in NOMINAL for b in (True, False)]
    stamps = [e.header.stamp.sec + 1e-9 * e.header.stamp.nanosec for e in events]
    assert stamps == sorted(stamps)
    # The beliefs after the task's start name it from the first that does on. (Before it, a
    # belief stamped after the start may still hold the previous task's counts: the estimator
    # had its states before the start event, which the executor sends after the reset.)
    start = events[0].header.stamp
    this = (start.sec, start.nanosec)

    def naming():
        after = sorted(((b.header.stamp.sec, b.header.stamp.nanosec),
                        (b.task_start.sec, b.task_start.nanosec)) for b in beliefs
                       if (b.header.stamp.sec, b.header.stamp.nanosec) > this and b.actions > 0)
        return [task for _, task in after]
    # The beliefs may reach this peer after the result does (a busy machine).
    named = wait_for(lambda: (lambda n: n if this in n else None)(naming()), 20,
                     "a belief naming this task after an action", spin=rcl)
    assert set(named[named.index(this):]) == {this}, named
    # No door sensing (config/nodes.yaml): the estimator tracked the door from the arm. Where it
    # believed the door open, the sim's truth at the same instant agrees to 0.1 rad.
    end = events[-1].header.stamp
    wait_for(lambda: any(w.header.stamp == end for w in truths), 10, "the end's truth", spin=rcl)
    by_stamp = {(w.header.stamp.sec, w.header.stamp.nanosec): w.state for w in truths}
    last = [b for b in beliefs if (b.header.stamp.sec, b.header.stamp.nanosec) in by_stamp][-1]
    hinge = by_stamp[(last.header.stamp.sec, last.header.stamp.nanosec)][15]
    assert last.state[15] >= 0.3 and abs(last.state[15] - hinge) < 0.1, (last.state[15], hinge)
    assert 0 < last.variance[15] < 0.01, last.variance[15]
    for s in (sub, tracked, truth):
        rcl.destroy_subscription(s)


@pytest.mark.parametrize("goal, needle", [
    (task("learnt"), 'unknown strategy "learnt"'),
    (task("open-loop", sigma=math.nan), "sigma is NaN"),
    (task("open-loop", max_skills=1000), "max_skills 1000"),
    (task("open-loop", handle="no-such-handle"), "no-such-handle"),
    (task("open-loop", bag="episode.mcap"), "bag episode.mcap: not an absolute path"),
    (task("open-loop", bag="/no/such/folder/e.mcap"), "no such directory"),
])
def test_bad_goals_end_aborted_with_the_reason(rcl, executor, goal, needle):
    r = result_of(rcl, send(rcl, executor, goal))
    assert r.status == 6 and not r.result.success
    assert needle in r.result.message, r.result.message


def tcp_after(rcl, seconds):
    poses = []
    sub = rcl.create_subscription(PoseStamped, "/franka_robot_state_broadcaster/current_pose",
                                  poses.append, RELIABLE)
    wait_for(lambda: poses, 10, "a current pose", spin=rcl)
    t = time.monotonic()
    while time.monotonic() - t < seconds:
        wait_for(lambda: True, 0.05, spin=rcl)
    rcl.destroy_subscription(sub)
    return [(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in poses]


def test_cancel_stops_the_arm_where_it_is(rcl, executor):
    feedback = []
    h = send(rcl, executor, task("open-loop"), lambda m: feedback.append(m.feedback))
    wait_for(lambda: len(feedback) >= 2, 30, "the second skill", spin=rcl)
    cancel = h.cancel_goal_async()
    wait_for(cancel.done, 20, "cancel response", spin=rcl)
    assert len(cancel.result().goals_canceling) == 1
    r = result_of(rcl, h)
    assert r.status == 5 and not r.result.success, r.result.message  # CANCELED
    assert "canceled" in r.result.message
    assert len(r.result.skills) == 2
    # The arm holds: over 1.5 s (the sim runs free without commands) it stays within 1 cm.
    path = tcp_after(rcl, 1.5)
    spread = max(math.dist(path[0], p) for p in path)
    assert spread < 0.01, spread
    # And the next goal runs.
    r = result_of(rcl, send(rcl, executor, task("open-loop", episode=1)))
    assert r.status == 4 and r.result.success, r.result.message


def test_a_client_that_vanishes_mid_goal_leaves_the_executor_serving(rcl, executor, ros_domain):
    script = """
import os, rclpy
from rclpy.action import ActionClient
from reskill_msgs.action import ExecuteTask
rclpy.init()
n = rclpy.create_node("vanishing_client")
c = ActionClient(n, ExecuteTask, "/reskill/execute_task")
c.wait_for_server(timeout_sec=20)
def gone(m):
    print("feedback", flush=True)
    os._exit(9)
c.send_goal_async(ExecuteTask.Goal(strategy="open-loop", reset=True, seed=7, episode=2,
                                   sigma=0.0), feedback_callback=gone)
while True:
    rclpy.spin_once(n, timeout_sec=0.1)
"""
    p = python(script, ros_domain)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 9 and "feedback" in out
    r = result_of(rcl, send(rcl, executor, task("open-loop", episode=3)))
    assert r.status == 4 and r.result.success, r.result.message


def test_the_sim_killed_mid_goal_aborts_it_and_is_restarted(rcl, launch, executor, work):
    def sim_pid():
        return child_of(launch.pid, "reskill_sim")

    feedback = []
    h = send(rcl, executor, task("open-loop", episode=4), lambda m: feedback.append(m.feedback))
    wait_for(lambda: feedback, 30, "the first skill", spin=rcl)
    pid = sim_pid()
    os.kill(pid, signal.SIGKILL)
    r = result_of(rcl, h, timeout=60)
    assert r.status == 6 and not r.result.success
    assert "robot" in r.result.message, r.result.message
    wait_for(lambda: sim_pid() not in (None, pid), 20, "a restarted reskill_sim")
    r = result_of(rcl, send(rcl, executor, task("open-loop", episode=5)))
    assert r.status == 4 and r.result.success, r.result.message


@pytest.fixture(scope="module")
def trained(rcl, executor, work):
    """The tiny model, trained through /reskill/train_recoveries: its path and the result's
    model. Tests that need a model take it from here, whichever of them runs first."""
    trainer = ActionClient(rcl, TrainRecoveries, "/reskill/train_recoveries")
    assert trainer.wait_for_server(timeout_sec=20)
    out = work / "model.json"
    sent = trainer.send_goal_async(TrainRecoveries.Goal(profile=TINY, seed=-1, out=str(out)))
    wait_for(sent.done, 20, "training goal response", spin=rcl)
    r = result_of(rcl, sent.result(), timeout=600)
    assert r.status == 4 and r.result.success, r.result.message
    trainer.destroy()
    return out, r.result.model


def with_model(rcl, trained):
    """Makes the trained model the current one (a test before may have announced another) and
    returns its sha256 once /reskill/model announces it."""
    path, model = trained
    load = rcl.create_client(LoadModel, "/reskill/load_model")
    assert load.wait_for_service(timeout_sec=20)
    answer = load.call_async(LoadModel.Request(path=str(path)))
    wait_for(answer.done, 20, "the load_model answer", spin=rcl)
    assert answer.result().success, answer.result().message
    rcl.destroy_client(load)
    run_with(rcl, model.sha256)
    return model.sha256


def run_with(rcl, sha, episode=6):
    """A learned episode run with the model `sha`, once the executor, the monitor and the
    classifier have each loaded it as it was announced: its result and feedback."""
    executor = ActionClient(rcl, ExecuteTask, "/reskill/execute_task")

    def learned():
        feedback = []
        res = result_of(rcl, send(rcl, executor, task("learned", sigma=0.0, episode=episode),
                                  lambda m: feedback.append(m.feedback)))
        return res, feedback
    found = wait_for(lambda: (lambda x: x if x[0].result.model_sha256 == sha and
                              x[0].status == 4 else None)(learned()), 90,
                     "a learned episode run with the model")
    executor.destroy()
    return found


def test_a_model_trained_through_the_trainer_is_used_without_a_restart(rcl, executor, trained):
    models = []
    sub = rcl.create_subscription(ModelInfo, "/reskill/model", models.append, LATCHED)
    path, model = trained
    sha = model.sha256
    assert model.loaded and model.path == str(path)
    wait_for(lambda: any(m.sha256 == sha for m in models), 20, "the model announced", spin=rcl)
    # The executor, monitor and classifier each load the announced model as it comes.
    res, feedback = run_with(rcl, sha)
    assert res.status == 4 and res.result.success, res.result.message
    assert [f.skill for f in feedback] == NOMINAL
    s = feedback[0].symbolic_state
    assert list(s.names) == NOMINAL + ["goal"] and s.applicable_skill == 0
    assert s.model_sha256 == sha
    rcl.destroy_subscription(sub)


def test_a_corrupt_model_is_refused_and_the_executor_keeps_its_model(rcl, executor, work,
                                                                      trained):
    with_model(rcl, trained)
    logs = []
    sub = rcl.create_subscription(Log, "/rosout", logs.append, RELIABLE)
    models = []
    latest = rcl.create_subscription(ModelInfo, "/reskill/model", models.append, LATCHED)
    current = wait_for(lambda: next((m for m in models if m.path == str(trained[0])), None),
                       20, "the trained model announced", spin=rcl)
    corrupt = work / "corrupt.json"
    corrupt.write_text("{not a model")
    load = rcl.create_client(LoadModel, "/reskill/load_model")
    assert load.wait_for_service(timeout_sec=20)
    answer = load.call_async(LoadModel.Request(path=str(corrupt)))
    wait_for(answer.done, 20, "the load_model answer", spin=rcl)
    a = answer.result()
    assert not a.success and "corrupt.json" in a.message, a.message
    assert a.model.sha256 == current.sha256
    # Announced anyway (by another trainer, say): the executor refuses it and keeps its model.
    bad = ModelInfo(path=str(corrupt), sha256="0" * 64, profile="", loaded=True)
    pub = rcl.create_publisher(ModelInfo, "/reskill/model", LATCHED)
    pub.publish(bad)
    wait_for(lambda: any(m.name == "reskill_skill_executor" and "model refused" in m.msg
                         for m in logs), 20, "the executor refusing the model", spin=rcl)
    r = result_of(rcl, send(rcl, executor, task("learned", episode=8)))
    assert r.result.model_sha256 == current.sha256, r.result.message
    pub.publish(current)  # the trainer's model again, for what follows
    for x in (sub, latest):
        rcl.destroy_subscription(x)
    rcl.destroy_publisher(pub)
    rcl.destroy_client(load)


def test_a_recorded_episode_replays_through_its_model_to_the_same_judgements(
        rcl, executor, ros_domain, work, trained):
    model = str(trained[0])
    sha = with_model(rcl, trained)
    bag = work / "episode.mcap"
    topics = ["/reskill/belief", "/reskill/symbolic_state", "/reskill/skill_events",
              "/reskill/sim/world_state"]
    recorder = start([str(BIN / "reskill"), "record", "--out", str(bag), "--topics",
                      ",".join(topics)], ros_domain, stdout=subprocess.PIPE,
                     stderr=subprocess.PIPE)
    wait_for(lambda: recording(rcl, topics), 30, "the recorder's subscriptions", spin=rcl)
    r = result_of(rcl, send(rcl, executor, task("learned", sigma=0.02, episode=9)))
    assert r.status == 4 and r.result.model_sha256 == sha, r.result.message
    recorder.send_signal(signal.SIGINT)
    _, err = recorder.communicate(timeout=30)
    assert recorder.returncode == 0, err
    out = subprocess.run([str(BIN / "reskill"), "replay", str(bag), "--model", model, "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    # Without the observations and robot states, replay judges the recorded beliefs.
    assert "judging the recorded beliefs" in out.stderr
    report = json.loads(out.stdout)
    assert report["estimated"] is False
    episodes = [e for e in report["episodes"] if e["strategy"] == "learned"]
    assert len(episodes) == 1, report["episodes"]
    e = episodes[0]
    assert e["skills"] == list(r.result.skills)
    assert e["outcome"] == ("door open" if r.result.success else "door shut")
    assert e["truth_agrees"] is True
    # The model that judged them live judges every recorded belief the same on replay.
    assert report["symbolic_compared"] > 100
    assert report["symbolic_identical"] == report["symbolic_compared"]
    judged = report["failure"]
    assert sum(judged.values()) == report["beliefs"] - len(report["refused"])
    for name, c in report["preconditions"].items():
        assert sum(c.values()) == sum(judged.values()), name
    # A bag without beliefs cannot be replayed.
    empty = work / "events.mcap"
    rec = start([str(BIN / "reskill"), "record", "--out", str(empty), "--topics",
                 "/reskill/skill_events", "--duration", "1"], ros_domain,
                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    rec.communicate(timeout=30)
    bad = subprocess.run([str(BIN / "reskill"), "replay", str(empty), "--model", model],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "/reskill/belief" in bad.stderr, bad.stderr


def test_a_goal_with_a_bag_records_its_episode_with_the_facts(rcl, executor, work, trained):
    model = str(trained[0])
    sha = with_model(rcl, trained)
    bag = work / "goal-episode.mcap"
    r = result_of(rcl, send(rcl, executor, task("learned", sigma=0.02, episode=4, bag=str(bag))))
    assert r.status == 4, r.result.message
    assert f"messages in {bag}" in r.result.message
    counts, events = {}, []
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for _, channel, _, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/reskill/skill_events":
                events.append(decoded)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    # Commands, the arm's states, perception, the judgements, the events and the ground truth.
    for t in ["/cartesian_impedance_example_controller/equilibrium_pose", "/franka/joint_states",
              "/franka_robot_state_broadcaster/current_pose", "/franka_gripper/joint_states",
              "/reskill/perception/handle_pose", "/reskill/belief", "/reskill/symbolic_state",
              "/reskill/skill_events", "/reskill/sim/world_state"]:
        assert counts.get(t, 0) > 0, (t, counts)
    if r.result.recoveries:
        assert counts.get("/reskill/failure_mode", 0) > 0, counts
    # This episode and no other: from the task's start to its end.
    assert (events[0].kind, events[0].start) == ("task", True), events[0]
    assert (events[-1].kind, events[-1].start) == ("task", False), events[-1]
    info = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])["rosbag2_bagfile_information"]
    facts = info["custom_data"]
    assert (facts["reskill.strategy"], facts["reskill.seed"], facts["reskill.episode"]) == \
        ("learned", "7", "4")
    assert facts["reskill.outcome"] == ("door open" if r.result.success else "door shut")
    assert json.loads(facts["reskill.skills"]) == list(r.result.skills)
    assert facts["reskill.model_sha256"] == r.result.model_sha256 == sha
    out = subprocess.run([str(BIN / "reskill"), "replay", str(bag), "--model", model, "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    replayed = [e for e in report["episodes"] if e["strategy"] == "learned"]
    assert [e["skills"] for e in replayed] == [list(r.result.skills)]
    # The beliefs estimated afresh from the bag's observations and robot states are the
    # estimator's, bit for bit, and so are their judgements: all but an input DDS delivered
    # later than the estimator's reorder window (a loaded machine), which replay counts.
    assert report["estimated"] is True and facts["reskill.estimator"] == "protocol"
    assert report["beliefs_compared"] > 100
    assert report["beliefs_identical"] >= 0.99 * report["beliefs_compared"], report
    assert report["symbolic_compared"] > 100
    assert report["symbolic_identical"] >= 0.99 * report["symbolic_compared"]
    # The model judges the recorded beliefs as it did live, every one.
    out = subprocess.run([str(BIN / "reskill"), "replay", str(bag), "--model", model, "--json",
                          "--recorded-beliefs"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    judged = json.loads(out.stdout)
    assert judged["symbolic_identical"] == judged["symbolic_compared"] > 100
    # A bag is never written over: a second goal into it is refused, the first bag kept.
    size = bag.stat().st_size
    again = result_of(rcl, send(rcl, executor, task("open-loop", bag=str(bag))))
    assert again.status == 6 and "exists already" in again.result.message, again.result.message
    assert bag.stat().st_size == size
    the_bag_holds_the_scene_a_viewer_draws(bag, r.result)


VIEW_TYPES = {"tf2_msgs/msg/TFMessage": TFMessage,
              "visualization_msgs/msg/MarkerArray": MarkerArray}


def the_bag_holds_the_scene_a_viewer_draws(bag, result):
    """The robot model, the frames and the markers are in the episode's bag; they decode alike in
    the MCAP readers (from the bag's own definitions) and in rclpy; every frame a marker is
    drawn in is in the bag's TF tree; the waypoints are drawn once per skill, before it runs."""
    counts, frames, marker_frames, waypoints = {}, set(), set(), []
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema.name not in VIEW_TYPES and channel.topic != "/robot_description":
                continue
            if channel.topic == "/robot_description":
                assert "<robot" in decoded.data
                continue
            ours = deserialize_message(message.data, VIEW_TYPES[schema.name])
            if schema.name == "tf2_msgs/msg/TFMessage":
                assert [t.child_frame_id for t in ours.transforms] == \
                    [t.child_frame_id for t in decoded.transforms]
                for t in ours.transforms:
                    frames |= {t.header.frame_id, t.child_frame_id}
                continue
            assert [(m.ns, m.id, m.type) for m in ours.markers] == \
                [(m.ns, m.id, m.type) for m in decoded.markers]
            marker_frames |= {m.header.frame_id for m in ours.markers}
            if channel.topic == "/reskill/markers/waypoints":
                label = [m for m in ours.markers if m.type == 9]
                path = [m for m in ours.markers if m.type == 4]
                assert len(path[0].points) > 10, channel.topic
                waypoints.append(label[0].text)
    for t in ["/tf", "/tf_static", "/joint_states", "/robot_description", "/reskill/markers/door",
              "/reskill/markers/belief", "/reskill/markers/preconditions",
              "/reskill/markers/waypoints"]:
        assert counts.get(t, 0) > 0, (t, counts)
    if result.recoveries:
        assert counts.get("/reskill/markers/failure_mode", 0) > 0, counts
    assert {"panda_link0", "panda_hand", "door", "door_panel", "door_handle",
            "believed_handle"} <= frames, frames
    assert marker_frames and marker_frames <= frames, marker_frames - frames
    assert waypoints == list(result.skills), waypoints


def test_launch_serves_an_episode_live_to_foxglove(rcl, executor, trained):
    """`reskill launch --view PORT`: a client of the Foxglove WebSocket sees an episode as it
    runs: the waypoints of every skill, named as the result names them, and the preconditions'
    lines."""
    with_model(rcl, trained)
    wanted = ["/reskill/markers/waypoints", "/reskill/markers/preconditions"]
    with connect(f"ws://127.0.0.1:{VIEW_PORT}", subprotocols=["foxglove.sdk.v1"],
                 open_timeout=10) as ws:
        channels = foxglove_channels(ws, wanted)
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[t]["id"]} for i, t in enumerate(wanted)]}))
        got, done = [], threading.Event()

        def listen():
            while not done.is_set():
                try:
                    m = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                if isinstance(m, bytes) and m[0] == 1:
                    got.append((struct.unpack_from("<I", m, 1)[0], m[13:]))
        listener = threading.Thread(target=listen)
        listener.start()
        r = result_of(rcl, send(rcl, executor, task("learned", sigma=0.02, episode=5)))
        time.sleep(1.0)
        done.set()
        listener.join()
    assert r.status == 4, r.result.message
    labels = [m.text for sub, data in got if sub == 0
              for m in deserialize_message(data, MarkerArray).markers if m.type == 9]
    assert labels == list(r.result.skills), labels
    lines = [deserialize_message(data, MarkerArray) for sub, data in got if sub == 1]
    assert lines and all(len(a.markers) == 5 for a in lines), len(lines)


def test_the_trainer_killed_mid_training_is_restarted_and_resume_ends_with_the_same_model(
        rcl, launch, work):
    def trainer_pid():
        return child_of(launch.pid, "reskill_recovery_trainer")

    straight = work / "straight.json"
    subprocess.run([str(BIN / "reskill"), "train", "--config", TINY, "--budget", "4", "--json",
                    "--out", str(straight)], check=True, capture_output=True, timeout=600)
    trainer = ActionClient(rcl, TrainRecoveries, "/reskill/train_recoveries")
    assert trainer.wait_for_server(timeout_sec=20)
    out = work / "killed.json"
    progress = []
    goal = TrainRecoveries.Goal(profile=TINY, budget=4, seed=-1, out=str(out))
    send(rcl, trainer, goal, lambda m: progress.append(m.feedback))
    wait_for(lambda: len(progress) >= 2, 300, "two REPS queries", spin=rcl)
    pid = trainer_pid()
    os.kill(pid, signal.SIGKILL)
    wait_for(lambda: trainer_pid() not in (None, pid), 20, "a restarted trainer")
    assert trainer.wait_for_server(timeout_sec=20)
    goal.resume = True
    done = []
    r = result_of(rcl, send(rcl, trainer, goal, lambda m: done.append(m.feedback)), timeout=600)
    assert r.status == 4 and r.result.success, r.result.message
    # It continued from the checkpoint: only the queries after it ran again.
    assert done and done[0].progress.query >= 2
    assert out.read_bytes() == straight.read_bytes()


def test_a_command_lead_past_what_the_sim_keeps_is_refused(ros_domain):
    """The sim keeps a pose stamped at most 1 s ahead: a longer lead stops the executor at start,
    naming the parameter."""
    p = start([str(BIN / "reskill_skill_executor"), "--ros-args", "-p", "command_lead:=2.0"],
              ros_domain, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 2 and "command_lead" in err and "0 to 1 s" in err, (p.returncode, err)


@pytest.mark.parametrize("args, needle", [
    (["--model", "/no/such/model.json"], "/no/such/model.json"),
    (["--params", "/no/such/params.yaml"], "/no/such/params.yaml"),
    (["--evaluate"], "--evaluate needs a model"),
    (["--seeds", "many"], "--seeds"),
    (["--bag", "/tmp"], "--evaluate"),
])
def test_launch_refuses_bad_input_naming_it(ros_domain, args, needle):
    p = start([str(BIN / "reskill"), "launch", *args], ros_domain, stdout=subprocess.PIPE,
              stderr=subprocess.PIPE)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 2 and needle in err, (p.returncode, err)


# A second set, for the evaluation job, on a domain of its own.
EVALUATION_DOMAIN = DOMAINS["test_executor"] + OTHER_DOMAIN


def test_an_evaluation_through_the_nodes_records_every_episode(work, trained):
    bags, logs = work / "evaluation-bags", work / "evaluation-logs"
    p = start([str(BIN / "reskill"), "launch", "--model", str(trained[0]), "--evaluate",
               "--seeds", "1", "--episodes", "1", "--bag", str(bags), "--logs", str(logs)],
              EVALUATION_DOMAIN, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    compared = json.loads((logs / "evaluation.json").read_text())
    names = sorted(b.name for b in bags.iterdir())
    strategies = sorted(c["strategy"] for c in compared)
    assert names == sorted(f"{s}-0-000.mcap" for s in strategies), names
    for c in compared:
        with open(bags / f"{c['strategy']}-0-000.mcap", "rb") as f:
            meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
        facts = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])[
            "rosbag2_bagfile_information"]["custom_data"]
        assert facts["reskill.strategy"] == c["strategy"] and facts["reskill.episode"] == "0"
        # The bag holds what the executor believed; the evaluation has that beside the truth.
        assert (facts["reskill.success"] == "true") == (c["nodes_believed_success"] == 1.0), (
            facts, c)
