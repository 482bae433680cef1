"""``export``: write checked TorchScript and ONNX artifacts and their manifest."""

from __future__ import annotations

from pathlib import Path

from ..errors import UserError
from ..exporters.parity import PYTORCH32
from ..models import registry
from ..models.config import Sg2vecConfig
from ..models.weights import choose_weights
from ..scenegraph.padding import DEFAULT_MAX_NODES
from ..targets import Target, load_target
from .arguments import add_models, chosen_models, given_path, number

MAX_NODES_LIMIT = 512


def register(commands) -> None:
    export = commands.add_parser("export", help="write TorchScript and ONNX artifacts and manifest.json")
    add_models(export)
    export.add_argument(
        "--checkpoint",
        type=given_path,
        help=f"a state_dict (this project's or the public PyG layout); needs --model {' or '.join(registry.NAMES)}",
    )
    export.add_argument(
        "--untrained",
        action="store_true",
        help="export seeded untrained weights instead of the bundled trained ones (for tests of the toolchain)",
    )
    export.add_argument(
        "--max-nodes",
        type=number(
            int,
            1,
            MAX_NODES_LIMIT,
            why=f"the dense adjacency [1, R, N_max, N_max] would exceed {12 * MAX_NODES_LIMIT**2 * 4 // 10**6} MB "
            "per frame",
        ),
        default=DEFAULT_MAX_NODES,
        help=f"N_max, the node slots of the padded sg2vec inputs (default {DEFAULT_MAX_NODES})",
    )
    export.add_argument(
        "--pooling-ratio",
        type=number(float, 0, 1, low_open=True),
        help=f"SAGPool ratio of sg2vec (default {Sg2vecConfig.pooling_ratio}, the paper's; the public code's default "
        "is 0.5)",
    )
    export.add_argument(
        "--target", default="host", help="a shipped target's name or a target .toml path (default host)"
    )
    export.add_argument("--out", type=given_path, default=Path("export"), help="output folder (default export/)")
    export.set_defaults(run=run)


def run(args) -> int:
    target = load_target(args.target)
    names = chosen_models(args.model)
    if args.checkpoint and len(names) > 1:
        one = " or ".join(f"--model {name}" for name in registry.NAMES)
        raise UserError(f"--checkpoint holds one model's weights: add {one}")
    if args.checkpoint and args.untrained:
        raise UserError("--untrained and --checkpoint exclude each other: give one of them")
    export_models(names, target, args.out, args.max_nodes, args.pooling_ratio, args.checkpoint, args.untrained)
    return 0


def _auc(value) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def export_models(
    names: tuple[str, ...],
    target: Target,
    out: Path,
    max_nodes: int,
    pooling_ratio: float | None = None,
    checkpoint: Path | None = None,
    untrained: bool = False,
) -> None:
    """Export ``names`` for ``target`` into ``out``, saying what was written (``profile``
    exports this way too, when its artifacts are missing)."""
    from ..exporters.pipeline import ExportRequest, run_export  # onnx: kept off a board install, which lacks it

    weights = choose_weights(names, pooling_ratio, checkpoint, untrained)
    for w in weights:
        for notice in w.notices:
            print(f"{w.model}: {notice}")
        if w.source["kind"] == "untrained":
            print(
                f"{w.model}: --untrained: exporting UNTRAINED seeded weights "
                f"(seed {w.source['seed']}); its predictions mean nothing"
            )
        elif w.source["kind"] == "bundled":
            training = w.source["training"]
            cv, held = training["cross_validation"], training["held_out"]
            scored = ""
            if held:
                at = f" (horizon {held['horizon_s']:g} s)" if held.get("horizon_s") is not None else ""
                scored = (
                    f"; on {held['clips']} held-out clips{at} ROC AUC {_auc(held['frame_roc_auc'])} over frames, "
                    f"{_auc(held['clip_level']['roc_auc_last_frame'])} over clips by their last frame"
                )
            crossed = f"; {cv['folds']}-fold pooled ROC AUC {_auc(cv['pooled']['roc_auc'])}" if cv["pooled"] else ""
            horizon = training["data"].get("horizon_s")
            ending = f", each collision clip ending {horizon:g} s before its impact" if horizon is not None else ""
            print(
                f"{w.model}: bundled weights, trained on {training['data']['clips']} simulated highway-env clips"
                f"{ending}{crossed}{scored}"
            )
    manifest = run_export(ExportRequest(weights, target, out, max_nodes), progress=print)
    for artifact in manifest["artifacts"]:
        if artifact["model"] in names:
            print(f"wrote {out / artifact['file']} ({artifact['bytes'] / 1000:.1f} KB)")
    for name in names:
        print(f"{name}: {_parity_summary(manifest['models'][name]['parity'])}")
    print(f"wrote {out / 'manifest.json'} (target {target.name})")


def _parity_summary(parity: dict) -> str:
    """The quantity closest to its bound, from a manifest's parity entry."""
    closest = max(
        (
            (q, runtime, diff)
            for q, entry in parity["quantities"].items()
            for runtime, diff in entry["max_abs_diff"].items()
            if runtime != PYTORCH32
        ),
        key=lambda item: item[2] / parity["quantities"][item[0]]["bound"],
    )
    name, runtime, diff = closest
    entry = parity["quantities"][name]
    return (
        f"parity with PyTorch float64 on {parity['cases']} inputs: closest to its bound is {name} in {runtime}, "
        f"|diff| {diff:.2e} (bound {entry['bound']:.2e}; PyTorch float32 {entry['max_abs_diff'][PYTORCH32]:.2e})"
    )
