"""The highway-env wrapper: deterministic for a seed, collision clips end the horizon
before the impact, safe clips at the same phase of the lane change, and the class
ratio of a small run near the paper's."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_user_error, run_cli

from sg2vec_edge.datasets import simulation
from sg2vec_edge.datasets.format import read_dataset
from sg2vec_edge.datasets.frames import EGO, render


@pytest.fixture(scope="module")
def env():
    made = simulation.make_env()
    yield made
    made.close()


def test_an_episode_is_the_same_for_the_same_seed(env):
    first, again = (simulation.simulate_episode(env, 11, 1.0) for _ in range(2))
    assert (first.impact, first.change, len(first.frames)) == (again.impact, again.change, len(again.frames))
    for a, b in zip(first.frames, again.frames):
        assert a == b


@pytest.mark.slow
def test_a_collision_clip_ends_the_horizon_before_its_impact(env):
    horizon = 15
    crashed = next(
        e for seed in range(80) if (e := simulation.simulate_episode(env, seed, 1.0, horizon)).impact is not None
    )
    clip = simulation.cut(crashed, crashed.impact - horizon)
    assert clip.label == 1 and clip.impact_frame == len(clip.frames) - 1 + horizon
    assert simulation.CLIP_FRAMES[0] <= len(clip.frames) <= simulation.CLIP_FRAMES[1]
    at_impact = simulation.cut(crashed, crashed.impact)
    last = simulation.to_clip(at_impact, "x").graphs[-1]
    # At the impact the cars touch, their centres no more than a car's length (16 ft) apart: the
    # partner, ahead in its lane, is related to the ego by a proximity relation (near_coll to near).
    assert {1, 2, 3, 4} & set(last.edge_type[last.edge_index[1] == 4].tolist())
    image = render(at_impact.frames[-1])
    assert image.shape == (64, 64) and image.dtype == np.uint8 and (image == EGO).sum() >= 15


@pytest.mark.slow
def test_simulate_writes_a_deterministic_dataset_whose_clips_end_at_one_phase(tmp_path):
    runs = []
    for name in ("a", "b"):
        result = run_cli("simulate", "--clips", "8", "--seed", "3", "--horizon", "0.5", "--out", str(tmp_path / name))
        assert result.returncode == 0, result.stderr
        runs.append(json.loads((tmp_path / name / "dataset.json").read_text()))
    assert [c["sha256"] for c in runs[0]["clips"]] == [c["sha256"] for c in runs[1]["clips"]]
    provenance = runs[0]["provenance"]
    assert provenance["simulator"]["highway-env"] and provenance["seed"] == 3 and provenance["horizon_frames"] == 8
    dataset = read_dataset(tmp_path / "a")
    collisions = int(dataset.labels.sum())
    # About 1 in 12 (the paper's 271-syn: 1 in 7); this seed's 8 clips have some of each kind.
    assert 1 <= collisions <= 4, collisions
    lengths = [c.length for c in dataset.clips]
    assert 30 <= np.mean(lengths) <= 38
    assert all(c.images.shape == (c.length, 64, 64) for c in dataset.clips)
    # Each clip ends where a collision clip ends: the same frames after its lane change began.
    changes = provenance["lane_change_frames"]
    after = [(c.label, c.length - 1 - change) for c, change in zip(dataset.clips, changes) if change is not None]
    assert {a for label, a in after if label == 0} <= {a for label, a in after if label == 1}
    assert all(c.impact_frame == c.length - 1 + 8 for c in dataset.clips if c.label == 1)


def test_simulate_refuses_an_existing_folder(tmp_path):
    (tmp_path / "ds").mkdir()
    assert_user_error(run_cli("simulate", "--clips", "2", "--out", str(tmp_path / "ds")), "already exists")
