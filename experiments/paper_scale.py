"""The study behind the bundled weights: both fields of view, both models, several
seeds, held out at two horizons (``docs/training.md``, "How the bundled weights were
made").

Stages, each skipped where its output already exists, so that a run stopped half-way
goes on from where it was (``--stage`` runs one):

- ``simulate``: the training clips and the held-out clips, each simulated once (its
  road users kept, as JSON, so that the views can be written again without the
  simulator) and written in both views (``simulation.write_simulated``: the same bytes
  as ``sg2vec-edge simulate --view VIEW`` of the same settings);
- ``train``: ``sg2vec-edge train`` of each model, view and seed;
- ``evaluate``: ``sg2vec-edge evaluate`` of each trained model's export on the held-out clips.

Every command it runs is the CLI's, and is written with its time into
``experiments/results/paper_scale.json`` beside the figures.
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
import statistics
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

from sg2vec_edge.datasets.simulation import VIEWS, SimClip, SimFrame, simulate, write_simulated
from sg2vec_edge.scenegraph.extraction import RoadObject
from sg2vec_edge.util.files import file_sha256
from sg2vec_edge.util.workers import Workers

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data" / "paper-scale"
# (name, clips, seed, horizon in seconds): training clips, and two held-out sets of other seeds.
DATASETS = (
    ("train", 1000, 0, 1.0),
    ("held-h1", 700, 1000, 1.0),
    ("held-h0", 600, 2000, 0.0),
    ("train-h0", 1000, 0, 0.0),  # the paper's setting: clips that end at the impact, to train on
)
RISKY_SHARE = 0.9


HELD_OUT = ("held-h1", "held-h0")
# A run "VIEW@h0" trains on the clips that end at the impact (train-h0) rather than 1 s before it.
AT_IMPACT = "@h0"
RUN_VIEWS = (*VIEWS, "forward" + AT_IMPACT)


def base_view(view: str) -> str:
    return view.removesuffix(AT_IMPACT)


def training_set(view: str) -> str:
    return "train-h0" if view.endswith(AT_IMPACT) else "train"


def dataset_folder(name: str, view: str) -> Path:
    return DATA / f"{name}-{view}"


def _frame(record: dict) -> SimFrame:
    return SimFrame(
        RoadObject(**record["ego"]),
        tuple(RoadObject(**o) for o in record["objects"]),
        tuple(tuple(line) for line in record["lane_lines"]),
        record["travelled"],
    )


def load_clips(path: Path) -> list[SimClip]:
    records = json.loads(gzip.decompress(path.read_bytes()))
    return [SimClip(**{**r, "frames": [_frame(f) for f in r["frames"]]}) for r in records]


def save_clips(path: Path, simulated: list[SimClip]) -> None:
    temporary = path.with_suffix(".partial")
    temporary.write_bytes(gzip.compress(json.dumps([asdict(c) for c in simulated]).encode()))
    temporary.replace(path)


def stage_simulate(workers: Workers) -> None:
    for name, clips, seed, horizon in DATASETS:
        folders = {view: dataset_folder(name, view) for view in VIEWS}
        if all(f.exists() for f in folders.values()):
            continue
        started = time.monotonic()
        episodes = DATA / f"{name}-clips.json.gz"
        if episodes.exists():
            simulated = load_clips(episodes)
        else:
            simulated = simulate(clips, seed, RISKY_SHARE, horizon, workers)
            save_clips(episodes, simulated)
        for view, folder in folders.items():
            if not folder.exists():
                write_simulated(folder, simulated, seed, RISKY_SHARE, horizon, view)
        print(f"{name}: {clips} clips of seed {seed} in {time.monotonic() - started:.0f} s", flush=True)


RUNS = ROOT / "runs" / "paper-scale"
CLI = [sys.executable, "-m", "sg2vec_edge"]
# Each model's training settings: the learning rate (sg2vec's at the pilot's 2e-4, DPM's the
# paper's), the public trainer's weight decay, a cap on epochs with early stopping, one thread
# (two runs share the two cores), a validation split of 20% (at least 15 collision clips).
TRAINING = {
    "sg2vec": ["--learning-rate", "2e-4", "--weight-decay", "5e-4", "--epochs", "60", "--patience", "15"],
    "dpm": ["--learning-rate", "1e-4", "--weight-decay", "5e-4", "--epochs", "12", "--patience", "4"],
}
COMMON = ["--folds", "0", "--validation-share", "0.2", "--threads", "1"]
BOOTSTRAP = 1000  # draws of the held-out clips for every interval


def run_folder(model: str, view: str, seed: int) -> Path:
    return RUNS / f"{model}-{view}-s{seed}"


def _cli(args: list[str], log: Path) -> float:
    """``sg2vec-edge ARGS`` with its output in ``log``; the seconds it took."""
    started = time.monotonic()
    with open(log, "a") as out:
        out.write("$ sg2vec-edge " + " ".join(args) + "\n")
        out.flush()
        if subprocess.run(CLI + args, stdout=out, stderr=subprocess.STDOUT).returncode:
            raise SystemExit(f"sg2vec-edge {args[0]} failed: see {log}")
    return time.monotonic() - started


def job_train(model: str, view: str, seed: int) -> None:
    out = run_folder(model, view, seed)
    if (out / f"{model}.pt").exists():
        return
    data = dataset_folder(training_set(view), base_view(view))
    args = ["train", "--model", model, "--data", str(data), "--seed", str(seed), *COMMON, *TRAINING[model]]
    _cli([*args, "--out", str(out)], RUNS / f"{out.name}.log")


def job_evaluate(model: str, view: str, seed: int, held: str, reference: bool = False) -> None:
    """Export a run's checkpoint and score it on a held-out set (without PyTorch's
    side unless ``reference``: the study needs the figures, and the bundled weights'
    evaluation checks the agreement)."""
    folder = run_folder(model, view, seed)
    result = folder / f"{held}.json"
    if result.exists():
        return
    log = RUNS / f"{folder.name}.log"
    export = folder / "export"
    if not (export / f"{model}.onnx").exists():
        _cli(["export", "--model", model, "--checkpoint", str(folder / f"{model}.pt"), "--out", str(export)], log)
    args = ["evaluate", str(export / f"{model}.onnx"), "--data", str(dataset_folder(held, base_view(view))), "--workers", "1"]
    _cli([*args, *([] if reference else ["--no-reference"]), "--out", str(result)], log)


RESULTS = ROOT / "experiments" / "results" / "paper_scale.json"
WEIGHTS = ROOT / "sg2vec_edge" / "data" / "weights"
LABELS = {"sg2vec": "sg2vec", "dpm": "DPM"}


def _validation_auc(metrics: dict) -> float:
    final = metrics["final"]
    return final["history"][final["best_epoch"] - 1]["roc_auc"]


def _scores(evaluation: dict) -> dict:
    """The held-out figures the study compares runs by."""
    metrics = evaluation["metrics"]
    by = {h["seconds_before_end"]: h["roc_auc"] for h in metrics["by_horizon"]}
    return {
        "frame_roc_auc": metrics["roc_auc"],
        "clip_roc_auc_last_frame": metrics["clip_level"]["roc_auc_last_frame"],
        "clip_roc_auc_1_s_before_end": by[1.0],
        "atp_ratio": metrics["time_of_prediction"]["atp_ratio"],
    }


def _dataset_stats(name: str, view: str) -> dict:
    index = json.loads((dataset_folder(name, view) / "dataset.json").read_text())
    clips = index["clips"]
    return {
        "clips": len(clips),
        "collision_clips": sum(c["label"] for c in clips),
        "seed": index["provenance"]["seed"],
        "horizon_s": index["provenance"]["horizon_s"],
        "index_sha256": file_sha256(dataset_folder(name, view) / "dataset.json"),
    }


def _graph_stats(name: str, view: str) -> dict:
    from sg2vec_edge.datasets.reading import read_dataset

    dataset = read_dataset(dataset_folder(name, view))
    nodes = [g.num_nodes for c in dataset.clips for g in c.graphs]
    related = [bool((g.edge_type != 0).any()) for c in dataset.clips for g in c.graphs]
    last = [bool((c.graphs[-1].edge_type != 0).any()) for c in dataset.clips if c.label == 1]
    return {
        "nodes_min": min(nodes),
        "nodes_max": max(nodes),
        "nodes_mean": sum(nodes) / len(nodes),
        "frames_with_an_ego_car_relation": sum(related) / len(related),
        "collision_clips_related_in_their_last_frame": sum(last) / len(last),
    }


def runs_done() -> list[dict]:
    """Every finished training run, with its held-out scores where they exist."""
    runs = []
    for metrics_file in sorted(RUNS.glob("*-s*/*-metrics.json")):
        folder = metrics_file.parent
        model, view, seed = folder.name.rsplit("-", 2)
        metrics = json.loads(metrics_file.read_text())
        final = metrics["final"]
        run = {
            "model": model,
            "view": view,
            "seed": int(seed[1:]),
            "command": metrics["command"],
            "trained_horizon_s": metrics["dataset"]["provenance"]["horizon_s"],
            "seconds": metrics["seconds"]["total"],
            "ran_on": metrics["ran_on"],
            "checkpoint_sha256": file_sha256(folder / f"{model}.pt"),
            "validation_clips": final["validation_clips"],
            "validation_collision_clips": final["validation_collision_clips"],
            "validation_roc_auc": _validation_auc(metrics),
            "best_epoch": final["best_epoch"],
            "epochs_run": final["epochs_run"],
            "validation_curve": [h["roc_auc"] for h in final["history"]],
            "held_out": {},
        }
        for held in HELD_OUT:
            if (folder / f"{held}.json").exists():
                run["held_out"][held] = _scores(json.loads((folder / f"{held}.json").read_text()))
        runs.append(run)
    return runs


def best_runs(runs: list[dict], view: str) -> dict:
    """Each model's run of ``view`` with the best validation AUC (never the held-out one)."""
    return {
        model: max(
            (r for r in runs if r["model"] == model and r["view"] == view), key=lambda r: r["validation_roc_auc"]
        )
        for model in TRAINING
    }


