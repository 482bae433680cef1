"""Shared fixtures: a public-code (PyG) sg2vec checkpoint and the CLI run as a user would."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from reference_pyg import PublicMRGCN

REPO = Path(__file__).resolve().parent.parent


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``sg2vec-edge ARGS`` in a fresh interpreter: exit code, stdout, stderr."""
    return subprocess.run([sys.executable, "-m", "sg2vec_edge", *args], capture_output=True, text=True,
                          cwd=cwd or REPO, timeout=600)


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
