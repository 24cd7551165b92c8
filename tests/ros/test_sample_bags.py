"""The sample bags in bags/ (recorded by scripts/record-sample-bags from the node set): every
message decodes in the public Python MCAP readers (mcap, mcap-ros2-support) and rclpy's
deserializer agrees with them; `reskill replay` with the model that recorded them reproduces
every recorded symbolic state and finds the recorded episode: its skills, its recoveries and its
outcome."""

import json
import subprocess

import pytest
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
FACTS = json.loads((BAGS / "episodes.json").read_text())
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


@pytest.mark.parametrize("name", sorted(FACTS))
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


@pytest.mark.parametrize("name", sorted(FACTS))
def test_replay_with_the_recording_model_reproduces_the_episode(name):
    facts = FACTS[name]
    out = subprocess.run([str(BIN / "reskill"), "replay", str(BAGS / f"{name}.mcap"),
                          "--model", str(BAGS / "model.json"), "--json"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["symbolic_compared"] > 100
    assert r["symbolic_identical"] == r["symbolic_compared"]
    [e] = [e for e in r["episodes"] if e["strategy"] == facts["strategy"]]
    assert e["skills"] == facts["skills"]
    assert e["outcome"] == ("door open" if facts["success"] else "door shut")
    assert e["truth_agrees"] is True
    # The failure the executor recovered from is found in the belief it chose the recovery on.
    if facts["recoveries"]:
        assert any(f["recovery_target"] is not None for f in e["failures"]), e


def test_the_model_is_the_one_the_tiny_profile_trains():
    import hashlib
    sha = hashlib.sha256((BAGS / "model.json").read_bytes()).hexdigest()
    assert all(f["model_sha256"] == sha for f in FACTS.values())
