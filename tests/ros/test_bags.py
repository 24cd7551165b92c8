"""`reskill record` from the sim and the state estimator over DDS, read back by the public
Python MCAP readers (mcap, mcap-ros2-support) and by rclpy's deserializer: rosbag2's profile,
schemas, channels, QoS metadata, zstd chunks, statistics and the rosbag2 metadata record; a
recorder killed mid-recording leaves its completed chunks readable; bad input is refused."""

import json
import signal
import struct
import sys
import subprocess

import pytest
import yaml
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.records import Channel, Message
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from reskill_msgs.msg import Belief, WorldState
from sensor_msgs.msg import JointState

from conftest import BIN, ROOT, Sim, start, wait_for

TOPICS = {
    "/franka/joint_states": JointState,
    "/franka_robot_state_broadcaster/current_pose": PoseStamped,
    "/reskill/perception/handle_pose": PoseWithCovarianceStamped,
    "/reskill/sim/world_state": WorldState,
    "/reskill/belief": Belief,
}
TYPES = {
    "/franka/joint_states": "sensor_msgs/msg/JointState",
    "/franka_robot_state_broadcaster/current_pose": "geometry_msgs/msg/PoseStamped",
    "/reskill/perception/handle_pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "/reskill/sim/world_state": "reskill_msgs/msg/WorldState",
    "/reskill/belief": "reskill_msgs/msg/Belief",
}


@pytest.fixture(scope="module")
def streams(ros_domain, tmp_path_factory):
    """The sim at real time and the state estimator, publishing every topic above."""
    logs = tmp_path_factory.mktemp("bag_nodes")
    sim = Sim(ros_domain, "--params", str(ROOT / "config" / "sim.yaml"))
    with open(logs / "estimator.log", "w") as err:
        est = start([str(BIN / "reskill_state_estimator"), "--params",
                     str(ROOT / "config" / "nodes.yaml")], ros_domain,
                    stdout=subprocess.DEVNULL, stderr=err)
    yield
    est.terminate()
    est.wait(timeout=10)
    sim.stop()


def record(ros_domain, out, *args):
    return start([str(BIN / "reskill"), "record", "--out", str(out), "--topics",
                  ",".join(TOPICS), *args], ros_domain, stdout=subprocess.PIPE,
                 stderr=subprocess.PIPE)


def test_a_recorded_bag_reads_in_the_mcap_readers_and_rclpy(ros_domain, streams, tmp_path):
    out = tmp_path / "run.mcap"
    p = record(ros_domain, out, "--duration", "6")
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 0, stderr
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        assert {c.topic for c in summary.channels.values()} == set(TOPICS)
        for c in summary.channels.values():
            schema = summary.schemas[c.schema_id]
            assert schema.encoding == "ros2msg" and c.message_encoding == "cdr"
            assert schema.name == TYPES[c.topic]
            qos = yaml.safe_load(c.metadata["offered_qos_profiles"])
            assert qos[0]["reliability"] == 1, qos
        assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
        counts = summary.statistics.channel_message_counts
        by_topic = {summary.channels[k].topic: n for k, n in counts.items()}
        # Joint states come at the 100 Hz physics rate for at least 4 of the 6 s.
        assert by_topic["/franka/joint_states"] > 400, by_topic
        assert all(n > 0 for n in by_topic.values()), by_topic
        decoded = 0
        for schema, channel, message, ros_msg in reader.iter_decoded_messages():
            ours = deserialize_message(message.data, TOPICS[channel.topic])
            assert ours.header.stamp.sec == ros_msg.header.stamp.sec
            assert ours.header.stamp.nanosec == ros_msg.header.stamp.nanosec
            if channel.topic == "/reskill/belief":
                assert list(ours.state) == list(ros_msg.state)
                assert list(ours.names)[:2] == ["q1", "q2"]
            if channel.topic == "/franka/joint_states":
                assert list(ours.position) == list(ros_msg.position)
            assert message.log_time >= message.publish_time - 10**9
            decoded += 1
        assert decoded == sum(counts.values())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        info = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
        bag = info["rosbag2_bagfile_information"]
        assert bag["storage_identifier"] == "mcap" and bag["message_count"] == decoded
        listed = {t["topic_metadata"]["name"]: t["message_count"]
                  for t in bag["topics_with_message_count"]}
        assert listed == by_topic
    # What the recorder printed agrees.
    assert f"{decoded} messages" in stdout


