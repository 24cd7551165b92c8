"""The node set's figures (README): idle RSS of each node, CPU of the whole set at
real_time_factor 1, belief in -> symbolic state out and failure state -> recovery command out
(p50, p99). Run after `cargo build --release` and `source target/ros/env.sh`:

    python benches/node_set.py MODEL.json [--episodes 30]

It starts `reskill launch --model MODEL` on ROS domain 176 (DDS on loopback). The set idles 20 s
at real_time_factor 1 for RSS and CPU; then, in lockstep (config/evaluation.yaml), learned
episodes at sigma 2 cm until their failures give the recovery latencies: from the symbolic state
that judged a belief a failure (as rclpy receives it) to the first equilibrium pose of the
recovery the executor chose from it."""

import argparse
import os
import pathlib
import signal
import statistics
import subprocess
import time

import rclpy
from rclpy.action import ActionClient
from rclpy.qos import QoSProfile, ReliabilityPolicy

from geometry_msgs.msg import PoseStamped
from reskill_msgs.action import ExecuteTask
from reskill_msgs.msg import Belief, SkillEvent, SymbolicState

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = ROOT / "target" / "release"
DOMAIN = "176"
QOS = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
NODES = ["reskill_sim", "reskill_state_estimator", "reskill_precondition_monitor",
         "reskill_failure_classifier", "reskill_skill_executor", "reskill_recovery_trainer"]


def children(pid):
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    pids = [int(p) for p in out.split()]
    return {pathlib.Path(os.readlink(f"/proc/{p}/exe")).name: p for p in pids}


def rss_mb(pid):
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def cpu_s(pid):
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def launch(model, *extra):
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RUST_LOG="error")
    p = subprocess.Popen([str(BIN / "reskill"), "launch", "--model", model, "--logs",
                          str(ROOT / "target" / "bench-node-set"), *extra], env=env,
                         stdout=subprocess.PIPE, text=True)
    line = p.stdout.readline()
    assert "up and matched" in line, line
    return p


def stop(p):
    p.send_signal(signal.SIGINT)
    p.wait(timeout=30)


def cpu_shares(kids, work, what):
    c0 = {n: cpu_s(k) for n, k in kids.items()}
    t0 = time.monotonic()
    work()
    wall = time.monotonic() - t0
    c1 = {n: cpu_s(k) for n, k in kids.items()}
    print(f"{what}, over {wall:.0f} s:")
    total = 0.0
    for n in NODES:
        share = 100 * (c1[n] - c0[n]) / wall
        total += share
        print(f"  {n:<30} RSS {rss_mb(kids[n]):5.1f} MB  CPU {share:5.1f} % of a core")
    print(f"  the whole set: CPU {total:.1f} % of a core (of 200 %)")


def at_real_time(model, seconds=20.0, episodes=3):
    """RSS and CPU per node at real_time_factor 1: idle, then running open-loop episodes."""
    p = launch(model)
    time.sleep(5.0)
    kids = children(p.pid)
    cpu_shares(kids, lambda: time.sleep(seconds), "idle at real_time_factor 1 (no goal)")
    os.environ["ROS_DOMAIN_ID"] = DOMAIN
    rclpy.init()
    n = rclpy.create_node("reskill_bench_peer")
    client = ActionClient(n, ExecuteTask, "/reskill/execute_task")
    assert client.wait_for_server(timeout_sec=20)

    def run():
        for i in range(episodes):
            f = client.send_goal_async(ExecuteTask.Goal(strategy="learned", reset=True, seed=3,
                                                        episode=i, sigma=0.02))
            rclpy.spin_until_future_complete(n, f, timeout_sec=30)
            r = f.result().get_result_async()
            rclpy.spin_until_future_complete(n, r, timeout_sec=120)
    cpu_shares(kids, run, f"{episodes} learned episodes at real_time_factor 1")
    n.destroy_node()
    rclpy.shutdown()
    stop(p)


def latencies(model, episodes):
    os.environ["ROS_DOMAIN_ID"] = DOMAIN
    p = launch(model, "--params", str(ROOT / "config" / "evaluation.yaml"))
    rclpy.init()
    n = rclpy.create_node("reskill_bench_peer")
    got = {"belief": {}, "symbolic": {}, "failure": {}, "events": [], "poses": []}

    def on_belief(m):
        got["belief"][(m.header.stamp.sec, m.header.stamp.nanosec)] = time.perf_counter()

    def on_symbolic(m):
        k = (m.header.stamp.sec, m.header.stamp.nanosec)
        got["symbolic"][k] = time.perf_counter()
        if m.failure:
            got["failure"][k] = time.perf_counter()

    n.create_subscription(Belief, "/reskill/belief", on_belief, QOS)
    n.create_subscription(SymbolicState, "/reskill/symbolic_state", on_symbolic, QOS)
    n.create_subscription(SkillEvent, "/reskill/skill_events",
                          lambda m: got["events"].append((time.perf_counter(), m)), QOS)
    n.create_subscription(PoseStamped, "/cartesian_impedance_example_controller/equilibrium_pose",
                          lambda m: got["poses"].append(time.perf_counter()), QOS)
    client = ActionClient(n, ExecuteTask, "/reskill/execute_task")
    assert client.wait_for_server(timeout_sec=20)
    recovery_latency = []
    t0 = time.monotonic()
    for i in range(episodes):
        feedback = []
        f = client.send_goal_async(ExecuteTask.Goal(strategy="learned", reset=True, seed=11,
                                                    episode=i, sigma=0.02),
                                   feedback_callback=lambda m: feedback.append(
                                       (time.perf_counter(), m.feedback)))
        rclpy.spin_until_future_complete(n, f, timeout_sec=30)
        r = f.result().get_result_async()
        rclpy.spin_until_future_complete(n, r, timeout_sec=120)
        for t, fb in feedback:
            if fb.failure_mode < 0:
                continue
            s = fb.symbolic_state.header.stamp
            judged = got["failure"].get((s.sec, s.nanosec))
            first_pose = next((x for x in got["poses"] if x > t), None)
            if judged is not None and first_pose is not None:
                recovery_latency.append(first_pose - judged)
    wall = time.monotonic() - t0
    belief_latency = [got["symbolic"][k] - t for k, t in got["belief"].items()
                      if k in got["symbolic"]]
    print(f"belief in -> symbolic state out ({len(belief_latency)} beliefs): "
          f"p50 {1e3 * pct(belief_latency, 0.5):.2f} ms, p99 {1e3 * pct(belief_latency, 0.99):.2f} ms")
    if recovery_latency:
        print(f"failure state -> recovery command ({len(recovery_latency)} failures): "
              f"p50 {1e3 * pct(recovery_latency, 0.5):.1f} ms, "
              f"p99 {1e3 * pct(recovery_latency, 0.99):.1f} ms")
    print(f"{episodes} learned episodes through the nodes in {wall:.1f} s "
          f"({60 * episodes / wall:.0f} episodes/min)")
    n.destroy_node()
    rclpy.shutdown()
    stop(p)


if __name__ == "__main__":
    a = argparse.ArgumentParser()
    a.add_argument("model")
    a.add_argument("--episodes", type=int, default=30)
    args = a.parse_args()
    at_real_time(args.model)
    latencies(args.model, args.episodes)
