"""Scene graphs from object lists, by the rules of the sg2vec paper's public code
(AICPS/sg-collision-prediction, ``scene_graph.py`` and ``relation_extractor.py``), in
its vocabulary (``vocabulary.SG_COLLISION``: F = 8, R = 12).

Everything is in the ego frame, in feet: x ahead of the ego, y to its right, the ego
at the origin heading along +x. The public code's distance thresholds below are numbers
without a unit; ``Rules`` says in which unit they are read (``Rules.unit``): feet, as
the paper's text says and as its camera path's bird's-eye view is scaled, or metres, as
its CARLA path applied them to CARLA's world locations (AICPS/roadscene2vec's
``lane_change_recorder.py`` stores ``int()`` of each actor's location, in metres, and
nothing on that path converts them); and which road users are recorded at all
(``Rules.range_m``: that recorder keeps the vehicles within 100 m of the ego;
``Rules.view``: the public code's view cone, or every road user around the ego). The
lanes' bounds (6 and 9) stay in feet whatever the unit: they are half a 12 ft lane and
its edge, and read in metres they would put a car two lanes over in the ego's lane. A
frame's graph is

- node 0 the road; nodes 1-3 the relative lanes (left, middle, right), each ``isIn``
  the road; node 4 the ego, ``isIn`` the middle lane; then the road users the public
  code keeps: those in its view cone ahead (``in_view``), at any distance, and every
  sign (``isIn`` the road);
- each road user ``isIn`` the lanes its lateral offset y puts it in: y < -6 left,
  |y| <= 9 middle, y > 6 right, so one between 6 and 9 ft off (changing lanes) is in
  two;
- between the ego and each car whose centre is within 16 (ft or m) of the ego's, in
  both directions: the proximity relation of their distance d (near_coll d <= 4,
  super_near <= 7, very_near <= 10, near <= 16; the first that matches); the
  directional relation of each by the bearing of the other from its own heading
  (``direction``), so car -> ego is in general not the relation of ego -> car; and
  ``toLeftOf`` / ``toRightOf`` by lane index: a car in a lane left of the ego's is
  ``toLeftOf`` the ego, which is ``toRightOf`` it;
- between two pedestrians less than 50 (ft or m) apart, ``near`` both ways; no other pair of
  road users is related (the public code's relation functions for them return none).

Where the public code has a quantity a source lacks: a camera's object has no lane
index, so its side comes from y (< -6 left, > 6 right), and no heading, so it heads as
the ego does unless the source gives one.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from .padding import SceneGraph, scene_graph
from .vocabulary import SG_COLLISION

CAR, MOTO, BICYCLE, PED, LANE, LIGHT, SIGN, ROAD = range(8)
IS_IN, NEAR_COLL, SUPER_NEAR, VERY_NEAR, NEAR, VISIBLE = range(6)
IN_D_FRONT_OF, IN_S_FRONT_OF, AT_D_REAR_OF, AT_S_REAR_OF, TO_LEFT_OF, TO_RIGHT_OF = range(6, 12)
# The public code's distance thresholds, in ``Rules.unit``. Its ``visible`` (25) lies
# beyond the gate (16) that car-ego relations pass, so no relation built by these
# rules is ``visible``.
PROXIMITY = ((4.0, NEAR_COLL), (7.0, SUPER_NEAR), (10.0, VERY_NEAR), (16.0, NEAR), (25.0, VISIBLE))
NEAR_GATE = 16.0
VISIBLE_FT = 25.0  # the synthetic scenes' scale (``synthetic.py``), in feet
PEDESTRIANS_NEAR = 50.0
# The public code keeps a road user whose bearing from the ego's heading is at most 80
# degrees, computed as acos(x / (1 + d)): it divides by the sum of the two vectors'
# lengths (the heading's is 1), not their product, which narrows the cone near the ego
# (a road user 5 ft away is kept up to 78 degrees off, one 1 ft away up to 70).
VIEW_DEGREES = 80.0
# The directional relation by the bearing (degrees, from the actor's heading, in
# [0, 360)): the public code's sectors, bounds included as it includes them.
_SECTOR_ENDS = (45.0, 90.0, 135.0, 225.0, 270.0, 315.0)
_SECTORS = (AT_D_REAR_OF, AT_S_REAR_OF, IN_S_FRONT_OF, IN_D_FRONT_OF, IN_S_FRONT_OF, AT_S_REAR_OF, AT_D_REAR_OF)
LANE_FT, CENTRE_LANE_FT = 6.0, 9.0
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
UNITS_FT = {"ft": 1.0, "m": FEET_PER_METRE}  # feet per unit the thresholds are read in
VIEWS = ("cone", "around")


@dataclass(frozen=True)
class Rules:
    """The settings of the rules: the unit the public code's distance thresholds are
    read in (``"ft"`` or ``"m"``); the range beyond which road users are not recorded
    (metres from the ego; None: no range); the road users that become nodes
    (``"cone"``: the public code's view cone ahead; ``"around"``: every one, in any
    direction). The default is the paper's text: feet, no range, the cone."""

    unit: str = "ft"
    range_m: float | None = None
    view: str = "cone"

    def __post_init__(self):
        if self.unit not in UNITS_FT or self.view not in VIEWS:
            raise ValueError(f"rules in {self.unit!r} with the view {self.view!r}")
        if self.range_m is not None and not (math.isfinite(self.range_m) and self.range_m > 0):
            raise ValueError(f"a range of {self.range_m!r} m")

    @property
    def feet_per_unit(self) -> float:
        return UNITS_FT[self.unit]

    def as_dict(self) -> dict:
        """As a dataset's provenance and a manifest record them."""
        return {"distance_unit": self.unit, "range_m": self.range_m, "view": self.view}

    @classmethod
    def from_dict(cls, record: dict | None) -> Rules:
        """The rules a provenance records; a dataset made before they were recorded
        was made by the paper's (feet, no range, the cone)."""
        record = record or {}
        return cls(record.get("distance_unit", "ft"), record.get("range_m"), record.get("view", "cone"))

    def records(self, obj: RoadObject) -> bool:
        """Whether a road user is recorded and becomes a node: a sign always (it is in
        the road), another within the range and the view."""
        if obj.kind == SIGN:
            return True
        if self.range_m is not None and math.hypot(obj.x, obj.y) > self.range_m * FEET_PER_METRE:
            return False
        # The cone's formula adds the heading's unit length to a distance, so it depends on the unit.
        return self.view == "around" or in_view(obj.x / self.feet_per_unit, obj.y / self.feet_per_unit)


