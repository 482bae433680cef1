"""The extraction rules (``sg2vec_edge.scenegraph.extraction``, after the sg2vec paper
and its public code), case by case, on hand-drawn scenes; and ``extract``'s inputs:
the camera calibration's geometry and the videos, refused in one line where they
cannot give what they should."""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from dataclasses import replace

import numpy as np
import pytest
import reference_sg_rules
from conftest import assert_user_error, run_cli, run_in_new_interpreter
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sg2vec_edge.datasets.detections import homography, to_ground
from sg2vec_edge.errors import DetectionsError, UserError
from sg2vec_edge.scenegraph.extraction import (
    CAMERA_RULES,
    FEET_PER_METRE,
    SIMULATION_RULES,
    RoadObject,
    Rules,
    frame_graph,
    to_ego_frame,
)

# The vocabulary's ids, written out rather than imported: the test holds the code to them.
CAR, MOTO, BICYCLE, PED, LANE, LIGHT, SIGN, ROAD = range(8)
IS_IN, NEAR_COLL, SUPER_NEAR, VERY_NEAR, NEAR, VISIBLE = range(6)
IN_D_FRONT_OF, IN_S_FRONT_OF, AT_D_REAR_OF, AT_S_REAR_OF, TO_LEFT_OF, TO_RIGHT_OF = range(6, 12)
PROXIMITY = {NEAR_COLL, SUPER_NEAR, VERY_NEAR, NEAR, VISIBLE}
ROAD_NODE, EGO, FIRST = 0, 4, 5  # the road's node, the ego's, and the first road user's


def edges_list(graph) -> list[tuple[int, int, int]]:
    return [(int(s), int(d), int(r)) for (s, d), r in zip(graph.edge_index.T, graph.edge_type)]


def edges(graph) -> set[tuple[int, int, int]]:
    return set(edges_list(graph))


def between(graph, a: int, b: int) -> set[int]:
    return {r for s, d, r in edges(graph) if (s, d) == (a, b)}


def test_the_skeleton_is_road_three_lanes_and_the_ego_in_the_middle_one():
    graph = frame_graph([])
    assert graph.node_features.argmax(1).tolist() == [ROAD, LANE, LANE, LANE, CAR]
    assert edges(graph) == {(1, 0, IS_IN), (2, 0, IS_IN), (3, 0, IS_IN), (EGO, 2, IS_IN)}


@pytest.mark.parametrize(
    "d, relation",
    [
        (4.0, NEAR_COLL),
        (4.01, SUPER_NEAR),
        (7.0, SUPER_NEAR),
        (7.01, VERY_NEAR),
        (10.0, VERY_NEAR),
        (10.01, NEAR),
        (16.0, NEAR),
    ],
)
def test_proximity_by_the_centre_distance_takes_the_first_threshold_it_meets_both_ways(d, relation):
    graph = frame_graph([RoadObject(CAR, d, 0.0, lane=0)])  # straight ahead, in the ego's lane
    assert between(graph, FIRST, EGO) == {relation, IN_D_FRONT_OF}
    assert between(graph, EGO, FIRST) == {relation, AT_D_REAR_OF}


def test_beyond_16_ft_a_car_is_a_node_with_lanes_and_no_relation_to_the_ego():
    graph = frame_graph([RoadObject(CAR, 16.01, 0.0, lane=0), RoadObject(CAR, 400.0, 13.0, lane=1)])
    assert graph.num_nodes == 7
    assert {(s, d) for s, d, r in edges(graph) if r != IS_IN} == set()


@pytest.mark.parametrize("metres, relation", [(3.9, NEAR_COLL), (6.9, SUPER_NEAR), (9.9, VERY_NEAR), (15.9, NEAR)])
def test_in_metres_the_same_thresholds_reach_3_3_times_as_far(metres, relation):
    car = RoadObject(CAR, metres * FEET_PER_METRE, 0.0, lane=0)
    assert between(frame_graph([car], SIMULATION_RULES), FIRST, EGO) == {relation, IN_D_FRONT_OF}
    in_feet = between(frame_graph([car], CAMERA_RULES), FIRST, EGO)
    assert in_feet == ({NEAR, IN_D_FRONT_OF} if metres * FEET_PER_METRE <= 16 else set())


