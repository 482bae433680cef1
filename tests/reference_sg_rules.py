"""The scene-graph rules of the sg2vec paper's public code, transcribed as an oracle:
AICPS/sg-collision-prediction, ``sg_risk_assessment/scene_graph.py`` (which actors
become nodes, the relative lanes) and ``relation_extractor.py`` (the relations of
each pair), kept in the public code's own terms: a frame dict of actors in world
coordinates (``location`` [x, y, z], ``rotation`` [yaw in degrees, ...],
``lane_idx``), with names that say their type. Only what a frame of cars,
pedestrians, motorcycles, bicycles, traffic lights and signs needs is kept; networkx
is replaced by a node list and an edge list (a MultiDiGraph keeps every edge added).

The public code's CARLA path feeds these rules CARLA's world locations, in metres, and
its recorder (AICPS/roadscene2vec, ``roadscene2vec/data/gen/lane_change_recorder.py``)
keeps only the actors within 100 m of the ego: ``recorded`` transcribes that filter.
"""

from __future__ import annotations

import itertools
import math

ISIN, NEAR_COLL, SUPER_NEAR, VERY_NEAR, NEAR, VISIBLE = range(6)
IN_D_FRONT_OF, IN_S_FRONT_OF, AT_D_REAR_OF, AT_S_REAR_OF, TO_LEFT_OF, TO_RIGHT_OF = range(6, 12)
CAR, MOTO, BICYCLE, PED, LANE, LIGHT, SIGN, ROAD = range(8)
NAMES = ["car", "moto", "bicycle", "ped", "lane", "light", "sign", "road"]
LANE_THRESHOLD, CENTER_LANE_THRESHOLD = 6, 9


class Node:
    def __init__(self, name, attr, kind):
        self.name, self.attr, self.type = name, attr, kind


def actor_type(node) -> int:
    if "curr" in node.attr:
        return LANE
    name = node.attr["name"]
    if name == "Traffic Light":
        return LIGHT
    first = name.split(" ")[0]
    if first == "Pedestrian":
        return PED
    if first in ("Ford", "Bmw", "Toyota", "Tesla", "Audi"):
        return CAR
    if first in ("Harley-Davidson", "Kawasaki", "Yamaha"):
        return MOTO
    if first in ("Gazelle", "Diamondback", "Bh"):
        return BICYCLE
    if "Sign" in name:
        return SIGN
    raise NameError(name)


def euclidean_distance(a, b) -> float:
    l1, l2 = a.attr["location"], b.attr["location"]
    return math.sqrt((l1[0] - l2[0]) ** 2 + (l1[1] - l2[1]) ** 2 + (l1[2] - l2[2]) ** 2)


def create_proximity_relations(a, b):
    d = euclidean_distance(a, b)
    for limit, relation in ((4, NEAR_COLL), (7, SUPER_NEAR), (10, VERY_NEAR), (16, NEAR), (25, VISIBLE)):
        if d <= limit:
            return [[a, relation, b]]
    return []


def extract_directional_relation(a, b):
    out = []
    x1, y1 = math.cos(math.radians(a.attr["rotation"][0])), math.sin(math.radians(a.attr["rotation"][0]))
    x2, y2 = b.attr["location"][0] - a.attr["location"][0], b.attr["location"][1] - a.attr["location"][1]
    x2, y2 = x2 / math.sqrt(x2**2 + y2**2), y2 / math.sqrt(x2**2 + y2**2)
    degree = math.degrees(math.atan2(y1, x1)) - math.degrees(math.atan2(y2, x2))
    if degree < 0:
        degree += 360
    if degree <= 45:
        out.append([a, AT_D_REAR_OF, b])
    elif 45 <= degree <= 90:
        out.append([a, AT_S_REAR_OF, b])
    elif 90 <= degree <= 135:
        out.append([a, IN_S_FRONT_OF, b])
    elif 135 <= degree <= 225:
        out.append([a, IN_D_FRONT_OF, b])
    elif 225 <= degree <= 270:
        out.append([a, IN_S_FRONT_OF, b])
    elif 270 <= degree <= 315:
        out.append([a, AT_S_REAR_OF, b])
    elif 315 <= degree <= 360:
        out.append([a, AT_D_REAR_OF, b])
    if b.attr["lane_idx"] < a.attr["lane_idx"]:
        out.append([a, TO_RIGHT_OF, b])
    elif b.attr["lane_idx"] > a.attr["lane_idx"]:
        out.append([a, TO_LEFT_OF, b])
    return out