def complete_messages(path):
    """The messages of a bag that ends without its summary (a killed recorder, a cut file):
    every one in its complete chunks, decoded by rclpy, as (topic, message)."""
    topics, messages = {}, []
    with open(path, "rb") as f:
        try:
            for r in StreamReader(f).records:
                if isinstance(r, Channel):
                    topics[r.id] = r.topic
                elif isinstance(r, Message):
                    topic = topics[r.channel_id]
                    messages.append((topic, deserialize_message(r.data, TOPICS[topic])))
        except (EndOfFile, RecordLengthLimitExceeded, struct.error):
            # Where the file stops: in a record, in a record's length (the reader's struct
            # unpack then fails), or in the chunk being written (its length field still the
            # placeholder the writer fills in when the chunk closes).
            pass
    return messages


def played(path, *args):
    """`reskill play` on the playback domain: its exit status, the count it says it played and
    its stderr."""
    player = start([str(BIN / "reskill"), "play", str(path), *args], PLAY_DOMAIN,
                   stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    said, err = player.communicate(timeout=60)
    return player.returncode, int(said.split()[0]) if said else None, err


def test_a_killed_recorder_leaves_its_completed_chunks_readable(ros_domain, streams, tmp_path):
    out = tmp_path / "killed.mcap"
    p = record(ros_domain, out)
    # Chunks are flushed every second: kill it once a few are on disk.
    wait_for(lambda: out.exists() and out.stat().st_size > 200_000, 30, "the recorder's chunks")
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=10)
    messages = complete_messages(out)
    assert len(messages) > 100, len(messages)
    assert {t for t, _ in messages} == set(TOPICS)
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
              for t, m in messages if t == "/franka/joint_states"]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    # Played, it gives every complete message and says where it stopped.
    status, n, err = played(out, "--rate", "20", "--delay", "0")
    assert status == 0 and "unreadable record" in err, err
    assert n == len(messages), (n, len(messages))
    # Replayed through a model: without the gripper's states (not among the topics recorded
    # here) it judges the recorded beliefs, every one in the completed chunks.
    r = subprocess.run([str(BIN / "reskill"), "replay", str(out), "--model",
                        str(ROOT / "bags" / "model.json"), "--json", "--params",
                        str(ROOT / "config" / "nodes.yaml")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and "unreadable record" in r.stderr, r.stderr
    assert "judging the recorded beliefs" in r.stderr, r.stderr
    report = json.loads(r.stdout)
    beliefs = sum(t == "/reskill/belief" for t, _ in messages)
    assert not report["estimated"] and report["beliefs"] == beliefs > 0, (report, beliefs)
    assert sum(report["failure"].values()) == beliefs - len(report["refused"]), report


@pytest.mark.parametrize("args, needle", [
    (["--out", "/tmp/x.mcap", "--topics", "/no/such/topic"], "/no/such/topic"),
    (["--out", "/tmp/x.mcap", "--duration", "-1"], "--duration"),
    (["--out", "/no/such/dir/x.mcap", "--duration", "1"], "/no/such/dir/x.mcap"),
])
def test_bad_input_is_refused_naming_it(ros_domain, args, needle):
    p = start([str(BIN / "reskill"), "record", *args], ros_domain, stdout=subprocess.PIPE,
              stderr=subprocess.PIPE)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 2 and needle in err, err


def test_a_bag_already_there_is_not_written_over(ros_domain, tmp_path):
    kept = tmp_path / "kept.mcap"
    kept.write_bytes(b"what was here")
    p = start([str(BIN / "reskill"), "record", "--out", str(kept), "--duration", "1"],
              ros_domain, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 2 and "exists already" in err, err
    assert kept.read_bytes() == b"what was here"


# Playback goes to a domain of its own, apart from the live streams (Fast DDS takes <= 232).
PLAY_DOMAIN = 229

SUBSCRIBER = """
import sys, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from reskill_msgs.msg import Belief
from rosgraph_msgs.msg import Clock
rclpy.init()
n = rclpy.create_node("play_listener")
got = {"belief": 0, "clock": 0, "last_clock": 0}
qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
n.create_subscription(Belief, "/reskill/belief", lambda m: got.__setitem__("belief", got["belief"] + 1), qos)
def on_clock(m):
    got["clock"] += 1
    got["last_clock"] = m.clock.sec * 10**9 + m.clock.nanosec
n.create_subscription(Clock, "/clock", on_clock, qos)
print("ready", flush=True)
end = time.monotonic() + float(sys.argv[1]) if len(sys.argv) > 1 else time.monotonic() + 25
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.05)
print(got["belief"], got["clock"], got["last_clock"], flush=True)
"""


def test_a_bag_plays_back_with_clock_on_another_domain(ros_domain, streams, tmp_path):
    out = tmp_path / "play.mcap"
    p = start([str(BIN / "reskill"), "record", "--out", str(out), "--topics",
               "/reskill/belief,/reskill/sim/world_state", "--duration", "3"], ros_domain,
              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.communicate(timeout=60)
    assert p.returncode == 0
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {summary.channels[k].topic: n
              for k, n in summary.statistics.channel_message_counts.items()}
    end_ns = summary.statistics.message_end_time
    listener = start([sys.executable, "-c", SUBSCRIBER, "15"], PLAY_DOMAIN, stdout=subprocess.PIPE,
                     stderr=subprocess.PIPE)
    assert listener.stdout.readline().strip() == "ready"
    # The player's delay is the matching time any new ROS 2 publisher needs; every belief
    # heard below says it sufficed.
    status, n, err = played(out, "--rate", "2", "--delay", "3")
    assert status == 0, err
    assert n == sum(counts.values())
    heard, _ = listener.communicate(timeout=60)
    beliefs, clocks, last_clock = map(int, heard.split())
    assert beliefs == counts["/reskill/belief"], (beliefs, counts)
    assert clocks >= beliefs and last_clock == end_ns


def test_a_cut_off_bag_plays_what_it_has_and_other_files_are_refused(ros_domain, streams,
                                                                      tmp_path):
    out = tmp_path / "whole.mcap"
    p = start([str(BIN / "reskill"), "record", "--out", str(out), "--topics",
               "/reskill/belief", "--duration", "3"], ros_domain, stdout=subprocess.PIPE,
              stderr=subprocess.PIPE)
    p.communicate(timeout=60)
    assert p.returncode == 0
    cut = tmp_path / "cut.mcap"
    data = out.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    with open(out, "rb") as f:
        total = make_reader(f).get_summary().statistics.message_count
    # Playback reaches the cut: every message before it, none after.
    before = len(complete_messages(cut))
    assert 0 < before < total, (before, total)
    status, n, err = played(cut, "--rate", "10", "--delay", "0")
    assert status == 0 and "unreadable record" in err, err
    assert n == before, (n, before)
    text = tmp_path / "notes.mcap"
    text.write_text("not a bag")
    for args, needle in [([str(text)], "not an MCAP file"),
                         ([str(out), "--rate", "0"], "--rate"),
                         ([str(tmp_path / "absent.mcap")], "absent.mcap")]:
        status, _, err = played(*args)
        assert status == 2 and needle in err, err
