"""The fuzzer over DDS (tests/ros/fuzz.py) at a large size (README): `reskill launch` with the
sample model and the sim in lockstep (config/evaluation.yaml) on ROS domain 87 with DDS on
loopback, one storm of --count inputs (at most --seconds), then a normal goal. Run after
`cargo build --release` and `source target/ros/env.sh`:

    python benches/fuzz.py [--count 20000] [--seconds 900] [--seed 1]

It prints, as JSON, the inputs sent by kind, the refusals, what was taken (goals, parameters),
the executor's commands seen and its largest step, the problems (broken promises: an input left
unanswered, a refusal without a reason, a command out of the box or too fast), the nodes that
died or were restarted, and whether the normal goal afterwards opened the door."""

import argparse
import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

import rclpy
from rclpy.action import ActionClient

from reskill_msgs.action import ExecuteTask

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "ros"))
from fuzz import NODES, Fuzzer  # noqa: E402

BIN = ROOT / "target" / "release"
DOMAIN = "87"


def children(pid):
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return {pathlib.Path(os.readlink(f"/proc/{p}/exe")).name: int(p) for p in out.split()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=20000)
    ap.add_argument("--seconds", type=float, default=900)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rate", type=float, default=200.0, help="inputs a second")
    args = ap.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RUST_LOG="error")
    os.environ.update(ROS_DOMAIN_ID=DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    logs = ROOT / "target" / "fuzz-logs"
    launch = subprocess.Popen([str(BIN / "reskill"), "launch", "--model",
                               str(ROOT / "bags" / "model.json"), "--logs", str(logs),
                               "--params", str(ROOT / "config" / "evaluation.yaml")], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = launch.stdout.readline()
        assert "up and matched" in line, line
        rclpy.init()
        node = rclpy.create_node("reskill_fuzz_bench")
        before = children(launch.pid)
        with tempfile.TemporaryDirectory() as record:
            storm = Fuzzer(node, args.seed).run(args.count, args.seconds,
                                                pathlib.Path(record) / "storm.mcap", args.rate)
        after = children(launch.pid)
        client = ActionClient(node, ExecuteTask, "/reskill/execute_task")
        assert client.wait_for_server(timeout_sec=20)
        sent = client.send_goal_async(ExecuteTask.Goal(strategy="learned", reset=True, seed=7,
                                                       episode=6, sigma=0.0))
        rclpy.spin_until_future_complete(node, sent, timeout_sec=30)
        r = sent.result().get_result_async()
        rclpy.spin_until_future_complete(node, r, timeout_sec=120)
        report = storm.summary()
        report["nodes restarted"] = sorted(x for x in NODES if before.get(x) != after.get(x))
        report["normal goal afterwards"] = (r.result().result.message or "opened the door") \
            if r.done() else "no result"
        print(json.dumps(report, indent=1))
    finally:
        launch.send_signal(signal.SIGINT)
        try:
            _, err = launch.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            launch.kill()
            _, err = launch.communicate()
        died = [line for line in err.splitlines() if "died" in line]
        print(json.dumps({"launch exit": launch.returncode, "nodes died": died}))


if __name__ == "__main__":
    main()
