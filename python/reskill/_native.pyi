"""Type hints of reskill's native module (python/src/lib.rs)."""

from collections.abc import Callable
from typing import Any

class ReskillError(Exception): ...

class Prepared:
    def __init__(self, context: bytes) -> None: ...
    def run(self, chunk: bytes) -> bytes: ...

def serve(request: str, farm: Any, emit: Callable[[str], None]) -> None: ...
def train_model(
    config: str,
    out: str,
    *,
    seed: int | None = None,
    budget: int | None = None,
    allocator: str | None = None,
    heuristic_edges: bool = False,
    resume: bool = False,
    scene: str | None = None,
    skills: str | None = None,
    farm: Any = None,
    on_round: Callable[[str, float], None] | None = None,
) -> str: ...
def evaluate_model(
    model: str,
    *,
    seeds: int | None = None,
    episodes: int | None = None,
    handle: str | None = None,
    scene: str | None = None,
    skills: str | None = None,
    farm: Any = None,
) -> str: ...
def rollout_nominal(
    errors: list[tuple[float, float, float]],
    *,
    seed: int = 0,
    handle: str | None = None,
    scene: str | None = None,
    skills: str | None = None,
) -> str: ...
def rollout_recovery(
    model: str,
    failure: int,
    target: int,
    thetas: list[list[float]],
    *,
    scene: str | None = None,
    skills: str | None = None,
) -> list[tuple[float, bool]]: ...
def model_summary(path: str) -> str: ...
