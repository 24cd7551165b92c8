"""Latency of the equilibrium pose from rclpy to the sim's controller, and the joint-state
stream's gaps, at real_time_factor 1. Run after `source target/ros/env.sh`:

    python benches/ros_latency.py [COMMANDS]

Starts reskill_sim on its own ROS domain, publishes COMMANDS (default 10,000) equilibrium poses
10-13 ms apart (alternating 1 mm steps), and times each from publish to the first
`last_desired_pose` (published with every joint state) that carries it. Prints p50/p99 and the
largest gaps between joint-state messages, and the sim's CPU share and RSS from /proc."""

import os
import statistics
import sys
import time

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "ros"))
from conftest import Sim, wait_for  # noqa: E402

N = int(sys.argv[1]) if len(sys.argv) > 1 else 10_000
DOMAIN = 87
os.environ.update(ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
sim = Sim(DOMAIN)
rclpy.init()
node = rclpy.create_node("reskill_latency_bench")
qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
pending = {}
latencies = []
arrivals = []


def on_desired(m):
    key = round(m.pose.position.x, 9)
    if key in pending:
        latencies.append(time.perf_counter() - pending.pop(key))


def on_joints(_):
    arrivals.append(time.perf_counter())


node.create_subscription(PoseStamped, "/franka_robot_state_broadcaster/last_desired_pose", on_desired, qos)
node.create_subscription(JointState, "/franka/joint_states", on_joints, qos)
current = []
node.create_subscription(PoseStamped, "/franka_robot_state_broadcaster/current_pose", current.append, qos)
pub = node.create_publisher(PoseStamped, "/cartesian_impedance_example_controller/equilibrium_pose", qos)
wait_for(lambda: current and pub.get_subscription_count() > 0, what="the sim", spin=node)


def proc_stats(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    ticks = int(fields[11]) + int(fields[12])
    with open(f"/proc/{pid}/status") as f:
        rss = next(int(l.split()[1]) for l in f if l.startswith("VmRSS"))
    return ticks / os.sysconf("SC_CLK_TCK"), rss / 1024


time.sleep(2)
cpu0, idle_rss = proc_stats(sim.proc.pid)
wall0 = time.perf_counter()
base = current[-1].pose
arrivals.clear()
next_send = time.perf_counter()
for i in range(N):
    m = PoseStamped()
    m.header.frame_id = "panda_link0"
    m.pose = base
    m.pose.position.x = round(base.position.x + (0.001 if i % 2 else -0.001) + i * 1e-9, 9)
    while time.perf_counter() < next_send:
        rclpy.spin_once(node, timeout_sec=0.001)
    pending[round(m.pose.position.x, 9)] = time.perf_counter()
    pub.publish(m)
    # 10-13 ms apart, so that commands meet the 10 ms physics step at every phase.
    next_send += 0.010 + (i * 7919 % 3000) * 1e-6
end = time.perf_counter() + 1
while time.perf_counter() < end:
    rclpy.spin_once(node, timeout_sec=0.01)
cpu1, rss = proc_stats(sim.proc.pid)
wall = time.perf_counter() - wall0
gaps = sorted(b - a for a, b in zip(arrivals, arrivals[1:]))
q = statistics.quantiles(latencies, n=100)
print(f"commands {N}, seen {len(latencies)}")
print(f"latency rclpy -> controller target: p50 {q[49]*1e3:.2f} ms, p99 {q[98]*1e3:.2f} ms")
print(f"joint states over {arrivals[-1]-arrivals[0]:.0f} s: {len(arrivals)} messages, "
      f"median gap {statistics.median(gaps)*1e3:.1f} ms, largest {gaps[-1]*1e3:.1f} ms, "
      f"gaps > 20 ms: {sum(g > 0.02 for g in gaps)}")
print(f"sim CPU share at real_time_factor 1: {100*(cpu1-cpu0)/wall:.1f} % of a core; "
      f"RSS idle {idle_rss:.1f} MB, after {rss:.1f} MB")
sim.stop()
rclpy.try_shutdown()
