"""The ``sg2vec-edge`` command line. The only place that prints or exits."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import UserError
from .padding import DEFAULT_MAX_NODES

PROG = "sg2vec-edge"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as for every user error
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _ratio(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Export sg2vec and DPM for edge boards, and profile them.")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    export = commands.add_parser("export", help="write TorchScript and ONNX artifacts and manifest.json")
    export.add_argument("--model", choices=("sg2vec", "dpm", "all"), default="all")
    export.add_argument("--checkpoint", type=Path, help="a state_dict (this project's or the public PyG layout); "
                        "needs --model sg2vec or dpm")
    export.add_argument("--max-nodes", type=_positive_int, default=DEFAULT_MAX_NODES,
                        help=f"N_max, the node slots of the padded sg2vec inputs (default {DEFAULT_MAX_NODES})")
    export.add_argument("--pooling-ratio", type=_ratio, default=0.25,
                        help="SAGPool ratio of sg2vec (default 0.25, the paper's; the public code's default is 0.5)")
    export.add_argument("--target", default="host", help="a target name from targets/ or a target .toml path "
                        "(default host)")
    export.add_argument("--out", type=Path, default=Path("export"), help="output folder (default export/)")
    export.set_defaults(handler=_export)
    return parser


def _export(args) -> int:
    from .checkpoints import default_weights, load_checkpoint
    from .exporters.pipeline import MODELS, ExportRequest, run_export
    from .models import Sg2vecConfig
    from .targets import load_target

    target = load_target(args.target)
    names = MODELS if args.model == "all" else (args.model,)
    if args.checkpoint and len(names) > 1:
        raise UserError("--checkpoint holds one model's weights: add --model sg2vec or --model dpm")
    if args.checkpoint:
        weights = (load_checkpoint(args.checkpoint, names[0], args.pooling_ratio),)
    else:
        weights = tuple(default_weights(n, Sg2vecConfig(pooling_ratio=args.pooling_ratio)) for n in names)
    for w in weights:
        for notice in w.notices:
            print(f"{w.model}: {notice}")
        if w.source["kind"] == "untrained":
            print(f"{w.model}: no --checkpoint given, exporting UNTRAINED seeded weights "
                  f"(seed {w.source['seed']}); its predictions mean nothing")
    request = ExportRequest(weights=weights, target=target, out_dir=args.out, max_nodes=args.max_nodes)
    manifest = run_export(request, progress=print)
    for artifact in manifest["artifacts"]:
        if artifact["model"] in names:
            print(f"wrote {args.out / artifact['file']} ({artifact['bytes'] / 1000:.1f} KB)")
    for name in names:
        worst = max(d for runtime in manifest["models"][name]["parity"]["max_abs_diff"].values() for d in runtime.values())
        print(f"{name}: parity with PyTorch: worst |diff| {worst:.2e} (tolerance 1e-05)")
    print(f"wrote {args.out / 'manifest.json'} (target {target.name})")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except UserError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
