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
from sg2vec_edge.profiling.store import Profile, load_profile
from sg2vec_edge.report.facts import default_export_facts, export_facts, stale
from sg2vec_edge.report.table import render
from sg2vec_edge.targets import known_targets, load_target
from sg2vec_edge.util.files import file_sha256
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
    measured = Profile(measured)
    printed = render(references + [measured]).splitlines()
    readme = (REPO / "README.md").read_text()
    for line in printed[:4]:  # the header, its rule and the paper's two rows
        assert line in readme, line


def study():
    """experiments/paper_scale.py, the study behind the bundled weights, as a module."""
    sys.path.insert(0, str(REPO / "experiments"))
    import paper_scale

    return paper_scale


def study_section(page: Path, name: str) -> str:
    begin, end = study().markers(name)
    return page.read_text().split(begin + "\n", 1)[1].split(end, 1)[0]


def test_the_held_out_tables_are_the_bundled_evaluations():
    want = study().render_held_out()
    for page in (REPO / "README.md", REPO / "docs" / "training.md"):
        assert study_section(page, "held-out") == want, page.name


def test_the_held_out_evaluations_are_of_the_bundled_weights_at_both_horizons():
    weights = bundled("weights")
    sha = {m: file_sha256(Path(str(weights / f"{m}.pt"))) for m in ("sg2vec", "dpm")}
    for suffix, horizon in (("", 1.0), ("-h0", 0.0)):
        for model in ("sg2vec", "dpm"):
            held = json.loads((weights / f"{model}-held-out{suffix}.json").read_text())
            assert held["weights_sha256"] == sha[model] and held["horizon_s"] == horizon, (model, suffix)
            assert held["trained_horizon_s"] == 1.0 and held["bootstrap"]["draws"] >= 1000
        assert held["clips"] >= 600 and held["metrics"]["time_of_prediction"]["collision_clips"] >= 50
        sg2vec = json.loads((weights / f"sg2vec-held-out{suffix}.json").read_text())
        assert sg2vec["against"]["weights_sha256"] == sha["dpm"]


def test_the_study_section_is_its_results_file_of_the_bundled_weights():
    paper_scale = study()
    results = json.loads(paper_scale.RESULTS.read_text())
    assert study_section(REPO / "docs" / "training.md", "study") == paper_scale.render(results)
    weights = bundled("weights")
    for model, chosen in results["bundled"].items():
        assert chosen["checkpoint_sha256"] == file_sha256(Path(str(weights / f"{model}.pt"))), model
    differ = stale(results["facts"], default_export_facts())
    assert not differ, f"the study's results record another {', '.join(differ)}: run experiments/paper_scale.py"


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


# Each results file a figure of the README or docs/ comes from, and the command that measures it again.
MEASURED = {
    "benchmarks/results/performance.json": "python benchmarks/performance.py --docs docs/benchmarks.md",
    "benchmarks/results/cpp_vs_python.json": "python benchmarks/cpp_vs_python.py --docs docs/benchmarks.md",
    "benchmarks/results/workers.json": "python benchmarks/workers.py --clips 16 --rounds 2 --docs docs/benchmarks.md",
    "docs/figures/results.json": "python docs/figures/make.py",
}


@pytest.mark.parametrize("results", sorted(MEASURED))
def test_every_quoted_figure_was_measured_with_todays_default_export(results):
    recorded = json.loads((REPO / results).read_text()).get("facts")
    differ = stale(recorded, default_export_facts())
    assert not differ, (
        f"{results} was measured with another {', '.join(differ)} than today's default export records: "
        f"measure it again with {MEASURED[results]}"
    )


def test_the_facts_a_figure_is_held_to_are_what_the_default_export_records(default_export):
    manifest = json.loads((default_export[0] / "manifest.json").read_text())
    assert export_facts(manifest) == default_export_facts()


def test_a_figure_of_another_n_max_or_other_weights_is_stale():
    today = default_export_facts()
    assert stale({**today, "commit": "another"}, today) == []  # the commit is provenance, not a measured fact
    assert stale({**today, "n_max": 16}, today) == ["n_max"]
    assert stale({**today, "weights_sha256": {"dpm": "0" * 64}}, today) == ["weights_sha256"]
    assert stale(None, today) == ["(no facts recorded)"]


def test_the_main_jobs_output_in_the_readme_is_what_export_prints_and_the_figures_measured(default_export):
    readme = (REPO / "README.md").read_text()
    printed = default_export[1].stdout.splitlines()
    sg2vec_line = next(line for line in printed if line.startswith("sg2vec: bundled weights"))
    assert sg2vec_line in readme
    figures = json.loads((REPO / "docs" / "figures" / "results.json").read_text())["models"]
    for model, label in (("sg2vec", "sg2vec"), ("dpm", "DPM")):
        row = f"| {label} | measured: YOUR CPU, ONNX Runtime from Python, 1 thread(s) | - | - | ... | "
        assert f"{row}{figures[model]['size_kb']:,.0f} | - | - |" in readme, model


def test_each_room_names_every_module_it_holds():
    """A room's ``__init__`` is its map: every module and room inside it is named there,
    as ``name`` (docs/architecture.md draws the house; this, each room)."""
    package = REPO / "sg2vec_edge"
    unnamed = []
    for init in sorted(package.rglob("__init__.py")):
        room = init.parent
        if room == package:
            continue  # the house: docs/architecture.md, checked above
        text = ast.get_docstring(ast.parse(init.read_text())) or ""
        held = [p.stem for p in room.glob("*.py") if p.name != "__init__.py"]
        held += [p.name for p in room.iterdir() if (p / "__init__.py").is_file()]
        unnamed += [f"{room.relative_to(package)}/{name}" for name in held if f"``{name}``" not in text]
    assert not unnamed
