"""Independent tasks (episodes, folds, clips) run in this process, in local worker
processes, or on a Dask distributed cluster, with the results in task order whatever
the order they finish in: each task's randomness comes from its own arguments (a seed
derived from the run's seed and the task's index), never from the worker that runs it,
so a run's output is the same bytes however it ran.

A worker that dies has its tasks run again (local: a new pool for the unfinished
ones; Dask: its scheduler moves them), so the results are still complete. Ctrl-C ends
every local worker, or cancels this run's tasks on the cluster, before it reaches the
caller, which then writes nothing.
"""

from __future__ import annotations

import concurrent.futures
import logging
import multiprocessing
import platform
import signal
import socket
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..errors import UserError, first_line
from . import signals
from .versions import installed

# Pools broken, in a row without a task finishing, before a local run gives up: a task
# that kills its worker every time is a bug or a machine out of memory, not bad luck.
MOST_BROKEN_POOLS = 3
CONNECT_TIMEOUT_S = 5.0
GIVE_ADDRESS = "give the address its scheduler prints, e.g. tcp://HOST:8786"


@dataclass(frozen=True)
class Workers:
    """Where tasks run: ``count`` local processes (1: this process), or the Dask
    cluster whose scheduler is at ``cluster``."""

    count: int = 1
    cluster: str | None = None

    @property
    def in_process(self) -> bool:
        return self.count == 1 and not self.cluster

    def describe(self) -> str:
        if self.cluster:
            return f"the Dask cluster at {self.cluster}"
        return "1 process" if self.count == 1 else f"{self.count} local worker processes"


def run_tasks(
    function: Callable,
    tasks: Sequence,
    workers: Workers,
    shared=None,
    done: Callable | None = None,
    describe: str = "",
    unit: str = "task",
) -> list:
    """``function(shared, task)`` for every task, the results in task order. ``shared``
    (a dataset, say) goes to each worker once; ``done(index, result)`` is called in
    this process as each task finishes, in the order they finish; a tqdm bar counts them."""
    from tqdm import tqdm

    if not tasks:
        return []
    # Off where stderr is no terminal (disable=None): a log would keep the bar above a late error.
    with tqdm(total=len(tasks), desc=describe, unit=unit, disable=None, leave=False) as bar:

        def finished(index: int, result) -> None:
            bar.update()
            if done is not None:
                done(index, result)

        if workers.cluster:
            return _on_cluster(function, tasks, workers.cluster, shared, finished)
        if workers.in_process:
            results = []
            try:
                for index, task in enumerate(tasks):
                    results.append(function(shared, task))
                    finished(index, results[-1])
            finally:
                _made.clear()  # what the tasks set up for ``shared``, kept no longer than the run
            return results
        return _in_processes(function, tasks, workers.count, shared, finished)


_made: list = []  # (shared, make, what it made) for the last shared data this process was given


def per_process(shared, make: Callable):
    """``make(shared)``, made once per process and shared data: a task's setup that the
    tasks after it in the same worker reuse (a runtime, padded tensors)."""
    if not _made or _made[0][0] is not shared or _made[0][1] is not make:
        _made[:] = [(shared, make, make(shared))]
    return _made[0][2]


# ---- local processes ----------------------------------------------------------------

_SHARED = None  # a worker process's copy of ``shared``


def _start_worker(shared) -> None:
    from tqdm import tqdm

    global _SHARED
    _SHARED = shared
    # Ctrl-C is the parent's to handle: it ends the workers itself, and a worker's own
    # KeyboardInterrupt would come back as a task's error. A kill or a hangup ends a
    # worker as any process (the parent then runs its tasks again, or is ending too).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM, signal.SIGHUP})
    # A worker's bars (off) need no lock across processes; tqdm's default one is a
    # semaphore that a killed worker would leave behind.
    tqdm.set_lock(threading.RLock())


def _call(function: Callable, task):
    return function(_SHARED, task)


def _end(pool: concurrent.futures.ProcessPoolExecutor, kill: bool) -> None:
    """Stop ``pool`` and wait for its threads, so that none of its queues outlives it;
    with ``kill``, its running tasks too (no public way to before Python 3.14). An
    idle pool's workers are let go, not killed, so that each frees its semaphores."""
    processes = list((getattr(pool, "_processes", None) or {}).values()) if kill else []
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.kill()
    pool.shutdown(wait=True)


def _in_processes(function: Callable, tasks: Sequence, count: int, shared, finished) -> list:
    results: dict[int, object] = {}
    broken = 0
    # Spawned, not forked: a fork of a process whose torch or OpenMP threads are running can hang.
    context = multiprocessing.get_context("spawn")
    while len(results) < len(tasks):
        pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=min(count, len(tasks) - len(results)),
            mp_context=context,
            initializer=_start_worker,
            initargs=(shared,),
        )
        idle = False
        try:
            # After the pool is made: starting multiprocessing's resource tracker unblocks SIGINT.
            with signals.held():
                futures = {
                    pool.submit(_call, function, task): index
                    for index, task in enumerate(tasks)
                    if index not in results
                }
            for future in concurrent.futures.as_completed(futures):
                try:
                    result = future.result()
                except concurrent.futures.process.BrokenProcessPool:
                    break  # a worker died: the unfinished tasks go to a new pool
                results[futures[future]] = result
                broken = 0
                finished(futures[future], result)
            else:
                idle = True
                continue
            broken += 1
            if broken >= MOST_BROKEN_POOLS:
                raise UserError(
                    f"worker processes died {broken} times in a row before a task finished (killed, or out of "
                    "memory?): run with fewer --workers"
                )
        finally:
            _end(pool, kill=not idle)
    return [results[index] for index in range(len(tasks))]