def stage_bundle(view: str) -> None:
    """The best seed of each model in ``view`` becomes the bundled weights (checkpoint
    and metrics file), then their held-out evaluations are made from the default
    export, at both horizons, with intervals and the paired difference."""
    chosen = best_runs(runs_done(), view)
    for model, run in chosen.items():
        folder = run_folder(model, view, run["seed"])
        for name in (f"{model}.pt", f"{model}-metrics.json"):
            shutil.copyfile(folder / name, WEIGHTS / name)
        for stale in WEIGHTS.glob(f"{model}-held-out*.json"):
            stale.unlink()
    log = RUNS / "bundled.log"
    export = RUNS / "bundled-export"
    shutil.rmtree(export, ignore_errors=True)
    _cli(["export", "--out", str(export)], log)
    for held, suffix in (("held-h1", ""), ("held-h0", "-h0")):
        data = str(dataset_folder(held, view))
        # DPM first: sg2vec's file scores DPM again beside it, for the paired differences.
        _cli(["evaluate", str(export / "dpm.onnx"), "--data", data, "--bootstrap", str(BOOTSTRAP), "--workers", "2",
              "--out", str(WEIGHTS / f"dpm-held-out{suffix}.json")], log)  # fmt: skip
        _cli(["evaluate", str(export / "sg2vec.onnx"), "--data", data, "--against", str(export / "dpm.onnx"),
              "--bootstrap", str(BOOTSTRAP), "--workers", "2",
              "--out", str(WEIGHTS / f"sg2vec-held-out{suffix}.json")], log)  # fmt: skip


