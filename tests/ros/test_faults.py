"""Faults of the node set under `reskill launch` (the sim in lockstep, the sample model): the
estimator, the monitor, the classifier and the executor each killed mid-goal (the goal ends,
naming what it lost, or completes; launch restarts the node; the next goal succeeds); SIGTERM
to launch stops every node it started; a node that keeps dying is given up on after launch's
restart limit, and the set goes down with launch."""

import hashlib
import os
import signal
import subprocess

import pytest

from reskill_msgs.action import ExecuteTask

from conftest import (BIN, OTHER_DOMAIN, ROOT, child_of, peer, result_of, send, start,
                      wait_for)

MODEL = str(ROOT / "bags" / "model.json")
NODES = ["reskill_sim", "reskill_state_estimator", "reskill_precondition_monitor",
         "reskill_failure_classifier", "reskill_skill_executor", "reskill_recovery_trainer"]
MAX_RESTARTS = 5  # nodes/src/launch.rs


def launched(domain, logs):
    """`reskill launch` with the sample model, up and matched."""
    p = start([str(BIN / "reskill"), "launch", "--model", MODEL, "--logs", str(logs), "--params",
               str(ROOT / "config" / "evaluation.yaml")], domain, stdout=subprocess.PIPE,
              stderr=subprocess.PIPE)
    line = p.stdout.readline()
    assert "up and matched" in line, (line, p.stderr.read() if p.poll() is not None else "")
    return p


def children(launch):
    """The pid of each node `launch` started."""
    return {exe: wait_for(lambda: child_of(launch.pid, exe), 20, exe) for exe in NODES}


def alive(pid):
    """Whether `pid` runs (a zombie does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.fixture(scope="module")
def launch(ros_domain, tmp_path_factory):
    p = launched(ros_domain, tmp_path_factory.mktemp("faults") / "logs")
    yield p
    assert p.poll() is None, "reskill launch died"
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=20)
    assert p.returncode == 0


@pytest.fixture(scope="module")
def rcl(launch):
    yield from peer("reskill_fault_peer")


def task(seed, episode, sigma=0.0):
    return ExecuteTask.Goal(strategy="learned", reset=True, seed=seed, episode=episode,
                            sigma=sigma)


# An episode the nominal skills open with an exact estimate (test_executor.py runs it too).
CLEAN = dict(seed=7, episode=6)


@pytest.mark.parametrize("exe, episode", [("reskill_state_estimator", 1),
                                          ("reskill_precondition_monitor", 2),
                                          ("reskill_failure_classifier", 3),
                                          ("reskill_skill_executor", 4)])
def test_a_node_killed_mid_goal_is_restarted_and_the_next_goal_succeeds(rcl, launch, executor,
                                                                        exe, episode):
    feedback = []
    h = send(rcl, executor, task(11, episode, sigma=0.02), lambda m: feedback.append(m.feedback))
    wait_for(lambda: feedback, 60, "the first skill", spin=rcl)
    pid = child_of(launch.pid, exe)
    os.kill(pid, signal.SIGKILL)
    if exe != "reskill_skill_executor":
        # The goal ends: done before the loss mattered, or aborted naming the node it waited on.
        r = result_of(rcl, h)
        assert r.status == 4 or (r.status == 6 and exe in r.result.message), r.result.message
    wait_for(lambda: child_of(launch.pid, exe) not in (None, pid), 20, f"a restarted {exe}")
    # The next goal runs whole with every node back (the monitor and classifier reload the
    # model at start; a restarted estimator's beliefs name no task until the goal's start).
    r = result_of(rcl, send(rcl, executor, task(**CLEAN)))
    assert r.status == 4 and r.result.success, r.result.message
    assert list(r.result.skills) == ["ReachAndGraspHandle", "RotateHandle", "PullHandle"]
    assert r.result.model_sha256 == hashlib.sha256(open(MODEL, "rb").read()).hexdigest()
    assert launch.poll() is None


def test_sigterm_stops_launch_and_every_node(ros_domain, tmp_path):
    p = launched(ros_domain + OTHER_DOMAIN, tmp_path / "logs")
    pids = children(p)
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 0 and "stopping the nodes" in out + err, (out, err)
    wait_for(lambda: not any(alive(pid) for pid in pids.values()), 10, "every node stopped")


def test_a_node_that_keeps_dying_is_given_up_on_and_the_set_goes_down(ros_domain, tmp_path):
    p = launched(ros_domain + OTHER_DOMAIN, tmp_path / "logs")
    pids = children(p)
    pid = pids["reskill_precondition_monitor"]
    for restart in range(MAX_RESTARTS):
        os.kill(pid, signal.SIGKILL)
        pid = wait_for(lambda: (lambda q: q if q not in (None, pid) else None)(
            child_of(p.pid, "reskill_precondition_monitor")), 20, f"restart {restart + 1}")
    os.kill(pid, signal.SIGKILL)
    out, err = p.communicate(timeout=30)
    assert p.returncode != 0, (out, err)
    assert f"reskill_precondition_monitor died {MAX_RESTARTS + 1} times" in err, err
    assert err.count("restarting it") == MAX_RESTARTS, err
    others = [q for exe, q in pids.items() if exe != "reskill_precondition_monitor"]
    wait_for(lambda: not any(alive(q) for q in others), 10, "every other node stopped")
