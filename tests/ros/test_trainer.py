"""reskill_recovery_trainer from rclpy: a training goal streams a feedback per REPS query and
announces the model it wrote; cancel keeps the checkpoint and a resume goal ends with the model
of an uninterrupted run; bad goals and corrupt model files are refused with the reason; the
skill graph is drawn as `reskill report --graph` draws it."""

import hashlib
import json
import subprocess
from pathlib import Path

import pytest
from rclpy.action import ActionClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from rcl_interfaces.msg import Log
from reskill_msgs.action import TrainRecoveries
from reskill_msgs.msg import ModelInfo, TrainingProgress
from reskill_msgs.srv import DrawSkillGraph, LoadModel

from conftest import BIN, ROOT, start, wait_for

TINY = str(ROOT / "tests" / "data" / "train-tiny.yaml")
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def trainer_process(domain, *ros_args, env_extra=None):
    """A reskill_recovery_trainer; it must stop cleanly when its fixture ends."""
    argv = [str(BIN / "reskill_recovery_trainer")] + (["--ros-args", *ros_args] if ros_args else [])
    p = start(argv, domain, env_extra=env_extra, stdout=subprocess.DEVNULL,
              stderr=subprocess.PIPE)
    yield p
    p.terminate()
    assert p.wait(timeout=10) == 0, p.stderr.read()


def trained_locally(out, budget):
    """The model file of an uninterrupted run of the tiny profile, from the command line."""
    subprocess.run([str(BIN / "reskill"), "train", "--config", TINY, "--budget", str(budget),
                    "--json", "--out", str(out)], check=True, capture_output=True, timeout=600)
    return out.read_bytes()


@pytest.fixture(scope="module")
def trainer(ros_domain):
    yield from trainer_process(ros_domain)


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """The model of an uninterrupted four-query run."""
    return trained_locally(tmp_path_factory.mktemp("straight") / "model.json", 4)


def send(rcl, client, goal, on_feedback=None, timeout=600):
    assert client.wait_for_server(timeout_sec=20), "no /reskill/train_recoveries"
    sent = client.send_goal_async(goal, feedback_callback=on_feedback)
    wait_for(sent.done, 20, "goal response", spin=rcl)
    return sent.result()


def result_of(rcl, handle, timeout=600):
    r = handle.get_result_async()
    wait_for(r.done, timeout, "training result", spin=rcl)
    return r.result()


def cancel_after_the_first_query(rcl, client, goal, feedback):
    """Sends `goal`, cancels it once its first query's feedback (into `feedback`) came, and
    checks that it ended canceled, with no model file."""
    h = send(rcl, client, goal, lambda f: feedback.append(f.feedback.progress))
    wait_for(lambda: feedback, 600, "the first query's feedback", spin=rcl)
    cancel = h.cancel_goal_async()
    wait_for(cancel.done, 20, "cancel response", spin=rcl)
    res = result_of(rcl, h)
    assert res.status == 5, res  # CANCELED
    assert "stopped after" in res.result.message and not Path(goal.out).exists()


def test_a_goal_streams_feedback_and_announces_its_model(rcl, trainer, tmp_path):
    models = []
    rcl.create_subscription(ModelInfo, "/reskill/model", models.append, LATCHED)
    progress = []
    rcl.create_subscription(TrainingProgress, "/reskill/training_progress", progress.append, RELIABLE)
    client = ActionClient(rcl, TrainRecoveries, "/reskill/train_recoveries")
    feedback = []
    out = tmp_path / "m.json"
    h = send(rcl, client, TrainRecoveries.Goal(profile=TINY, budget=2, seed=-1, out=str(out)),
             lambda f: feedback.append(f.feedback.progress))
    assert h.accepted
    res = result_of(rcl, h).result
    assert res.success, res.message
    assert [f.query for f in feedback] == [0, 1] and feedback[-1].budget_used == 2
    # Each feedback is the round the model file logs: the same recovery, q and VoF.
    log = json.loads(out.read_text())["state"]["log"]
    assert [(f.failure_mode, f.target, f.q_before, f.q_after, f.vof) for f in feedback] == \
        [(r["failure_mode"], r["target"], r["q_before"], r["q"], r["vof"]) for r in log]
    wait_for(lambda: len(progress) >= 2, what="/reskill/training_progress", spin=rcl)
    wait_for(lambda: models and models[-1].path == str(out), what="/reskill/model", spin=rcl)
    m = models[-1]
    assert m.loaded and m.sha256 == hashlib.sha256(out.read_bytes()).hexdigest()
    assert m.failure_modes >= 1 and m.vof == feedback[-1].vof
    client.destroy()


