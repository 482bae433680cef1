"""Shared fixtures: a public-code (PyG) sg2vec checkpoint, the exports the tests share,
and the CLI run as a user would."""

from __future__ import annotations

import contextlib
import copy
import io
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from reference_pyg import PublicMRGCN

from sg2vec_edge.cli import main

TESTS = Path(__file__).resolve().parent  # helpers, data and stand-ins; the tests are in folders mirroring the rooms
REPO = TESTS.parent


class _Watched(io.StringIO):
    """Standard output that calls ``at[text]()`` the first time ``text`` is written."""

    def __init__(self, at: dict):
        super().__init__()
        self.at = dict(at)

    def write(self, text: str) -> int:
        for marker in [m for m in self.at if m in text]:
            self.at.pop(marker)()
        return super().write(text)


def run_cli(
    *args: str, cwd: Path | None = None, env: dict | None = None, at: dict | None = None
) -> subprocess.CompletedProcess:
    """``sg2vec-edge ARGS`` as ``main(argv)`` in this interpreter, in folder ``cwd``
    with ``env`` added to the environment: exit code, stdout, stderr, as a new
    interpreter would give them, without its start (torch alone takes seconds).
    Everything the command changes of this process is put back (folder, environment,
    torch's thread count); an exception it lets escape fails the test, as a traceback
    would. ``at``: text -> what to do the moment the command prints it (a power step
    between two windows). ``run_in_new_interpreter`` is the real thing, for the
    contract itself."""
    out, err = _Watched(at or {}), io.StringIO()
    saved_env, saved_cwd, saved_threads = dict(os.environ), os.getcwd(), torch.get_num_threads()
    try:
        os.environ.update(env or {})
        os.chdir(cwd or REPO)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as exc:  # argparse: --help, or a bad argument
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(saved_cwd)
        os.environ.clear()
        os.environ.update(saved_env)
        torch.set_num_threads(saved_threads)
    return subprocess.CompletedProcess(["sg2vec-edge", *args], code, out.getvalue(), err.getvalue())


# sg2vec-edge as a terminal starts it: Ctrl-C raises KeyboardInterrupt. (A shell's
# background job, as a CI script may run the tests, inherits SIGINT ignored, and Python
# keeps an ignored SIGINT ignored.) ``[sys.executable, "-c", AS_AT_A_TERMINAL, *args]``.
AS_AT_A_TERMINAL = (
    "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "sys.argv[0] = 'sg2vec-edge'; runpy.run_module('sg2vec_edge', run_name='__main__')"
)