def test_in_metres_nothing_is_related_beyond_16_m_and_nothing_recorded_beyond_100_m():
    ahead = [RoadObject(CAR, m * FEET_PER_METRE, 0.0, lane=0) for m in (16.1, 99.0, 101.0)]
    graph = frame_graph(ahead, SIMULATION_RULES)
    assert graph.num_nodes == 5 + 2
    assert {(s, d) for s, d, r in edges(graph) if r != IS_IN} == set()
    assert frame_graph(ahead, CAMERA_RULES).num_nodes == 5 + 3  # no range on camera data


def test_the_lanes_bounds_stay_in_feet_whatever_the_unit():
    # 13 ft (4 m) to the right, the next lane: a right-lane node in both units, not a middle-lane one.
    graph = frame_graph([RoadObject(CAR, 200.0, 13.0)], SIMULATION_RULES)
    assert {d for s, d, r in edges(graph) if s == FIRST and r == IS_IN} == {3}


def test_around_keeps_road_users_behind_and_alongside_that_the_cone_drops():
    behind, alongside = RoadObject(CAR, -20.0, 0.0, lane=0), RoadObject(CAR, 0.0, 13.0, lane=1)
    around = frame_graph([behind, alongside], replace(SIMULATION_RULES, view="around"))
    assert around.num_nodes == 7 and between(around, EGO, FIRST) == {SUPER_NEAR, IN_D_FRONT_OF}  # 6.1 m
    assert between(around, FIRST + 1, EGO) == {NEAR_COLL, AT_S_REAR_OF, TO_RIGHT_OF}
    assert frame_graph([behind, alongside], SIMULATION_RULES).num_nodes == 5


def test_the_rules_record_themselves_and_refuse_what_they_cannot_mean():
    assert Rules.from_dict(SIMULATION_RULES.as_dict()) == SIMULATION_RULES
    assert Rules.from_dict(None) == CAMERA_RULES  # a dataset made before the rules were recorded
    for bad in ({"unit": "yd"}, {"view": "up"}, {"range_m": 0.0}, {"range_m": math.inf}):
        with pytest.raises(ValueError):
            Rules(**bad)


@pytest.mark.parametrize(
    "x, y, kept",
    [
        (100.0, 0.0, True),
        (-1.0, 0.0, False),
        (0.0, 12.0, False),
        (1000.0, 1000 * math.tan(math.radians(79.5)), True),
        (1000.0, 1000 * math.tan(math.radians(80.5)), False),
        (1.0, 5.0, False),
        (1.0, 0.5, True),
    ],
)
def test_road_users_in_the_public_codes_view_cone_are_nodes_at_any_distance(x, y, kept):
    # acos(x / (1 + d)) <= 80 degrees: (1, 5) is 78.7 degrees off, but 5.1 ft away, so outside.
    assert frame_graph([RoadObject(PED, x, y)]).num_nodes == 5 + kept


