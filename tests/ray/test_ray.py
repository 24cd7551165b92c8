"""Training and evaluation on a Ray cluster (loopback, started and stopped here): the model of
a local run byte for byte with one and with two worker nodes, and with workers killed mid-run;
a stopped run resumed on the cluster; the evaluation JSON bit for bit; an unreachable cluster
refused with a clear message; the Python package's API on the same footing."""

import json
import os
import signal
import subprocess
import threading
import time

import pytest

import reskill
from cluster import BIN, DRIVER_ENV, ROOT

TINY = str(ROOT / "tests" / "data" / "train-tiny.yaml")
BUDGET = "4"


def reskill_cli(*args, timeout=600, check=True):
    out = subprocess.run([str(BIN / "reskill"), *args], capture_output=True, text=True,
                         timeout=timeout, env={**os.environ, **DRIVER_ENV})
    if check:
        assert out.returncode == 0, out.stderr
    return out


def train(out, *extra):
    reskill_cli("train", "--config", TINY, "--budget", BUDGET, "--json", "--out", str(out), *extra)
    return out.read_bytes()


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The model of a run on this machine's threads."""
    return train(tmp_path_factory.mktemp("local") / "model.json")


@pytest.fixture(scope="module")
def one_worker(cluster):
    cluster.add_worker()
    return cluster


def test_a_model_trained_on_one_worker_node_is_the_local_one(one_worker, local, tmp_path):
    assert train(tmp_path / "m.json", "--ray", one_worker.address) == local


def test_a_model_trained_on_two_worker_nodes_is_the_local_one(one_worker, local, tmp_path):
    if one_worker.workers < 2:
        one_worker.add_worker()
    assert train(tmp_path / "m.json", "--ray", one_worker.address) == local


def test_workers_killed_mid_training_change_nothing(one_worker, local, tmp_path):
    """Ray retries a task whose worker process died; the model is the same."""
    killed = []
    done = threading.Event()

    def kill_workers():
        while not done.is_set() and len(killed) < 3:
            busy = subprocess.run(["pgrep", "-f", "^ray::_run_chunk"], capture_output=True,
                                  text=True).stdout.split()
            if busy:
                os.kill(int(busy[0]), signal.SIGKILL)
                killed.append(busy[0])
                time.sleep(1.0)
            time.sleep(0.02)

    killer = threading.Thread(target=kill_workers)
    killer.start()
    try:
        model = train(tmp_path / "m.json", "--ray", one_worker.address)
    finally:
        done.set()
        killer.join()
    assert killed, "no worker was busy with a chunk to kill"
    assert model == local


def test_a_run_stopped_on_the_cluster_resumes_to_the_same_model(one_worker, local, tmp_path):
    out = tmp_path / "m.json"
    ckpt = tmp_path / "m.json.ckpt"
    p = subprocess.Popen([str(BIN / "reskill"), "train", "--config", TINY, "--budget", BUDGET,
                          "--json", "--out", str(out), "--ray", one_worker.address],
                         env={**os.environ, **DRIVER_ENV}, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)

    def queries():
        try:
            return len(json.loads(ckpt.read_text())["state"]["log"])
        except (OSError, ValueError, KeyError):
            return 0

    deadline = time.monotonic() + 300
    while queries() < 1 and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    p.kill()
    p.wait()
    assert not out.exists() and 1 <= queries() < int(BUDGET)
    # The driver died with its parent: the checkpoint stays as it was.
    before = ckpt.read_bytes()
    time.sleep(2)
    assert ckpt.read_bytes() == before
    assert train(out, "--resume", "--ray", one_worker.address) == local
    assert not ckpt.exists()


def test_evaluation_on_the_cluster_is_the_local_json(one_worker, tmp_path):
    model = tmp_path / "m.json"
    train(model)
    args = ["evaluate", "--model", str(model), "--seeds", "2", "--episodes", "6", "--json"]
    here = reskill_cli(*args).stdout
    there = reskill_cli(*args, "--ray", one_worker.address).stdout
    assert json.loads(here)["strategies"], here
    assert there == here