def extract_relations(a, b):
    """``RelationExtractor.extract_relations``: the pair's function, lower type first."""
    ta, tb = actor_type(a), actor_type(b)
    if ta > tb:
        a, b, ta, tb = b, a, tb, ta
    if (ta, tb) == (CAR, CAR):
        if (a.name.startswith("ego:") or b.name.startswith("ego:")) and euclidean_distance(a, b) <= 16:
            return (
                create_proximity_relations(a, b)
                + create_proximity_relations(b, a)
                + extract_directional_relation(a, b)
                + extract_directional_relation(b, a)
            )
        return []
    if (ta, tb) == (PED, PED) and euclidean_distance(a, b) < 50:
        return [[a, NEAR, b], [b, NEAR, a]]
    return []  # every other pair's function returns no relation


def recorded(framedict, within: float = 100.0):
    """The frame as the CARLA recorder keeps it: the actors within ``within`` (metres)
    of the ego, by the distance of their locations; signs as they are."""
    ego = framedict["ego"]["location"]
    near = {k: a for k, a in framedict["actors"].items() if math.dist(a["location"], ego) <= within}
    return {**framedict, "actors": near}


def scene_graph(framedict, lane_thresholds=(LANE_THRESHOLD, CENTER_LANE_THRESHOLD), in_view=True):
    """``SceneGraph(framedict)``: the node names in the order they were added, and
    every edge as (source name, relation id, destination name). ``lane_thresholds``
    are the public code's 6 and 9 in the units of the locations; ``in_view`` False
    keeps every actor, not only those in the view cone (a departure the project
    offers, ``Rules.view`` "around")."""
    lane_threshold, center_lane_threshold = lane_thresholds
    nodes, edges = [], []

    def relate(relation):
        edges.append((relation[0].name, relation[1], relation[2].name))

    road = Node("Root Road", {}, ROAD)
    nodes.append(road)
    ego = Node("ego:" + framedict["ego"]["name"], framedict["ego"], CAR)
    nodes.append(ego)
    yaw = math.radians(ego.attr["rotation"][0])
    cos, sin = math.cos(yaw), math.sin(yaw)
    lanes = {side: Node(f"lane_{side}", {"curr": f"lane_{side}"}, LANE) for side in ("left", "right", "middle")}
    nodes.extend(lanes.values())
    for lane in lanes.values():
        relate([lane, ISIN, road])
    relate([ego, ISIN, lanes["middle"]])

    def rotated_y(x, y):
        return -x * sin + y * cos

    for key, attrs in framedict.items():
        if key == "sign":
            for sign_id, attr in attrs.items():
                sign = Node(sign_id, attr, SIGN)
                nodes.append(sign)
                relate([sign, ISIN, road])
        elif key == "actors":
            for actor_id, attr in attrs.items():
                x1, y1 = math.cos(yaw), math.sin(yaw)
                x2 = attr["location"][0] - ego.attr["location"][0]
                y2 = attr["location"][1] - ego.attr["location"][1]
                inner_product = x1 * x2 + y1 * y2
                length_product = math.sqrt(x1**2 + y1**2) + math.sqrt(x2**2 + y2**2)
                degree = math.degrees(math.acos(inner_product / length_product))
                if degree <= 80 or 280 <= degree <= 360 or not in_view:
                    node = Node(actor_id, attr, None)
                    node.type = actor_type(node)
                    node.name = NAMES[node.type] + ":" + actor_id
                    nodes.append(node)
                    y_diff = rotated_y(*attr["location"][:2]) - rotated_y(*ego.attr["location"][:2])
                    if y_diff < -lane_threshold:
                        relate([node, ISIN, lanes["left"]])
                    elif y_diff > lane_threshold:
                        relate([node, ISIN, lanes["right"]])
                    if abs(y_diff) <= center_lane_threshold:
                        relate([node, ISIN, lanes["middle"]])
    for a, b in itertools.combinations(nodes, 2):
        if a.name != b.name and ROAD not in (a.type, b.type):
            for relation in extract_relations(a, b):
                relate(relation)
    return [n.name for n in nodes], edges
