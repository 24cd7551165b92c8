"""What the rclpy tests share: a reskill_sim process on a ROS domain of its own, and an rclpy
node to talk to it. Each test module gets its own domain, so modules can run in parallel."""

import ctypes
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.action import ActionClient

from reskill_msgs.action import ExecuteTask

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = ROOT / "target" / "release"


def wait_for(predicate, timeout=20.0, what="condition", spin=None):
    """Spins `spin` (an rclpy node) until `predicate()` holds; fails naming `what`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if spin is not None:
            rclpy.spin_once(spin, timeout_sec=0.02)
        else:
            time.sleep(0.02)
        value = predicate()
        if value:
            return value
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def child_of(parent, exe):
    """The pid of the process `exe` that `parent` started (None if there is none): the node a
    test's own launch runs, never another one on this machine."""
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                argv0 = f.read().split(b"\0")[0].decode()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == parent and os.path.basename(argv0) == exe:
            return int(pid)
    return None


def die_with_parent():
    """In the child: be killed when the test process dies, so no process outlives its test."""
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def start(argv, domain, env_extra=None, **kw):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), RUST_LOG="error",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", **(env_extra or {}))
    return subprocess.Popen(argv, env=env, preexec_fn=die_with_parent, text=True, **kw)


def python(script, domain):
    """Runs `script` in another rclpy process on `domain`."""
    return start([sys.executable, "-c", script], domain, stdout=subprocess.PIPE,
                 stderr=subprocess.PIPE)


class Sim:
    """A reskill_sim process that is killed with its fixture."""

    def __init__(self, domain, *args):
        self.proc = start([str(BIN / "reskill_sim"), *args], domain,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


# A ROS domain per test module, so modules can run side by side. All of them lie in 0-101, as
# ROS 2 advises on Linux: a higher domain's well-known DDS ports fall in the kernel's ephemeral
# port range (32768-60999), where any process's outgoing socket can take one, and a node whose
# user-traffic port was taken is never seen by a Fast DDS peer (found holding such a port).
# A test's second set of processes uses its module's domain + OTHER_DOMAIN.
DOMAINS = {"test_agreement": 11, "test_bags": 12, "test_evaluation_bags": 13,
           "test_executor": 14, "test_interfaces": 15, "test_learning_nodes": 16,
           "test_path_inputs": 17, "test_sample_bags": 18, "test_sim": 19, "test_trainer": 20,
           "test_franka_cell": 21, "test_drop_in": 22, "test_faults": 23, "test_fuzz": 24,
           "test_view": 25, "test_trainer_on_ray": 26}
OTHER_DOMAIN = 30


def domain_for(module_name):
    name = module_name.rsplit(".", 1)[-1]
    assert name in DOMAINS, f"{name}: give it a domain of its own in conftest.DOMAINS"
    return DOMAINS[name]


@pytest.fixture(scope="module")
def ros_domain(request):
    domain = domain_for(request.module.__name__)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return domain


def peer(name):
    """An rclpy node on the module's domain, for a fixture to yield from. A module with a
    launched set starts it once the set is up and matched: its discovery then meets every node
    already there (rclpy's graph misses nodes announced while its own discovery starts up)."""
    rclpy.init()
    node = rclpy.create_node(name)
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


@pytest.fixture(scope="module")
def rcl(ros_domain):
    yield from peer("reskill_test_peer")


@pytest.fixture(scope="module")
def executor(rcl, launch):
    """An action client of /reskill/execute_task, in a module whose `launch` starts the set."""
    client = ActionClient(rcl, ExecuteTask, "/reskill/execute_task")
    assert client.wait_for_server(timeout_sec=20), "no /reskill/execute_task"
    return client


def send(rcl, client, goal, on_feedback=None):
    """Sends `goal` until it is accepted: the server runs one goal at a time, and a goal sent
    to a restarted server before discovery matched it is lost."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        sent = client.send_goal_async(goal, feedback_callback=on_feedback)
        try:
            wait_for(sent.done, 5, "goal response", spin=rcl)
        except AssertionError:
            continue
        if sent.result().accepted:
            return sent.result()
        time.sleep(0.5)
    raise AssertionError("goal never accepted")


def result_of(rcl, handle, timeout=120):
    r = handle.get_result_async()
    wait_for(r.done, timeout, "task result", spin=rcl)
    return r.result()


def recording(rcl, topics):
    """Whether `reskill record` has a subscription on every topic in the graph."""
    return all(any(i.node_name == "reskill_record" for i in rcl.get_subscriptions_info_by_topic(t))
               for t in topics)


def foxglove_channels(ws, topics, timeout=10.0):
    """The channels a Foxglove WebSocket server (`ws`, connected) advertises, by topic, once
    every one of `topics` is among them."""
    channels = {}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not set(topics) <= set(channels):
        m = ws.recv(timeout=timeout)
        if isinstance(m, str) and json.loads(m)["op"] == "advertise":
            channels.update({c["topic"]: c for c in json.loads(m)["channels"]})
    assert set(topics) <= set(channels), sorted(channels)
    return channels
