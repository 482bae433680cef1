"""Clips from a user's own recordings: per-frame detections (camera boxes or
ego-frame positions) in one JSON file, made into scene graphs by ``extraction``,
with DPM frames decoded from each clip's video where it has one.

The input (all lengths in feet, pixels for boxes)::

    {
      "fps": 30,
      "calibration": {"image_points": [[u, v] x 4], "ground_points": [[x, y] x 4]},
      "clips": [
        {"name": "clip-001", "label": 1, "impact_frame": 41, "video": "clip-001.mp4",
         "calibration": {...},
         "frames": [
           [{"type": "car", "box": [u1, v1, u2, v2]}, {"type": "ped", "x": 20.5, "y": -4.0}],
           ...
         ]}
      ]
    }

A box is projected to the ground at its bottom centre by the perspective transform
that takes the calibration's four image points to its four ground points (x ahead of
the ego, y to its right, feet; OpenCV's ``getPerspectiveTransform``): calibrate each
camera once, e.g. on lane marks of known spacing. A clip's own ``calibration``
overrides the file's. An object given by ``x`` and ``y`` is already on the ground, and
may carry ``lane``, its lane index relative to the ego's, and ``heading``, its heading
in degrees from the ego's (clockwise seen from above, as y is to the right; 0 where
absent, as for a box). ``label`` is 1 for a
collision clip, 0 for a safe one; ``impact_frame`` and ``video`` are optional
(``video`` relative to the JSON file; it must have one frame per entry of
``frames``).

These rules keep the transform to what it can tell. A calibration is refused where its
points are nearly degenerate, since a pixel's error would then move a ground point
without bound: of the four triangles that three of its image points (or of its
ground points) make, the thinnest must have an area of at least ``MIN_THINNEST`` =
1e-3 times the points' mean squared distance from their centroid (a square has 1);
and the two sets must go round their quadrilaterals in one order. A box whose bottom
centre is on or above the calibration's horizon (the image line where the transform's
projective denominator w = H[2] . [u, v, 1] is 0; it is positive at the calibration's
own points) stands on no point of the ground: it is refused where w is at most
``HORIZON_EPS`` = 1e-6 of the size of its terms, instead of landing on the ego, as
OpenCV's (0, 0) for w = 0 would, or behind it.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import DetectionsError, UserError
from ..scenegraph.extraction import CAMERA_RULES, RoadObject, frame_graph, object_type
from ..scenegraph.vocabulary import SG_COLLISION
from ..util.files import read_json
from ..util.typed import finite_number
from ..util.versions import source_commit
from .format import Clip, check_new_folder, first_repeat, write_dataset
from .frames import from_video

MIN_THINNEST = 1e-3  # the calibration's shape rule (module docstring)
HORIZON_EPS = 1e-6  # how near w may come to 0, as a share of its terms' size
MAX_COORDINATE = 1e6  # px or ft: far past any camera image or calibration ground


def _number(value, where: str) -> float:
    return finite_number(value, where, DetectionsError)


def _points(value, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != 4 or not all(isinstance(p, list) and len(p) == 2 for p in value):
        raise DetectionsError(f"{where} must be four [x, y] points")
    points = np.array([[_number(c, where) for c in p] for p in value], np.float64)
    if np.abs(points).max() > MAX_COORDINATE:  # also keeps OpenCV's float32 finite
        raise DetectionsError(f"{where}: a point beyond {MAX_COORDINATE:g} px or ft is no camera's: {value}")
    return points


def _thinness(points: np.ndarray) -> float:
    """The area of the thinnest triangle three of four points make, over their mean
    squared distance from their centroid: 1 for a square, 0 with three on a line."""
    points = points.astype(np.float64)
    spread = ((points - points.mean(axis=0)) ** 2).sum(axis=1).mean()
    areas = []
    for a, b, c in itertools.combinations(points, 3):
        (x1, y1), (x2, y2) = b - a, c - a
        areas.append(abs(x1 * y2 - y1 * x2) / 2)
    return min(areas) / spread if spread > 0 else 0.0


def homography(calibration, where: str) -> np.ndarray:
    """The image-to-ground perspective transform of a calibration entry, signed so
    that its projective denominator w is positive at the calibration's own points
    (below the horizon, where the ground is seen)."""
    import cv2

    if not isinstance(calibration, dict):
        raise DetectionsError(f"{where}: the calibration must be an object with image_points and ground_points")
    image = _points(calibration.get("image_points"), f"{where}: image_points")
    ground = _points(calibration.get("ground_points"), f"{where}: ground_points")
    for name, points in (("image_points", image), ("ground_points", ground)):
        thinness = _thinness(points)
        if thinness < MIN_THINNEST:
            raise DetectionsError(
                f"{where}: three of the four {name} lie on one line, or nearly: the thinnest triangle three of them "
                f"make has an area of {thinness:.1e} times their mean squared distance from their centroid, below the "
                f"{MIN_THINNEST:g} a calibration needs (a square has 1): choose four points in general position"
            )
    transform = cv2.getPerspectiveTransform(image.astype(np.float32), ground.astype(np.float32))
    w = transform[2] @ np.c_[image, np.ones(4)].T
    if not ((w > 0).all() or (w < 0).all()):
        raise DetectionsError(
            f"{where}: its image_points and ground_points are not in the same order around their quadrilaterals "
            "(the horizon they give passes between the points): list them in corresponding order"
        )
    return transform * np.sign(w[0])


def to_ground(transform: np.ndarray, box: list[float], where: str) -> tuple[float, float]:
    """A box's bottom centre on the ground: (x ahead, y right), feet; refused on or
    above the horizon (the module's docstring says why)."""
    u1, v1, u2, v2 = box
    point = np.array([(u1 + u2) / 2, max(v1, v2), 1.0])
    x, y, w = transform @ point
    if w <= HORIZON_EPS * (np.abs(transform[2]) @ np.abs(point)):
        raise DetectionsError(
            f"{where}: the bottom centre of its box, ({point[0]:g}, {point[1]:g}) px, is on or above the "
            "calibration's horizon, where no ground is seen: check the box, or the calibration's image_points"
        )
    return float(x / w), float(y / w)


def _object(entry, transform, where: str) -> RoadObject:
    if not isinstance(entry, dict):
        raise DetectionsError(f"{where} must be an object with a type and a box or x and y")
    kind = object_type(entry.get("type"), where)
    if "box" in entry:
        box = entry["box"]
        if not isinstance(box, list) or len(box) != 4:
            raise DetectionsError(f"{where}: box must be [u1, v1, u2, v2] in pixels")
        box = [_number(v, f"{where}: box") for v in box]
        if transform is None:
            raise DetectionsError(f"{where} has a box but no calibration applies: add one to the file or the clip")
        x, y = to_ground(transform, box, where)
        return RoadObject(kind, x, y)
    if "x" not in entry or "y" not in entry:
        raise DetectionsError(f"{where} needs a box, or x and y (feet)")
    lane = entry.get("lane")
    if lane is not None and (isinstance(lane, bool) or not isinstance(lane, int)):
        raise DetectionsError(f"{where}: lane must be a whole number (relative to the ego's lane) or absent")
    heading = math.radians(_number(entry.get("heading", 0.0), f"{where}: heading"))
    return RoadObject(
        kind, _number(entry["x"], f"{where}: x"), _number(entry["y"], f"{where}: y"), lane, heading=heading
    )


def _clip(entry, number: int, base: Path, transform, source: Path) -> Clip:
    where = f"{source}: clip {number}"
    if not isinstance(entry, dict):
        raise DetectionsError(f"{where} must be an object")
    name = str(entry.get("name", f"clip-{number:05d}"))
    label = entry.get("label")
    if label not in (0, 1) or isinstance(label, bool):
        raise DetectionsError(f"{where}: label must be 0 (safe) or 1 (collision), not {json.dumps(label)[:40]}")
    frames = entry.get("frames")
    if not isinstance(frames, list) or not frames or not all(isinstance(f, list) for f in frames):
        raise DetectionsError(f"{where}: frames must be a non-empty list of per-frame lists of objects")
    impact = entry.get("impact_frame")
    if impact is not None and (
        isinstance(impact, bool) or not isinstance(impact, int) or not 0 <= impact < len(frames)
    ):
        raise DetectionsError(f"{where}: impact_frame must be a frame index in 0..{len(frames) - 1}, or absent")
    if impact is not None and label != 1:
        raise DetectionsError(f"{where}: a safe clip (label 0) has no impact_frame")
    if "calibration" in entry:
        transform = homography(entry["calibration"], where)
    graphs = [
        frame_graph(
            [_object(o, transform, f"{where} frame {t} object {k}") for k, o in enumerate(objects)], CAMERA_RULES
        )
        for t, objects in enumerate(frames)
    ]
    images = None
    if entry.get("video") is not None:
        images = from_video(base / str(entry["video"]))
        if len(images) != len(frames):
            raise DetectionsError(
                f"{where}: its video has {len(images)} frames but its detections {len(frames)}: give one entry per frame"
            )
    return Clip(name, label, impact, graphs, images)


def read_detections(path: Path) -> tuple[list[Clip], float | None]:
    """The clips of a detections file, and its ``fps`` (optional)."""
    try:
        data = read_json(path, "detections file")
    except UserError as exc:
        raise DetectionsError(str(exc)) from exc
    if not isinstance(data, dict) or not isinstance(data.get("clips"), list) or not data["clips"]:
        raise DetectionsError(f"{path} must be an object with a non-empty 'clips' list")
    fps = data.get("fps")
    if fps is not None and (_number(fps, f"{path}: fps") <= 0):
        raise DetectionsError(f"{path}: fps must be positive")
    transform = homography(data["calibration"], str(path)) if "calibration" in data else None
    clips = [_clip(entry, number, path.parent, transform, path) for number, entry in enumerate(data["clips"])]
    repeat = first_repeat(clip.name for clip in clips)  # as the dataset reader refuses them, and convert
    if repeat:
        first, again = repeat
        raise DetectionsError(
            f"{path}: clips {first} and {again} are both named {clips[again].name!r}: a dataset names each clip once "
            "(give each its own name)"
        )
    return clips, fps


def extract_dataset(detections: Path, folder: Path) -> list[Clip]:
    """The clips of a detections file, written as a new dataset folder; the clips."""
    check_new_folder(folder)
    clips, fps = read_detections(detections)
    provenance = {
        "source": f"sg2vec-edge extract {detections.name}",  # by name: the record holds no path of the machine
        "scene_graphs": "sg2vec_edge.scenegraph.extraction: the rules of AICPS/sg-collision-prediction, its vocabulary, feet",
        "scene_graph_rules": CAMERA_RULES.as_dict(),
        "sg2vec_edge": {"version": __version__, "commit": source_commit()},
    }
    write_dataset(folder, clips, SG_COLLISION, fps, provenance)
    return clips
