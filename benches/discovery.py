"""How often an rclpy peer misses a node of the set: `reskill launch` again and again, and each
time a new rclpy participant, created as soon as the set is up and matched (as the tests do),
waits up to 20 s for every node and the trainer's /reskill/load_model. On a miss it prints what
the peer saw, what a second, fresh rclpy process sees, and each node's UDP sockets with their
receive queues. Run from the repository with the ROS environment sourced:

    python benches/discovery.py [launches] [first domain] [domains] [after|before]

With `before`, the peer is created before each launch starts (as a test module's peer is when
it starts its nodes), so it sees every node join.

It stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and on domains 60-69 by default,
apart from the tests' 11-50. It stops by itself."""

import ctypes
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

import rclpy
import rclpy.executors
from reskill_msgs.srv import LoadModel

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = ROOT / "target" / "release"
NODES = {"reskill_sim", "reskill_state_estimator", "reskill_precondition_monitor",
         "reskill_failure_classifier", "reskill_skill_executor", "reskill_recovery_trainer"}
FRESH = """
import rclpy, sys
from reskill_msgs.srv import LoadModel
rclpy.init(); n = rclpy.create_node('fresh_peer')
print(n.create_client(LoadModel, '/reskill/load_model').wait_for_service(timeout_sec=15))
"""


def die_with_parent():
    ctypes.CDLL("libc.so.6").prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def sockets(pid):
    out = subprocess.run(["ss", "-uanp"], capture_output=True, text=True).stdout
    return " ".join(f"{line.split()[3]}(queued {line.split()[1]})" for line in out.splitlines()
                    if f"pid={pid}," in line)


def launch(i, env, logs):
    """`reskill launch` on the bags' model, returned once it says the set is up."""
    p = subprocess.Popen([str(BIN / "reskill"), "launch", "--logs", str(logs / str(i)),
                          "--model", str(ROOT / "bags" / "model.json"), "--params",
                          str(ROOT / "config" / "evaluation.yaml")], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         preexec_fn=die_with_parent)
    p.stdout.readline()
    return p


def main():
    launches = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    first = int(sys.argv[2]) if len(sys.argv) > 2 else 60
    spread = int(sys.argv[3]) if len(sys.argv) > 3 else 10
    peer_first = len(sys.argv) > 4 and sys.argv[4] == "before"
    logs = pathlib.Path(tempfile.mkdtemp(prefix="reskill-discovery-"))
    misses = 0
    for i in range(launches):
        d = first + i % spread
        env = dict(os.environ, RUST_LOG="error", ROS_DOMAIN_ID=str(d),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        if not peer_first:
            p = launch(i, env, logs)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=d)
        node = rclpy.create_node("discovery_peer", context=ctx)
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        if peer_first:
            p = launch(i, env, logs)
        load = node.create_client(LoadModel, "/reskill/load_model")
        t0 = time.monotonic()
        seen = set()
        while time.monotonic() - t0 < 20:
            ex.spin_once(timeout_sec=0.05)
            seen = set(node.get_node_names())
            if NODES <= seen and load.service_is_ready():
                break
        took = time.monotonic() - t0
        missing = sorted(NODES - seen) + ([] if load.service_is_ready() else ["/reskill/load_model"])
        print(f"launch {i} domain {d}: {'all seen' if not missing else 'MISSED'} in {took:.2f} s",
              flush=True)
        if missing:
            misses += 1
            print(f"  missing: {missing}", flush=True)
            fresh = subprocess.run([sys.executable, "-c", FRESH], env=env, capture_output=True,
                                   text=True)
            print(f"  a fresh rclpy process sees /reskill/load_model: {fresh.stdout.strip()}",
                  flush=True)
            for k in subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True,
                                    text=True).stdout.split():
                name = pathlib.Path(f"/proc/{k}/cmdline").read_text().split("\0")[0]
                print(f"  {os.path.basename(name)}: {sockets(k)}", flush=True)
        node.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)
        p.send_signal(signal.SIGINT)
        try:
            p.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
    print(f"{misses} of {launches} launches had a node the peer missed")


if __name__ == "__main__":
    main()
