"""The same model evaluated through the node set (`reskill launch --evaluate --door-sensing`:
every strategy's episodes through /reskill/execute_task, the sim in lockstep, the protocol
estimator with the door's angles from the sim, as the in-process belief has them) and in-process
over the same seeds and door placements: the success rates (the judge's, from the ground truth)
agree within sampling error, each strategy's and all of them pooled, the nominal skills travel
as far, and what the executor believed at each episode's end is what the judge saw. The
perception draws differ (the sim's stream against the in-process one), so the episodes are not
paired; the bound is the launcher's own: two standard errors of the difference of two
independent rates, or one episode."""

import json
import math
import subprocess

import pytest

from conftest import BIN, ROOT, start

TINY = str(ROOT / "tests" / "data" / "train-tiny.yaml")
STRATEGIES = ["learned", "learned+heuristics", "retry", "recover-to-prev", "recover-to-start",
              "learned-to-prev", "learned-to-start", "no-recovery", "open-loop"]


SEEDS, EPISODES = 2, 10
N = SEEDS * EPISODES


def within(a, b, n, episodes=1):
    """Whether rates `a` and `b` of `n` episodes each differ by no more than two standard errors
    of their difference (independent samples), or `episodes` episodes."""
    se = math.sqrt((a * (1 - a) + b * (1 - b)) / n)
    return abs(a - b) <= max(2 * se, episodes / n) + 1e-9


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    """The tiny test model, trained once for the module's tests."""
    path = tmp_path_factory.mktemp("agreement") / "model.json"
    subprocess.run([str(BIN / "reskill"), "train", "--config", TINY, "--out", str(path)],
                   check=True, capture_output=True, timeout=600)
    return path


def evaluate(model, domain, logs, seeds, episodes):
    """`reskill launch --evaluate --door-sensing` of `model`: its rows and its output."""
    p = start([str(BIN / "reskill"), "launch", "--model", str(model), "--evaluate",
               "--door-sensing", "--seeds", str(seeds), "--episodes", str(episodes), "--logs",
               str(logs)], domain, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    out, _ = p.communicate(timeout=1500)
    assert p.returncode == 0, out
    rows = json.loads((logs / "evaluation.json").read_text())
    assert [r["strategy"] for r in rows] == STRATEGIES
    return rows, out


def test_every_strategy_through_the_nodes_agrees_with_in_process(model, ros_domain, tmp_path):
    rows, out = evaluate(model, ros_domain, tmp_path / "logs", SEEDS, EPISODES)
    for r in rows:
        assert r["episodes"] == N
        a, b = r["nodes_success"], r["in_process_success"]
        assert within(a, b, N) and r["within_sampling_error"], (r, out)
        c = r["believed_vs_true"]
        assert sum(c.values()) == N, r
        assert c["believed_open_but_shut"] + c["believed_shut_but_open"] <= 1, r
    # Pooled, a shift of a few points in every strategy shows.
    pooled = [sum(r[k] for r in rows) / len(rows) for k in ("nodes_success", "in_process_success")]
    assert within(*pooled, N * len(rows), episodes=2), (pooled, out)
    # The nominal skills alone (no recovery runs) travel as far through the nodes as in-process.
    for r in rows:
        if r["strategy"] in ("open-loop", "no-recovery"):
            assert abs(r["nodes_cost_m"] / r["in_process_cost_m"] - 1) < 0.1, r
    # The table says the same, and where the model and logs are.
    assert "| learned |" in out and str(model) in out


def test_episodes_through_the_nodes_repeat(model, ros_domain, tmp_path):
    """The executor decides at fixed robot times after its beliefs' stamps, and checks each
    current pose against the joint states of its own instant, so two runs of the same episodes
    through the nodes (lockstep, the commands sent ahead) open the same doors along the same
    paths, however fast the judgements and the state travelled in each. Before, the arm held for
    as long as judgements took, and a pose that came before its joint states was checked against
    the previous ones and could be refused: the strategies' travel moved from run to run. One
    episode in the two runs may still differ (a stall of the machine past the estimator's reorder
    window)."""
    n = 5
    first, second = (evaluate(model, ros_domain, tmp_path / f"logs{i}", 1, n)[0]
                     for i in range(2))
    differing = [(a, b) for a, b in zip(first, second)
                 if a["nodes_success"] != b["nodes_success"]
                 or abs(a["nodes_cost_m"] - b["nodes_cost_m"]) > 1e-6 * a["nodes_cost_m"]]
    assert len(differing) <= 1, differing
    for a, b in differing:
        assert abs(a["nodes_success"] - b["nodes_success"]) * n <= 1 + 1e-9, (a, b)
