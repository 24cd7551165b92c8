"""Training on a Ray cluster against training on this machine (README, "Training on a Ray
cluster"): a loopback cluster (tests/ray/cluster.py: a head with no CPUs and worker nodes of one
CPU each) trains --profile with --budget queries on one and on two worker nodes, through the
Python package, and `reskill train` trains it on this machine's threads; the three models must
be the same bytes. Run after ./scripts/python-env, with its interpreter:

    target/py/venv/bin/python benches/ray_cluster.py [--profile config/train-paper.yaml] [--budget 4]

It prints, as JSON: the per-task overhead (a task with no jobs: one at a time, and many at
once), and for each run the wall time, the preparation's (chaining, discovery, clustering, the
heuristics' validation) and every query's wall time with the share of it the driver spent
outside the farm (the serial fraction: REPS updates, kNN, stages written for the workers), and
the episodes the measured queries and the preparation ran (for benches/ray_projection.py)."""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "ray"))
from cluster import BIN, DRIVER_ENV, Cluster, free_port  # noqa: E402

os.environ.update(DRIVER_ENV)

import ray  # noqa: E402

import reskill  # noqa: E402
import reskill.ray_farm as ray_farm  # noqa: E402

# Time spent inside the farm (binding stages and running batches), as the driver sees it.
inside = []
for name in ("bind", "run"):
    def timed(self, *args, _f=getattr(ray_farm.RayFarm, name)):
        t = time.perf_counter()
        try:
            return _f(self, *args)
        finally:
            inside.append((t, time.perf_counter()))
    setattr(ray_farm.RayFarm, name, timed)


def farm_time(start, end):
    return sum(max(0.0, min(b, end) - max(a, start)) for a, b in inside)


def task_overhead(address):
    """Wall time of a task with no jobs: round trips one at a time, then 400 at once."""
    farm = ray_farm.RayFarm(address)
    scene = (ROOT / "config" / "scene.yaml").read_text()
    skills = (ROOT / "config" / "skills.yaml").read_text()
    chaining = {"samples_per_skill": 1, "sample_sigma": 0.02, "start_displacement": 0.04,
                "holdout": 0.25, "negative_components": 4}
    context = json.dumps({
        "task": {"scene_file": "scene.yaml", "scene": scene, "skills_file": "skills.yaml",
                 "skills": skills, "handle": "lever1"},
        "stage": {"Chaining": {"config": chaining, "seed": 1}},
    }).encode()
    handle = farm.bind(context)
    farm.run(handle, [b"[]"] * 4)  # every worker has the stage
    n = 100
    t = time.perf_counter()
    for _ in range(n):
        farm.run(handle, [b"[]"])
    one = (time.perf_counter() - t) / n
    t = time.perf_counter()
    farm.run(handle, [b"[]"] * 400)
    many = (time.perf_counter() - t) / 400
    return {"one_at_a_time_ms": 1e3 * one, "400_at_once_ms_each": 1e3 * many}


def on_ray(address, profile, budget, out):
    inside.clear()
    rounds = []
    t0 = time.perf_counter()
    reskill.train(profile, out, budget=budget, ray=address,
                  on_round=lambda log, wall: rounds.append((time.perf_counter(), wall)))
    wall = time.perf_counter() - t0
    prepare_end = rounds[0][0] - rounds[0][1]
    queries = []
    for end, w in rounds:
        farm = farm_time(end - w, end)
        queries.append({"wall_s": w, "serial_fraction": (w - farm) / w})
    return {
        "wall_s": wall,
        "prepare_s": prepare_end - t0,
        "prepare_serial_s": (prepare_end - t0) - farm_time(t0, prepare_end),
        "queries": queries,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default=str(ROOT / "config" / "train-paper.yaml"))
    ap.add_argument("--budget", type=int, default=4)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))
    result = {"profile": args.profile, "budget": args.budget}

    t0 = time.perf_counter()
    local = subprocess.run([str(BIN / "reskill"), "train", "--config", args.profile, "--budget",
                            str(args.budget), "--json", "--out", str(work / "local.json")],
                           check=True, capture_output=True, text=True)
    summary = json.loads(local.stdout)
    result["local"] = {"wall_s": time.perf_counter() - t0,
                       "prepare_s": summary["wall_s"] - sum(summary["query_wall_s"]),
                       "queries": [{"wall_s": w} for w in summary["query_wall_s"]]}

    cluster = Cluster(free_port(), work)
    try:
        cluster.add_worker()
        result["task_overhead"] = task_overhead(cluster.address)
        result["ray_1_worker"] = on_ray(cluster.address, args.profile, args.budget,
                                        work / "ray1.json")
        cluster.add_worker()
        result["ray_2_workers"] = on_ray(cluster.address, args.profile, args.budget,
                                         work / "ray2.json")
    finally:
        ray.shutdown()
        cluster.stop()
    models = {p.name: p.read_bytes() for p in work.glob("*.json")}
    result["models_identical"] = len(set(models.values())) == 1 and len(models) == 3
    # What the measured queries and the preparation ran, for benches/ray_projection.py.
    state = json.loads(models["local.json"])["state"]
    validation = state["config"]["recovery"]["validation_rollouts"]
    result["rollouts_measured"] = sum(q["rollouts"] + validation for q in state["log"])
    modes = sum(1 for size in state["graph"]["failure_sizes"] if size > 0)
    result["heuristic_validation_episodes"] = modes * 3 * validation
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
