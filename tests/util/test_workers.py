"""simulate, train and evaluate in this process, in two local worker processes and on a
real Dask cluster (a scheduler and two workers on loopback, tests/dask_cluster.py) give
the same bytes; a worker killed mid-run has its tasks run again, with the same bytes;
Ctrl-C ends every worker and this run's tasks on the cluster, and leaves nothing
half-written; an address where no scheduler listens is one line."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from boards import free_port
from conftest import AS_AT_A_TERMINAL, REPO, assert_user_error, run_cli
from dask_cluster import start_cluster
from separable_clips import separable

from sg2vec_edge.datasets.format import write_dataset
from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION

pytestmark = pytest.mark.slow

SIMULATE = ("simulate", "--clips", "4", "--seed", "21", "--horizon", "0.5")
# Long enough (about 2 s an episode) to be mid-run when the test acts.
LONG = ("simulate", "--clips", "12", "--seed", "22")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    started = start_cluster(tmp_path_factory.mktemp("dask"))
    yield started
    started.stop()


@pytest.fixture(scope="module")
def client(cluster):
    with cluster.client() as made:
        yield made


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder``, by its path inside it."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def one_process(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("one") / "ds"
    result = run_cli(*SIMULATE, "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "on 1 process" in result.stdout
    return out


@pytest.fixture(scope="module")
def one_process_long(tmp_path_factory) -> Path:
    """LONG in this one process: what a run of it on workers must equal."""
    out = tmp_path_factory.mktemp("one-long") / "ds"
    result = run_cli(*LONG, "--out", str(out))
    assert result.returncode == 0, result.stderr
    return out


@pytest.fixture
def start():
    """``start(*ARGS)``: ``sg2vec-edge ARGS`` in a new interpreter, as a terminal starts
    it, in a process group of its own (a terminal's Ctrl-C reaches the whole group), to
    be signalled and watched; whatever of it is left is killed at the end."""
    started = []

    def begin(*args: str) -> subprocess.Popen:
        process = subprocess.Popen(
            [sys.executable, "-c", AS_AT_A_TERMINAL, *args],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        started.append(process)
        return process

    yield begin
    for process in started:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.communicate()


def ctrl_c(process: subprocess.Popen) -> None:
    """What a terminal's Ctrl-C does: SIGINT to every process of the group."""
    os.killpg(process.pid, signal.SIGINT)


INTERRUPTED = ["sg2vec-edge: interrupted; nothing half-written was left behind"]


def local_workers(process: subprocess.Popen, count: int = 2, timeout: float = 60) -> list[psutil.Process]:
    """The worker processes of ``process`` once ``count`` have started."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = [c for c in psutil.Process(process.pid).children() if "spawn_main" in " ".join(c.cmdline())]
        if len(found) >= count:
            return found
        assert process.poll() is None, process.communicate()
        time.sleep(0.1)
    raise AssertionError("the worker processes did not start")


def busy_worker(client, timeout: float = 60) -> str:
    """The address of a cluster worker running one of the tasks."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        busy = [address for address, tasks in client.processing().items() if tasks]
        if busy:
            return busy[0]
        time.sleep(0.05)
    raise AssertionError("no task reached the cluster")


def test_simulate_is_the_same_bytes_on_two_workers_and_on_a_cluster(one_process, cluster, tmp_path):
    for where in (("--workers", "2"), ("--cluster", cluster.address)):
        out = tmp_path / where[0].strip("-")
        result = run_cli(*SIMULATE, *where, "--out", str(out))
        assert result.returncode == 0, result.stderr
        assert tree(out) == tree(one_process), where


def first_busy(workers: list[psutil.Process], seconds: float, timeout: float = 120) -> psutil.Process:
    """The first of ``workers`` to have used ``seconds`` of CPU. On a loaded machine one
    worker can take every episode while the other is still importing, and the pool
    ends that one with the batch: a worker gone is passed over, not waited on."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for worker in workers:
            try:
                if sum(worker.cpu_times()[:2]) >= seconds:
                    return worker
            except psutil.NoSuchProcess:
                continue
        time.sleep(0.05)
    raise AssertionError(f"no worker used {seconds} s of CPU within {timeout} s")


def test_a_local_worker_killed_mid_run_has_its_episodes_run_again(one_process_long, start, tmp_path):
    # LONG, not SIMULATE: SIMULATE's 4 episodes take 2 workers about 3 s of CPU each,
    # imports (2 to 2.5 s) included, so a worker may be done before any threshold past its
    # imports; LONG's 12 keep both busy for several more.
    run = start(*LONG, "--workers", "2", "--out", str(tmp_path / "ds"))
    # Past its imports and into an episode: the batch is running.
    victim = first_busy(local_workers(run), 3.5)
    victim.kill()
    assert run.poll() is None  # mid-run
    _, err = run.communicate(timeout=300)
    assert run.returncode == 0, err
    assert tree(tmp_path / "ds") == tree(one_process_long)


def test_a_cluster_worker_killed_mid_run_has_its_episodes_run_again(one_process, cluster, client, start, tmp_path):
    run = start(*SIMULATE, "--cluster", cluster.address, "--out", str(tmp_path / "ds"))
    address = busy_worker(client)
    psutil.Process(client.run(os.getpid, workers=[address])[address]).kill()
    assert run.poll() is None
    _, err = run.communicate(timeout=300)
    assert run.returncode == 0, err
    assert tree(tmp_path / "ds") == tree(one_process)
    client.wait_for_workers(2, timeout=60)  # its nanny restarts it, for the next test


def test_ctrl_c_ends_every_local_worker_at_once_and_leaves_nothing(start, tmp_path):
    data = tmp_path / "ds"
    write_dataset(data, separable(12).clips, SG_COLLISION, 15, {"source": "test"})
    # Folds of many epochs: a worker let finish its fold would hold the run for seconds.
    run = start(
        "train", "--model", "sg2vec", "--data", str(data), "--folds", "2", "--epochs", "500", "--patience", "500",
        "--threads", "1", "--workers", "2", "--copies-meant", "--out", str(tmp_path / "run"),
    )  # fmt: skip
    workers = local_workers(run)
    time.sleep(6)  # into the first folds
    assert run.poll() is None
    ctrl_c(run)
    interrupted = time.monotonic()
    _, err = run.communicate(timeout=60)
    assert time.monotonic() - interrupted < 10  # a fold left to finish takes a minute
    assert run.returncode == 130 and err.strip().splitlines() == INTERRUPTED, err
    _, alive = psutil.wait_procs(workers, timeout=1)
    assert not alive
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_ctrl_c_as_the_workers_start_is_one_line(start, tmp_path):
    """Before a worker ignores SIGINT itself, the group's SIGINT must not reach it as a
    KeyboardInterrupt (a traceback of multiprocessing's on stderr)."""
    run = start(*SIMULATE, "--workers", "2", "--out", str(tmp_path / "ds"))
    workers = local_workers(run, count=1)
    ctrl_c(run)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 130 and err.strip().splitlines() == INTERRUPTED, err
    _, alive = psutil.wait_procs(workers, timeout=5)
    assert not alive and list(tmp_path.iterdir()) == []


# A worker spawned, its start data not yet written, when the group's SIGINT comes, and
# a thread of the parent's that does not block SIGINT (as tqdm's monitor or torch's
# threads) takes it: deterministic, where the test above needs the timing to land.
SIGINT_INSIDE_SPAWN = """
import multiprocessing.util, os, signal, threading, time
threading.Thread(target=time.sleep, args=(60,), daemon=True).start()
spawned = multiprocessing.util.spawnv_passfds
def spawn(path, args, fds):
    pid = spawned(path, args, fds)
    if '--multiprocessing-fork' in args:
        os.killpg(0, signal.SIGINT)
        time.sleep(0.5)
    return pid
multiprocessing.util.spawnv_passfds = spawn
"""


def test_ctrl_c_inside_a_workers_spawn_is_one_line(tmp_path):
    run = subprocess.run(
        [sys.executable, "-c", SIGINT_INSIDE_SPAWN + AS_AT_A_TERMINAL, *SIMULATE, "--workers", "2",
         "--out", str(tmp_path / "ds")],
        cwd=REPO, capture_output=True, text=True, timeout=120, start_new_session=True,
    )  # fmt: skip
    assert run.returncode == 130 and run.stderr.strip().splitlines() == INTERRUPTED, run.stderr
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_cancels_the_runs_tasks_on_the_cluster(cluster, client, start, tmp_path):
    run = start(*LONG, "--cluster", cluster.address, "--out", str(tmp_path / "ds"))
    busy_worker(client)
    ctrl_c(run)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 130, err
    deadline = time.monotonic() + 20
    while any(client.processing().values()) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(client.processing().values())
    assert list(tmp_path.iterdir()) == []


def stopped(number: int) -> list[str]:
    return [f"sg2vec-edge: stopped by {signal.Signals(number).name}; nothing half-written was left behind"]


@pytest.mark.parametrize("number", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
@pytest.mark.parametrize("command", ["simulate", "train"])
def test_a_kill_or_a_hangup_of_a_local_worker_run_ends_every_worker_and_leaves_nothing(
    start, tmp_path, command, number
):
    """As ``kill PID`` sends it: to the run alone, not its group. Every child ends with it
    (the workers and multiprocessing's resource tracker), with one line."""
    if command == "simulate":
        run = start(*LONG, "--workers", "2", "--out", str(tmp_path / "out"))
    else:
        data = tmp_path / "ds"
        write_dataset(data, separable(12).clips, SG_COLLISION, 15, {"source": "test"})
        run = start(
            "train", "--model", "sg2vec", "--data", str(data), "--folds", "2", "--epochs", "500", "--patience",
            "500", "--threads", "1", "--workers", "2", "--copies-meant", "--out", str(tmp_path / "out"),
        )  # fmt: skip
    first_busy(local_workers(run), 3.5)  # past their imports: the tasks are running
    children = psutil.Process(run.pid).children(recursive=True)
    os.kill(run.pid, number)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 128 + number and err.strip().splitlines() == stopped(number), err
    _, alive = psutil.wait_procs(children, timeout=5)
    assert not alive
    assert not (tmp_path / "out").exists()


def test_a_kill_of_a_cluster_run_cancels_its_tasks(cluster, client, start, tmp_path):
    run = start(*LONG, "--cluster", cluster.address, "--out", str(tmp_path / "ds"))
    busy_worker(client)
    os.kill(run.pid, signal.SIGTERM)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 128 + signal.SIGTERM and err.strip().splitlines() == stopped(signal.SIGTERM), err
    deadline = time.monotonic() + 20
    while any(client.processing().values()) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(client.processing().values())
    assert list(tmp_path.iterdir()) == []


def test_an_address_without_a_scheduler_is_one_line(tmp_path):
    address = f"tcp://127.0.0.1:{free_port()}"
    result = run_cli(*SIMULATE, "--cluster", address, "--out", str(tmp_path / "ds"))
    assert_user_error(result, f"cannot reach a Dask scheduler at --cluster {address}")
    # A server that accepts and never speaks: the client's handshake would wait for ever.
    with socket.create_server(("127.0.0.1", 0)) as silent:
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        result = run_cli(*SIMULATE, "--cluster", address, "--out", str(tmp_path / "ds"))
    assert_user_error(result, f"nothing at --cluster {address} answered as a Dask scheduler within 5 s")
    assert not (tmp_path / "ds").exists()


def test_a_cluster_of_threaded_workers_is_refused(tmp_path):
    threaded = start_cluster(tmp_path / "dask", workers=1, threads=2)
    try:
        result = run_cli(*SIMULATE, "--cluster", threaded.address, "--out", str(tmp_path / "ds"))
    finally:
        threaded.stop()
    assert_user_error(result, "runs 2 threads: start the cluster's workers with --nthreads 1")
    assert not (tmp_path / "ds").exists()


def test_train_and_evaluate_give_the_same_files_on_two_workers_and_on_a_cluster(
    default_export, one_process, cluster, tmp_path
):
    data = tmp_path / "ds"
    write_dataset(data, separable(12).clips, SG_COLLISION, 15, {"source": "test"})
    artifact = default_export[0] / "sg2vec.onnx"
    outputs = []
    for name, where in (("one", ()), ("two", ("--workers", "2")), ("cluster", ("--cluster", cluster.address))):
        run = tmp_path / name / "run"
        trained = run_cli(
            "train", "--model", "sg2vec", "--data", str(data), "--folds", "2", "--epochs", "2", "--threads", "1",
            "--copies-meant", *where, "--out", str(run),
        )  # fmt: skip
        assert trained.returncode == 0, trained.stderr
        evaluated = run_cli("evaluate", str(artifact), "--data", str(one_process), *where, "--out", str(run / "e.json"))
        assert evaluated.returncode == 0, evaluated.stderr
        metrics = json.loads((run / "sg2vec-metrics.json").read_text())
        # How long it took and where it ran: all that may differ.
        ran_on, _ = metrics.pop("ran_on"), metrics.pop("seconds")
        outputs.append(((run / "sg2vec.pt").read_bytes(), metrics, (run / "e.json").read_bytes()))
        assert ran_on == {"one": "1 process", "two": "2 local worker processes", "cluster": "a Dask cluster"}[name]
    assert outputs[0] == outputs[1] == outputs[2]
    assert json.loads(outputs[0][2])["clips"] == 4