@pytest.mark.parametrize(
    "x, y, heading, ego_to_car, car_to_ego",
    [
        (10.0, -5.0, 0.0, AT_D_REAR_OF, IN_D_FRONT_OF),  # ahead on the left, same heading
        (3.0, 5.0, 0.0, AT_S_REAR_OF, IN_S_FRONT_OF),  # just ahead on the right
        (10.0, 0.0, math.pi, AT_D_REAR_OF, AT_D_REAR_OF),  # ahead, heading towards the ego
        # On the sectors' bounds, taken as the public code takes them: 45 degrees to the left
        # (45) and to the right (315) of the heading fall in different sectors, as does 225.
        (8.0, -8.0, 0.0, AT_D_REAR_OF, IN_D_FRONT_OF),
        (8.0, 8.0, math.pi / 2, AT_S_REAR_OF, IN_D_FRONT_OF),
        (10.0, 2.0, -math.pi / 2, AT_D_REAR_OF, AT_S_REAR_OF),  # heading left: the ego is 79 degrees off its heading
    ],
)
def test_directional_relations_each_from_its_own_actors_heading(x, y, heading, ego_to_car, car_to_ego):
    graph = frame_graph([RoadObject(CAR, x, y, lane=0, heading=heading)])
    assert between(graph, EGO, FIRST) - PROXIMITY == {ego_to_car}
    assert between(graph, FIRST, EGO) - PROXIMITY == {car_to_ego}


def test_left_and_right_both_ways_by_lane_index_within_16_ft_else_by_y():
    graph = frame_graph(
        [RoadObject(CAR, 10.0, -3.0, lane=-1), RoadObject(CAR, 10.0, 12.0), RoadObject(CAR, 30.0, 13.0, lane=1)]
    )
    # Mid lane change, 3 ft off but already in the lane to the left: by its lane index.
    assert between(graph, FIRST, EGO) >= {TO_LEFT_OF} and between(graph, EGO, FIRST) >= {TO_RIGHT_OF}
    assert between(graph, FIRST + 1, EGO) >= {TO_RIGHT_OF} and between(graph, EGO, FIRST + 1) >= {TO_LEFT_OF}
    assert between(graph, FIRST + 2, EGO) == set()  # 32.7 ft away


@pytest.mark.parametrize(
    "y, lanes",
    [(-13.0, {1}), (-9.0, {1, 2}), (-6.0, {2}), (0.0, {2}), (6.0, {2}), (6.5, {2, 3}), (9.0, {2, 3}), (9.5, {3})],
)
def test_lanes_by_lateral_offset_with_two_during_a_lane_change(y, lanes):
    graph = frame_graph([RoadObject(CAR, 60.0, y)])
    assert {d for s, d, r in edges(graph) if s == FIRST and r == IS_IN} == lanes


def test_only_pairs_with_the_ego_and_pairs_of_pedestrians_are_related():
    graph = frame_graph(
        [
            RoadObject(CAR, 10.0, 0.0),
            RoadObject(CAR, 12.0, 1.0),
            RoadObject(PED, 30.0, 8.0),
            RoadObject(PED, 70.0, 8.0),
            RoadObject(MOTO, 5.0, 0.0),
            RoadObject(SIGN, -40.0, 30.0),
        ]
    )
    pairs = {(s, d) for s, d, r in edges(graph) if r != IS_IN}
    assert pairs == {
        (EGO, FIRST),
        (FIRST, EGO),
        (EGO, FIRST + 1),
        (FIRST + 1, EGO),
        (FIRST + 2, FIRST + 3),
        (FIRST + 3, FIRST + 2),
    }
    assert between(graph, FIRST + 2, FIRST + 3) == {NEAR}  # 40 ft apart: the public code's 50 ft for pedestrians
    assert between(graph, FIRST + 5, ROAD_NODE) == {IS_IN}  # a sign is on the road, wherever it stands


WORLD_TYPES = {
    CAR: "Tesla model3",
    PED: "Pedestrian 7",
    MOTO: "Yamaha yzf",
    BICYCLE: "Gazelle omafiets",
    LIGHT: "Traffic Light",
    SIGN: "Stop Sign",
}