def test_an_unreachable_cluster_is_refused_with_a_clear_message(local, tmp_path):
    out = tmp_path / "m.json"
    started = time.monotonic()
    r = reskill_cli("train", "--config", TINY, "--out", str(out), "--ray", "127.0.0.1:9",
                    check=False, timeout=120)
    assert r.returncode == 1
    assert "--ray 127.0.0.1:9: cannot reach the Ray cluster" in r.stderr, r.stderr
    assert time.monotonic() - started < 60
    assert not out.exists()
    model = tmp_path / "model.json"
    model.write_bytes(local)
    r = reskill_cli("evaluate", "--model", str(model), "--ray", "no-port", check=False)
    assert r.returncode == 1, r.stderr
    assert "--ray no-port: not an address (host:port of the Ray head)" in r.stderr, r.stderr
    r = subprocess.run([str(BIN / "reskill"), "train", "--config", TINY, "--out", str(out),
                        "--ray", "127.0.0.1:9"], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "RESKILL_PYTHON": str(tmp_path / "no-python")})
    assert r.returncode == 1 and "RESKILL_PYTHON" in r.stderr, r.stderr


def test_the_python_package_trains_and_evaluates_as_the_command_line(one_worker, local, tmp_path):
    rounds = []
    out = tmp_path / "m.json"
    summary = reskill.train(TINY, out, budget=int(BUDGET), ray=one_worker.address,
                            on_round=lambda log, wall: rounds.append(log["query"]))
    assert out.read_bytes() == local
    assert rounds == list(range(int(BUDGET))) and summary["queries"] == int(BUDGET)
    local_out = tmp_path / "l.json"
    reskill.train(TINY, local_out, budget=int(BUDGET))
    assert local_out.read_bytes() == local
    there = reskill.evaluate(out, seeds=1, episodes=4, ray=one_worker.address)
    cli = json.loads(reskill_cli("evaluate", "--model", str(out), "--seeds", "1", "--episodes",
                                 "4", "--json").stdout)
    assert there == cli == reskill.evaluate(out, seeds=1, episodes=4)


def test_the_python_package_raises_the_command_lines_messages(tmp_path):
    missing = tmp_path / "none.yaml"
    with pytest.raises(reskill.ReskillError) as e:
        reskill.train(missing, tmp_path / "m.json")
    cli = reskill_cli("train", "--config", str(missing), "--out", str(tmp_path / "m.json"),
                      check=False)
    assert cli.stderr.strip() == f"error: {e.value}"
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(reskill.ReskillError, match="not a reskill model file"):
        reskill.evaluate(bad)
    with pytest.raises(reskill.ReskillError, match="allocator"):
        reskill.train(TINY, tmp_path / "m.json", allocator="greedy")


def test_rollouts_from_python(local, tmp_path):
    # On the true handle the nominal skills open the door; 8 cm off they miss the handle.
    spot_on, far_off = reskill.rollout_nominal([[0.0, 0.0, 0.0], [0.0, 0.08, 0.0]], seed=3)
    assert spot_on["success"] and spot_on["failure"] is None
    assert not far_off["success"] and far_off["failure"]["kind"]
    assert spot_on["placement"] != far_off["placement"]  # episodes 0 and 1 of seed 3

    model = tmp_path / "m.json"
    model.write_bytes(local)
    summary = reskill.model_summary(model)
    failure = summary["failures_by_mode"][0][0]
    thetas = [[0.0] * 21, [0.01] * 21]
    rollouts = reskill.rollout_recovery(model, failure, 0, thetas)
    assert len(rollouts) == 2 and all(isinstance(r, float) and isinstance(s, bool)
                                      for r, s in rollouts)
    assert reskill.rollout_recovery(model, failure, 0, thetas) == rollouts
    with pytest.raises(reskill.ReskillError, match="thetas\\[1\\] has 3 values"):
        reskill.rollout_recovery(model, failure, 0, [[0.0] * 21, [0.0] * 3])
    with pytest.raises(reskill.ReskillError, match="failure 100000"):
        reskill.rollout_recovery(model, 100000, 0, thetas)
