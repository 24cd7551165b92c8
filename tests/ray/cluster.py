"""A Ray cluster on loopback for the tests: a head with no CPUs of its own and worker nodes of
one CPU each, every node a `ray start` (through loopback.py), all stopped by `ray stop` however
the test ends. Importable from tests/ros too (it needs only the Python of target/py/venv)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PYTHON = ROOT / "target" / "py" / "venv" / "bin" / "python"
LOOPBACK = Path(__file__).with_name("loopback.py")
RAY = ROOT / "target" / "py" / "venv" / "bin" / "ray"
BIN = ROOT / "target" / "release"

# What a driver on this machine needs to reach a loopback cluster, and the driver's interpreter.
DRIVER_ENV = {
    "RAY_USAGE_STATS_ENABLED": "0",
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
    "RESKILL_PYTHON": str(PYTHON),
}
# A second node on one host needs ports of its own: 0 lets each pick a free one.
WORKER_PORTS = [
    "--dashboard-agent-listen-port=0",
    "--dashboard-agent-grpc-port=0",
    "--runtime-env-agent-port=0",
    "--metrics-export-port=0",
    "--node-manager-port=0",
    "--object-manager-port=0",
]


def _ray(*args: str, timeout: float = 120) -> None:
    # loopback.py sets the cluster switch for the node's processes itself.
    env = {k: v for k, v in os.environ.items() if k != "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"}
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    r = subprocess.run([str(PYTHON), str(LOOPBACK), *args], env=env, timeout=timeout,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    assert r.returncode == 0, f"ray {' '.join(args)}: {r.stderr[-3000:]}"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop() -> None:
    """Stops every Ray process of this machine's user (Ray has no narrower stop)."""
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    subprocess.run([str(RAY), "stop", "--force"], env=env, timeout=120,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


class Cluster:
    """A head on 127.0.0.1:`port` and `add_worker()`'s worker nodes."""

    def __init__(self, port: int, temp_dir: Path) -> None:
        self.address = f"127.0.0.1:{port}"
        self.workers = 0
        stop()
        _ray("start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=0",
             "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp_dir}")

    def add_worker(self) -> None:
        _ray("start", f"--address={self.address}", "--node-ip-address=127.0.0.1", "--num-cpus=1",
             "--disable-usage-stats", *WORKER_PORTS)
        self.workers += 1
        self.wait_for_cpus(self.workers)

    def wait_for_cpus(self, cpus: int, timeout: float = 60) -> None:
        """Until the cluster reports `cpus` CPUs (a node counts once the head knows it)."""
        probe = ("import ray, sys; ray.init(address=sys.argv[1], logging_level='ERROR'); "
                 "print(int(ray.cluster_resources().get('CPU', 0)))")
        deadline = time.monotonic() + timeout
        while True:
            out = subprocess.run([str(PYTHON), "-c", probe, self.address], capture_output=True,
                                 text=True, timeout=60, env={**os.environ, **DRIVER_ENV})
            if out.stdout.strip() == str(cpus):
                return
            if time.monotonic() > deadline:
                raise AssertionError(f"the cluster has {out.stdout.strip()!r} CPUs, not {cpus}: "
                                     f"{out.stderr[-2000:]}")
            time.sleep(1)

    def stop(self) -> None:
        stop()


def running(workers: int = 0):
    """A cluster with `workers` worker nodes for a fixture to yield from, stopped and its files
    removed however the fixture ends."""
    # Short: Ray's sockets live under it, and a socket's path has at most 107 bytes.
    temp = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))
    c = Cluster(free_port(), temp)
    try:
        for _ in range(workers):
            c.add_worker()
        yield c
    finally:
        if "ray" in sys.modules:
            sys.modules["ray"].shutdown()  # this process's connection, before the cluster goes
        c.stop()
        shutil.rmtree(temp, ignore_errors=True)
