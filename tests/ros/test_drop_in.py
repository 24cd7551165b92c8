"""The drop-in: `reskill launch --no-sim` against an arm that is not reskill_sim. A stand-in for
franka_bringup (tests/ros/franka_standin.py: franka_ros2's names only, its own kinematics and a
kinematic latched door, no code of reskill's simulator) is the cell; the set passes its
pre-flight, the graph has no /reskill/sim/* name, and execute_task goals (no reset: a real arm
has none) open the door, open-loop and with the learned strategy, as the stand-in's own door
angles confirm."""

import signal
import subprocess
import sys
import time

import pytest
import rclpy
import rclpy.executors
from rclpy.action import ActionClient
from rclpy.qos import QoSProfile, ReliabilityPolicy

from reskill_msgs.action import ExecuteTask
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from conftest import BIN, ROOT, start

SUCCESS_ANGLE = 0.3  # config/scene.yaml's door.success_angle


@pytest.fixture(scope="module")
def cell(ros_domain, tmp_path_factory):
    standin = start([sys.executable, str(ROOT / "tests" / "ros" / "franka_standin.py"), "0.0"],
                    ros_domain, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    assert "franka stand-in up" in standin.stdout.readline()
    logs = tmp_path_factory.mktemp("drop_in")
    launch = start([str(BIN / "reskill"), "launch", "--no-sim", "--wait", "30", "--logs",
                    str(logs), "--model", str(ROOT / "bags" / "model.json")], ros_domain,
                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    line = launch.stdout.readline()
    assert "up and matched" in line, line + launch.stdout.read()
    yield launch
    launch.send_signal(signal.SIGINT)
    rest, _ = launch.communicate(timeout=20)
    assert launch.returncode == 0, rest
    standin.terminate()
    standin.wait(timeout=10)


@pytest.fixture(scope="module")
def peer(cell, ros_domain):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = rclpy.create_node("reskill_drop_in_peer", context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    node.destroy_node()
    ex.shutdown()
    rclpy.try_shutdown(context=ctx)


def spin(ex, predicate, timeout, what):
    """Spins the peer's executor until `predicate()` holds; fails naming `what`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.02)
        value = predicate()
        if value:
            return value
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def run(node, ex, goal):
    client = ActionClient(node, ExecuteTask, "/reskill/execute_task")
    spin(ex, client.server_is_ready, 20, "/reskill/execute_task")
    sent = client.send_goal_async(goal)
    spin(ex, sent.done, 20, "the goal's response")
    assert sent.result().accepted
    result = sent.result().get_result_async()
    spin(ex, result.done, 120, "the task's result")
    client.destroy()
    return result.result()


def test_no_sim_name_is_in_the_graph(peer):
    node, ex = peer
    nodes = spin(ex, lambda: (lambda n: n if {"franka_standin", "reskill_skill_executor"} <= n
                              else None)(set(node.get_node_names())), 20, "the nodes")
    assert "reskill_sim" not in nodes
    def names():
        found = [n for n, _ in node.get_topic_names_and_types()] + \
            [n for n, _ in node.get_service_names_and_types()]
        return {"/franka/joint_states", "/reskill/belief"} <= set(found) and found
    names = spin(ex, names, 20, "the cell's and the set's topics")
    assert not [n for n in names if n.startswith("/reskill/sim/")], names


@pytest.mark.parametrize("strategy", ["open-loop", "learned"])
def test_a_goal_opens_the_door_of_an_arm_that_is_not_the_sim(peer, strategy):
    node, ex = peer
    reset = node.create_client(Trigger, "/standin/reset")
    spin(ex, reset.service_is_ready, 20, "/standin/reset")
    answer = reset.call_async(Trigger.Request())
    spin(ex, answer.done, 20, "the stand-in's reset")
    truth = []
    sub = node.create_subscription(JointState, "/standin/door_state", truth.append,
                                   QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    spin(ex, lambda: truth and truth[-1].position[0] == 0.0, 20, "a shut door")
    r = run(node, ex, ExecuteTask.Goal(strategy=strategy, reset=False))
    assert r.status == 4 and r.result.success, r.result.message  # SUCCEEDED, believed open
    assert "door is open" in r.result.message
    assert list(r.result.skills) == ["ReachAndGraspHandle", "RotateHandle", "PullHandle"]
    n = len(truth)
    spin(ex, lambda: len(truth) > n, 5, "the door's angles")
    assert truth[-1].position[0] >= SUCCESS_ANGLE, truth[-1].position  # and open it is
    node.destroy_subscription(sub)


def test_a_goal_asking_for_a_sim_reset_is_refused(peer):
    node, ex = peer
    r = run(node, ex, ExecuteTask.Goal(strategy="open-loop", reset=True, seed=1, sigma=0.0))
    assert r.status == 6 and "no sim to reset" in r.result.message, r.result.message
