"""`reskill record` at 1 kHz (README): an rclpy publisher streams JointState on
/franka/joint_states at 1 kHz (as franka_ros2's joint state broadcaster does on a real Panda)
beside the sim and the state estimator at real time (their joint states, poses, perception,
ground truth and beliefs), `reskill record` records every topic it knows for 60 s, and the bag
is read back: messages of the 1 kHz stream published against recorded, and the bag's size per
minute. Run after `cargo build --release` and `source target/ros/env.sh`:

    python benches/record.py [SECONDS]

ROS domain 175, DDS on loopback."""

import os
import pathlib
import subprocess
import sys
import tempfile
import time

import rclpy
from mcap.reader import make_reader
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = ROOT / "target" / "release"
SECONDS = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0

env = dict(os.environ, ROS_DOMAIN_ID="85", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
           RUST_LOG="error")
os.environ.update(env)
nodes = [subprocess.Popen([str(BIN / "reskill_sim"), "--params", str(ROOT / "config/sim.yaml")],
                          env=env, stderr=subprocess.DEVNULL),
         subprocess.Popen([str(BIN / "reskill_state_estimator"), "--params",
                           str(ROOT / "config/nodes.yaml")], env=env, stderr=subprocess.DEVNULL)]
out = pathlib.Path(tempfile.mkdtemp()) / "record.mcap"
rclpy.init()
node = rclpy.create_node("reskill_record_bench")
pub = node.create_publisher(JointState, "/franka/joint_states",
                            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
rec = subprocess.Popen([str(BIN / "reskill"), "record", "--out", str(out)], env=env,
                       stdout=subprocess.PIPE, text=True)
deadline = time.monotonic() + 10
while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
    time.sleep(0.05)  # the recorder's and the estimator's subscriptions
time.sleep(1.0)
sent = 0
t0 = time.perf_counter()
while time.perf_counter() - t0 < SECONDS:
    m = JointState(name=[f"bench_joint{i}" for i in range(1, 8)], position=[0.1 * sent] * 7)
    m.header.frame_id = "bench"
    m.header.stamp.sec, m.header.stamp.nanosec = sent // 1000, (sent % 1000) * 1_000_000
    pub.publish(m)
    sent += 1
    next_at = t0 + sent / 1000.0
    while time.perf_counter() < next_at:
        pass
rate = sent / (time.perf_counter() - t0)
time.sleep(1.0)
rec.send_signal(2)
rec.wait(timeout=30)
for p in nodes:
    p.terminate()
    p.wait(timeout=10)
with open(out, "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    got = sum(1 for _, ch, msg in reader.iter_messages(topics=["/franka/joint_states"])
              if b"bench" in msg.data[:40])
    total = summary.statistics.message_count
size = out.stat().st_size
print(f"1 kHz stream: {sent} published at {rate:.0f} Hz, {got} recorded, {sent - got} lost")
print(f"bag: {total} messages in all, {size / 1e6:.1f} MB for {SECONDS:.0f} s: "
      f"{size / 1e6 * 60 / SECONDS:.1f} MB per minute (zstd chunks)")
node.destroy_node()
rclpy.shutdown()