# ---- a Dask cluster -----------------------------------------------------------------


def _answers(address: str) -> None:
    """Refuse a tcp address where nothing listens, or where what listens says nothing
    within the timeout: a Dask scheduler greets each connection at once, and the
    client's own handshake would wait for ever on a server that never writes."""
    scheme, _, rest = address.partition("://")
    if scheme in ("tls", "wss"):
        import dask.config

        if not dask.config.get("distributed.comm.tls.ca-file", None):
            raise UserError(
                f"--cluster {address} needs Dask's TLS settings, which its configuration lacks: set "
                "distributed.comm.tls.ca-file (and the client's certificate and key) as Dask's TLS docs say"
            )
    if scheme != "tcp":
        return
    host, _, port = rest.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S) as probe:
            probe.settimeout(CONNECT_TIMEOUT_S)
            greeted = probe.recv(1, socket.MSG_PEEK)
    except TimeoutError:
        raise UserError(
            f"nothing at --cluster {address} answered as a Dask scheduler within {CONNECT_TIMEOUT_S:g} s: "
            + GIVE_ADDRESS
        ) from None
    except OSError as exc:
        raise UserError(
            f"cannot reach a Dask scheduler at --cluster {address} ({exc.strerror or exc}): " + GIVE_ADDRESS
        ) from None
    if not greeted:
        raise UserError(f"what listens at --cluster {address} closed the connection: it is no Dask scheduler")


def stack_versions() -> dict:
    """The versions that make a task's result what it is, as a worker reports them."""
    names = ("sg2vec-edge", "torch", "numpy", "onnxruntime", "highway-env", "gymnasium", "scikit-learn")
    return {"python": platform.python_version(), **{name: installed(name) for name in names}}


def connect(address: str):
    """A client of the Dask scheduler at ``address``, whose scheduler and workers run
    the versions this process does, one thread each; an unreachable address, or
    anything else, is one line."""
    try:
        from distributed import Client
    except ModuleNotFoundError as exc:
        raise UserError(
            "--cluster needs Dask's distributed, which this install lacks: pip install 'sg2vec-edge[cluster]'"
        ) from exc
    _answers(address)
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except Exception as exc:  # noqa: BLE001 - a server that is no scheduler can make the client raise anything
        raise UserError(
            f"cannot reach a Dask scheduler at --cluster {address} ({first_line(exc)}): " + GIVE_ADDRESS
        ) from None
    try:
        _check_cluster(client, address)
    except BaseException:
        client.close()
        raise
    return client


def _check_cluster(client, address: str) -> None:
    # The scheduler reads the tasks too (their arguments are this package's objects).
    try:
        reported = {"the scheduler": client.run_on_scheduler(stack_versions)}
        reported.update(client.run(stack_versions))
    except Exception as exc:  # noqa: BLE001 - whatever a remote import raises, said in one line
        raise UserError(
            f"the Dask cluster at {address} cannot run sg2vec-edge ({first_line(exc)}): install this sg2vec-edge "
            "on its scheduler and workers"
        ) from None
    if len(reported) == 1:
        raise UserError(f"the Dask cluster at {address} has no workers: start some (dask worker {address})")
    wanted = stack_versions()
    for where, versions in reported.items():
        # The scheduler only reads the tasks: it may lack what runs them.
        names = ("sg2vec-edge",) if where == "the scheduler" else tuple(wanted)
        differ = [f"{k} {versions.get(k)} (here {wanted[k]})" for k in names if versions.get(k) != wanted[k]]
        if differ:
            raise UserError(
                f"{where} of the Dask cluster at {address} runs {', '.join(differ)}: give the cluster the same "
                "versions as this machine, so that its results are what this machine's would be"
            )
    # Tasks of one process share its simulator, torch's seed and thread count.
    threaded = {worker: n for worker, n in client.nthreads().items() if n != 1}
    if threaded:
        worker, n = next(iter(threaded.items()))
        raise UserError(
            f"the Dask worker {worker} runs {n} threads: start the cluster's workers with --nthreads 1 "
            "(as many per node as it has cores), since tasks of one process share its simulator and torch"
        )


def _on_cluster(function: Callable, tasks: Sequence, address: str, shared, finished) -> list:
    from distributed import KilledWorker, as_completed

    client = connect(address)
    futures = []
    # The client's own log lines (reconnecting to a lost scheduler) would bury the one line a failure gets.
    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        # On every worker, so that a worker's death loses no copy the others need.
        shared_data = client.scatter(shared, broadcast=True, hash=False) if shared is not None else None
        futures = [client.submit(function, shared_data, task, pure=False) for task in tasks]
        index_of = {future.key: index for index, future in enumerate(futures)}
        results: dict[int, object] = {}
        for future, result in as_completed(futures, loop=client.loop, with_results=True):
            if future.cancelled():  # the scheduler lost: as_completed gives the error as the result
                raise UserError(f"the Dask scheduler at {address} went away mid-run: nothing was written")
            results[index_of[future.key]] = result
            finished(index_of[future.key], result)
        return [results[index] for index in range(len(tasks))]
    except KilledWorker:
        raise UserError(
            f"workers of the Dask cluster at {address} died again and again running one task (out of memory?): "
            "give its workers more memory each, or fewer workers per node"
        ) from None
    except (OSError, TimeoutError) as exc:  # the connection to the scheduler, lost
        raise UserError(
            f"lost the Dask scheduler at {address} mid-run ({first_line(exc)}): nothing was written"
        ) from None
    finally:
        if futures:
            client.cancel(futures)
        client.close()
        log.setLevel(level)
