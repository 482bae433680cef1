"""The benchmarks page, ``docs/benchmarks.md``: each benchmark writes its own section of
it, between markers, from the figures of one of its runs (``--docs``), and keeps those
figures beside it in ``benchmarks/results/NAME.json``, from which a test renders the
section again: no figure on the page is copied by hand."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
HEADER = """# Benchmarks

Speed goals live here, not in the tests: each script measures its candidates side by
side in one run and prints ratios, so that the machine's speed cancels out; each wrote
its section below from the figures of its latest run (`--docs`, which keeps them in
`benchmarks/results/`; `--render FILE` writes a section again from a run's JSON without
measuring). The figures depend on the CPU: compare ratios, not milliseconds, across
machines.
"""


def facts_line(facts: dict) -> str:
    """What a run measured with (``sg2vec_edge.report.facts``), as a sentence."""
    weights = ", ".join(f"{model} {sha[:12]}" for model, sha in facts["weights_sha256"].items())
    return (
        f"Measured with the export's N_max {facts['n_max']}, F {facts['F']}, R {facts['R']}, the weights of sha256 "
        f"{weights}..., at commit {(facts['commit'] or 'unknown')[:12]}."
    )


def run_heading(results: dict) -> str:
    """Where and how a run was made: its command, date, CPU, versions and facts."""
    host, versions = results["host"], results["host"].get("versions") or {}
    libraries = ", ".join(f"{k} {v}" for k, v in sorted(versions.items()) if v and k != "sg2vec_edge")
    return (
        f"`{results['command']}`, {results['date']}, on {host['cpu']} ({host['cpu_count']} cores, "
        f"{host['machine']}); sg2vec-edge {versions.get('sg2vec_edge')}, {libraries}. {facts_line(results['facts'])}"
        "\n\n"
    )


def markers(name: str) -> tuple[str, str]:
    return f"<!-- begin {name}: written by benchmarks/{name} --docs -->", f"<!-- end {name} -->"


def section(title: str, results: dict, markdown: str) -> str:
    """A benchmark's section of the page, between (not including) its markers."""
    return f"## {title}\n\n{run_heading(results)}{markdown.rstrip()}\n"


def write_section(page: Path, name: str, title: str, results: dict, markdown: str) -> None:
    """Put the run's ``markdown`` under ``title`` as the section of benchmark ``name``,
    replacing the one it wrote before and keeping the rest of the page; keep the run's
    figures in ``benchmarks/results``."""
    begin, end = markers(name)
    text = page.read_text() if page.exists() else HEADER
    block = f"{begin}\n{section(title, results, markdown)}{end}"
    if begin in text:
        before, rest = text.split(begin, 1)
        text = before + block + rest.split(end, 1)[1]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{Path(name).stem}.json").write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    page.write_text(text)


def run(parser: argparse.ArgumentParser, name: str, title: str, measure, render) -> None:
    """A benchmark's command line: ``parser`` (its own options) with ``--json``,
    ``--docs`` and ``--render`` added; measure (or read an earlier run), print the
    figures, and write them where asked, ``--docs`` as section ``title`` of ``name``."""
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--docs", type=Path, help="also write the figures into this page (docs/benchmarks.md)")
    parser.add_argument("--render", type=Path, metavar="JSON", help="no measuring: the figures of this earlier run")
    args = parser.parse_args()
    results = json.loads(args.render.read_text()) if args.render else measure(args)
    if args.json and not args.render:
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    print(render(results))
    if args.docs:
        write_section(args.docs, name, title, results, render(results))
        print(f"wrote {args.docs}")