def paper_text_departures(rules: Rules) -> list[str]:
    """Where ``rules`` depart from the paper's text, each with its reason."""
    said = []
    if rules.unit == "m":
        said.append(
            "the distance thresholds (4, 7, 10, 16, 25) and the ego-car gate (16) in metres, not the feet of the "
            "paper's text: the public code's CARLA path applied them to CARLA's world locations, which are metres "
            "(AICPS/roadscene2vec lane_change_recorder.py stores int() of each actor's location)"
        )
    if rules.range_m is not None:
        said.append(
            f"road users beyond {rules.range_m:g} m of the ego are not recorded, as the public code's CARLA recorder "
            "kept only the vehicles within 100 m (the paper's text names no range)"
        )
    if rules.view == "around":
        said.append("every road user in range becomes a node, not only those in the view cone ahead")
    return said


# The rules of camera data (``extract``, the public pickles): the paper's text, whose
# bird's-eye view is scaled to feet.
CAMERA_RULES = Rules()
# The rules of simulated data: the public code's CARLA path, whose thresholds met
# metres and whose recorder kept the vehicles within 100 m of the ego.
SIMULATION_RULES = Rules(unit="m", range_m=100.0)
# Where these rules depart from the public code's, for the manifest and the README.
DEPARTURES = (
    "distances in the ground plane (the public code's include height, which a top-down simulator and a camera's "
    "ground point lack)",
    "an object without a lane index (a camera's box) takes its side from y: left below -6 ft, right above 6 ft",
    "an object without a heading (a camera's box) heads as the ego does",
)
# Where rules that read the thresholds in metres depart from the public code's CARLA path.
METRIC_DEPARTURE = (
    "the lanes' bounds (6 and 9) stay in feet where the distance thresholds are read in metres: they are half a "
    "12 ft lane and its edge, and in metres they would put a car two lanes over in the ego's lane"
)


