"""What a quoted figure was measured with, so that a figure cannot outlive its export:
the export's N_max, F and R, the sha256 of the weights of each model, the package's
version and commit. Every results file a figure of the README or ``docs/`` comes from
records these (``export_facts`` of the manifest its run exported), and a test holds
them to what today's default export records (``stale``)."""

from __future__ import annotations

import json

from .. import __version__
from ..data import bundled
from ..scenegraph.padding import DEFAULT_MAX_NODES
from ..util.files import file_sha256
from ..util.versions import source_commit

# Facts that name the code rather than what it computed: recorded, never compared (every
# commit would make every figure stale).
PROVENANCE_ONLY = ("commit",)


def export_facts(manifest: dict) -> dict:
    """The facts of an export's ``manifest.json`` (a folder of sg2vec and DPM files)."""
    models = manifest["models"]
    sg2vec = models.get("sg2vec") or {}
    return {
        "n_max": sg2vec.get("n_max"),
        "F": sg2vec.get("F"),
        "R": sg2vec.get("R"),
        "weights_sha256": {name: facts["weights"].get("sha256") for name, facts in sorted(models.items())},
        "version": __version__,
        "commit": source_commit(),
    }


def default_export_facts() -> dict:
    """What ``sg2vec-edge export`` with its defaults (the bundled weights, the default
    N_max) records, without exporting."""
    weights = bundled("weights")
    config = json.loads((weights / "sg2vec-metrics.json").read_text())["sg2vec_config"]
    return {
        "n_max": DEFAULT_MAX_NODES,
        "F": config["num_features"],
        "R": config["num_relations"],
        "weights_sha256": {model: file_sha256(weights / f"{model}.pt") for model in ("dpm", "sg2vec")},
        "version": __version__,
        "commit": source_commit(),
    }


def stale(recorded: dict | None, today: dict) -> list[str]:
    """The facts of ``recorded`` (a results file's) that differ from ``today``'s, by
    name; every fact when the file records none."""
    if not recorded:
        return ["(no facts recorded)"]
    return [key for key in today if key not in PROVENANCE_ONLY and recorded.get(key) != today[key]]