def test_cancel_keeps_the_checkpoint_and_resume_ends_with_the_straight_model(
        rcl, trainer, tmp_path, straight):
    client = ActionClient(rcl, TrainRecoveries, "/reskill/train_recoveries")
    out = tmp_path / "m.json"
    goal = TrainRecoveries.Goal(profile=TINY, budget=4, seed=-1, out=str(out))
    cancel_after_the_first_query(rcl, client, goal, [])
    assert (tmp_path / "m.json.ckpt").exists()
    goal.resume = True
    h = send(rcl, client, goal)
    res = result_of(rcl, h).result
    assert res.success, res.message
    assert out.read_bytes() == straight
    client.destroy()


@pytest.mark.parametrize("goal, needle", [
    (dict(allocator="greedy"), "allocator"),
    (dict(budget=1_000_000), "allocation.budget"),
    (dict(out=""), "out"),
    (dict(profile="/nonexistent/profile.yaml"), "profile.yaml"),
    (dict(out="/nonexistent/dir/m.json"), "does not exist"),
])
def test_bad_goals_end_with_the_reason(rcl, trainer, tmp_path, goal, needle):
    client = ActionClient(rcl, TrainRecoveries, "/reskill/train_recoveries")
    g = TrainRecoveries.Goal(profile=TINY, seed=-1, out=str(tmp_path / "m.json"))
    for k, v in goal.items():
        setattr(g, k, v)
    res = result_of(rcl, send(rcl, client, g), timeout=30).result
    assert not res.success and needle in res.message, res.message
    client.destroy()


def test_a_corrupt_model_is_refused_and_the_current_one_kept(rcl, trainer, tmp_path):
    load = rcl.create_client(LoadModel, "/reskill/load_model")
    assert load.wait_for_service(timeout_sec=20)

    def call(path):
        future = load.call_async(LoadModel.Request(path=str(path)))
        wait_for(future.done, 20, "load_model answer", spin=rcl)
        return future.result()

    good = tmp_path / "good.json"
    good.write_bytes((ROOT / "bags" / "model.json").read_bytes())
    a = call(good)
    assert a.success and a.model.loaded and a.model.path == str(good), a.message
    bad = tmp_path / "corrupt.json"
    bad.write_text('{"format": "reskill-model", "version": 2, "state": {')
    a = call(bad)
    assert not a.success and "corrupt.json" in a.message, a.message
    assert a.model.loaded and a.model.path == str(good), a.model
    assert a.model.sha256 == hashlib.sha256(good.read_bytes()).hexdigest()


def test_the_skill_graph_is_drawn_as_the_report_draws_it(rcl, trainer, tmp_path):
    """/reskill/draw_skill_graph gives the SVG and the DOT that `reskill report --graph` writes
    for the same model, and refuses a format or a file it cannot draw, naming it."""
    draw = rcl.create_client(DrawSkillGraph, "/reskill/draw_skill_graph")
    assert draw.wait_for_service(timeout_sec=20)

    def call(model, fmt):
        future = draw.call_async(DrawSkillGraph.Request(model=model, format=fmt))
        wait_for(future.done, 30, "draw_skill_graph answer", spin=rcl)
        return future.result()

    model = tmp_path / "sample.json"
    model.write_bytes((ROOT / "bags" / "model.json").read_bytes())
    report = tmp_path / "report"
    subprocess.run([str(BIN / "reskill"), "report", "--graph", "--out", str(report), "--models",
                    str(model)],
                   check=True, capture_output=True, timeout=120)
    for fmt in ["svg", "dot"]:
        a = call(str(model), fmt)
        assert a.success, a.message
        assert a.graph == (report / f"sample-graph.{fmt}").read_text(), fmt
    assert call(str(model), "svg").graph.lstrip().startswith(("<svg", "<?xml"))
    a = call(str(model), "png")
    assert not a.success and '"png"' in a.message and not a.graph, a.message
    a = call(str(tmp_path / "missing.json"), "svg")
    assert not a.success and "missing.json" in a.message, a.message
