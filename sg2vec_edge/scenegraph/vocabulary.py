"""Scene-graph vocabularies: relation and node-type names by id.

A vocabulary is part of a model's identity (ids differ between the public code
bases), so it travels in every manifest.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Vocabulary:
    name: str
    relations: tuple[str, ...]
    node_types: tuple[str, ...]
    # Feature columns after the node-type one-hot, in the generator's order.
    extra_features: tuple[str, ...] = ()

    @property
    def num_features(self) -> int:
        return len(self.node_types) + len(self.extra_features)

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "relations": list(self.relations),
            "node_types": list(self.node_types),
            "extra_features": list(self.extra_features),
        }


_SG_RELATIONS = (
    "isIn",
    "near_coll",
    "super_near",
    "very_near",
    "near",
    "visible",
    "inDFrontOf",
    "inSFrontOf",
    "atDRearOf",
    "atSRearOf",
    "toLeftOf",
    "toRightOf",
)
_SG_NODE_TYPES = ("car", "moto", "bicycle", "ped", "lane", "light", "sign", "road")

SG_COLLISION = Vocabulary("sg-collision-prediction", _SG_RELATIONS, _SG_NODE_TYPES)
# The older sg-collision-prediction generator appended four continuous columns.
SG_COLLISION_F12 = Vocabulary(
    "sg-collision-prediction+xyzd",
    _SG_RELATIONS,
    _SG_NODE_TYPES,
    ("relative_x", "relative_y", "relative_z", "distance"),
)
ROADSCENE2VEC = Vocabulary(
    "roadscene2vec",
    (
        "isIn",
        "inDFrontOf",
        "inSFrontOf",
        "atDRearOf",
        "atSRearOf",
        "toLeftOf",
        "toRightOf",
        "near_coll",
        "super_near",
        "very_near",
        "near",
        "visible",
    ),
    ("ego_car", "car", "moto", "bicycle", "ped", "lane", "light", "sign", "road"),
)

VOCABULARIES = (SG_COLLISION, ROADSCENE2VEC, SG_COLLISION_F12)


def vocabulary_for(num_features: int, num_relations: int) -> Vocabulary | None:
    """The vocabulary a checkpoint with this F and R was trained on, if one fits.

    Checkpoints do not name their vocabulary; F tells them apart (8, 9, 12).
    """
    for vocab in VOCABULARIES:
        if vocab.num_features == num_features and len(vocab.relations) == num_relations:
            return vocab
    return None
