"""The Ray farm: reskill's batches of episodes as Ray tasks.

The driver (the process that trains or evaluates) keeps the allocation, the REPS updates and the
checkpoints; each batch of jobs (discovery episodes, an update's rollouts, a validation's
episodes, evaluation episodes) is cut into chunks, each chunk one Ray task. A stage (the model
so far, a query's start) is put into the object store once and read by each worker process once.
Every job carries its own random stream, so the outcomes, and the model, do not depend on the
number of workers or the order they finish in. Ray retries a task whose worker died.
"""

from __future__ import annotations

import socket
import uuid
from typing import Any

import ray

from reskill import _native
from reskill._native import ReskillError

# A worker process's prepared stage: (stage id, prepared). The driver moves on stage by stage,
# so one is enough.
_prepared: tuple[str, Any] | None = None


@ray.remote(num_cpus=1, max_retries=5)
def _run_chunk(stage_id: str, stage_ref: list[Any], chunk: bytes) -> bytes:
    global _prepared
    if _prepared is None or _prepared[0] != stage_id:
        # The reference comes in a list so that Ray does not fetch the stage for every task.
        _prepared = (stage_id, _native.Prepared(ray.get(stage_ref[0])))
    return _prepared[1].run(chunk)


def _reachable(address: str, timeout_s: float = 5.0) -> None:
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise ReskillError(f"--ray {address}: not an address (host:port of the Ray head)")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise ReskillError(f"--ray {address}: cannot reach the Ray cluster: {e}") from None


class RayFarm:
    """A connection to a Ray cluster that runs reskill's jobs."""

    def __init__(self, address: str) -> None:
        _reachable(address)
        if not ray.is_initialized():
            ray.init(address=address, logging_level="ERROR", log_to_driver=False)
        cpus = int(ray.cluster_resources().get("CPU", 0))
        if cpus < 1:
            raise ReskillError(f"--ray {address}: the cluster has no CPUs to run episodes on")
        self._cpus = cpus

    def slots(self) -> int:
        """The cluster's cores (the chunks of a batch are sized to them)."""
        return self._cpus

    def bind(self, context: bytes) -> tuple[str, Any]:
        """Puts a stage into the object store; the handle the chunks of its batches name."""
        return (uuid.uuid4().hex, ray.put(context))

    def run(self, handle: tuple[str, Any], chunks: list[bytes]) -> list[bytes]:
        """Runs each chunk as a task; their answers in chunk order."""
        stage_id, ref = handle
        return ray.get([_run_chunk.remote(stage_id, [ref], c) for c in chunks])
