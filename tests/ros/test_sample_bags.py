"""The sample bags in bags/ (recorded by the skill executor from the node set, through
scripts/record-sample-bags): every message decodes in the public Python MCAP readers (mcap,
mcap-ros2-support) and rclpy's deserializer agrees with them; each bag's metadata says which
episode it holds; `reskill replay` with the model that recorded them estimates every recorded
belief afresh from the recorded observations and robot states, bit for bit, reproduces every
recorded symbolic state and finds the recorded episode: its skills, its recoveries and its
outcome."""

import json
import math
import subprocess

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap.writer import Writer
from rclpy.serialization import deserialize_message

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from reskill_msgs.msg import (Belief, FailureMode, ModelInfo, SkillEvent, SymbolicState,
                              TrainingProgress, WorldState)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from conftest import BIN, DOMAINS, ROOT, start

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
    # The view: the robot's description and frames and the markers (RViz, Foxglove).
    "std_msgs/msg/String": String,
    "tf2_msgs/msg/TFMessage": TFMessage,
    "visualization_msgs/msg/MarkerArray": MarkerArray,
}


def same(a, b, where):
    """Asserts that rclpy's message `a` and the MCAP reader's `b` hold the same values, nested
    messages and sequences of them included; `where` names the field for the failure."""
    if hasattr(a, "get_fields_and_field_types"):
        for field in a.get_fields_and_field_types():
            same(getattr(a, field), getattr(b, field), f"{where}.{field}")
    elif isinstance(a, (str, bytes)):
        assert a == b, (where, a, b)
    elif hasattr(a, "__len__"):
        assert len(a) == len(b), (where, len(a), len(b))
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert math.isnan(b), (where, a, b)
    else:
        assert a == b, (where, a, b)


