"""The README and docs/ say only what is so: every command they show is one the real
command line takes (its cheap ones are run), their Python example runs, and the figures
and facts they quote equal their sources (the metrics files, the target files, the
reference profiles, the package's modules)."""

from __future__ import annotations

import ast
import glob
import json
import re
import shlex
import shutil
import sys
from pathlib import Path

import pytest
from conftest import REPO, run_cli

from sg2vec_edge.cli import build_parser
from sg2vec_edge.data import bundled
from sg2vec_edge.models import registry
from sg2vec_edge.profiling.store import load_profile
from sg2vec_edge.report.table import render
from sg2vec_edge.targets import known_targets, load_target
from sg2vec_edge.util.tomlfile import read_toml

PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
# What runs in a test's few seconds: reading profiles, checking files, a short profile.
CHEAP = ("table", "check", "profile")


def fenced(path: Path, language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", path.read_text(), re.S | re.M)


def commands(path: Path) -> list[list[str]]:
    """The commands of a page's ``sh`` blocks, each as argv: continuation lines joined,
    comments dropped, ``&&`` chains split."""
    found = []
    for block in fenced(path, "sh"):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            while words:
                cut = words.index("&&") if "&&" in words else len(words)
                found.append(words[:cut])
                words = words[cut + 1 :]
    return [c for c in found if c]


def sg2vec_edge(argv: list[str]) -> list[str] | None:
    """The arguments of an ``sg2vec-edge`` command (however it is reached), else None."""
    return argv[1:] if argv[0].endswith("sg2vec-edge") else None


DOCUMENTED = [(path.name, argv) for path in PAGES for argv in commands(path) if sg2vec_edge(argv)]


def test_the_pages_show_commands():
    assert len(DOCUMENTED) >= 15
    assert {argv[1] for _, argv in DOCUMENTED} >= {"export", "check", "profile", "table", "simulate", "train"}


@pytest.mark.parametrize("page,argv", DOCUMENTED, ids=[f"{p}: {' '.join(a[1:4])}" for p, a in DOCUMENTED])
def test_every_documented_command_is_one_the_command_line_takes(page, argv):
    build_parser().parse_args(sg2vec_edge(argv))  # a flag or value it refuses exits here


def _cheap(argv: list[str]) -> bool:
    args = sg2vec_edge(argv)
    if args[0] != "profile":
        return args[0] in CHEAP
    try:
        parsed = build_parser().parse_args(args)
    except SystemExit:  # a command the parser refuses: the test above fails on it, by name
        return False
    return parsed.duration <= 2 and parsed.idle <= 2


RUN = [(page, argv) for page, argv in DOCUMENTED if _cheap(argv)]


@pytest.mark.parametrize("page,argv", RUN, ids=[f"{p}: {' '.join(a[1:4])}" for p, a in RUN])
def test_the_cheap_documented_commands_run(default_export, tmp_path, page, argv):
    """In a folder that holds what the pages assume: an export in each export folder
    they name (export/, export-orin/, ...: the default export, which check holds to
    each target's rules) and the paper's reference profiles in profiles/reference/."""
    for folder in {"export"} | {w.split("/")[0] for w in argv if w.startswith("export")}:
        shutil.copytree(default_export[0], tmp_path / folder)
    shutil.copytree(Path(str(bundled("reference_profiles"))), tmp_path / "profiles" / "reference")
    args = []
    for word in sg2vec_edge(argv):
        args += sorted(glob.glob(word, root_dir=tmp_path)) or [word] if "*" in word else [word]
    result = run_cli(*args, "--meter", "none", cwd=tmp_path) if args[0] == "profile" else run_cli(*args, cwd=tmp_path)
    assert result.returncode in ((0, 1) if args[0] == "check" else (0,)), result.stderr


def test_the_install_commands_name_what_the_repository_has():
    extras = read_toml(REPO / "pyproject.toml")["project"]["optional-dependencies"]
    for path in PAGES:
        for argv in commands(path):
            if "pip" in argv and "install" in argv:
                if "-c" in argv:
                    assert (REPO / argv[argv.index("-c") + 1]).is_file(), (path.name, argv)
                for word in argv:
                    named = re.fullmatch(r"(?:\.|-e \.)?\[([\w,]+)\]", word.removeprefix("-e").strip())
                    if word.startswith((".[", "'.[")) or named:
                        assert set(re.findall(r"\w+", word.split("[", 1)[1])) <= set(extras), (path.name, word)
            if argv[0] in ("python", "python3") and len(argv) > 1 and argv[1].startswith("benchmarks/"):
                script = (REPO / argv[1]).read_text()
                for flag in (w for w in argv[2:] if w.startswith("--")):
                    assert f'"{flag}"' in script, (path.name, flag)


def test_the_python_example_runs(default_export, tmp_path, monkeypatch):
    (example,) = fenced(REPO / "README.md", "python")
    shutil.copytree(default_export[0], tmp_path / "export")
    monkeypatch.chdir(tmp_path)
    scope = {}
    exec(compile(example, "README.md", "exec"), scope)
    assert scope["log_probs"].shape == (2,) and scope["clip_log_probs"].shape == (5, 2)


def test_the_readme_shows_the_tables_paper_rows_as_the_table_prints_them(tmp_path):
    references = [load_profile(Path(str(p))) for p in sorted(bundled("reference_profiles").iterdir(), key=str)]
    measured = {**references[0], "reference": None, "target": "host", "host": {"cpu": "YOUR CPU"}}
    measured.pop("reference")
    printed = render(references + [measured]).splitlines()
    readme = (REPO / "README.md").read_text()
    for line in printed[:4]:  # the header, its rule and the paper's two rows
        assert line in readme, line


def _auc(value) -> str:
    return "-" if value is None else f"{value:.3f}"


def anticipation_row(data: str, scored_by: str, scores: dict, warning: bool = True) -> str:
    """A row of the anticipation tables: a model's metrics (``clip_metrics``) or a
    rule's (``baselines``), as README.md and docs/training.md print it."""
    if "clip_level" in scores:  # a model's
        frame, level = scores["roc_auc"], scores["clip_level"]
        last, highest = level["roc_auc_last_frame"], level["roc_auc_max"]
        atp = scores["time_of_prediction"]["frames_before_impact"]
        warned = "-" if atp is None or not warning else f"{atp:.1f}"
    else:
        frame, last, highest = scores["frame_roc_auc"], scores["clip_roc_auc_last_frame"], scores["clip_roc_auc_max"]
        warned = "-"
    earlier = " / ".join(_auc(h["roc_auc"]) for h in scores["by_horizon"][1:])
    return f"| {data} | {scored_by} | {_auc(frame)} | {_auc(last)} | {_auc(highest)} | {earlier} | {warned} |"


def rise_rows(label: str, metrics: dict, horizon: int, steps=(0, 8, 15, 22, 30)) -> list[str]:
    """Mean p(collision) of collision clips ``horizon + k`` frames before their impact,
    and of safe clips ``k`` frames before their end, for k in ``steps``."""
    rise = metrics["rise"]
    collision = [rise["collision_by_frames_before_impact"][horizon + k] for k in steps]
    safe = [rise["safe_by_frames_before_end"][k] for k in steps]
    return [
        f"| {label}, collision clips | " + " | ".join(_auc(v) for v in collision) + " |",
        f"| {label}, safe clips | " + " | ".join(_auc(v) for v in safe) + " |",
    ]


def held_out_rows() -> list[str]:
    """The rows of the held-out and cross-validated tables, from the bundled files."""
    rows = []
    for model, label in (("sg2vec", "sg2vec"), ("dpm", "DPM")):
        held = json.loads((bundled("weights") / f"{model}-held-out.json").read_text())
        metrics = json.loads((bundled("weights") / f"{model}-metrics.json").read_text())
        data = f"held out: {held['clips']} clips, seed {held['seed']}"
        rows.append(anticipation_row(data, label, held["metrics"]))
        rows.extend(rise_rows(label, held["metrics"], held["horizon_frames"]))
        # The training runs counted the horizon as warning for a clip never alarmed (since fixed): not shown.
        cv = f"{metrics['settings']['folds']}-fold, {metrics['dataset']['clips']} clips"
        rows.append(anticipation_row(cv, label, metrics["pooled"], warning=False))
        for rule, scores in (held["baselines"] or {}).items():
            rows.append(anticipation_row(data, f"rule: {rule}", scores))
        for rule, scores in (metrics["baselines"] or {}).items():
            rows.append(anticipation_row(cv, f"rule: {rule}", scores))
    return rows


def training_lines() -> list[str]:
    """docs/training.md's fold-to-fold spread and validation curves, from the metrics files."""
    lines = []
    for model in ("sg2vec", "dpm"):
        metrics = json.loads((bundled("weights") / f"{model}-metrics.json").read_text())
        spread = metrics["fold_mean"]["roc_auc"]
        lines.append(f"{spread['mean']:.3f} +- {spread['std']:.3f}")
        final = metrics["final"]
        epochs = [
            f"**{h['roc_auc']:.3f}**" if h["epoch"] == final["best_epoch"] else f"{h['roc_auc']:.3f}"
            for h in final["history"]
        ]
        lines.append(f"- {registry.get(model).label}: " + ", ".join(epochs))
    return lines


def test_the_anticipation_figures_are_the_bundled_files():
    pages = (REPO / "README.md").read_text() + (REPO / "docs" / "training.md").read_text()
    for row in held_out_rows() + training_lines():
        assert row in pages, row


def test_the_training_figures_are_the_metrics_files():
    page = (REPO / "docs" / "training.md").read_text()
    for model, label in (("sg2vec", "sg2vec (full history)"), ("dpm", "DPM")):
        metrics = json.loads((bundled("weights") / f"{model}-metrics.json").read_text())
        pooled, atp = metrics["pooled"], metrics["pooled"]["time_of_prediction"]
        row = (
            f"| simulated highway-env, {metrics['dataset']['clips']} clips (this project) | {label} | "
            f"{pooled['accuracy']:.4f} | {pooled['roc_auc']:.4f} | {pooled['mcc']:.4f} | "
            f"{atp['atp_frames']:.2f} of {atp['mean_clip_frames']:.1f} ({atp['atp_ratio']:.4f}) |"
        )
        assert row in page, row
        assert f"{pooled['clip_level']['roc_auc_last_frame']:.4f}" in page
        assert f"{metrics['seconds']['total']:,.0f} s" in page
    provenance = json.loads((bundled("weights") / "sg2vec-metrics.json").read_text())["dataset"]["provenance"]
    assert f"`simulate` {provenance['seconds']:.0f} s for the {len(provenance['episode_seeds'])} clips" in page


def test_the_targets_table_is_the_target_files():
    section = (REPO / "docs" / "export.md").read_text().split("\n## Targets\n")[1].split("\n## ")[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    named = {}
    for row in rows:
        for name in re.findall(r"`([\w-]+)`", row.split("|")[1]):
            named[name] = row.split("|")[2]
    assert sorted(named) == known_targets()
    for name, flavour in named.items():
        target = load_target(name)
        assert f"{target.onnx.exporter} exporter" in flavour, name
        assert f"opset {target.onnx.exporter_opset}" in flavour, name


def test_the_architecture_names_every_module():
    """Every module with code in it (a package face that holds only its docstring
    describes itself)."""
    page = (REPO / "docs" / "architecture.md").read_text()
    package = REPO / "sg2vec_edge"
    for path in sorted(package.rglob("*.py")):
        body = ast.parse(path.read_text()).body
        if path.name == "__init__.py" and all(isinstance(n, ast.Expr) for n in body):
            continue
        name = str(path.relative_to(package))
        assert f"`{name}`" in page, name


def test_the_benchmarks_page_is_what_the_benchmarks_rendered():
    """Each section of docs/benchmarks.md, rendered again from the figures its benchmark
    kept (benchmarks/results/): the page holds no figure of anyone's hand."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    import cpp_vs_python
    import performance
    import workers
    from docs_page import RESULTS, markers, section

    page = (REPO / "docs" / "benchmarks.md").read_text()
    for module in (performance, cpp_vs_python, workers):
        name = Path(module.__file__).name
        results = json.loads((RESULTS / f"{Path(name).stem}.json").read_text())
        begin, end = markers(name)
        assert (
            page.split(begin, 1)[1].split(end, 1)[0].strip()
            == section(module.TITLE, results, module.render(results)).strip()
        )
