"""The same model evaluated through the node set (`reskill launch --evaluate --door-sensing`:
every strategy's episodes through /reskill/execute_task, the sim in lockstep, the protocol
estimator with the door's angles from the sim, as the in-process belief has them) and in-process
over the same seeds and door placements: the success rates (the judge's, from the ground truth)
agree within sampling error, and what the executor believed at each episode's end is what the
judge saw. The perception draws differ (the sim's stream against the in-process one), so the
episodes are not paired; the check allows three standard errors of the difference of two
independent rates, or one episode."""

import json
import subprocess

from conftest import BIN, ROOT, start

TINY = str(ROOT / "tests" / "data" / "train-tiny.yaml")
STRATEGIES = ["learned", "learned+heuristics", "retry", "recover-to-prev", "recover-to-start",
              "learned-to-prev", "learned-to-start", "no-recovery", "open-loop"]


def test_every_strategy_through_the_nodes_agrees_with_in_process(ros_domain, tmp_path):
    model = tmp_path / "model.json"
    subprocess.run([str(BIN / "reskill"), "train", "--config", TINY, "--out", str(model)],
                   check=True, capture_output=True, timeout=600)
    p = start([str(BIN / "reskill"), "launch", "--model", str(model), "--evaluate",
               "--door-sensing", "--seeds", "2", "--episodes", "6", "--logs",
               str(tmp_path / "logs")], ros_domain,
              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    out, _ = p.communicate(timeout=900)
    assert p.returncode == 0, out
    rows = json.loads((tmp_path / "logs" / "evaluation.json").read_text())
    assert [r["strategy"] for r in rows] == STRATEGIES
    for r in rows:
        assert r["episodes"] == 12
        d = abs(r["nodes_success"] - r["in_process_success"])
        assert d <= max(3 * r["standard_error"], 1 / 12) + 1e-9, (r, out)
        assert 0.3 < r["nodes_cost_m"] < 3.0, r
        c = r["believed_vs_true"]
        assert sum(c.values()) == 12, r
        assert c["believed_open_but_shut"] + c["believed_shut_but_open"] <= 1, r
    # The table says the same, and where the model and logs are.
    assert "| learned |" in out and str(model) in out
