"""Shared fixtures: a public-code (PyG) sg2vec checkpoint and the CLI run as a user would."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from reference_pyg import PublicMRGCN

REPO = Path(__file__).resolve().parent.parent


def run_cli(*args: str, cwd: Path | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
    """``sg2vec-edge ARGS`` in a fresh interpreter (``env`` added to this one's):
    exit code, stdout, stderr."""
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


def profile_cli(
    artifacts: Path, out: Path, *args: str, quick: bool = True, bin_dir: Path | None = None, **env: str
) -> subprocess.CompletedProcess:
    """``sg2vec-edge profile`` of ``artifacts`` into ``out``, on QUICK windows unless
    told otherwise; ``bin_dir`` goes first on PATH, ``env`` is added."""
    if bin_dir:
        env["PATH"] = with_path(bin_dir)
    return run_cli(
        "profile", "--artifacts", str(artifacts), "--out", str(out), *(QUICK if quick else ()), *args, env=env
    )


def assert_user_error(result: subprocess.CompletedProcess, *fragments: str) -> None:
    """Exit 2, one line on stderr naming the problem, no traceback."""
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


def public_reference(num_features: int, ratio: float = 0.25, seed: int = 7) -> PublicMRGCN:
    torch.manual_seed(seed)
    return PublicMRGCN(num_features, 12, ratio).eval()


@pytest.fixture(scope="session")
def pyg_checkpoints(tmp_path_factory) -> dict[int, Path]:
    """state_dicts of the public PyG model (attn and lstm_decoder included), F = 8 and 12."""
    folder = tmp_path_factory.mktemp("checkpoints")
    paths = {}
    for num_features in (8, 12):
        path = folder / f"pyg_f{num_features}.pt"
        torch.save(public_reference(num_features).state_dict(), path)
        paths[num_features] = path
    return paths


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


@pytest.fixture
def tegrastats_bin(tmp_path) -> Path:
    """A folder holding a stand-in ``tegrastats``: it prints the lines of the file named
    by $FAKE_TEGRASTATS_LINES (blank and # lines skipped), one per --interval ms, until
    it is stopped, as the real one does."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    script = bin_dir / "tegrastats"
    script.write_text(f"""#!{sys.executable}
import os, sys, time
interval = int(sys.argv[sys.argv.index("--interval") + 1]) / 1000.0
lines = [l.rstrip("\\n") for l in open(os.environ["FAKE_TEGRASTATS_LINES"]) if l.strip() and not l.startswith("#")]
i = 0
while True:
    print(lines[i % len(lines)], flush=True)
    i += 1
    time.sleep(interval)
""")
    script.chmod(0o755)
    return bin_dir


def with_path(bin_dir: Path) -> str:
    return f"{bin_dir}{os.pathsep}{os.environ['PATH']}"


@pytest.fixture(scope="session")
def default_export(tmp_path_factory):
    """``sg2vec-edge export`` with every default: the folder and the command's result."""
    out = tmp_path_factory.mktemp("default") / "export"
    result = run_cli("export", "--out", str(out))
    assert result.returncode == 0, result.stderr
    return out, result
