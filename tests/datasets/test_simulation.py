"""The highway-env wrapper: an episode the same for its seed, collision clips end the horizon
before the impact, safe clips at the same phase of the lane change, and the class
ratio of a small run near the paper's."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_user_error, run_cli

from sg2vec_edge.datasets import simulation
from sg2vec_edge.datasets.frames import EGO, render
from sg2vec_edge.datasets.reading import read_dataset


@pytest.fixture(scope="module")
def env():
    made = simulation.make_env()
    yield made
    made.close()


def test_an_episode_is_the_same_for_its_seed_whatever_ran_before(env):
    """What lets each worker reuse one environment: reset with an episode's seed, it
    forgets the episodes before."""
    simulation.simulate_episode(env, 5, 0.5)
    first = simulation.simulate_episode(env, 11, 1.0)
    fresh = simulation.make_env()
    again = simulation.simulate_episode(fresh, 11, 1.0)
    fresh.close()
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
def test_simulate_writes_clips_that_end_at_one_phase(tmp_path):
    # The same bytes from any number of workers: tests/util/test_workers.py.
    result = run_cli(
        "simulate", "--clips", "8", "--seed", "3", "--horizon", "0.5", "--workers", "2", "--out", str(tmp_path / "a")
    )
    assert result.returncode == 0, result.stderr
    provenance = json.loads((tmp_path / "a" / "dataset.json").read_text())["provenance"]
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


@pytest.mark.slow
def test_one_simulation_written_in_both_views_is_what_simulate_view_writes(tmp_path):
    """The study's datasets (one simulation, both views) are those of ``simulate --view``;
    the forward view is black outside the graph's cone, and around's graphs hold every
    node the cone's do."""
    simulated = simulation.simulate(3, 4, 0.9, 1.0)
    for view in simulation.VIEWS:
        simulation.write_simulated(tmp_path / view, simulated, 4, 0.9, 1.0, view)
    result = run_cli("simulate", "--clips", "3", "--seed", "4", "--view", "around", "--out", str(tmp_path / "cli"))
    assert result.returncode == 0, result.stderr
    for name in ("dataset.json", *(p.name for p in (tmp_path / "cli").glob("*.npz"))):
        assert (tmp_path / "cli" / name).read_bytes() == (tmp_path / "around" / name).read_bytes(), name
    forward, around = read_dataset(tmp_path / "forward"), read_dataset(tmp_path / "around")
    provenance = json.loads((tmp_path / "forward" / "dataset.json").read_text())["provenance"]
    assert provenance["view"] == "forward"
    assert provenance["scene_graph_rules"] == {"distance_unit": "m", "range_m": 100.0, "view": "cone"}
    behind_the_ego = forward.clips[0].images[:, 62:, :]  # 4 ft behind the ego's centre: outside the cone
    assert (behind_the_ego == 0).all() and (around.clips[0].images[:, 62:, :] != 0).any()
    for a, f in zip(around.clips, forward.clips):
        assert all(ga.num_nodes >= gf.num_nodes for ga, gf in zip(a.graphs, f.graphs))
