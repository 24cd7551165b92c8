"""The node set's RSS and CPU per node at real_time_factor 1, idle and running learned
episodes (README; the latencies are nodes/examples/node_set_bench.rs, from a Rust peer, since
an rclpy peer cannot keep up with 1 kHz beliefs). Run after `cargo build --release` and
`source target/ros/env.sh`:

    python benches/node_set.py MODEL.json [--episodes 3] [--no-view]

It starts `reskill launch --model MODEL` on ROS domain 176 (DDS on loopback), lets the set idle
20 s, then runs learned episodes at sigma 2 cm through /reskill/execute_task. `--no-view` runs
the set with nothing published for a viewer (benches/no-view.yaml), for the view's cost."""

import argparse
import os
import pathlib
import signal
import subprocess
import time

import rclpy
from rclpy.action import ActionClient

from reskill_msgs.action import ExecuteTask

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = ROOT / "target" / "release"
DOMAIN = "86"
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


def at_real_time(model, seconds=20.0, episodes=3, extra=()):
    """RSS and CPU per node at real_time_factor 1: idle, then running learned episodes."""
    p = launch(model, *extra)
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


if __name__ == "__main__":
    a = argparse.ArgumentParser()
    a.add_argument("model")
    a.add_argument("--episodes", type=int, default=3)
    a.add_argument("--no-view", action="store_true")
    args = a.parse_args()
    extra = ("--params", str(ROOT / "benches" / "no-view.yaml")) if args.no_view else ()
    at_real_time(args.model, episodes=args.episodes, extra=extra)
