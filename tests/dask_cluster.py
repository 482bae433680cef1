"""A real Dask distributed cluster for the tests of ``--cluster``: a scheduler and two
workers started as child processes with this environment's ``dask`` command, every one
bound to 127.0.0.1, each in a session of its own so that it is ended, with the
processes it started, by its process id."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from boards import free_port

DASK = str(Path(sys.executable).with_name("dask"))


def _start(command: list[str], log: Path) -> subprocess.Popen:
    with open(log, "wb") as handle:
        return subprocess.Popen(
            command, stdin=subprocess.DEVNULL, stdout=handle, stderr=subprocess.STDOUT, start_new_session=True
        )


def _end(process: subprocess.Popen) -> None:
    """SIGTERM to the process's session (a worker's nanny and its worker), then SIGKILL."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGTERM)
    try:
        process.wait(10)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()


@dataclass
class Cluster:
    address: str
    scheduler: subprocess.Popen
    workers: list[subprocess.Popen]
    folder: Path

    def client(self):
        from distributed import Client

        return Client(self.address, timeout=10, set_as_default=False)

    def stop(self) -> None:
        for process in [*self.workers, self.scheduler]:
            _end(process)


def start_cluster(folder: Path, workers: int = 2, threads: int = 1) -> Cluster:
    """A scheduler on a free loopback port and ``workers`` workers of ``threads``
    threads each, returned once every worker has joined."""
    folder.mkdir(parents=True, exist_ok=True)
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    scheduler = _start(
        [DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], folder / "scheduler.log"
    )
    started = [
        _start(
            [
                DASK,
                "worker",
                address,
                "--host",
                "127.0.0.1",
                "--nworkers",
                "1",
                "--nthreads",
                str(threads),
                "--no-dashboard",
            ],
            folder / f"worker{number}.log",
        )
        for number in range(workers)
    ]
    cluster = Cluster(address, scheduler, started, folder)
    try:
        deadline = time.monotonic() + 60
        while True:
            with contextlib.suppress(OSError, TimeoutError):
                with cluster.client() as client:
                    client.wait_for_workers(workers, timeout=60)
                    return cluster
            if scheduler.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError((folder / "scheduler.log").read_text()[-2000:])
            time.sleep(0.2)
    except BaseException:
        cluster.stop()
        raise
