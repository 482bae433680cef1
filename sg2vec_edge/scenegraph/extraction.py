"""Scene graphs from object lists, by the extraction rules of the sg2vec paper, in
the sg-collision-prediction vocabulary (``vocabulary.SG_COLLISION``: F = 8, R = 12).

Everything is in the ego frame, in feet: x ahead of the ego, y to its right, the ego
at the origin heading along +x. A frame's graph is

- node 0 the road; nodes 1-3 the relative lanes (left, middle, right), each ``isIn``
  the road; node 4 the ego, ``isIn`` the middle lane; then the road users within
  ``radius`` feet of the ego (the rules' 25 ft);
- each road user ``isIn`` the lanes its lateral offset y puts it in: y < -6 left,
  |y| <= 9 middle, y > 6 right, so one between 6 and 9 ft off (changing lanes) is in
  two;
- between any two road users (the ego included), the first proximity relation whose
  threshold their distance d meets, in both directions: near_coll d <= 4,
  super_near <= 7, very_near <= 10, near <= 16, visible <= 25. d is the gap between
  their footprints where both have one (a simulator knows each vehicle's length,
  width and heading; cars that touch are 0 apart), else the distance between their
  points (a camera's box gives one ground point);
- between the ego and another car within the near threshold, a directional relation
  by the bearing angle from the ego's heading, in both directions: <= 45 degrees
  atDRearOf (the car is directly ahead), <= 90 atSRearOf, <= 135 inSFrontOf, else
  inDFrontOf;
- a road user in a lane left of the ego's is ``toLeftOf`` the ego, one in a lane to its
  right ``toRightOf`` it: by lane indices where the source knows them (a simulator),
  else by y < -6 or y > 6 (a camera).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from .padding import SceneGraph, scene_graph
from .vocabulary import SG_COLLISION

CAR, MOTO, BICYCLE, PED, LANE, LIGHT, SIGN, ROAD = range(8)
IS_IN, NEAR_COLL, SUPER_NEAR, VERY_NEAR, NEAR, VISIBLE = range(6)
IN_D_FRONT_OF, IN_S_FRONT_OF, AT_D_REAR_OF, AT_S_REAR_OF, TO_LEFT_OF, TO_RIGHT_OF = range(6, 12)
PROXIMITY = ((4.0, NEAR_COLL), (7.0, SUPER_NEAR), (10.0, VERY_NEAR), (16.0, NEAR), (25.0, VISIBLE))
NEAR_FT = 16.0
VISIBLE_FT = 25.0
# Every frame's first nodes: the road, the three relative lanes (left, middle, right), the ego.
SKELETON = (ROAD, LANE, LANE, LANE, CAR)
EGO = 4
# Object types a source may name, by the vocabulary's node-type ids; trucks and buses are cars.
OBJECT_TYPES = {
    "car": CAR,
    "truck": CAR,
    "bus": CAR,
    "moto": MOTO,
    "motorcycle": MOTO,
    "bicycle": BICYCLE,
    "ped": PED,
    "pedestrian": PED,
    "person": PED,
    "light": LIGHT,
    "traffic light": LIGHT,
    "sign": SIGN,
    "stop sign": SIGN,
}
FEET_PER_METRE = 1 / 0.3048


@dataclass(frozen=True)
class RoadObject:
    """A road user in the ego frame: ``kind`` a node-type id, ``x`` ahead and ``y``
    to the right in feet; ``lane`` its lane index relative to the ego's (-1 the lane
    on the left, +1 on the right) where the source knows it, else None; its
    footprint, ``length`` and ``width`` in feet and ``heading`` in radians from the
    ego's, where known."""

    kind: int
    x: float
    y: float
    lane: int | None = None
    length: float | None = None
    width: float | None = None
    heading: float = 0.0

    def corners(self) -> np.ndarray | None:
        """The footprint's corners [4, 2] in the ego frame, or None."""
        if self.length is None or self.width is None:
            return None
        along = np.array([math.cos(self.heading), math.sin(self.heading)]) * self.length / 2
        across = np.array([-math.sin(self.heading), math.cos(self.heading)]) * self.width / 2
        centre = np.array([self.x, self.y])
        return np.array(
            [centre + along + across, centre + along - across, centre - along - across, centre - along + across]
        )