def run_in_new_interpreter(*args: str, cwd: Path | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
    """``sg2vec-edge ARGS`` in a fresh interpreter (``env`` added to this one's):
    exit code, stdout, stderr, warnings and all."""
    return subprocess.run(
        [sys.executable, "-m", "sg2vec_edge", *args],
        capture_output=True,
        text=True,
        cwd=cwd or REPO,
        env={**os.environ, **(env or {})},
        timeout=600,
    )


# Short windows and few queries: the tests check behaviour, not speed.
QUICK = ("--duration", "1", "--idle", "1", "--warmup", "5", "--min-queries", "20")


# What profile prints between the idle window's end and the warm-up: where a power step
# goes, so that each window sees one level only and a misplaced window sees the other.
WARM_UP = "warm-up queries"


def profile_cli(
    artifacts: Path,
    out: Path,
    *args: str,
    quick: bool = True,
    bin_dir: Path | None = None,
    at: dict | None = None,
    **env: str,
) -> subprocess.CompletedProcess:
    """``sg2vec-edge profile`` of ``artifacts`` into ``out``, on QUICK windows unless
    told otherwise; ``bin_dir`` goes first on PATH, ``env`` is added, ``at`` as for
    ``run_cli``."""
    if bin_dir:
        env["PATH"] = with_path(bin_dir)
    return run_cli(
        "profile", "--artifacts", str(artifacts), "--out", str(out), *(QUICK if quick else ()), *args, env=env, at=at
    )


def assert_user_error(result: subprocess.CompletedProcess, *fragments: str) -> None:
    """Exit 2, one line on stderr naming the problem, no traceback."""
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


def public_reference(
    num_features: int, ratio: float = 0.25, seed: int = 7, scale: float = 1.0, scorer_scale: float = 1.0
) -> PublicMRGCN:
    """The public PyG model with seeded weights: PyG's initialisation with biases drawn
    non-zero (PyG starts them at zero, which would let a dropped ``+ bias`` pass),
    every tensor times ``scale`` and the SAGPool scorer's times ``scorer_scale`` more."""
    torch.manual_seed(seed)
    model = PublicMRGCN(num_features, 12, ratio).eval()
    with torch.no_grad():
        for name, param in model.named_parameters():
            if name.endswith("bias"):
                param.uniform_(-0.5, 0.5)
            param.mul_(scale * (scorer_scale if name.startswith("pool1.") else 1.0))
    return model


# A trained-like checkpoint: weights 3x the initialisation and a scorer 30x, so that
# tanh of the SAGPool score is exactly 1.0 in float32 for many nodes.
SATURATED = {"scale": 3.0, "scorer_scale": 10.0}
FEATURES = (8, 9, 12)  # sg-collision-prediction, roadscene2vec, sg-collision-prediction + xyzd


@pytest.fixture(scope="session")
def pyg_checkpoints(tmp_path_factory) -> dict[int, Path]:
    """Saturated state_dicts of the public PyG model (attn and lstm_decoder included)
    for each F of FEATURES."""
    folder = tmp_path_factory.mktemp("checkpoints")
    paths = {}
    for num_features in FEATURES:
        path = folder / f"pyg_f{num_features}.pt"
        torch.save(public_reference(num_features, **SATURATED).state_dict(), path)
        paths[num_features] = path
    return paths


def assert_matches_pyg(got: np.ndarray, reference: PublicMRGCN, clip) -> None:
    """``got`` [T, 2] equals the PyG model's log-probabilities on ``clip`` by the
    export's parity rule, with PyG's own float32 run as the measure of float32 noise:
    |got - pyg float64| <= noise_bound(|pyg float32 - pyg float64|, scale)."""
    from sg2vec_edge.exporters.parity import noise_bound

    with torch.no_grad():
        exact = copy.deepcopy(reference).double()(clip, torch.float64).numpy()
        fp32 = reference(clip).numpy()
    bound = noise_bound(float(np.abs(fp32 - exact).max()), float(np.abs(exact).max()))
    assert np.abs(got - exact).max() <= bound, (np.abs(got - exact).max(), bound)


def export(out: Path, *args: str) -> Path:
    """``sg2vec-edge export --out OUT ARGS``, which must succeed."""
    result = run_cli("export", "--out", str(out), *args)
    assert result.returncode == 0, result.stderr
    return out


@pytest.fixture(scope="session")
def pyg_exports(tmp_path_factory, pyg_checkpoints) -> dict[int, Path]:
    """Export folders of sg2vec from the public-layout checkpoints, F = 8 and 12."""
    return {
        num_features: export(
            tmp_path_factory.mktemp(f"pyg{num_features}") / "export", "--model", "sg2vec", "--checkpoint", str(path)
        )
        for num_features, path in pyg_checkpoints.items()
    }


@pytest.fixture(scope="session")
def px2_export(tmp_path_factory, pyg_checkpoints) -> Path:
    """A px2-flavour export folder: the bundled DPM, then sg2vec from the saturated F = 8 checkpoint."""
    root = tmp_path_factory.mktemp("px2")
    export(root, "--target", "px2", "--model", "dpm")
    return export(root, "--target", "px2", "--model", "sg2vec", "--checkpoint", str(pyg_checkpoints[8]))


@pytest.fixture(scope="session")
def legacy_exports(tmp_path_factory) -> dict[int, Path]:
    """Exports of both models in the two legacy flavours the shipped targets use besides
    px2, by their opset: 13 (jetson-trt8) and 17 (xavier-nx)."""
    return {
        opset: export(tmp_path_factory.mktemp(f"legacy{opset}"), "--target", target)
        for opset, target in ((13, "jetson-trt8"), (17, "xavier-nx"))
    }


STANDINS = Path(__file__).parent / "standins"


def _stand_in(folder: Path, name: str) -> Path:
    """``folder``/bin holding the stand-in ``standins/NAME``, run by this interpreter."""
    bin_dir = folder / "bin"
    bin_dir.mkdir(exist_ok=True)
    script = bin_dir / name
    _, body = (STANDINS / name).read_text().split("\n", 1)
    script.write_text(f"#!{sys.executable}\n{body}")
    script.chmod(0o755)
    return bin_dir


def stand_in_tegrastats(folder: Path) -> Path:
    """``folder``/bin holding the stand-in ``tegrastats`` (what it prints, by its
    $FAKE_TEGRASTATS_* variables)."""
    return _stand_in(folder, "tegrastats")


def stand_in_trtexec(folder: Path) -> Path:
    """``folder``/bin holding the stand-in ``trtexec`` (what it replays, from the folder
    $TRTEXEC_FIXTURE)."""
    return _stand_in(folder, "trtexec")


@pytest.fixture
def tegrastats_bin(tmp_path) -> Path:
    return stand_in_tegrastats(tmp_path)


def make_rapl_tree(root: Path, max_range_uj: int) -> dict[str, Path]:
    """A powercap tree as Linux has it: a package with core and dram, and psys."""
    zones = {"intel-rapl:0": "package-0", "intel-rapl:0:0": "core", "intel-rapl:0:1": "dram", "intel-rapl:1": "psys"}
    files = {}
    for folder, name in zones.items():
        (root / folder).mkdir(parents=True)
        (root / folder / "name").write_text(name + "\n")
        (root / folder / "max_energy_range_uj").write_text(f"{max_range_uj}\n")
        (root / folder / "energy_uj").write_text("0\n")
        files[name] = root / folder / "energy_uj"
    return files


# Each zone's power in the fake tree: idle, and once the load starts.
RAPL_IDLE_W = {"package-0": 4.0, "core": 2.0, "dram": 1.0, "psys": 15.0}
RAPL_LOADED_W = {"package-0": 10.0, "core": 6.0, "dram": 2.0, "psys": 25.0}


@contextlib.contextmanager
def running_rapl(root: Path, max_range_uj: int):
    """``make_rapl_tree(root)`` whose counters run (and wrap) at RAPL_IDLE_W until the
    event yielded is set, then at RAPL_LOADED_W; stopped on leaving."""
    files = make_rapl_tree(root, max_range_uj)
    stop, loaded = threading.Event(), threading.Event()
    energy_uj = dict.fromkeys(files, 0.0)

    def counters():
        last = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            for name, path in files.items():  # replaced whole, as a sysfs read never sees half a value
                energy_uj[name] += (now - last) * (RAPL_LOADED_W if loaded.is_set() else RAPL_IDLE_W)[name] * 1e6
                staged = path.with_name("energy_uj.new")
                staged.write_text(f"{int(energy_uj[name]) % max_range_uj}\n")
                os.replace(staged, path)
            last = now
            time.sleep(0.002)

    writer = threading.Thread(target=counters, daemon=True)
    writer.start()
    try:
        yield loaded
    finally:
        stop.set()
        writer.join()


@contextlib.contextmanager
def logging_meter(log: Path, interval_s: float, idle_w: float = 3.0, loaded_w: float = 7.5):
    """An external meter writing a generic CSV log (wall-clock time, watts) at ``log``
    every ``interval_s``: ``idle_w`` until the event yielded is set, then ``loaded_w``."""
    stop, loaded = threading.Event(), threading.Event()

    def meter():
        with open(log, "w") as handle:
            handle.write("timestamp,power\n")
            while not stop.is_set():
                handle.write(f"{time.time():.3f},{loaded_w if loaded.is_set() else idle_w}\n")
                handle.flush()
                time.sleep(interval_s)

    writer = threading.Thread(target=meter)
    writer.start()
    try:
        yield loaded
    finally:
        stop.set()
        writer.join()


def gone(pid: int) -> bool:
    """Whether process ``pid`` has ended (a zombie of another parent counts as ended)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"


def with_path(bin_dir: Path) -> str:
    return f"{bin_dir}{os.pathsep}{os.environ['PATH']}"


@pytest.fixture(scope="session")
def default_export(tmp_path_factory):
    """``sg2vec-edge export`` with every default: the folder and the command's result."""
    out = tmp_path_factory.mktemp("default") / "export"
    result = run_cli("export", "--out", str(out))
    assert result.returncode == 0, result.stderr
    return out, result


@pytest.fixture(scope="session")
def untrained_export(tmp_path_factory):
    """``sg2vec-edge export --model dpm --untrained``: the folder and the command's result."""
    out = tmp_path_factory.mktemp("untrained") / "export"
    result = run_cli("export", "--model", "dpm", "--untrained", "--out", str(out))
    assert result.returncode == 0, result.stderr
    return out, result
