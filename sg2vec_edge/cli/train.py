"""``train`` (cross-validate and train a model on a dataset folder by the paper's
protocol) and ``evaluate`` (an exported file's metrics on a dataset, and its agreement
with PyTorch)."""

from __future__ import annotations

import json
from pathlib import Path

from ..datasets.format import read_dataset
from ..errors import UserError
from ..models import registry
from ..training.evaluation import evaluate
from ..training.protocol import Settings, format_metrics, write_run
from ..util.files import write_atomic
from .arguments import add_models, number

# Every model's modes: sg2vec's LSTM history (full, 5-frames); the others take full only.
MODES = tuple(dict.fromkeys(mode for entry in registry.MODELS for mode in entry.queries.modes))


def register(commands) -> None:
    train = commands.add_parser("train", help="cross-validate and train sg2vec or DPM on a dataset folder")
    add_models(train, all_too=False, required=True)
    train.add_argument("--data", type=Path, required=True, help="a dataset folder (simulate, extract or convert)")
    train.add_argument("--mode", choices=MODES, default="full", help="sg2vec's LSTM history (default full)")
    train.add_argument("--folds", type=number(int, 2), default=5, help="stratified folds over clips (default 5)")
    train.add_argument("--seed", type=number(int, 0), default=0)
    defaults = ", ".join(f"{m.name} {m.training.epochs}" for m in registry.MODELS)
    train.add_argument("--epochs", type=number(int, 1), help=f"most epochs per training (default {defaults})")
    train.add_argument(
        "--patience", type=number(int, 1), help="epochs without a better validation loss before stopping"
    )
    train.add_argument(
        "--windows-per-clip", type=number(int, 1), default=3, help="DPM windows drawn per clip per epoch"
    )
    threads = ", ".join(f"{m.name} {m.training.threads}" for m in registry.MODELS)
    train.add_argument("--threads", type=number(int, 1), help=f"torch threads (default {threads})")
    train.add_argument("--out", type=Path, required=True, help="folder for MODEL.pt and MODEL-metrics.json")
    train.set_defaults(run=run)

    evaluate_ = commands.add_parser(
        "evaluate", help="the paper's metrics of an exported file on a dataset, and its agreement with PyTorch"
    )
    evaluate_.add_argument("artifact", type=Path, metavar="ARTIFACT", help="an exported .onnx or .torchscript.pt file")
    evaluate_.add_argument("--data", type=Path, required=True, help="a dataset folder (simulate, extract or convert)")
    evaluate_.add_argument("--mode", choices=MODES, default="full", help="sg2vec's LSTM history")
    evaluate_.add_argument("--checkpoint", type=Path, help="the weights to compare with, if not the ones recorded")
    evaluate_.add_argument("--no-reference", action="store_true", help="skip the comparison with PyTorch")
    evaluate_.add_argument("--out", type=Path, help="also write the result as JSON to this file")
    evaluate_.set_defaults(run=run)


def run(args) -> int:
    return {"train": _train, "evaluate": _evaluate}[args.command](args)


def _has_modes(model: str) -> bool:
    """Whether results name the model's mode: it has more than one."""
    return len(registry.get(model).queries.modes) > 1


def _train(args) -> int:
    checkpoint, metrics_file = args.out / f"{args.model}.pt", args.out / f"{args.model}-metrics.json"
    for path in (checkpoint, metrics_file):
        if path.exists():
            raise UserError(f"{path} already exists: choose another --out, or remove it first")
    dataset = read_dataset(args.data)
    settings = Settings(
        model=args.model,
        mode=args.mode,
        folds=args.folds,
        seed=args.seed,
        epochs=args.epochs,
        patience=args.patience,
        windows_per_clip=args.windows_per_clip,
        threads=args.threads,
    )
    metrics = write_run(dataset, settings, args.out, progress=print)
    name = f"{args.model} ({args.mode})" if _has_modes(args.model) else args.model
    print(f"{name}, {args.folds}-fold pooled: {format_metrics(metrics['pooled'])}")
    print(f"wrote {checkpoint} and {metrics_file} in {metrics['seconds']['total']:.0f} s")
    return 0


def _evaluate(args) -> int:
    if not args.artifact.is_file():
        raise UserError(f"{args.artifact} does not exist: export it first with sg2vec-edge export")
    if args.out is not None and args.out.exists():
        raise UserError(f"--out {args.out} already exists: choose another file")
    result = evaluate(args.artifact, read_dataset(args.data), args.mode, args.checkpoint, not args.no_reference)
    mode = f", {result['mode']}" if _has_modes(result["model"]) else ""
    print(
        f"{result['model']} ({args.artifact.name}{mode}) on {result['clips']} clips: {format_metrics(result['metrics'])}"
    )
    agreement = result["agreement"]
    if agreement:
        print(
            f"decisions agree with PyTorch on {agreement['decisions_agree']:.2%} of {agreement['frames']} frames "
            f"(largest |diff| in p(collision) {agreement['max_abs_diff_p_collision']:.2e})"
        )
    if args.out is not None:
        write_atomic(args.out, json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0
