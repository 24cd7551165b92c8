"""The fuzzer over DDS (tests/ros/fuzz.py) at a small size against the whole node set under
`reskill launch` (the sim in lockstep, the sample model): no node dies or is restarted, every
input is answered and every refusal carries a reason, the executor's targets stay in its box and
under its speed limit, the arm in its reach; after the storm a normal goal opens the door."""

import hashlib
import signal
import subprocess

import pytest

from reskill_msgs.action import ExecuteTask

from conftest import BIN, ROOT, child_of, peer, result_of, send, start, wait_for
from fuzz import NODES, Fuzzer

MODEL = str(ROOT / "bags" / "model.json")


@pytest.fixture(scope="module")
def launch(ros_domain, tmp_path_factory):
    p = start([str(BIN / "reskill"), "launch", "--model", MODEL, "--logs",
               str(tmp_path_factory.mktemp("fuzz") / "logs"), "--params",
               str(ROOT / "config" / "evaluation.yaml")], ros_domain, stdout=subprocess.PIPE,
              stderr=subprocess.PIPE)
    line = p.stdout.readline()
    assert "up and matched" in line, (line, p.stderr.read() if p.poll() is not None else "")
    yield p
    assert p.poll() is None, "reskill launch died"
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    assert "died" not in err and "restarting" not in err, err


@pytest.fixture(scope="module")
def rcl(launch):
    yield from peer("reskill_fuzz_peer")


@pytest.mark.parametrize("seed", [1, 2])
def test_a_storm_of_bad_input_breaks_nothing_and_a_normal_goal_then_succeeds(rcl, launch,
                                                                           executor, seed,
                                                                           tmp_path):
    pids = {exe: wait_for(lambda: child_of(launch.pid, exe), 20, exe) for exe in NODES}
    storm = Fuzzer(rcl, seed).run(count=400, seconds=60, bag=tmp_path / "storm.mcap", rate=100)
    summary = storm.summary()
    assert not storm.problems, summary
    assert summary["inputs"] >= 300, summary
    # Every kind of input was tried, and many were refused; some of them goals.
    kinds = {k.split(" ", 1)[0] for k in storm.sent}
    assert kinds == {"message", "service", "parameters", "goal", "cancel"}, summary
    assert sum(storm.refused.values()) > summary["inputs"] / 5, summary
    assert storm.refused["goal gripper move"] + storm.refused["goal gripper grasp"] > 0, summary
    # The current poses sent off the joint states while a task ran moved none of its targets.
    assert summary["disagreeing current poses"] > 100 and summary["executor commands"] > 0, summary
    assert summary["sim TCPs recorded"] > summary["executor commands"], summary
    assert {exe: child_of(launch.pid, exe) for exe in NODES} == pids, "a node was restarted"
    # An episode the nominal skills open with an exact estimate, from a fresh reset.
    goal = ExecuteTask.Goal(strategy="learned", reset=True, seed=7, episode=6, sigma=0.0)
    r = result_of(rcl, send(rcl, executor, goal))
    assert r.status == 4 and r.result.success, r.result.message
    assert list(r.result.skills) == ["ReachAndGraspHandle", "RotateHandle", "PullHandle"]
    assert r.result.model_sha256 == hashlib.sha256(open(MODEL, "rb").read()).hexdigest()
