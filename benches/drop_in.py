"""The node set on an arm that is not reskill_sim: `reskill launch --no-sim` against the
franka_bringup stand-in (tests/ros/franka_standin.py) with its handle detector's noise at
`sigma`, and `episodes` goals per strategy, the stand-in reset before each (its door shut, the
arm at the start). Prints each strategy's believed and true successes (the true ones from the
stand-in's door angles). Run from the repository with the ROS environment sourced:

    python benches/drop_in.py [sigma] [episodes] [domain]

It stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and on domain 79 by default, and
stops by itself."""

import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

import rclpy
import rclpy.executors
from rclpy.action import ActionClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from reskill_msgs.action import ExecuteTask
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = ROOT / "target" / "release"


def spin(ex, predicate, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.02)
        if predicate():
            return True
    raise TimeoutError


def main():
    sigma = float(sys.argv[1]) if len(sys.argv) > 1 else 0.02
    episodes = int(sys.argv[2]) if len(sys.argv) > 2 else 10
    domain = int(sys.argv[3]) if len(sys.argv) > 3 else 79
    env = dict(os.environ, RUST_LOG="error", ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    standin = subprocess.Popen([sys.executable, str(ROOT / "tests" / "ros" / "franka_standin.py"),
                                str(sigma), "1"], env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True)
    standin.stdout.readline()
    launch = subprocess.Popen([str(BIN / "reskill"), "launch", "--no-sim", "--logs",
                               tempfile.mkdtemp(prefix="reskill-drop-in-"), "--model",
                               str(ROOT / "bags" / "model.json")], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    print(launch.stdout.readline().strip(), flush=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("drop_in_bench", context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    truth = []
    node.create_subscription(JointState, "/standin/door_state", truth.append,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    reset = node.create_client(Trigger, "/standin/reset")
    client = ActionClient(node, ExecuteTask, "/reskill/execute_task")
    spin(ex, lambda: reset.service_is_ready() and client.server_is_ready(), 20)
    try:
        for strategy in ["open-loop", "learned", "recover-to-start"]:
            believed = opened = 0
            started = time.monotonic()
            for _ in range(episodes):
                answer = reset.call_async(Trigger.Request())
                spin(ex, answer.done, 20)
                spin(ex, lambda: truth and truth[-1].position[0] == 0.0, 20)
                sent = client.send_goal_async(ExecuteTask.Goal(strategy=strategy, reset=False))
                spin(ex, sent.done, 20)
                result = sent.result().get_result_async()
                spin(ex, result.done, 300)
                n = len(truth)
                spin(ex, lambda: len(truth) > n, 5)
                believed += result.result().result.success
                opened += truth[-1].position[0] >= 0.3
            print(f"{strategy}: believed open {believed}/{episodes}, open {opened}/{episodes} "
                  f"({(time.monotonic() - started) / episodes:.1f} s a goal)", flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        launch.send_signal(signal.SIGINT)
        launch.communicate(timeout=20)
        standin.terminate()
        standin.wait(timeout=10)


if __name__ == "__main__":
    main()
