"""`reskill evaluate --bag DIR`: the in-process evaluation (no DDS) writes every episode into a
bag with the node set's topics and types, which the public MCAP readers and rclpy decode alike;
each bag's metadata has its episode's facts, which agree with the evaluation's results; the bags
hold the same messages whatever the thread count; replay judges their beliefs; a bag already
there is never written over."""

import hashlib
import json
import os
import subprocess

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message

from geometry_msgs.msg import PoseStamped
from reskill_msgs.msg import Belief, FailureMode, SkillEvent, SymbolicState, WorldState
from sensor_msgs.msg import JointState

from conftest import BIN, ROOT

MODEL = ROOT / "bags" / "model.json"
TYPES = {
    "sensor_msgs/msg/JointState": JointState,
    "geometry_msgs/msg/PoseStamped": PoseStamped,
    "reskill_msgs/msg/WorldState": WorldState,
    "reskill_msgs/msg/Belief": Belief,
    "reskill_msgs/msg/SymbolicState": SymbolicState,
    "reskill_msgs/msg/FailureMode": FailureMode,
    "reskill_msgs/msg/SkillEvent": SkillEvent,
}
# Every strategy: the sample model has heuristic edges, so learned+heuristics is evaluated too.
STRATEGIES = ["learned", "learned+heuristics", "retry", "recover-to-prev", "recover-to-start",
              "learned-to-prev", "learned-to-start", "no-recovery", "open-loop"]


def evaluate(out, threads):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    return subprocess.run([str(BIN / "reskill"), "evaluate", "--model", str(MODEL), "--seeds",
                           "1", "--episodes", "3", "--bag", str(out), "--json"],
                          capture_output=True, text=True, timeout=300, env=env)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    out = tmp_path_factory.mktemp("evaluation") / "bags"
    r = evaluate(out, 2)
    assert r.returncode == 0, r.stderr
    return out, json.loads(r.stdout)


def facts(path):
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    info = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    return info["rosbag2_bagfile_information"]["custom_data"]


def test_every_episode_has_a_bag_whose_facts_agree_with_the_evaluation(bags):
    out, result = bags
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(f"{s}-0-{i:03}.mcap" for s in STRATEGIES for i in range(3))
    for s in STRATEGIES:
        f = [facts(out / f"{s}-0-{i:03}.mcap") for i in range(3)]
        assert all(x["reskill.strategy"] == s and x["reskill.evaluation_seed"] == "0" for x in f)
        assert [x["reskill.episode"] for x in f] == ["0", "1", "2"]
        successes = [x["reskill.success"] == "true" for x in f]
        assert sum(successes) / 3 == pytest.approx(result["strategies"][s]["success_rate"])
        assert all(x["reskill.outcome"] == ("door open" if ok else "door shut")
                   for x, ok in zip(f, successes))
        cost = sum(float(x["reskill.cost_m"]) for x in f) / 3
        assert cost == pytest.approx(result["strategies"][s]["cost_m"], abs=1e-3)


def test_the_bags_decode_alike_in_mcap_and_rclpy_with_the_node_sets_topics(bags):
    out, _ = bags
    path = out / "learned-0-001.mcap"
    counts, events = {}, []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            ours = deserialize_message(message.data, TYPES[schema.name])
            assert ours.header.stamp.sec == decoded.header.stamp.sec
            assert ours.header.stamp.nanosec == decoded.header.stamp.nanosec
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/reskill/skill_events":
                events.append((decoded.kind, decoded.skill, decoded.start))
    steps = counts["/franka/joint_states"]
    assert steps > 100
    for t in ["/franka_robot_state_broadcaster/current_pose", "/franka_gripper/joint_states",
              "/reskill/sim/world_state"]:
        assert counts[t] == steps, t
    assert counts["/cartesian_impedance_example_controller/equilibrium_pose"] > 10
    skills = json.loads(facts(path)["reskill.skills"])
    assert counts["/reskill/belief"] == counts["/reskill/symbolic_state"] == len(skills)
    assert events[0] == ("task", "learned", True) and events[-1][0::2] == ("task", False)
    assert [e[1] for e in events[1:-1:2]] == skills


def content(path):
    """Every message (topic, log time, CDR) and the metadata: what a bag says. (The mcap crate
    writes its summary's schemas in an order of its own.)"""
    with open(path, "rb") as f:
        reader = make_reader(f)
        messages = [(c.topic, m.log_time, m.publish_time, m.data)
                    for _, c, m in reader.iter_messages(log_time_order=False)]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return hashlib.sha256(repr((messages, meta)).encode()).hexdigest()


def test_the_bags_are_the_same_whatever_the_thread_count(bags, tmp_path):
    out, _ = bags
    r = evaluate(tmp_path / "one", 1)
    assert r.returncode == 0, r.stderr
    for p in out.iterdir():
        assert content(p) == content(tmp_path / "one" / p.name), p.name


def test_replay_judges_an_evaluation_bags_beliefs(bags):
    out, _ = bags
    r = subprocess.run([str(BIN / "reskill"), "replay", str(out / "learned-0-002.mcap"),
                        "--model", str(MODEL), "--json"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert "judging the recorded beliefs" in r.stderr
    report = json.loads(r.stdout)
    assert report["estimated"] is False
    assert report["symbolic_identical"] == report["symbolic_compared"] == report["beliefs"] > 0
    [e] = report["episodes"]
    assert e["strategy"] == "learned" and e["truth_agrees"] is True


def test_a_bag_already_there_is_not_written_over(bags):
    out, _ = bags
    kept = out / "open-loop-0-000.mcap"
    before = kept.read_bytes()
    r = evaluate(out, 2)
    assert r.returncode != 0 and "exists already" in r.stderr, r.stderr
    assert kept.read_bytes() == before
