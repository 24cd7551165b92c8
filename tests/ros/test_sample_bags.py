"""The sample bags in bags/ (recorded by the skill executor from the node set, through
scripts/record-sample-bags): every message decodes in the public Python MCAP readers (mcap,
mcap-ros2-support) and rclpy's deserializer agrees with them; each bag's metadata says which
episode it holds; `reskill replay` with the model that recorded them estimates every recorded
belief afresh from the recorded observations and robot states, bit for bit, reproduces every
recorded symbolic state and finds the recorded episode: its skills, its recoveries and its
outcome."""

import json
import subprocess

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from reskill_msgs.msg import (Belief, FailureMode, ModelInfo, SkillEvent, SymbolicState,
                              TrainingProgress, WorldState)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from conftest import BIN, ROOT

BAGS = ROOT / "bags"
NAMES = ["recovered-failure", "success", "unrecovered-failure"]


def facts_of(name):
    """The episode's facts in the bag's rosbag2 metadata (custom_data)."""
    with open(BAGS / f"{name}.mcap", "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    info = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    return info["rosbag2_bagfile_information"]["custom_data"]


FACTS = {name: facts_of(name) for name in NAMES}
TYPES = {
    "sensor_msgs/msg/JointState": JointState,
    "geometry_msgs/msg/PoseStamped": PoseStamped,
    "geometry_msgs/msg/PoseWithCovarianceStamped": PoseWithCovarianceStamped,
    "reskill_msgs/msg/WorldState": WorldState,
    "reskill_msgs/msg/Belief": Belief,
    "reskill_msgs/msg/SymbolicState": SymbolicState,
    "reskill_msgs/msg/FailureMode": FailureMode,
    "reskill_msgs/msg/SkillEvent": SkillEvent,
    "reskill_msgs/msg/ModelInfo": ModelInfo,
    "reskill_msgs/msg/TrainingProgress": TrainingProgress,
    "rosgraph_msgs/msg/Clock": Clock,
}


@pytest.mark.parametrize("name", NAMES)
def test_every_message_decodes_alike_in_mcap_and_rclpy(name):
    with open(BAGS / f"{name}.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        n = 0
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            ours = deserialize_message(message.data, TYPES[schema.name])
            for field in ours.get_fields_and_field_types():
                a, b = getattr(ours, field), getattr(decoded, field)
                if isinstance(a, (int, float, str, bool)):
                    assert a == b, (channel.topic, field, a, b)
                elif hasattr(a, "__len__") and not hasattr(a, "get_fields_and_field_types"):
                    assert list(a) == list(b), (channel.topic, field)
            n += 1
        assert n == reader.get_summary().statistics.message_count > 500


def test_each_bag_says_which_episode_it_holds():
    assert {f["reskill.outcome"] for f in FACTS.values()} == {"door open", "door shut"}
    assert json.loads(FACTS["recovered-failure"]["reskill.recoveries"]) == ["(0, 0)"]
    for f in FACTS.values():
        assert f["reskill.seed"] == "5" and f["reskill.estimator"] == "protocol"
        assert int(f["reskill.episode"]) >= 0


@pytest.mark.parametrize("name", NAMES)
def test_replay_with_the_recording_model_reproduces_the_episode(name):
    facts = FACTS[name]
    out = subprocess.run([str(BIN / "reskill"), "replay", str(BAGS / f"{name}.mcap"),
                          "--model", str(BAGS / "model.json"), "--json"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    # Estimated afresh from the observations and robot states: the recorded beliefs, bit for bit.
    assert r["estimated"] is True
    assert r["beliefs_compared"] > 500
    assert r["beliefs_identical"] == r["beliefs_compared"], r["belief_max_difference"]
    assert r["symbolic_compared"] > 500
    assert r["symbolic_identical"] == r["symbolic_compared"]
    assert r["robot_s"] > 5 and r["robot_s"] / r["wall_s"] > 20
    [e] = [e for e in r["episodes"] if e["strategy"] == facts["reskill.strategy"]]
    assert e["skills"] == json.loads(facts["reskill.skills"])
    assert e["outcome"] == facts["reskill.outcome"]
    assert e["truth_agrees"] is True
    # The failure the executor recovered from is found in the belief it chose the recovery on.
    if json.loads(facts["reskill.recoveries"]):
        assert any(f["recovery_target"] is not None for f in e["failures"]), e
    # Another estimator makes other beliefs, and the recorded ones are still there to judge.
    kalman = subprocess.run([str(BIN / "reskill"), "replay", str(BAGS / f"{name}.mcap"),
                             "--model", str(BAGS / "model.json"), "--json", "--params",
                             str(ROOT / "config" / "nodes.yaml")], capture_output=True,
                            text=True, timeout=120)
    k = json.loads(kalman.stdout)
    assert k["estimated"] and k["beliefs_identical"] < k["beliefs_compared"]
    recorded = subprocess.run([str(BIN / "reskill"), "replay", str(BAGS / f"{name}.mcap"),
                               "--model", str(BAGS / "model.json"), "--json",
                               "--recorded-beliefs"], capture_output=True, text=True, timeout=120)
    j = json.loads(recorded.stdout)
    assert not j["estimated"] and j["symbolic_identical"] == j["symbolic_compared"] > 500


def test_the_model_is_the_one_that_recorded_them():
    import hashlib
    sha = hashlib.sha256((BAGS / "model.json").read_bytes()).hexdigest()
    assert all(f["reskill.model_sha256"] == sha for f in FACTS.values())


def replay(path, *args):
    return subprocess.run([str(BIN / "reskill"), "replay", str(path), "--model",
                           str(BAGS / "model.json"), "--json", *args], capture_output=True,
                          text=True, timeout=120)


def test_a_cut_off_or_corrupt_bag_replays_what_it_has_and_other_files_are_refused(tmp_path):
    whole = (BAGS / "recovered-failure.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) // 2])
    # Its metadata went with its end: replay says so, and is told the estimator.
    r = replay(cut)
    assert r.returncode == 0 and "unreadable record" in r.stderr, r.stderr
    assert "does not say its estimator mode" in r.stderr, r.stderr
    r = replay(cut, "--params", str(ROOT / "config" / "evaluation.yaml"))
    assert r.returncode == 0, r.stderr
    part = json.loads(r.stdout)
    assert 0 < part["beliefs"] < 2177 and part["beliefs_identical"] == part["beliefs_compared"]
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(whole[:300_000] + bytes(5_000) + whole[305_000:])
    r = replay(corrupt)
    assert r.returncode == 0 and "unreadable record" in r.stderr, r.stderr
    text = tmp_path / "notes.mcap"
    text.write_text("not a bag")
    r = replay(text)
    assert r.returncode == 2 and "not an MCAP file" in r.stderr, r.stderr
    r = replay(tmp_path / "missing.mcap")
    assert r.returncode == 2 and "missing.mcap" in r.stderr, r.stderr