def stage_summarize(view: str) -> None:
    """The study's results file: every run, the views compared, the seeds' spread, and
    the bundled weights with the facts of today's default export."""
    from sg2vec_edge.report.facts import default_export_facts

    runs = runs_done()
    bundled = best_runs(runs, view)
    results = {
        "command": " ".join(["python experiments/paper_scale.py", *sys.argv[1:]]),
        "date": time.strftime("%Y-%m-%d"),
        "facts": default_export_facts(),
        "training": {model: [*COMMON, *args] for model, args in TRAINING.items()},
        "datasets": {
            f"{name}-{v}": {**_dataset_stats(name, v), **_graph_stats(name, v)} for name, *_ in DATASETS for v in VIEWS
        },
        "view": view,
        "runs": runs,
        "bundled": {
            model: {"seed": run["seed"], "checkpoint_sha256": run["checkpoint_sha256"]}
            for model, run in bundled.items()
        },
    }
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    print(render(results))
    replace_section(ROOT / "docs" / "training.md", "study", render(results))
    replace_section(ROOT / "README.md", "held-out", render_held_out())
    replace_section(ROOT / "docs" / "training.md", "held-out", render_held_out())


def _f(value, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _mean_sd(values: list[float]) -> str:
    return f"{statistics.mean(values):.3f} +- {statistics.stdev(values):.3f}" if len(values) > 1 else _f(values[0])


def render(results: dict) -> str:
    """docs/training.md's section of the study, from its results file."""
    lines = ["| dataset | clips | collision | seed | horizon | nodes a frame | frames with an ego-car relation |"]
    lines.append("|---|---|---|---|---|---|---|")
    # In the study's own order, whatever order the results file keeps its keys in.
    for name in (f"{n}-{v}" for n, *_ in DATASETS for v in VIEWS):
        d = results["datasets"][name]
        lines.append(
            f"| {name} | {d['clips']} | {d['collision_clips']} | {d['seed']} | {d['horizon_s']:g} s | "
            f"{d['nodes_min']} to {d['nodes_max']} (mean {d['nodes_mean']:.1f}) | {d['frames_with_an_ego_car_relation']:.0%} |"
        )
    lines += [
        "",
        "Each run on held-h1 (frame AUC; clip AUC by the last frame and 1 s before the end; ATP ratio), "
        "with the validation AUC that chose its epoch (a view marked @h0 trained on train-h0, whose clips end at "
        "the impact, and is scored on held-h0 only):",
        "",
    ]
    lines.append(
        "| model | view | seed | validation AUC (epoch of epochs run) | frame AUC | clip AUC, last frame | clip AUC 1 s earlier | ATP ratio | training |"
    )
    lines.append("|---|---|---|---|---|---|---|---|---|")
    for r in sorted(results["runs"], key=lambda r: (r["model"] != "sg2vec", r["view"], r["seed"])):
        h = r["held_out"].get("held-h1") or {}
        lines.append(
            f"| {LABELS[r['model']]} | {r['view']} | {r['seed']} | {r['validation_roc_auc']:.3f} ({r['best_epoch']} of "
            f"{r['epochs_run']}) | {_f(h.get('frame_roc_auc'))} | {_f(h.get('clip_roc_auc_last_frame'))} | "
            f"{_f(h.get('clip_roc_auc_1_s_before_end'))} | {_f(h.get('atp_ratio'))} | {r['seconds']:,.0f} s |"
        )
    lines += ["", "Over seeds (mean +- standard deviation, held-h1):", ""]
    lines.append("| model | view | seeds | frame AUC | clip AUC 1 s earlier | ATP ratio |")
    lines.append("|---|---|---|---|---|---|")
    for model in TRAINING:
        for view in VIEWS:
            scored = [r["held_out"]["held-h1"] for r in results["runs"] if (r["model"], r["view"]) == (model, view)
                      and "held-h1" in r["held_out"]]  # fmt: skip
            if scored:
                lines.append(
                    f"| {LABELS[model]} | {view} | {len(scored)} | {_mean_sd([s['frame_roc_auc'] for s in scored])} | "
                    f"{_mean_sd([s['clip_roc_auc_1_s_before_end'] for s in scored])} | "
                    f"{_mean_sd([s['atp_ratio'] for s in scored])} |"
                )
    at_impact = [r for r in results["runs"] if "held-h0" in r["held_out"]]
    if at_impact:
        lines += ["", "Scored at the impact (held-h0), by the horizon each run was trained at:", ""]
        lines.append("| model | view | seed | trained at | frame AUC | clip AUC, last frame | ATP ratio |")
        lines.append("|---|---|---|---|---|---|---|")
        for r in sorted(at_impact, key=lambda r: (r["model"] != "sg2vec", -r["trained_horizon_s"], r["view"], r["seed"])):
            h = r["held_out"]["held-h0"]
            lines.append(
                f"| {LABELS[r['model']]} | {base_view(r['view'])} | {r['seed']} | {r['trained_horizon_s']:g} s | "
                f"{_f(h['frame_roc_auc'])} | {_f(h['clip_roc_auc_last_frame'])} | {_f(h['atp_ratio'])} |"
            )
    lines += [
        "",
        f"The bundled weights ({results['view']} view), each model's seed of the best validation AUC, and "
        "the validation AUC of each of its epochs (the epoch kept in bold):",
        "",
    ]
    for model in TRAINING:
        chosen = results["bundled"][model]
        run = next(
            r for r in results["runs"] if (r["model"], r["view"], r["seed"]) == (model, results["view"], chosen["seed"])
        )
        curve = [
            f"**{v:.3f}**" if i + 1 == run["best_epoch"] else f"{v:.3f}" for i, v in enumerate(run["validation_curve"])
        ]
        lines.append(f"- {LABELS[model]}, seed {chosen['seed']}: " + ", ".join(curve))
    return "\n".join(lines) + "\n"


def _with_interval(figure: dict | None) -> str:
    if not figure or figure["value"] is None:
        return "-"
    low, high = figure["interval"]
    return f"{figure['value']:.3f} [{low:.3f}, {high:.3f}]"


RUN_LABELS = (
    ("model", "sg2vec"),
    ("against", "DPM"),
    ("rule closest_proximity", "rule: closest proximity"),
    ("rule node_count", "rule: node count"),
)
HELD_OUT_COLUMNS = ("frame_roc_auc", "clip_roc_auc_last_frame", "clip_roc_auc_1_s_before_end", "atp_ratio")


def render_held_out(weights: Path = WEIGHTS) -> str:
    """The README's table of the bundled weights on the held-out clips, at both
    horizons, from their evaluation files: each figure with its 95% interval, the
    rules beside the models, and sg2vec minus DPM on the same clips (paired)."""
    lines = [
        "| Held out (model trained at horizon 1 s) | Scored by | frame AUC | clip AUC, last frame | "
        "clip AUC 1 s earlier | ATP ratio |",
        "|---|---|---|---|---|---|",
    ]
    for suffix in ("", "-h0"):
        sg2vec = json.loads((weights / f"sg2vec-held-out{suffix}.json").read_text())
        boot = sg2vec["bootstrap"]["intervals"]
        data = f"{sg2vec['clips']} clips of seed {sg2vec['seed']}, ending {sg2vec['horizon_s']:g} s before the impact"
        for run, label in RUN_LABELS:
            # A rule's scores only order the frames: it has no time of prediction ("-").
            cells = " | ".join(_with_interval(boot[run].get(c)) for c in HELD_OUT_COLUMNS)
            lines.append(f"| {data} | {label} | {cells} |")
        difference = sg2vec["bootstrap"]["differences"]["model - against"]
        cells = " | ".join(_with_interval(difference.get(c)) for c in HELD_OUT_COLUMNS)
        lines.append(f"| {data} | sg2vec minus DPM, paired | {cells} |")
    return "\n".join(lines) + "\n"


def markers(name: str) -> tuple[str, str]:
    return f"<!-- begin {name}: written by experiments/paper_scale.py --stage summarize -->", f"<!-- end {name} -->"


def replace_section(page: Path, name: str, markdown: str) -> None:
    """Put ``markdown`` between the page's markers of ``name`` (which must be there)."""
    begin, end = markers(name)
    text = page.read_text()
    before, rest = text.split(begin, 1)
    page.write_text(f"{before}{begin}\n{markdown}{end}{rest.split(end, 1)[1]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", choices=("simulate", "train", "evaluate", "bundle", "summarize"), required=True)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--model", choices=tuple(TRAINING))
    parser.add_argument("--view", choices=RUN_VIEWS)
    parser.add_argument("--seed", type=int)
    parser.add_argument("--held", choices=HELD_OUT)
    args = parser.parse_args()
    DATA.mkdir(parents=True, exist_ok=True)
    RUNS.mkdir(parents=True, exist_ok=True)
    if args.stage == "simulate":
        stage_simulate(Workers(args.workers))
    elif args.stage == "train":
        job_train(args.model, args.view, args.seed)
    elif args.stage == "evaluate":
        job_evaluate(args.model, args.view, args.seed, args.held)
    elif args.stage == "bundle":
        stage_bundle(args.view)
    else:
        stage_summarize(args.view)


if __name__ == "__main__":
    main()
