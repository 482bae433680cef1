"""Draws the README's figures from real runs on this machine: both models profiled
on the host target (the bundled weights, ONNX Runtime, one thread, the default
windows) without a meter, which this machine lacks, then ``sg2vec-edge plot`` of the
two profiles beside the paper's: latency, distribution, comparison.

The power trace comes from a second sg2vec run whose power is a stand-in
``tegrastats`` (``tests/standins/tegrastats``) printing real lines of a Jetson Xavier
NX burn-in log, its CPU-only load until the warm-up begins and its CPU and GPU load
after: it shows how a board's trace is drawn, not this machine's power, and it is kept
out of the comparison.
Writes ``docs/figures/*.png``, ``docs/figures/README.md`` (what ran, and the
table) and ``docs/figures/results.json`` (the figures the README quotes, with the
facts of the export they were measured with, which ``tests/test_docs.py`` holds to
today's default export).

    .venv/bin/python docs/figures/make.py
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from sg2vec_edge.report.facts import export_facts

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
LINES = REPO / "tests" / "data" / "tegrastats" / "XAVIER_NX.txt"
# Both of bjgeiser/tegra_burn's log (see the file's source lines): CPUs at 100% with
# the GPU idle (VDD_IN 5542 mW), then CPUs and GPU at 99-100% (13671 mW).
IDLE_LINE, RUN_LINE = 3, 9
CLI = [sys.executable, "-m", "sg2vec_edge"]


def board_line(index: int) -> str:
    return [t for t in LINES.read_text().splitlines() if t.strip() and not t.startswith("#")][index]


def run(args: list[str], env: dict | None = None, step: Path | None = None) -> str:
    """``sg2vec-edge ARGS``, its output echoed; ``step`` is created when the warm-up begins."""
    print("$ sg2vec-edge " + " ".join(args), flush=True)
    child = subprocess.Popen(
        CLI + args, stdout=subprocess.PIPE, text=True, env={**os.environ, **(env or {}), "PYTHONUNBUFFERED": "1"}
    )
    output = []
    for line in child.stdout:
        print(line, end="", flush=True)
        output.append(line)
        if step and "warm-up queries" in line:
            step.touch()
    if child.wait():
        sys.exit(f"sg2vec-edge {args[0]} failed with exit status {child.returncode}")
    return "".join(output)


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="sg2vec-edge-figures-") as scratch:
        scratch = Path(scratch)
        bin_dir = scratch / "bin"
        bin_dir.mkdir()
        _, body = (REPO / "tests" / "standins" / "tegrastats").read_text().split("\n", 1)
        (bin_dir / "tegrastats").write_text(f"#!{sys.executable}\n{body}")
        (bin_dir / "tegrastats").chmod(0o755)
        for name, index in (("idle.txt", IDLE_LINE), ("run.txt", RUN_LINE)):
            (scratch / name).write_text(board_line(index) + "\n")
        run(["export", "--out", str(scratch / "export")])
        step = scratch / "step"
        env = {
            "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
            "FAKE_TEGRASTATS_LINES": str(scratch / "idle.txt"),
            "FAKE_TEGRASTATS_RUN_LINES": str(scratch / "run.txt"),
            "FAKE_TEGRASTATS_STEP": str(step),
        }
        profile = ["profile", "--target", "host", "--artifacts", str(scratch / "export")]
        run([*profile, "--meter", "none", "--out", str(scratch / "profiles")])
        metered = ["--meter", "tegrastats", "--rail", "VDD_IN", "--tegrastats-interval", "100"]
        run([*profile, "--model", "sg2vec", *metered, "--out", str(scratch / "replayed")], env, step)
        sg2vec, dpm = (next((scratch / "profiles").glob(f"{m}-*.json")) for m in ("sg2vec", "dpm"))
        (replayed,) = (scratch / "replayed").glob("*.json")
        drawn = scratch / "figures"
        run(["plot", str(sg2vec), str(dpm), "--out", str(drawn)])
        run(["plot", str(replayed), "--figure", "power", "--out", str(drawn)])
        table = run(["table", str(sg2vec), str(dpm)])
        for source, name in (
            (f"{sg2vec.stem}-latency.png", "latency.png"),
            (f"{sg2vec.stem}+1-distribution.png", "distribution.png"),
            (f"{replayed.stem}-power.png", "power.png"),
            (f"{sg2vec.stem}+1-comparison.png", "comparison.png"),
        ):
            shutil.copyfile(drawn / source, HERE / name)
        measured = json.loads(sg2vec.read_text())
        profiles = {p["model"]: p for p in (measured, json.loads(dpm.read_text()))}
        manifest = json.loads((scratch / "export" / "manifest.json").read_text())
        results = {
            "command": "python docs/figures/make.py",
            "date": time.strftime("%Y-%m-%d"),
            "facts": export_facts(manifest),
            "cpu": measured["host"]["cpu"],
            "models": {
                model: {"size_kb": p["size_kb"], "ait_ms": p["ait_ms"]["mean"], "runtime": p["runtime"]}
                for model, p in profiles.items()
            },
        }
        (HERE / "results.json").write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
        timing = measured["timing"]
        idle_mw, run_mw = (board_line(i).split("VDD_IN ")[1].split("/")[0] for i in (IDLE_LINE, RUN_LINE))
        about = (
            f"Drawn by `docs/figures/make.py` on a {platform.machine()} machine ({measured['host']['cpu']}, "
            f"Python {platform.python_version()}): `sg2vec-edge export`, then `profile --target host --meter none` "
            f"of both models (the default windows: {timing['idle_s']:g} s idle, {timing['warmup_queries']} warm-up "
            f"queries, then at least {timing['min_queries']} queries and {timing['duration_s']:g} s), then `plot` "
            "of the two profiles: the latency of sg2vec's queries, the distribution of both, and the comparison "
            "beside the paper's rows.\n\n"
            "The power trace is of a second sg2vec run, `--meter tegrastats --rail VDD_IN`: this machine has no "
            "meter, so a stand-in `tegrastats` (`tests/standins/tegrastats`) printed real lines of a Jetson Xavier "
            "NX burn-in log (`tests/data/tegrastats/XAVIER_NX.txt`, from bjgeiser/tegra_burn) every 100 ms: "
            f"VDD_IN {idle_mw} (CPUs at 100%, GPU idle) until the warm-up began, {run_mw} (CPUs and GPU at "
            "99-100%) after. The idle window is thus a loaded board's, not an idle one's; the trace shows how a "
            "board's trace is drawn, not this machine's power. Its energy per frame is that replayed power times "
            "this machine's AIT, and it is in neither the comparison nor the table."
        )
        paragraphs = [textwrap.fill(p, 88, break_on_hyphens=False) for p in about.split("\n\n")]
        table = table.split("\n\n", 1)[0]
        (HERE / "README.md").write_text(
            "# The README's figures\n\n"
            + "\n\n".join(paragraphs)
            + "\n\nThe table of the comparison's two profiles, beside the paper's rows:\n\n"
            + table
            + "\n"
        )
        print(f"figures -> {HERE}")


if __name__ == "__main__":
    main()
