"""A soak of the node set (README): `reskill launch --model MODEL` with the sim at
real_time_factor 1 (config/sim.yaml, as an arm runs), learned execute_task goals back to back for
--minutes, on ROS domain 88 with DDS on loopback. Run after `cargo build --release` and
`source target/ros/env.sh`:

    python benches/soak.py MODEL.json [--minutes 30] [--door-sensing] [--protocol]

It prints the goals sent, the goals lost (not accepted within a minute, or without a result
within five), RSS per node at the start and the end with the slope, the largest gap in the
/franka/joint_states stream (in its stamps and in arrival time), and the executor's success
rate against the in-process one on the same episodes (`reskill evaluate`, seed 0: goal seed
0 ^ the evaluation stream, as `reskill launch --evaluate` sends them)."""

import argparse
import json
import os
import pathlib
import signal
import subprocess
import time

import rclpy
from rclpy.action import ActionClient
from rclpy.qos import QoSProfile, ReliabilityPolicy

from reskill_msgs.action import ExecuteTask
from sensor_msgs.msg import JointState

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = ROOT / "target" / "release"
DOMAIN = "88"
EVAL_STREAM = 0x6576_616C_0000_0000  # src/results/eval.rs
WARMUP_GOALS = 5
NODES = ["reskill_sim", "reskill_state_estimator", "reskill_precondition_monitor",
         "reskill_failure_classifier", "reskill_skill_executor", "reskill_recovery_trainer"]


def children(pid):
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return {pathlib.Path(os.readlink(f"/proc/{p}/exe")).name: int(p) for p in out.split()}


def rss_mb(pid):
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class Gaps:
    """The largest gap between consecutive joint states: in their stamps and on arrival."""

    def __init__(self):
        self.last = None
        self.stamp_s = 0.0
        self.arrival_s = 0.0
        self.count = 0

    def __call__(self, m):
        t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        now = time.monotonic()
        if self.last is not None:
            # A reset moves the sim's clock back; that is no gap.
            if t >= self.last[0]:
                self.stamp_s = max(self.stamp_s, t - self.last[0])
            self.arrival_s = max(self.arrival_s, now - self.last[1])
        self.last = (t, now)
        self.count += 1


# The in-process belief's estimator (config/evaluation.yaml's, at real time).
PROTOCOL = """reskill_sim:
  ros__parameters:
    perception_rate: 100.0
reskill_state_estimator:
  ros__parameters:
    estimator: protocol
reskill_skill_executor:
  ros__parameters:
    estimator: protocol
"""


def soak(model, minutes, door_sensing, protocol):
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RUST_LOG="error")
    os.environ.update(env)
    params = ROOT / "target" / "soak" / "protocol.yaml"
    params.parent.mkdir(parents=True, exist_ok=True)
    params.write_text(PROTOCOL)
    launch = subprocess.Popen([str(BIN / "reskill"), "launch", "--model", model, "--logs",
                               str(ROOT / "target" / "soak"),
                               *(["--door-sensing"] if door_sensing else []),
                               *(["--params", str(params)] if protocol else [])], env=env,
                              stdout=subprocess.PIPE, text=True)
    line = launch.stdout.readline()
    assert "up and matched" in line, line
    kids = children(launch.pid)
    rclpy.init()
    node = rclpy.create_node("reskill_soak")
    gaps = Gaps()
    node.create_subscription(JointState, "/franka/joint_states", gaps,
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    client = ActionClient(node, ExecuteTask, "/reskill/execute_task")
    assert client.wait_for_server(timeout_sec=30)

    def wait(future, seconds):
        end = time.monotonic() + seconds
        while not future.done() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.01)
        return future.done()

    started = time.monotonic()
    sent = lost = 0
    successes = []
    start_rss = None
    while time.monotonic() - started < 60 * minutes:
        # RSS from after the first goals on: their allocations are warm-up, not growth.
        if sent == WARMUP_GOALS:
            start_rss, warm = {n: rss_mb(kids[n]) for n in NODES}, time.monotonic()
        goal = ExecuteTask.Goal(strategy="learned", reset=True, seed=EVAL_STREAM,
                                episode=sent, sigma=0.02)
        sent += 1
        handle = client.send_goal_async(goal)
        if not wait(handle, 60) or not handle.result().accepted:
            lost += 1
            continue
        result = handle.result().get_result_async()
        if not wait(result, 300):
            lost += 1
            continue
        successes.append(result.result().result.success)
    assert start_rss is not None, f"fewer than {WARMUP_GOALS} goals in {minutes} min"
    hours = (time.monotonic() - warm) / 3600
    end_rss = {n: rss_mb(kids[n]) for n in NODES}
    node.destroy_node()
    rclpy.shutdown()
    launch.send_signal(signal.SIGINT)
    launch.wait(timeout=30)
    evaluated = subprocess.run([str(BIN / "reskill"), "evaluate", "--model", model, "--seeds",
                                "1", "--episodes", str(sent), "--json"], capture_output=True,
                               text=True, check=True)
    in_process = json.loads(evaluated.stdout)["strategies"]["learned"]["success_rate"]
    print(f"{minutes} min at real_time_factor 1: {sent} goals sent, {lost} lost, "
          f"{len(successes)} finished")
    print(f"  RSS after the first {WARMUP_GOALS} goals -> at the end (slope):")
    for n in NODES:
        print(f"  {n:<30} RSS {start_rss[n]:5.1f} -> {end_rss[n]:5.1f} MB "
              f"({(end_rss[n] - start_rss[n]) / hours:+.2f} MB/h)")
    print(f"  joint states: {gaps.count}, largest gap {1000 * gaps.stamp_s:.0f} ms in their "
          f"stamps, {1000 * gaps.arrival_s:.0f} ms on arrival")
    rate = sum(successes) / max(len(successes), 1)
    print(f"  learned success through the nodes (the executor's belief) {100 * rate:.1f} %, "
          f"in-process on the same {sent} episodes {100 * in_process:.1f} %")


if __name__ == "__main__":
    a = argparse.ArgumentParser()
    a.add_argument("model")
    a.add_argument("--minutes", type=float, default=30.0)
    a.add_argument("--door-sensing", action="store_true",
                   help="the estimator takes the door's angles from the sim, as in-process")
    a.add_argument("--protocol", action="store_true",
                   help="the evaluation protocol's estimator (perception at 100 Hz), as in-process")
    args = a.parse_args()
    soak(args.model, args.minutes, args.door_sensing, args.protocol)
