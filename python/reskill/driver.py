"""The Ray driver: ``python -m reskill.driver``, started by ``reskill train --ray``, ``reskill
evaluate --ray`` and the trainer node. It reads one request (JSON) on stdin, connects to the
cluster it names, runs the work with its jobs as Ray tasks, and writes each query's round and
the result as JSON lines on stdout."""

from __future__ import annotations

import json
import os
import sys

from reskill import _native
from reskill._native import ReskillError


def main() -> int:
    # The answer goes out on stdout alone; whatever else is printed (Ray's own messages about
    # workers, say) goes to stderr.
    answer = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    request = sys.stdin.read()
    try:
        address = json.loads(request)["ray"]
    except (ValueError, KeyError, TypeError) as e:
        print(json.dumps({"Error": f"a request that does not parse: {e}"}), file=answer)
        return 1

    def emit(line: str) -> None:
        print(line, file=answer, flush=True)

    try:
        from reskill.ray_farm import RayFarm

        farm = RayFarm(address)
        _native.serve(request, farm, emit)
    except ReskillError as e:
        emit(json.dumps({"Error": str(e)}))
        return 1
    except ModuleNotFoundError as e:
        emit(json.dumps({"Error": f"{e.name} is not installed (pip install 'reskill[ray]')"}))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
