"""The highway-env wrapper: deterministic for a seed, collision clips end at the impact,
and the class ratio of a small run is near the paper's."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_user_error, run_cli

from sg2vec_edge.datasets import simulation
from sg2vec_edge.datasets.format import read_dataset
from sg2vec_edge.datasets.frames import EGO, render
from sg2vec_edge.scenegraph.padding import DEFAULT_MAX_NODES, suggested_max_nodes


@pytest.fixture(scope="module")
def env():
    made = simulation.make_env()
    yield made
    made.close()


def test_an_episode_is_the_same_for_the_same_seed(env):
    first, again = (simulation.simulate_episode(env, 11, 1.0) for _ in range(2))
    assert first is not None
    assert (first.label, first.impact_frame, len(first.frames)) == (again.label, again.impact_frame, len(again.frames))
    for a, b in zip(first.frames, again.frames):
        assert a == b


@pytest.mark.slow
def test_a_crash_ends_its_clip_at_the_frame_of_impact(env):
    crashed = next(c for seed in range(60) if (c := simulation.simulate_episode(env, seed, 1.0)) and c.label)
    assert crashed.impact_frame == len(crashed.frames) - 1
    assert simulation.CLIP_FRAMES[0] <= len(crashed.frames) <= simulation.CLIP_FRAMES[1]
    last = simulation.to_clip(crashed, "x").graphs[-1]
    near_coll = 1
    assert near_coll in last.edge_type[last.edge_index[1] == 4]  # touching the ego: 0 ft apart
    image = render(crashed.frames[-1])
    assert image.shape == (64, 64) and image.dtype == np.uint8 and (image == EGO).sum() >= 15


@pytest.mark.slow
def test_simulate_writes_a_deterministic_dataset_near_the_papers_balance(tmp_path):
    runs = []
    for name in ("a", "b"):
        result = run_cli("simulate", "--clips", "24", "--seed", "3", "--out", str(tmp_path / name))
        assert result.returncode == 0, result.stderr
        assert "the default N_max 16 holds them all" in result.stdout
        runs.append(json.loads((tmp_path / name / "dataset.json").read_text()))
    assert [c["sha256"] for c in runs[0]["clips"]] == [c["sha256"] for c in runs[1]["clips"]]
    provenance = runs[0]["provenance"]
    assert provenance["simulator"]["highway-env"] and provenance["seed"] == 3
    dataset = read_dataset(tmp_path / "a")
    collisions = int(dataset.labels.sum())
    # About 1 in 8 (the paper's 271-syn: 12.5%); 24 clips give 0 to 8 with 99% odds.
    assert 1 <= collisions <= 8, collisions
    lengths = [c.length for c in dataset.clips]
    assert 30 <= np.mean(lengths) <= 38
    assert all(c.images.shape == (c.length, 64, 64) for c in dataset.clips)
    # The default N_max was chosen from the simulated frames' node counts: these agree.
    assert suggested_max_nodes([g.num_nodes for c in dataset.clips for g in c.graphs]) == DEFAULT_MAX_NODES


def test_simulate_refuses_an_existing_folder(tmp_path):
    (tmp_path / "ds").mkdir()
    assert_user_error(run_cli("simulate", "--clips", "2", "--out", str(tmp_path / "ds")), "already exists")