# Actors' offsets from the ego, in metres: near it (where the relations are) and as far as beyond the range.
OFFSETS = st.one_of(st.floats(-8, 8), st.floats(-140, 140))
PATHS = {
    # The camera path: the thresholds in feet (the paper's text), the oracle fed feet.
    "feet": (CAMERA_RULES, FEET_PER_METRE, None, (6, 9)),
    # The CARLA path: the oracle fed metres, through the recorder's 100 m; the lanes' bounds
    # stay 6 and 9 ft (a departure, ``extraction``'s docstring).
    "metres": (SIMULATION_RULES, 1.0, 100.0, (6 / FEET_PER_METRE, 9 / FEET_PER_METRE)),
    "metres, around": (replace(SIMULATION_RULES, view="around"), 1.0, 100.0, (6 / FEET_PER_METRE, 9 / FEET_PER_METRE)),
}


def off_bound(heading_degrees: float, dx: float, dy: float) -> bool:
    bearing = (heading_degrees - math.degrees(math.atan2(dy, dx))) % 45.0
    return 1e-5 < bearing < 45.0 - 1e-5


@pytest.mark.parametrize("path", sorted(PATHS))
@settings(max_examples=200, deadline=None)
@given(
    ego=st.tuples(st.floats(-500, 500), st.floats(-500, 500), st.floats(-180, 180), st.integers(0, 3)),
    actors=st.lists(
        st.tuples(st.sampled_from(sorted(WORLD_TYPES)), OFFSETS, OFFSETS, st.floats(-180, 180), st.integers(0, 3)),
        max_size=8,
    ),
)
def test_the_graph_is_the_public_codes_on_random_scenes(path, ego, actors):
    """World positions in metres around an ego anywhere, headed anyhow; the oracle
    (the public code transcribed) gets them in the unit its thresholds are read in."""
    rules, unit, within, lanes = PATHS[path]
    # The public code's bearing divides by the distance: an actor on the ego's very spot has none.
    assume(all(math.hypot(dx, dy) > 1e-3 for _, dx, dy, _, _ in actors))
    ex, ey, eyaw, elane = ego
    # Bearings within a hair of a sector's bound fall on either side with the last bit of a
    # world coordinate (the hand-placed cases above test the bounds themselves).
    assume(all(off_bound(eyaw, dx, dy) and off_bound(yaw, -dx, -dy) for _, dx, dy, yaw, _ in actors))
    framedict = {
        "ego": {
            "name": "Tesla model3",
            "location": [ex * unit, ey * unit, 0.0],
            "rotation": [eyaw, 0, 0],
            "lane_idx": elane,
        },
        "actors": {},
        "sign": {},
    }
    ours = []
    for k, (kind, dx, dy, yaw, lane) in enumerate(actors):
        attr = {
            "name": WORLD_TYPES[kind],
            "location": [(ex + dx) * unit, (ey + dy) * unit, 0.0],
            "rotation": [yaw, 0, 0],
            "lane_idx": lane,
        }
        framedict["sign" if kind == SIGN else "actors"][f"{k}"] = attr
        x, y = to_ego_frame((ex + dx, ey + dy), (ex, ey), math.radians(eyaw))
        ours.append(RoadObject(kind, x, y, lane - elane, heading=math.radians(yaw - eyaw)))
    ours = [o for o in ours if o.kind != SIGN] + [o for o in ours if o.kind == SIGN]  # the public code's order
    if within is not None:
        framedict = reference_sg_rules.recorded(framedict, within)
    names, want = reference_sg_rules.scene_graph(framedict, lanes, in_view=rules.view == "cone")
    graph = frame_graph(ours, rules)
    skeleton = ["Root Road", "lane_left", "lane_middle", "lane_right", names[1]]
    assert graph.num_nodes == len(names)
    named = skeleton + names[5:]
    assert Counter((named[s], r, named[d]) for s, d, r in edges_list(graph)) == Counter(want)
    assert graph.node_features.argmax(1).tolist()[5:] == [
        reference_sg_rules.NAMES.index(n.split(":")[0]) if ":" in n else SIGN for n in names[5:]
    ]


