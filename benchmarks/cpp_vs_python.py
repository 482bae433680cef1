"""The C++ harness against the Python loop, for the same artifact and runtime, in one run.

    python benchmarks/cpp_vs_python.py [--duration S] [--rounds N] [--json FILE] [--docs PAGE] [--render JSON]

For each model and each runtime pair (ONNX Runtime from Python vs the C++ harness
on ONNX Runtime's C++ API; TorchScript from Python vs the harness on LibTorch), the
mean AIT of each, measured by the profiler itself, alternating Python and C++ for
``--rounds`` rounds so that the machine's drift falls on both alike; then their
ratio and what the Python loop adds per query (Python mean minus C++ mean). Prints
a table and writes the figures as JSON (``--json``). A benchmark, not a test:
nothing is asserted. The harness is built on first use, as ``profile`` builds it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from docs_page import run
from performance import ait

from sg2vec_edge.exporters.pipeline import ExportRequest, run_export
from sg2vec_edge.models import registry
from sg2vec_edge.models.weights import bundled_weights
from sg2vec_edge.profiling.host import host_metadata
from sg2vec_edge.profiling.timing import TimingSettings
from sg2vec_edge.report.facts import export_facts
from sg2vec_edge.scenegraph.padding import DEFAULT_MAX_NODES
from sg2vec_edge.targets import load_target

PAIRS = (("onnxruntime", "cpp-onnxruntime"), ("torchscript", "cpp-libtorch"))
TITLE = "The C++ harness against the Python loop"  # of its section of docs/benchmarks.md


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0, help="run window per measurement, s")
    parser.add_argument("--rounds", type=int, default=3, help="Python/C++ alternations per pair")
    run(parser, "cpp_vs_python.py", TITLE, measure, render)


def measure(args) -> dict:
    timing = TimingSettings(duration_s=args.duration, idle_s=0.01, warmup_queries=100, min_queries=500)
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        weights = tuple(bundled_weights(m) for m in registry.NAMES)
        manifest = run_export(ExportRequest(weights, load_target("host"), folder, DEFAULT_MAX_NODES))
        for model in registry.NAMES:
            for python, cpp in PAIRS:
                means = {python: [], cpp: []}
                for _ in range(args.rounds):
                    for runtime in (python, cpp):
                        means[runtime].append(ait(folder, model, runtime, timing))
                py, cc = (statistics.median(means[r]) for r in (python, cpp))
                rows.append(
                    {
                        "model": model,
                        "python_runtime": python,
                        "cpp_runtime": cpp,
                        "python_ait_ms": py,
                        "cpp_ait_ms": cc,
                        "python_over_cpp": py / cc,
                        "python_adds_us_per_query": 1000 * (py - cc),
                        "rounds_ms": means,
                    }
                )
    return {
        "n_max": DEFAULT_MAX_NODES,
        # What the figures were measured with, held to today's default export by tests/test_docs.py.
        "facts": export_facts(manifest),
        "command": " ".join(["python benchmarks/cpp_vs_python.py", *sys.argv[1:]]),
        "date": time.strftime("%Y-%m-%d"),
        "host": host_metadata(),
        "rounds": args.rounds,
        "timing": timing.as_dict(),
        "rows": rows,
    }


def render(results: dict) -> str:
    """The figures of a run as Markdown."""
    lines = [
        # Runs before N_max was recorded were made at the then default, 16.
        f"1 intra-op thread, sg2vec at the default N_max {results.get('n_max', 16)}, untrained weights (the work is the "
        f"same for any values); median of {results['rounds']} alternating rounds of "
        f"{results['timing']['duration_s']:g} s each.",
        "",
        "| model | runtime | Python AIT (ms) | C++ AIT (ms) | Python / C++ | Python adds per query (us) |",
        "|---|---|---|---|---|---|",
    ]
    for r in results["rows"]:
        lines.append(
            f"| {r['model']} | {r['python_runtime']} vs {r['cpp_runtime']} | {r['python_ait_ms']:.4f} | "
            f"{r['cpp_ait_ms']:.4f} | {r['python_over_cpp']:.2f} | {r['python_adds_us_per_query']:.1f} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
