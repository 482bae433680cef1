"""``train`` (cross-validate and train a model on a dataset folder by the paper's
protocol) and ``evaluate`` (an exported file's metrics on a dataset, and its agreement
with PyTorch)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..datasets.reading import read_dataset
from ..errors import UserError
from ..models import registry
from ..training.clips import first_names
from ..training.evaluation import evaluate
from ..training.records import run_files, write_run
from ..training.settings import DEFAULT_VALIDATION, Settings
from ..util.files import check_writable, path_kind, write_atomic
from .arguments import add_models, add_workers, chosen_workers, given_path, number, threads, usable_cpus

SKIP_HELP = "use only the clips the model can use (that have its inputs, long enough), recording the others"

# Every model's modes: sg2vec's LSTM history (full, 5-frames); the others take full only.
MODES = tuple(dict.fromkeys(mode for entry in registry.MODELS for mode in entry.queries.modes))


def register(commands) -> None:
    train = commands.add_parser("train", help="cross-validate and train sg2vec or DPM on a dataset folder")
    add_models(train, all_too=False, required=True)
    train.add_argument("--data", type=given_path, required=True, help="a dataset folder (simulate, extract or convert)")
    train.add_argument("--mode", choices=MODES, default="full", help="sg2vec's LSTM history (default full)")
    train.add_argument(
        "--folds",
        type=folds,
        default=5,
        help="stratified folds over clips (default 5); 0: no cross-validation, the final fit alone (to score it on "
        "held-out clips with evaluate)",
    )
    train.add_argument(
        "--seed",
        type=number(int, 0, 2**31 - 1, why=SEED_WHY),
        default=0,
        help="the seed of the folds, the validation split and the weights' start (default 0)",
    )
    defaults = ", ".join(f"{m.name} {m.training.epochs}" for m in registry.MODELS)
    train.add_argument("--epochs", type=number(int, 1), help=f"most epochs per training (default {defaults})")
    train.add_argument("--patience", type=number(int, 1), help="epochs without a better validation AUC before stopping")
    train.add_argument(
        "--windows-per-clip", type=number(int, 1), default=3, help="DPM windows drawn per clip per epoch"
    )
    default_threads = ", ".join(f"{m.name} {m.training.threads}" for m in registry.MODELS)
    train.add_argument(
        "--threads",
        type=threads,
        help=f"torch threads per worker (default {default_threads}, whatever --workers); the results depend on it, "
        "so keep it to compare runs",
    )
    default_rates = ", ".join(f"{m.name} {m.training.learning_rate:g}" for m in registry.MODELS)
    train.add_argument(
        "--learning-rate",
        type=number(float, 0, 1, low_open=True),
        help=f"Adam's learning rate (default the paper's: {default_rates})",
    )
    default_decays = ", ".join(f"{m.name} {m.training.weight_decay:g}" for m in registry.MODELS)
    train.add_argument(
        "--weight-decay",
        type=number(float, 0, 1),
        help=f"Adam's weight decay (default the public trainer's: {default_decays})",
    )
    train.add_argument(
        "--validation-share",
        type=number(float, 0, 0.5, low_open=True),
        default=Settings.validation_share,
        help=f"share of the training clips (stratified) that chooses the epoch (default {Settings.validation_share:g})",
    )
    train.add_argument("--skip-unusable", action="store_true", help=SKIP_HELP)
    train.add_argument("--copies-meant", action="store_true", help=COPIES_HELP)
    add_workers(train, "the folds and the final fit")
    train.add_argument("--out", type=given_path, required=True, help="folder for MODEL.pt and MODEL-metrics.json")
    train.set_defaults(run=run)

    evaluate_ = commands.add_parser(
        "evaluate", help="the paper's metrics of an exported file on a dataset, and its agreement with PyTorch"
    )
    evaluate_.add_argument(
        "artifact", type=given_path, metavar="ARTIFACT", help="an exported .onnx or .torchscript.pt file"
    )
    evaluate_.add_argument(
        "--data", type=given_path, required=True, help="a dataset folder (simulate, extract or convert)"
    )
    evaluate_.add_argument("--mode", choices=MODES, default="full", help="sg2vec's LSTM history")
    evaluate_.add_argument(
        "--checkpoint", type=given_path, help="the weights to compare with, if not the ones recorded"
    )
    evaluate_.add_argument("--no-reference", action="store_true", help="skip the comparison with PyTorch")
    evaluate_.add_argument("--skip-unusable", action="store_true", help=SKIP_HELP)
    evaluate_.add_argument("--copies-meant", action="store_true", help=COPIES_HELP)
    evaluate_.add_argument(
        "--bootstrap",
        type=number(int, 0),
        default=0,
        metavar="N",
        help="a 95%% interval for every figure from N draws of the clips, stratified by label (1000 is usual; "
        "default 0, none)",
    )
    evaluate_.add_argument(
        "--against",
        type=given_path,
        metavar="ARTIFACT",
        help="another exported file scored on the same clips (without the comparison with PyTorch: evaluate it "
        "alone for that): its figures, and with --bootstrap the paired intervals of this file's figures minus its",
    )
    add_workers(evaluate_, "the clips")
    evaluate_.add_argument("--out", type=given_path, help="also write the result as JSON to this file")
    evaluate_.set_defaults(run=run)


COPIES_HELP = (
    "read clips that hold the same scene graphs and frames as another (refused by default: a copy can land in "
    "both the training and the test clips)"
)
# scikit-learn's splits and NumPy's legacy seeding take seeds below 2**32, and each fold
# adds its number to the seed.
SEED_WHY = "scikit-learn's splits take seeds below 2**32, and each fold adds its number: give a smaller seed"


def folds(text: str) -> int:
    """``--folds``: 0 (none), or 2 or more."""
    value = number(int, 0)(text)
    if value == 1:
        raise argparse.ArgumentTypeError("1 fold tests on nothing: give 2 or more, or 0 for no cross-validation")
    return value


def run(args) -> int:
    return {"train": _train, "evaluate": _evaluate}[args.command](args)


def _has_modes(model: str) -> bool:
    """Whether results name the model's mode: it has more than one."""
    return len(registry.get(model).queries.modes) > 1