def test_the_birds_eye_projection_inverts_a_known_homography():
    # Ground points (x ahead, y right, ft) seen by a camera with this homography.
    ground_to_image = np.array([[-8.0, 30.0, 640.0], [-2.0, 0.0, 700.0], [-0.004, 0.0, 1.0]])
    ground = np.array([[20.0, -6.0], [20.0, 6.0], [60.0, 6.0], [60.0, -6.0]])

    def image_of(points):
        homogeneous = np.c_[points, np.ones(len(points))] @ ground_to_image.T
        return homogeneous[:, :2] / homogeneous[:, 2:]

    calibration = {"image_points": image_of(ground).tolist(), "ground_points": ground.tolist()}
    transform = homography(calibration, "test")
    ((u, v),) = image_of(np.array([[35.0, 2.5]]))
    x, y = to_ground(transform, [u - 40, v - 30, u + 40, v], "test")  # a box whose bottom centre stands on that point
    assert (x, y) == (pytest.approx(35.0, abs=1e-3), pytest.approx(2.5, abs=1e-3))


def test_a_calibration_with_three_points_on_a_line_is_refused():
    calibration = {"image_points": [[0, 0], [1, 1], [2, 2], [0, 5]], "ground_points": [[0, 0], [1, 0], [1, 1], [0, 1]]}
    with pytest.raises(UserError, match="on one line"):
        homography(calibration, "cam")


# --- the calibration's geometry -------------------------------------------------------------------


def pinhole(height_ft=4.0, focal_px=500.0, cx=320.0, cy=240.0):
    """A calibration from a level pinhole camera ``height_ft`` above the ego's origin,
    looking ahead: a ground point (x, y) is seen at u = cx + f y / x, v = cy + f h / x,
    so its horizon is the row v = cy; and that mapping, for the expected answers."""

    def image_of(x, y):
        return [cx + focal_px * y / x, cy + focal_px * height_ft / x]

    ground = [[10.0, -6.0], [10.0, 6.0], [40.0, 6.0], [40.0, -6.0]]
    calibration = {"image_points": [image_of(x, y) for x, y in ground], "ground_points": ground}
    return calibration, lambda u, v: (focal_px * height_ft / (v - cy), height_ft * (u - cx) / (v - cy))


@pytest.mark.parametrize("v", [240.0, 239.5, 100.0, 0.0])
def test_a_box_standing_on_or_above_the_horizon_is_refused(v):
    calibration, _ = pinhole()
    transform = homography(calibration, "cam")
    with pytest.raises(
        DetectionsError, match=r"d\.json: clip 0 frame 3 object 1: the bottom centre of its box, \(320, "
    ):
        to_ground(transform, [300, v - 40, 340, v], "d.json: clip 0 frame 3 object 1")


@settings(max_examples=200, deadline=None)
@given(
    height=st.floats(2.0, 10.0),
    focal=st.floats(200.0, 2000.0),
    cy=st.floats(100.0, 600.0),
    u=st.floats(-500.0, 1500.0),
    below=st.floats(-700.0, 700.0),
)
def test_a_box_is_where_the_camera_sees_it_on_the_ground_or_refused(height, focal, cy, u, below):
    calibration, ground_of = pinhole(height, focal, 320.0, cy)
    transform = homography(calibration, "cam")
    v = cy + below
    try:
        x, y = to_ground(transform, [u - 10, v - 20, u + 10, v], "cam")
    except DetectionsError as exc:
        assert "\n" not in str(exc)
        assert below <= 1e-3 * cy, below  # only on or above the horizon, or within a hair of it
        return
    assert below > 0  # never a point from above the horizon
    want_x, want_y = ground_of(u, v)
    if want_x > 1000:  # far past the 25 ft radius, where a hundredth of a pixel is feet: it is ahead, far
        assert x > 500
        return
    assert x == pytest.approx(want_x, rel=1e-3, abs=1e-3) and y == pytest.approx(want_y, rel=1e-3, abs=1e-3)


