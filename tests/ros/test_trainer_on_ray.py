"""reskill_recovery_trainer with a Ray cluster's address (its `ray` parameter): a goal from
rclpy trains on the cluster (loopback, started and stopped here), streams its feedback, and
ends with the model a local run writes, byte for byte; cancel stops the driver and keeps the
checkpoint, and a resume goal finishes on the cluster."""

import sys

import pytest
from rclpy.action import ActionClient

from reskill_msgs.action import TrainRecoveries

from conftest import ROOT
from test_trainer import (TINY, cancel_after_the_first_query, result_of, send, trained_locally,
                          trainer_process)

sys.path.insert(0, str(ROOT / "tests" / "ray"))
from cluster import DRIVER_ENV, running  # noqa: E402


@pytest.fixture(scope="module")
def cluster():
    yield from running(workers=1)


@pytest.fixture(scope="module")
def trainer(ros_domain, cluster):
    yield from trainer_process(ros_domain, "-p", f"ray:={cluster.address}",
                               env_extra=DRIVER_ENV)


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    return trained_locally(tmp_path_factory.mktemp("local") / "model.json", 3)


def test_a_goal_trains_on_the_cluster_to_the_local_model(rcl, trainer, local, tmp_path):
    client = ActionClient(rcl, TrainRecoveries, "/reskill/train_recoveries")
    out = tmp_path / "m.json"
    feedback = []
    goal = TrainRecoveries.Goal(profile=TINY, budget=3, seed=-1, out=str(out))
    cancel_after_the_first_query(rcl, client, goal, feedback)
    goal.resume = True
    h = send(rcl, client, goal, lambda f: feedback.append(f.feedback.progress))
    res = result_of(rcl, h).result
    assert res.success, res.message
    assert out.read_bytes() == local
    # Every query was reported once: those before the cancel, then the rest.
    queries = [f.query for f in feedback]
    assert queries == sorted(set(queries)) and queries[-1] == 2, queries
    client.destroy()
