"""DPM frames: 64x64 grayscale, raw 0-255, drawn from a simulated frame or decoded
from a video file.

Simulated clips are drawn with OpenCV from above (ahead is up, 2 ft per pixel) in one
of two views (``FRAME_VIEWS``): ``top-down``, centred on the ego (88 ft ahead and 40 ft
behind), or ``forward``, what a forward camera at the scene graph's view cone sees (the
ego at the bottom, 120 ft ahead; every pixel outside the public code's cone, as
``extraction.in_view`` keeps road users, black). It renders only the frames a clip
keeps, after the episode has ended, with no display, no SDL and no pygame version in
the loop, and it shows what the scene graph is built from (the same positions,
headings and sizes).
"""

from __future__ import annotations

import functools
import math
import os
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..errors import DetectionsError, telling_line
from ..models.config import DPM_SIZE
from ..scenegraph.extraction import in_view
from ..util.files import cannot, path_kind

FT_PER_PX = 2.0
# The ego's row, in pixels from the top, by view: 88 ft ahead and 40 ft behind in view
# from above; 120 ft ahead for the forward camera.
FRAME_VIEWS = {"top-down": 44, "forward": 60}
GRASS, ROAD, MARK, CAR, EGO = 40, 100, 220, 180, 255
DASH_FT, PERIOD_FT = 10.0, 40.0
_SHIFT = 4  # OpenCV's fixed-point bits: sub-pixel polygon corners, drawn without anti-aliasing
_ADDRESS = re.compile(r" @ 0x[0-9a-fA-F]+")


def _pixels(x_ft: np.ndarray, y_ft: np.ndarray, ego_row: int) -> np.ndarray:
    """Ego-frame points (x ahead, y right, ft) as OpenCV's fixed-point (col, row)."""
    cols = DPM_SIZE / 2 + np.asarray(y_ft) / FT_PER_PX
    rows = ego_row - np.asarray(x_ft) / FT_PER_PX
    return np.round(np.stack([cols, rows], axis=-1) * (1 << _SHIFT)).astype(np.int32)


@functools.cache
def _outside_cone(ego_row: int, feet_per_unit: float) -> np.ndarray:
    """The pixels whose centre's ground point lies outside the scene graph's view cone
    (whose formula depends on the unit its rules read distances in)."""
    rows, cols = np.mgrid[0:DPM_SIZE, 0:DPM_SIZE] + 0.5
    x, y = (ego_row - rows) * FT_PER_PX / feet_per_unit, (cols - DPM_SIZE / 2) * FT_PER_PX / feet_per_unit
    return ~np.vectorize(in_view)(x, y)


def render(frame, view: str = "top-down", feet_per_unit: float = 1.0) -> np.ndarray:
    """A ``simulation.SimFrame`` as a uint8 [64, 64] image in ``view`` (``FRAME_VIEWS``);
    the forward view's cone is the one of rules reading distances in a unit of
    ``feet_per_unit`` feet."""
    import cv2

    ego_row = FRAME_VIEWS[view]
    image = np.full((DPM_SIZE, DPM_SIZE), GRASS, np.uint8)
    top, bottom = ego_row * FT_PER_PX, (ego_row - DPM_SIZE) * FT_PER_PX
    lines = sorted(frame.lane_lines)
    if lines:
        (y_left, s_left), (y_right, s_right) = lines[0], lines[-1]
        xs = np.array([top, top, bottom, bottom])
        ys = np.array(
            [y_left + s_left * top, y_right + s_right * top, y_right + s_right * bottom, y_left + s_left * bottom]
        )
        cv2.fillConvexPoly(image, _pixels(xs, ys, ego_row), ROAD, cv2.LINE_8, _SHIFT)
    first = math.floor((bottom + frame.travelled) / PERIOD_FT) * PERIOD_FT - frame.travelled
    for y0, slope in lines[1:-1]:
        for start in np.arange(first, top, PERIOD_FT):
            xs = np.array([start, start + DASH_FT])
            ends = _pixels(xs, y0 + slope * xs, ego_row)
            cv2.line(image, tuple(ends[0]), tuple(ends[1]), MARK, 1, cv2.LINE_8, _SHIFT)
    for obj, shade in [(o, CAR) for o in frame.objects] + [(frame.ego, EGO)]:
        corners = obj.corners()
        cv2.fillConvexPoly(image, _pixels(corners[:, 0], corners[:, 1], ego_row), shade, cv2.LINE_8, _SHIFT)
    if view == "forward":
        image[_outside_cone(ego_row, feet_per_unit)] = 0
    return image


def _quietly(call):
    """``call()`` with the process's stderr (fd 2) caught in an unnamed temporary file:
    native code writes there past Python (FFmpeg's and OpenCV's complaints about a
    file), and a user must see only the one line of an error. Its result, and the
    text caught."""
    try:
        log = tempfile.TemporaryFile()
    except OSError as exc:
        raise cannot("write into", Path(tempfile.gettempdir()), exc, "set TMPDIR to a writable folder") from exc
    with log:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(log.fileno(), 2)
        try:
            result = call()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        log.seek(0)
        return result, log.read().decode("utf-8", "replace")


def _decode(path: Path) -> list[np.ndarray]:
    import cv2

    capture = cv2.VideoCapture(str(path))
    frames = []
    try:
        while True:
            ok, image = capture.read()
            if not ok:
                return frames
            gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
            frames.append(cv2.resize(gray, (DPM_SIZE, DPM_SIZE), interpolation=cv2.INTER_AREA))
    finally:
        capture.release()


def from_video(path: Path) -> np.ndarray:
    """Every frame of a video file as uint8 [T, 64, 64]: OpenCV decodes it, makes it
    grayscale and resizes it (area interpolation), as the public DPM code did. What
    FFmpeg says of a file it cannot read goes into the error, not onto stderr."""
    kind = path_kind(path)
    if kind != "file":
        raise DetectionsError(
            f"video {path} does not exist"
            if kind == "missing"
            else f"video {path} is not a file (a folder, FIFO or device)"
        )
    frames, said = _quietly(lambda: _decode(path))
    if not frames:
        # FFmpeg names its demuxer with the object's address ("[mov,mp4 @ 0x5594...]"), which tells a user nothing.
        reason = _ADDRESS.sub("", telling_line(said)) if said.strip() else "no decoder said why"
        raise DetectionsError(
            f"OpenCV could not decode any frame of {path} ({reason}): give a video file OpenCV can read (mp4, avi)"
        )
    return np.stack(frames)