NEARLY_DEGENERATE = {
    "image points within 1e-3 px of a line": (
        {"image_points": [[0, 0], [100, 0.001], [200, 0], [300, 0.001]]},
        "three of the four image_points lie on one line, or nearly",
    ),
    "ground points within 1e-4 ft of a line": (
        {"ground_points": [[10, -6], [20, -6.0001], [30, -6], [40, -6.0001]]},
        "three of the four ground_points lie on one line, or nearly",
    ),
    "two image points within 1e-3 px": (
        {"image_points": [[20, 440], [620, 440], [395, 290], [395.001, 290]]},
        "three of the four image_points lie on one line, or nearly",
    ),
    "ground points in another order": (
        {"ground_points": [[10, -6], [10, 6], [40, -6], [40, 6]]},
        "its image_points and ground_points are not in the same order",
    ),
}


@pytest.mark.parametrize("change, message", NEARLY_DEGENERATE.values(), ids=NEARLY_DEGENERATE.keys())
def test_an_ill_conditioned_calibration_is_refused_by_its_rule(change, message):
    calibration, _ = pinhole()
    with pytest.raises(DetectionsError, match=message) as caught:
        homography({**calibration, **change}, "cam")
    assert "\n" not in str(caught.value)


def test_extract_refuses_a_box_above_the_horizon_naming_clip_frame_and_object(tmp_path):
    calibration, _ = pinhole()
    sky = {"type": "car", "box": [300, 60, 340, 100]}  # seen 140 px above the horizon: 14.3 ft behind, mirrored
    frames = [[], [{"type": "car", "x": 12.0, "y": 0.0}, sky]]
    (tmp_path / "d.json").write_text(
        json.dumps({"calibration": calibration, "clips": [{"label": 0, "frames": frames}]})
    )
    result = run_cli("extract", "d.json", "--out", "ds", cwd=tmp_path)
    assert_user_error(
        result, "d.json: clip 0 frame 1 object 1: the bottom centre of its box, (320, 100) px, is on or above"
    )
    assert not (tmp_path / "ds").exists()


# --- videos: OpenCV's and FFmpeg's own words stay off the user's stderr --------------------------------


def _truncated_mp4(path):
    import cv2

    whole = path.with_name("whole.mp4")
    writer = cv2.VideoWriter(str(whole), cv2.VideoWriter_fourcc(*"mp4v"), 10, (160, 120))
    for t in range(8):
        writer.write(np.full((120, 160, 3), 20 * t, np.uint8))
    writer.release()
    data = whole.read_bytes()
    whole.unlink()
    path.write_bytes(data[: len(data) // 2])


VIDEOS = {
    "a text file named .mp4": lambda path: path.write_text("these are not the frames you are looking for\n"),
    "a truncated mp4": _truncated_mp4,
}


@pytest.mark.parametrize("make", VIDEOS.values(), ids=VIDEOS.keys())
def test_a_video_opencv_cannot_decode_is_one_line_in_a_new_interpreter(tmp_path, make):
    make(tmp_path / "clip.mp4")
    clip = {"name": "c", "label": 0, "video": "clip.mp4", "frames": [[]] * 8}
    (tmp_path / "d.json").write_text(json.dumps({"clips": [clip]}))
    result = run_in_new_interpreter("extract", "d.json", "--out", "ds", cwd=tmp_path)
    assert_user_error(result, "OpenCV could not decode any frame of clip.mp4 (", "moov atom not found")
    assert "0x" not in result.stderr  # FFmpeg's object address, which tells a user nothing
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.mp4", "d.json"]


def test_a_fifo_named_as_the_video_is_refused_without_blocking(tmp_path):
    os.mkfifo(tmp_path / "clip.mp4")
    (tmp_path / "d.json").write_text(json.dumps({"clips": [{"label": 0, "video": "clip.mp4", "frames": [[]]}]}))
    result = run_cli("extract", "d.json", "--out", "ds", cwd=tmp_path)
    assert_user_error(result, "video clip.mp4 is not a file (a folder, FIFO or device)")
