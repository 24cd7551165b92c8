"""The projection in README ("Training on a Ray cluster"): how long a whole training would take
on C cores of a Ray cluster (N hosts x M cores), from what benches/ray_cluster.py measured on
one worker core and the shape of a finished training of the same profile (its queries' REPS
updates, from the model file's log). It is a projection, not a measurement:

    python3 benches/ray_projection.py BENCH.json MODEL.json

A batch of n jobs on C cores takes ceil(n / C) job times plus one task round trip; a REPS
query is its updates' batches, one validation batch and one replay of its start, in sequence
(each update needs the previous one's policy); the preparation is chaining's, discovery's and
the heuristics' batches; the driver's own share (the serial fraction) is added as measured."""

import json
import math
import sys

bench = json.load(open(sys.argv[1]))
state = json.load(open(sys.argv[2]))["state"]
cfg = state["config"]
one = bench["ray_1_worker"]
overhead = bench["task_overhead"]["one_at_a_time_ms"] / 1e3

# Job times on one worker core, Ray's overhead included: the measured queries' rollouts and
# validation episodes, and the preparation's episodes.
bench_queries = one["queries"]
rollouts_measured = bench["rollouts_measured"]
query_core_s = sum(q["wall_s"] * (1 - q["serial_fraction"]) for q in bench_queries)
job = query_core_s / rollouts_measured
prep_jobs = (3 * cfg["chaining"]["samples_per_skill"] + cfg["discovery"]["episodes"]
             + bench["heuristic_validation_episodes"])
prep_job = (one["prepare_s"] - one["prepare_serial_s"]) / prep_jobs
serial_query = sum(q["wall_s"] * q["serial_fraction"] for q in bench_queries) / len(bench_queries)

updates = [max(1, round(q["rollouts"] / cfg["reps"]["rollouts"])) for q in state["log"]]
validation = cfg["recovery"]["validation_rollouts"]


def batch(n, cores, t):
    return math.ceil(n / cores) * t + overhead


def total(cores):
    prepare = (batch(3 * cfg["chaining"]["samples_per_skill"], cores, prep_job)
               + batch(cfg["discovery"]["episodes"], cores, prep_job)
               + batch(bench["heuristic_validation_episodes"], cores, prep_job)
               + one["prepare_serial_s"])
    queries = sum(u * batch(cfg["reps"]["rollouts"], cores, job) + batch(validation, cores, job)
                  + prep_job + serial_query for u in updates)
    return prepare, queries


rows = []
for cores in (1, 2, 8, 16, 32, 40, 64, 128, 1024):
    p, q = total(cores)
    rows.append({"cores": cores, "prepare_s": round(p, 1), "queries_s": round(q, 1),
                 "total_s": round(p + q, 1)})
print(json.dumps({"job_s": job, "prepare_job_s": prep_job, "queries": len(updates),
                  "updates": sum(updates), "rows": rows}, indent=1))
