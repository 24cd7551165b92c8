"""Every path that arrives from outside, over DDS and on the command line: LoadModel, the
/reskill/model announcement, a train goal's profile and out, an execute goal's bag, a node's
--params, `reskill replay` and `reskill play`. A device (/dev/zero), a FIFO no writer opens, a
folder and a file over its cap are each refused with the reason within a second; the node's
memory does not grow and its other services still answer."""

import os
import signal
import subprocess
import time

import pytest
from rclpy.action import ActionClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from rcl_interfaces.msg import Log
from rcl_interfaces.srv import ListParameters
from reskill_msgs.action import ExecuteTask, TrainRecoveries
from reskill_msgs.msg import ModelInfo
from reskill_msgs.srv import ClassifyFailure, LoadModel

from conftest import BIN, ROOT, child_of, peer, start, wait_for

MODEL = ROOT / "bags" / "model.json"
BAG = ROOT / "bags" / "success.mcap"
TINY = str(ROOT / "tests" / "data" / "train-tiny.yaml")
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
ROSOUT = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
# The caps of reskill::input, and what each refusal says.
MIB = 1 << 20
CAPS = {"model": (64 * MIB, "over the 64 MiB limit for a model file"),
        "config": (MIB, "over the 1 MiB limit for a configuration file"),
        "bag": (1024 * MIB, "over the 1024 MiB limit for a bag")}
KINDS = {"device": "is a character device, not a regular file",
         "fifo": "is a FIFO, not a regular file",
         "folder": "is a folder, not a regular file"}
# Refused at once: reading /dev/zero or waiting on the FIFO would never end.
PROMPT = 1.0
# A node's resident memory may move a little on its own; reading /dev/zero grew it by GBs.
RSS_SLACK_KB = 16 * 1024


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("path_inputs")


@pytest.fixture(scope="module")
def bad(work):
    """The paths of each kind that is refused; `over(cap)` is a file one byte over `cap`
    (sparse, so it costs no disk)."""
    os.mkfifo(work / "fifo")
    (work / "folder").mkdir()
    paths = {"device": "/dev/zero", "fifo": str(work / "fifo"), "folder": str(work / "folder")}
    for name, (cap, _) in CAPS.items():
        with open(work / f"over-{name}", "wb") as f:
            f.truncate(cap + 1)
    return paths


def over(work, cap):
    return str(work / f"over-{cap}")


def read_cases(work, bad, cap):
    """(path, the reason it is refused) for each kind of path a reader refuses."""
    return [(p, KINDS[k]) for k, p in bad.items()] + [(over(work, cap), CAPS[cap][1])]