@dataclass(frozen=True)
class RoadObject:
    """A road user in the ego frame: ``kind`` a node-type id, ``x`` ahead and ``y``
    to the right in feet (its centre); ``lane`` its lane index relative to the ego's
    (-1 the lane on the left, +1 on the right) where the source knows it, else None;
    ``heading`` in radians from the ego's; its footprint, ``length`` and ``width`` in
    feet, where known (the DPM frames draw it; the scene graph needs only the centre)."""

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

    @property
    def side(self) -> int:
        """The lane index relative to the ego's: the source's, else from y."""
        if self.lane is not None:
            return self.lane
        return -1 if self.y < -LANE_FT else (1 if self.y > LANE_FT else 0)


def object_type(name: str, where: str) -> int:
    try:
        return OBJECT_TYPES[str(name).strip().lower()]
    except KeyError:
        raise UserError(
            f"{where}: unknown object type {str(name)[:40]!r}; use one of {', '.join(OBJECT_TYPES)}"
        ) from None


def _rounded(degrees: float) -> float:
    """An angle to a millionth of a degree: on a sector's bound (90 degrees exactly, in
    the world frame the public code works in) the ego frame's rotation leaves a
    rounding error that would otherwise pick the sector on the bound's other side."""
    return round(degrees, 6) % 360.0


def in_view(x: float, y: float) -> bool:
    """Whether the public code keeps a road user at (x, y) as a node (``VIEW_DEGREES``),
    x and y in the unit its thresholds are read in."""
    return _rounded(math.degrees(math.acos(x / (1.0 + math.hypot(x, y))))) <= VIEW_DEGREES


def lanes_of(y: float) -> list[int]:
    """The relative lanes (0 left, 1 middle, 2 right) a lateral offset y (ft) puts an object in."""
    return [lane for lane, inside in enumerate((y < -LANE_FT, abs(y) <= CENTRE_LANE_FT, y > LANE_FT)) if inside]


def proximity(distance: float) -> int | None:
    for limit, relation in PROXIMITY:
        if distance <= limit:
            return relation
    return None


def direction(heading: float, dx: float, dy: float) -> int:
    """The directional relation of an actor heading ``heading`` (radians) to another
    at (dx, dy) from it: by the other's bearing from the heading."""
    degrees = _rounded((math.degrees(heading) - math.degrees(math.atan2(dy, dx))) % 360.0)
    return _SECTORS[bisect.bisect_left(_SECTOR_ENDS, degrees)]


def _car_and_ego(car: RoadObject, node: int, feet_per_unit: float) -> list[tuple[int, int, int]]:
    """The public code's relations between the ego and a car, both ways."""
    d = math.hypot(car.x, car.y) / feet_per_unit
    if d > NEAR_GATE:
        return []
    relation = proximity(d)
    edges = [(EGO, node, relation), (node, EGO, relation)]
    edges += [(EGO, node, direction(0.0, car.x, car.y)), (node, EGO, direction(car.heading, -car.x, -car.y))]
    if car.side < 0:
        edges += [(EGO, node, TO_RIGHT_OF), (node, EGO, TO_LEFT_OF)]
    elif car.side > 0:
        edges += [(EGO, node, TO_LEFT_OF), (node, EGO, TO_RIGHT_OF)]
    return edges


def frame_graph(objects: list[RoadObject], rules: Rules = CAMERA_RULES) -> SceneGraph:
    """One frame's scene graph from the road users around the ego, by ``rules``."""
    users = [o for o in objects if rules.records(o)]
    types = list(SKELETON) + [o.kind for o in users]
    edges = [(lane, 0, IS_IN) for lane in (1, 2, 3)] + [(EGO, 2, IS_IN)]
    for i, obj in enumerate(users):
        node = EGO + 1 + i
        if obj.kind == SIGN:
            edges.append((node, 0, IS_IN))
            continue
        edges.extend((node, 1 + lane, IS_IN) for lane in lanes_of(obj.y))
        if obj.kind == CAR:
            edges.extend(_car_and_ego(obj, node, rules.feet_per_unit))
    pedestrians = [(EGO + 1 + i, o) for i, o in enumerate(users) if o.kind == PED]
    for k, (a, pa) in enumerate(pedestrians):
        for b, pb in pedestrians[k + 1 :]:
            if math.hypot(pa.x - pb.x, pa.y - pb.y) / rules.feet_per_unit < PEDESTRIANS_NEAR:
                edges.extend([(a, b, NEAR), (b, a, NEAR)])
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
