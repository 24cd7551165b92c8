"""reskill: recovery-skill learning for a Franka Panda opening a latched door (MetaReSkill).

The learning stack as a Python package, usable from a notebook: rollouts of the nominal skills
and of a recovery, training, evaluation and the model file, on this machine's cores or, with
``ray="host:port"``, on a Ray cluster (the same model, byte for byte). Errors are raised as
:class:`ReskillError` with the message ``reskill`` prints on the command line.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from typing import Any

from reskill import _native
from reskill._native import ReskillError

__all__ = [
    "ReskillError",
    "evaluate",
    "model_summary",
    "rollout_nominal",
    "rollout_recovery",
    "train",
]

PathLike = str | os.PathLike[str]


def _path(p: PathLike | None) -> str | None:
    return None if p is None else os.fspath(p)


def _farm(ray: str | None) -> Any:
    if ray is None:
        return None
    from reskill.ray_farm import RayFarm

    return RayFarm(ray)


def train(
    config: PathLike,
    out: PathLike,
    *,
    seed: int | None = None,
    budget: int | None = None,
    allocator: str | None = None,
    heuristic_edges: bool = False,
    resume: bool = False,
    scene: PathLike | None = None,
    skills: PathLike | None = None,
    ray: str | None = None,
    on_round: Callable[[dict[str, Any], float], None] | None = None,
) -> dict[str, Any]:
    """Train recovery skills as ``reskill train`` does and write the model to ``out``.

    ``config`` is a training profile (config/train.yaml, config/train-paper.yaml); ``seed``,
    ``budget``, ``allocator`` (metareskill, round-robin, ucb) and ``heuristic_edges`` override
    it. ``resume`` continues from the checkpoint beside ``out``. With ``ray`` (the address of a
    Ray cluster's head), discovery, validation and every REPS update run as Ray tasks.
    ``on_round(log, wall_s)`` sees each REPS query as it ends. Returns the summary
    ``reskill train --json`` prints (without the timings).
    """
    callback = None
    if on_round is not None:
        callback = lambda log, wall: on_round(json.loads(log), wall)  # noqa: E731
    summary = _native.train_model(
        os.fspath(config),
        os.fspath(out),
        seed=seed,
        budget=budget,
        allocator=allocator,
        heuristic_edges=heuristic_edges,
        resume=resume,
        scene=_path(scene),
        skills=_path(skills),
        farm=_farm(ray),
        on_round=callback,
    )
    return json.loads(summary)


def evaluate(
    model: PathLike,
    *,
    seeds: int | None = None,
    episodes: int | None = None,
    handle: str | None = None,
    scene: PathLike | None = None,
    skills: PathLike | None = None,
    ray: str | None = None,
) -> dict[str, Any]:
    """Evaluate a model with the paper's protocol for every strategy it can run.

    Returns what ``reskill evaluate --json`` prints, bit for bit, locally or with ``ray`` on a
    Ray cluster. ``seeds`` and ``episodes`` default to the model's profile, ``handle`` to the
    handle it was trained on.
    """
    result = _native.evaluate_model(
        os.fspath(model),
        seeds=seeds,
        episodes=episodes,
        handle=handle,
        scene=_path(scene),
        skills=_path(skills),
        farm=_farm(ray),
    )
    return json.loads(result)


def rollout_nominal(
    errors: Sequence[Sequence[float]],
    *,
    seed: int = 0,
    handle: str | None = None,
    scene: PathLike | None = None,
    skills: PathLike | None = None,
) -> list[dict[str, Any]]:
    """Run the three nominal skills open loop, one episode per handle-estimate error.

    Row ``i`` of ``errors`` is the estimate's error (x, y, z in metres, world frame) in episode
    ``i`` of ``seed``, whose door placement is drawn as ``reskill rollout`` draws it. Each
    episode comes back as a dict: ``success``, ``failure`` (its stage and kind, or None),
    ``cost_m``, the true state around every skill and more.
    """
    rows = [tuple(float(x) for x in r) for r in errors]
    for i, r in enumerate(rows):
        if len(r) != 3:
            raise ReskillError(f"errors[{i}] has {len(r)} values; an estimate error has 3")
    return json.loads(
        _native.rollout_nominal(
            rows, seed=seed, handle=handle, scene=_path(scene), skills=_path(skills)
        )
    )


def rollout_recovery(
    model: PathLike,
    failure: int,
    target: int,
    thetas: Sequence[Sequence[float]],
    *,
    scene: PathLike | None = None,
    skills: PathLike | None = None,
) -> list[tuple[float, bool]]:
    """Roll out recovery parameter vectors from one discovered failure of a model.

    ``failure`` indexes the model's discovered failures (``model_summary(...)
    ["failures_by_mode"]`` lists each mode's), ``target`` the precondition aimed at (the last
    is the goal). Each row of ``thetas`` is a 21-D recovery (the via and end poses, the
    gripper). Returns (REPS return, success) per row, as training scores them.
    """
    rows = [[float(x) for x in r] for r in thetas]
    return _native.rollout_recovery(
        os.fspath(model), failure, target, rows, scene=_path(scene), skills=_path(skills)
    )


def model_summary(path: PathLike) -> dict[str, Any]:
    """A model (or checkpoint) file's summary: queries, failure modes, VoF, the preconditions'
    held-out accuracy, each failure mode's discovered failures and the number of targets."""
    return json.loads(_native.model_summary(os.fspath(path)))