def _separated(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two convex polygons are disjoint: some edge normal separates them."""
    for polygon in (a, b):
        for k in range(len(polygon)):
            edge = polygon[(k + 1) % len(polygon)] - polygon[k]
            normal = np.array([-edge[1], edge[0]])
            if (a @ normal).max() < (b @ normal).min() or (b @ normal).max() < (a @ normal).min():
                return True
    return False


def _point_to_segment(p: np.ndarray, start: np.ndarray, end: np.ndarray) -> float:
    edge = end - start
    t = np.clip((p - start) @ edge / (edge @ edge), 0.0, 1.0)
    return float(np.linalg.norm(p - (start + t * edge)))


def distance(a: RoadObject, b: RoadObject) -> float:
    """The gap between two footprints (0 when they touch or overlap), or the distance
    between the points where either has no footprint."""
    pa, pb = a.corners(), b.corners()
    if pa is None or pb is None:
        return math.hypot(a.x - b.x, a.y - b.y)
    if not _separated(pa, pb):
        return 0.0
    return min(
        _point_to_segment(p, q[k], q[(k + 1) % 4]) for p_all, q in ((pa, pb), (pb, pa)) for p in p_all for k in range(4)
    )


def object_type(name: str, where: str) -> int:
    try:
        return OBJECT_TYPES[str(name).strip().lower()]
    except KeyError:
        raise UserError(
            f"{where}: unknown object type {str(name)[:40]!r}; use one of {', '.join(OBJECT_TYPES)}"
        ) from None


def lanes_of(y: float) -> list[int]:
    """The relative lanes (0 left, 1 middle, 2 right) a lateral offset y (ft) puts an object in."""
    return [lane for lane, inside in enumerate((y < -6, abs(y) <= 9, y > 6)) if inside]


def proximity(distance: float) -> int | None:
    for limit, relation in PROXIMITY:
        if distance <= limit:
            return relation
    return None


def direction(x: float, y: float) -> int:
    """The directional relation of a car at (x, y) and the ego, by the bearing's angle
    from the ego's heading (+x)."""
    angle = abs(math.degrees(math.atan2(y, x)))
    if angle <= 45:
        return AT_D_REAR_OF
    if angle <= 90:
        return AT_S_REAR_OF
    return IN_S_FRONT_OF if angle <= 135 else IN_D_FRONT_OF


def _side(obj: RoadObject) -> int:
    if obj.lane is not None:
        return int(np.sign(obj.lane))
    return -1 if obj.y < -6 else (1 if obj.y > 6 else 0)


def frame_graph(objects: list[RoadObject], radius: float = VISIBLE_FT, ego: RoadObject | None = None) -> SceneGraph:
    """One frame's scene graph from the road users around the ego (``ego``, at the
    origin, gives its footprint where known); those farther than ``radius`` ft are
    left out."""
    ego = ego or RoadObject(CAR, 0.0, 0.0)
    kept = [(o, d) for o in objects if (d := distance(ego, o)) <= radius]
    users = [o for o, _ in kept]
    types = list(SKELETON) + [o.kind for o in users]
    edges = [(lane, 0, IS_IN) for lane in (1, 2, 3)] + [(EGO, 2, IS_IN)]
    for i, (obj, from_ego) in enumerate(kept):
        node = EGO + 1 + i
        edges.extend((node, 1 + lane, IS_IN) for lane in lanes_of(obj.y))
        if obj.kind == CAR and from_ego <= NEAR_FT:
            relation = direction(obj.x, obj.y)
            edges.extend([(EGO, node, relation), (node, EGO, relation)])
        side = _side(obj)
        if side:
            edges.append((node, EGO, TO_LEFT_OF if side < 0 else TO_RIGHT_OF))
    present = [ego] + users  # node EGO + i
    for a in range(len(present)):
        for b in range(a + 1, len(present)):
            relation = proximity(kept[b - 1][1] if a == 0 else distance(present[a], present[b]))
            if relation is not None:
                edges.extend([(EGO + a, EGO + b, relation), (EGO + b, EGO + a, relation)])
    features = np.zeros((len(types), SG_COLLISION.num_features), np.float32)
    features[np.arange(len(types)), types] = 1.0
    src, dst, rel = zip(*edges)
    return scene_graph(features, np.array([src, dst]), np.array(rel))


def to_ego_frame(position, ego_position, ego_heading: float) -> tuple[float, float]:
    """A point given in a world frame with y to the right of +x (highway-env's, in
    metres) as (x ahead, y right) of the ego, in feet."""
    dx, dy = position[0] - ego_position[0], position[1] - ego_position[1]
    cos, sin = math.cos(ego_heading), math.sin(ego_heading)
    return ((dx * cos + dy * sin) * FEET_PER_METRE, (-dx * sin + dy * cos) * FEET_PER_METRE)