@pytest.mark.parametrize("name", NAMES)
def test_every_message_decodes_alike_in_mcap_and_rclpy(name):
    with open(BAGS / f"{name}.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        n = 0
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            same(deserialize_message(message.data, TYPES[schema.name]), decoded, channel.topic)
            n += 1
        assert n == reader.get_summary().statistics.message_count > 500


def test_each_bag_says_which_episode_it_holds():
    assert {f["reskill.outcome"] for f in FACTS.values()} == {"door open", "door shut"}
    assert json.loads(FACTS["recovered-failure"]["reskill.recoveries"]) == ["(0, 0)"]
    for f in FACTS.values():
        assert f["reskill.seed"] == "5" and f["reskill.estimator"] == "protocol"
    # The episodes bags/README.md names, each the first of its kind the recording found.
    assert {n: FACTS[n]["reskill.episode"] for n in NAMES} == \
        {"recovered-failure": "3", "success": "0", "unrecovered-failure": "3"}


def task_span_s(name):
    """Sim time from the bag's first ground-truth state to its last."""
    with open(BAGS / f"{name}.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        stamps = [d.header.stamp.sec + 1e-9 * d.header.stamp.nanosec for _, _, _, d in
                  reader.iter_decoded_messages(topics=["/reskill/sim/world_state"])]
    return max(stamps) - min(stamps)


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
    assert abs(r["robot_s"] - task_span_s(name)) < 0.02, r["robot_s"]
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
    assert kalman.returncode == 0, kalman.stderr
    k = json.loads(kalman.stdout)
    assert k["estimated"] and k["beliefs_identical"] < k["beliefs_compared"]
    recorded = subprocess.run([str(BIN / "reskill"), "replay", str(BAGS / f"{name}.mcap"),
                               "--model", str(BAGS / "model.json"), "--json",
                               "--recorded-beliefs"], capture_output=True, text=True, timeout=120)
    assert recorded.returncode == 0, recorded.stderr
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
    evaluation = str(ROOT / "config" / "evaluation.yaml")
    r = replay(BAGS / "recovered-failure.mcap", "--params", evaluation)
    assert r.returncode == 0, r.stderr
    [full] = json.loads(r.stdout)["episodes"]

    def replays_what_precedes(r):
        """The part before the damage replays as the whole bag's start did."""
        assert r.returncode == 0, r.stderr
        part = json.loads(r.stdout)
        assert 0 < part["beliefs"] < full["beliefs"]
        assert part["beliefs_compared"] > 0
        assert part["beliefs_identical"] == part["beliefs_compared"]
        [e] = part["episodes"]
        assert 0 < len(e["skills"]) < len(full["skills"])
        assert e["skills"] == full["skills"][: len(e["skills"])], e
        assert e["failures"] == full["failures"][: len(e["failures"])], e
        return part

    cut_part = replays_what_precedes(replay(cut, "--params", evaluation))
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(whole[:300_000] + bytes(5_000) + whole[305_000:])
    r = replay(corrupt)
    assert r.returncode == 0 and "unreadable record" in r.stderr, r.stderr
    # The damage lies before the cut: less of the episode survives it.
    corrupt_part = replays_what_precedes(replay(corrupt, "--params", evaluation))
    assert corrupt_part["beliefs"] < cut_part["beliefs"]
    text = tmp_path / "notes.mcap"
    text.write_text("not a bag")
    r = replay(text)
    assert r.returncode == 2 and "not an MCAP file" in r.stderr, r.stderr
    r = replay(tmp_path / "missing.mcap")
    assert r.returncode == 2 and "missing.mcap" in r.stderr, r.stderr


def rewrite(dst, profile="ros2", facts=None, extra=False, src=BAGS / "success.mcap"):
    """`src` written again by the public MCAP writer: with another header profile, facts
    changed in its rosbag2 metadata, or (`extra`) a topic of a type reskill does not know and
    one in JSON added."""
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        w = Writer(out)
        w.start(profile=profile, library="test_sample_bags")
        schemas = {i: w.register_schema(s.name, s.encoding, s.data)
                   for i, s in summary.schemas.items()}
        channels = {i: w.register_channel(c.topic, c.message_encoding, schemas[c.schema_id],
                                          c.metadata) for i, c in summary.channels.items()}
        first = None
        for _, channel, message in reader.iter_messages():
            first = first or message.log_time
            w.add_message(channels[channel.id], message.log_time, message.data,
                          message.publish_time)
        if extra:
            unknown = w.register_channel("/elsewhere/thing", "cdr", w.register_schema(
                "elsewhere_msgs/msg/Thing", "ros2msg", b"int32 x"))
            w.add_message(unknown, first, b"\x00\x01\x00\x00\x07\x00\x00\x00", first)
            as_json = w.register_channel("/elsewhere/json", "json", 0)
            w.add_message(as_json, first, b'{"x": 7}', first)
        for m in reader.iter_metadata():
            metadata = dict(m.metadata)
            if m.name == "rosbag2" and facts:
                info = yaml.safe_load(metadata["serialized_metadata"])
                info["rosbag2_bagfile_information"]["custom_data"].update(facts)
                metadata["serialized_metadata"] = yaml.safe_dump(info)
            w.add_metadata(m.name, metadata)
        w.finish()
    return dst


def play(path):
    p = start([str(BIN / "reskill"), "play", str(path), "--rate", "50", "--delay", "0"],
              DOMAINS["test_sample_bags"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = p.communicate(timeout=60)
    return p.returncode, out, err


def test_a_bag_of_another_profile_is_refused_by_play_and_replay(tmp_path):
    other = rewrite(tmp_path / "ros1.mcap", profile="ros1")
    r = replay(other)
    assert r.returncode == 2 and 'of profile "ros1", not a rosbag2 bag' in r.stderr, r.stderr
    code, _, err = play(other)
    assert code == 2 and 'of profile "ros1", not a rosbag2 bag' in err, err


def test_topics_of_unknown_types_or_not_in_cdr_are_skipped(tmp_path):
    mixed = rewrite(tmp_path / "mixed.mcap", extra=True)
    code, out, err = play(BAGS / "success.mcap")
    assert code == 0, err
    known = int(out.split()[0])
    code, out, err = play(mixed)
    assert code == 0, err
    assert "/elsewhere/thing: reskill does not know type elsewhere_msgs/msg/Thing: skipped" in err
    assert "/elsewhere/json" in err and "not ros2msg/cdr: skipped" in err, err
    assert int(out.split()[0]) == known, out
    # Replay reads past them to the same episode, every belief as recorded.
    r = replay(mixed)
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["beliefs_identical"] == j["beliefs_compared"] > 500
    assert [e["skills"] for e in j["episodes"]] == [json.loads(FACTS["success"]["reskill.skills"])]


def test_an_unknown_estimator_mode_in_the_metadata_is_refused_naming_it(tmp_path):
    odd = rewrite(tmp_path / "odd.mcap", facts={"reskill.estimator": "clairvoyant"})
    r = replay(odd)
    assert r.returncode == 2 and "reskill.estimator clairvoyant" in r.stderr, r.stderr
    # Told the mode, it replays.
    r = replay(odd, "--params", str(ROOT / "config" / "evaluation.yaml"))
    assert r.returncode == 0, r.stderr