@pytest.fixture(scope="module")
def launch(ros_domain, work):
    p = start([str(BIN / "reskill"), "launch", "--logs", str(work / "logs"), "--model",
               str(MODEL), "--params", str(ROOT / "config" / "evaluation.yaml")], ros_domain,
              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    line = p.stdout.readline()
    assert "up and matched" in line, line
    yield p
    assert p.poll() is None, "reskill launch died"
    p.send_signal(signal.SIGINT)
    rest, _ = p.communicate(timeout=20)
    assert p.returncode == 0, rest


@pytest.fixture(scope="module")
def rcl(launch):
    yield from peer("reskill_path_peer")


@pytest.fixture(scope="module")
def rosout(rcl):
    msgs = []
    sub = rcl.create_subscription(Log, "/rosout", msgs.append, ROSOUT)
    yield msgs
    rcl.destroy_subscription(sub)


def rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


class Memory:
    """The resident memory of a node, compared before and after."""

    def __init__(self, launch, exe):
        self.exe, self.pid = exe, child_of(launch.pid, exe)
        assert self.pid, f"{exe} is not a child of this launch"
        self.before = rss_kb(self.pid)

    def unchanged(self):
        grew = rss_kb(self.pid) - self.before
        assert grew < RSS_SLACK_KB, f"{self.exe} grew by {grew} kB"


def warm(rcl, future, what):
    """The first call of a new client waits for the server to match its reply path (seconds,
    not the request's own time): made untimed before the timed calls."""
    wait_for(future.done, 20, what, spin=rcl)
    return future.result()


def timed(rcl, future, what):
    t0 = time.monotonic()
    wait_for(future.done, 20, what, spin=rcl)
    took = time.monotonic() - t0
    assert took < PROMPT, f"{what} took {took:.2f} s"
    return future.result()


def still_serving(rcl, node):
    """The node's parameter service answers."""
    client = rcl.create_client(ListParameters, f"/{node}/list_parameters")
    assert client.wait_for_service(timeout_sec=20), f"/{node}/list_parameters"
    warm(rcl, client.call_async(ListParameters.Request()), f"{node}'s parameters")
    r = timed(rcl, client.call_async(ListParameters.Request()), f"{node}'s parameters")
    assert "use_sim_time" in r.result.names
    rcl.destroy_client(client)


def test_load_model_refuses_each_kind_at_once(rcl, launch, work, bad):
    mem = Memory(launch, "reskill_recovery_trainer")
    load = rcl.create_client(LoadModel, "/reskill/load_model")
    assert load.wait_for_service(timeout_sec=20)
    warm(rcl, load.call_async(LoadModel.Request(path=str(MODEL))), "LoadModel")
    for path, reason in read_cases(work, bad, "model"):
        a = timed(rcl, load.call_async(LoadModel.Request(path=path)), f"LoadModel {path}")
        assert not a.success and path in a.message and reason in a.message, a.message
        assert a.model.path == str(MODEL), a.model
    mem.unchanged()
    ok = timed(rcl, load.call_async(LoadModel.Request(path=str(MODEL))), "LoadModel")
    assert ok.success, ok.message
    still_serving(rcl, "reskill_recovery_trainer")
    rcl.destroy_client(load)


def end_of(rcl, client, goal):
    """The result of `goal`, and how long it took from sending it."""
    assert client.wait_for_server(timeout_sec=20)
    t0 = time.monotonic()
    sent = client.send_goal_async(goal)
    wait_for(sent.done, 20, "goal response", spin=rcl)
    result = sent.result().get_result_async()
    wait_for(result.done, 20, "goal result", spin=rcl)
    return result.result().result, time.monotonic() - t0


def refused_goal(rcl, client, goal, path, reason):
    r, took = end_of(rcl, client, goal)
    assert took < PROMPT, f"the goal naming {path} took {took:.2f} s to end"
    assert not r.success and path in r.message and reason in r.message, r.message


def test_a_train_goals_profile_and_out_are_refused_at_once(rcl, launch, work, bad):
    mem = Memory(launch, "reskill_recovery_trainer")
    client = ActionClient(rcl, TrainRecoveries, "/reskill/train_recoveries")
    end_of(rcl, client, TrainRecoveries.Goal(profile=TINY, seed=-1, out=""))  # warm-up
    for path, reason in read_cases(work, bad, "config"):
        refused_goal(rcl, client, TrainRecoveries.Goal(profile=path, seed=-1,
                                                        out=str(work / "m.json")), path, reason)
    for kind, path in bad.items():
        refused_goal(rcl, client, TrainRecoveries.Goal(profile=TINY, seed=-1, out=path), path,
                     KINDS[kind] + "; only regular files are written")
    # A resumed goal reads its finished model back: one over the cap is refused.
    huge = over(work, "model")
    refused_goal(rcl, client, TrainRecoveries.Goal(profile=TINY, seed=-1, out=huge, resume=True),
                 huge, CAPS["model"][1])
    assert os.path.getsize(huge) == CAPS["model"][0] + 1, "the file was written over"
    mem.unchanged()
    still_serving(rcl, "reskill_recovery_trainer")
    client.destroy()


def said(rcl, rosout, node, text, since):
    def found():
        return next((m for m in rosout[since:] if m.name == node and text in m.msg), None)
    return wait_for(found, 20, f"{node} saying {text!r}", spin=rcl)


def test_an_announced_model_is_refused_at_once_and_the_nodes_keep_theirs(
        rcl, rosout, launch, work, bad):
    nodes = ["reskill_precondition_monitor", "reskill_failure_classifier",
             "reskill_skill_executor"]
    mems = [Memory(launch, n) for n in nodes]
    announce = rcl.create_publisher(ModelInfo, "/reskill/model", LATCHED)
    wait_for(lambda: announce.get_subscription_count() >= len(nodes), 20,
             "the nodes' model subscriptions", spin=rcl)
    # The first sample of a new writer may wait for the readers' side of the match: untimed.
    warmup = str(work / "absent.json")
    since = len(rosout)
    announce.publish(ModelInfo(path=warmup, profile="bad", loaded=True))
    for node in nodes:
        said(rcl, rosout, node, f"model refused: {warmup}", since)
    for path, reason in read_cases(work, bad, "model"):
        since = len(rosout)
        t0 = time.monotonic()
        announce.publish(ModelInfo(path=path, profile="bad", loaded=True))
        for node in nodes:
            m = said(rcl, rosout, node, "model refused", since)
            assert path in m.msg and reason in m.msg and f"keeping {MODEL}" in m.msg, m.msg
        took = time.monotonic() - t0
        assert took < PROMPT, f"refusing {path} took {took:.2f} s"
    for m in mems:
        m.unchanged()
    classify = rcl.create_client(ClassifyFailure, "/reskill/classify_failure")
    assert classify.wait_for_service(timeout_sec=20)
    warm(rcl, classify.call_async(ClassifyFailure.Request(state=[0.0] * 18)), "classify")
    a = timed(rcl, classify.call_async(ClassifyFailure.Request(state=[0.0] * 18)), "classify")
    assert a.success and len(a.posterior) >= 1, a.message
    for node in nodes:
        still_serving(rcl, node)
    rcl.destroy_client(classify)
    rcl.destroy_publisher(announce)


def test_an_execute_goals_bag_is_refused_at_once(rcl, launch, work, bad):
    mem = Memory(launch, "reskill_skill_executor")
    client = ActionClient(rcl, ExecuteTask, "/reskill/execute_task")

    def goal(bag):
        return ExecuteTask.Goal(strategy="open-loop", reset=True, seed=7, bag=bag)
    end_of(rcl, client, goal("relative.mcap"))  # warm-up
    cases = [(p, KINDS[k] + "; only regular files are written") for k, p in bad.items()]
    cases.append((over(work, "bag"), "exists already"))
    for path, reason in cases:
        refused_goal(rcl, client, goal(path), path, reason)
    assert os.path.getsize(over(work, "bag")) == CAPS["bag"][0] + 1
    mem.unchanged()
    still_serving(rcl, "reskill_skill_executor")
    client.destroy()


def refused_command(argv, reason, path):
    t0 = time.monotonic()
    done = subprocess.run(argv, capture_output=True, text=True, timeout=20,
                          env=dict(os.environ, RUST_LOG="error"))
    took = time.monotonic() - t0
    assert done.returncode == 2, (argv, done.stdout, done.stderr)
    assert path in done.stderr and reason in done.stderr and "panicked" not in done.stderr, \
        done.stderr
    # The process's own start is in this time, and takes seconds on a loaded machine; reading
    # /dev/zero or waiting on the FIFO would end only at the 20 s time-out above.
    assert took < PROMPT + 4.0, f"{argv} took {took:.2f} s"


@pytest.mark.parametrize("what", ["replay", "play", "replay --model", "replay --params",
                                  "node --params"])
def test_commands_refuse_each_kind_at_once(ros_domain, work, bad, what):
    cap = {"replay": "bag", "play": "bag", "replay --model": "model"}.get(what, "config")
    reskill = str(BIN / "reskill")
    for path, reason in read_cases(work, bad, cap):
        argv = {
            "replay": [reskill, "replay", path, "--model", str(MODEL)],
            "play": [reskill, "play", path],
            "replay --model": [reskill, "replay", str(BAG), "--model", path],
            "replay --params": [reskill, "replay", str(BAG), "--model", str(MODEL),
                                "--params", path],
            "node --params": [str(BIN / "reskill_state_estimator"), "--params", path],
        }[what]
        refused_command(argv, reason, path)