def _said(result: dict, record) -> None:
    """Say which clips a run left out (all listed in ``record``, where it has one),
    and the libraries' warnings it recorded."""
    skipped = result["skipped_clips"]
    if skipped:
        names = first_names([c["name"] for c in skipped])
        where = f": listed under skipped_clips in {record}" if record else ""
        count = f"{len(skipped)} clip" + ("s" if len(skipped) > 1 else "")
        print(f"skipped {count} the model cannot use ({names}){where}")
    for warning in result["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)


def _horizons(result: dict) -> str:
    """At which horizon the clips end, and the model's were, where known."""
    parts = []
    if result["horizon_s"] is not None:
        parts.append(f"collision clips ending {result['horizon_s']:g} s before the impact")
    if result["trained_horizon_s"] is not None:
        parts.append(f"the model trained at horizon {result['trained_horizon_s']:g} s")
    return f" ({'; '.join(parts)})" if parts else ""


def _against(result: dict) -> str | None:
    return result["against"]["model"] if result["against"] else None


def _print_scored(result: dict, artifact, rules) -> None:
    mode = f", {result['mode']}" if _has_modes(result["model"]) else ""
    print(f"{result['model']} ({artifact.name}{mode}): {format_metrics(result['metrics'])}")
    print("\n".join(format_anticipation(result["metrics"], rules)))
    agreement = result.get("agreement")
    if agreement:
        print(
            f"  decisions agree with PyTorch on {agreement['decisions_agree']:.2%} of {agreement['frames']} frames "
            f"(largest |diff| in p(collision) {agreement['max_abs_diff_p_collision']:.2e})"
        )


def _train(args) -> int:
    registry.get(args.model).mode(args.mode)  # DPM has no 5-frames mode to train or record
    checkpoint, metrics_file = run_files(args.out, args.model)
    dataset = read_dataset(args.data, args.copies_meant)
    workers = chosen_workers(args)
    # Not fewer threads for more workers: the thread count changes a float's last bits,
    # and the results are to be the same bytes whatever --workers.
    threads = args.threads or registry.get(args.model).training.threads
    if workers.count > 1 and workers.count * threads > len(usable_cpus()):
        print(
            f"{workers.count} workers x {threads} torch threads oversubscribe the {len(usable_cpus())} CPUs this "
            "process may use: --threads 1 would run faster (its results differ from these in the last bits)"
        )
    settings = Settings(
        model=args.model,
        mode=args.mode,
        folds=args.folds,
        seed=args.seed,
        epochs=args.epochs,
        patience=args.patience,
        windows_per_clip=args.windows_per_clip,
        threads=args.threads,
        skip_unusable=args.skip_unusable,
        learning_rate=args.learning_rate,
        weight_decay=args.weight_decay,
        validation_share=args.validation_share,
    )

    def fold_done(index: int, metrics: dict, fit: dict) -> None:
        epochs = f"epoch {fit['best_epoch']} of {fit['epochs_run']}"
        print(f"fold {index + 1}/{settings.folds}: {format_metrics(metrics)} ({epochs})")

    command = command_line(settings, args.data, args.out, args.copies_meant)
    metrics = write_run(dataset, settings, args.out, command, print, workers, fold_done)
    name = f"{args.model} ({args.mode})" if _has_modes(args.model) else args.model
    if metrics["pooled"] is not None:
        print(f"{name}, {args.folds}-fold pooled: {format_metrics(metrics['pooled'])}")
        print("\n".join(format_anticipation(metrics["pooled"], metrics["baselines"])))
    print(f"{name}, final fit: {format_final_fit(metrics['final'])}")
    _said(metrics, metrics_file)
    print(f"wrote {checkpoint} and {metrics_file} in {metrics['seconds']['total']:.0f} s")
    return 0


def _evaluate(args) -> int:
    for given in (args.artifact, args.against):
        kind = path_kind(given) if given is not None else "file"
        if kind != "file":
            what = "does not exist" if kind == "missing" else "is not a file (a folder, FIFO or device)"
            raise UserError(f"{given} {what}: give an exported .onnx or .torchscript.pt file (sg2vec-edge export)")
    if args.out is not None:
        if args.out.exists():
            raise UserError(f"--out {args.out} already exists: choose another file")
        if not args.out.parent.is_dir():
            raise UserError(f"no folder {args.out.parent} for {args.out}: create it or choose another --out")
        check_writable(args.out.parent, "--out")
    dataset = read_dataset(args.data, args.copies_meant)
    result = evaluate(
        args.artifact,
        dataset,
        args.mode,
        args.checkpoint,
        not args.no_reference,
        args.skip_unusable,
        chosen_workers(args),
        args.bootstrap,
        args.against,
    )
    print(f"{result['clips']} clips of {args.data}{_horizons(result)}")
    _print_scored(result, args.artifact, result["baselines"])
    if result["against"]:
        _print_scored(result["against"], args.against, None)
    if result["bootstrap"]:
        print("\n".join(format_intervals(result["bootstrap"], {"model": result["model"], "against": _against(result)})))
    _said(result, args.out)
    if args.out is not None:
        write_atomic(args.out, json.dumps(result, indent=1, allow_nan=False) + "\n")
        print(f"wrote {args.out}")
    return 0


# ---- what train and evaluate print, and the command a run's record says ran ----


def _text(value) -> str:
    return "n/a" if value is None else f"{value:.4f}"


def format_metrics(metrics: dict) -> str:
    """One line of ``metrics.clip_metrics``."""
    atp = metrics["time_of_prediction"]
    return f"accuracy {metrics['accuracy']:.4f}, ROC AUC {_text(metrics['roc_auc'])}, MCC {metrics['mcc']:.4f}" + (
        f", ATP {atp['atp_frames']:.2f} of {atp['mean_clip_frames']:.1f} frames ({atp['atp_ratio']:.4f})" if atp else ""
    )


def format_final_fit(final: dict) -> str:
    """What the final fit's validation chose (``metrics["final"]``), in a few words."""
    best = final["history"][final["best_epoch"] - 1]["roc_auc"]
    return (
        f"validation frame AUC {_text(best)} at epoch {final['best_epoch']} of {final['epochs_run']} "
        f"({final['validation_clips']} validation clips, {final['validation_collision_clips']} of them collisions)"
    )


def format_anticipation(metrics: dict, rules: dict | None) -> list[str]:
    """Lines of the AUCs a model is read by (over frames, over clips by the last frame
    and by the highest score, and k seconds before each clip's end), the
    zero-parameter rules' beside them."""
    level = metrics["clip_level"]

    def line(name: str, frame, last, highest, horizons) -> str:
        ahead = ", ".join(f"{h['seconds_before_end']:g} s {_text(h['roc_auc'])}" for h in horizons)
        return (
            f"{name}: frame AUC {_text(frame)}, clip AUC {_text(last)} (last frame) {_text(highest)} (highest); "
            f"clip AUC before the end: {ahead}"
        )

    lines = [
        line("  model", metrics["roc_auc"], level["roc_auc_last_frame"], level["roc_auc_max"], metrics["by_horizon"])
    ]
    for rule, scores in (rules or {}).items():
        lines.append(
            line(
                f"  rule {rule}",
                scores["frame_roc_auc"],
                scores["clip_roc_auc_last_frame"],
                scores["clip_roc_auc_max"],
                scores["by_horizon"],
            )
        )
    return lines


# How ``format_intervals`` names the bootstrap's figures.
FIGURE_NAMES = {
    "frame_roc_auc": "frame AUC",
    "clip_roc_auc_last_frame": "clip AUC (last frame)",
    "clip_roc_auc_max": "clip AUC (highest)",
    "atp_ratio": "ATP ratio",
}


def _figure_name(key: str) -> str:
    if key in FIGURE_NAMES:
        return FIGURE_NAMES[key]
    return "clip AUC " + key.removeprefix("clip_roc_auc_").replace("_s_before_end", " s before the end")


def format_intervals(bootstrap: dict, names: dict) -> list[str]:
    """Lines of a ``bootstrap.intervals`` result: each run's figures with their
    intervals, then each paired difference; ``names`` says what "model" and
    "against" are."""

    def named(run: str) -> str:
        return names.get(run) or run

    def figures(values: dict) -> str:
        return "; ".join(
            f"{_figure_name(k)} {v['value']:.3f} [{v['interval'][0]:.3f}, {v['interval'][1]:.3f}]"
            for k, v in values.items()
            if v["value"] is not None
        )

    level = f"{bootstrap['level']:.0%}"
    lines = [f"{level} intervals over {bootstrap['draws']} draws of the {bootstrap['resampled']}:"]
    lines += [f"  {named(run)}: {figures(values)}" for run, values in bootstrap["intervals"].items()]
    for pair, values in bootstrap["differences"].items():
        a, b = pair.split(" - ")
        lines.append(f"  {named(a)} minus {named(b)}, paired: {figures(values)}")
    return lines


def command_line(settings: Settings, data: Path, out: Path, copies_meant: bool = False) -> str:
    """The ``train`` command of a run as the metrics file records it: the options given
    (``settings`` before defaults are resolved), its folders by name only, so that the
    record holds no path of the machine that trained."""
    options = {
        "model": settings.model,
        "data": Path(data).resolve().name,
        "mode": settings.mode,
        "folds": settings.folds,
        "seed": settings.seed,
        "epochs": settings.epochs,
        "patience": settings.patience,
        "windows-per-clip": settings.windows_per_clip,
        "threads": settings.threads,
        "learning-rate": settings.learning_rate,
        "weight-decay": settings.weight_decay,
        # Named only where it is not the default, so that the records of earlier runs keep their command.
        "validation-share": settings.validation_share if settings.validation_share != DEFAULT_VALIDATION else None,
        "out": Path(out).resolve().name,
    }
    flags = (" --skip-unusable" if settings.skip_unusable else "") + (" --copies-meant" if copies_meant else "")
    return "sg2vec-edge train " + " ".join(f"--{k} {v}" for k, v in options.items() if v is not None) + flags
