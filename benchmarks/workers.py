"""simulate on 1 and 2 local worker processes, and on a Dask cluster, in one run.

    python benchmarks/workers.py [--clips N] [--rounds N] [--json FILE] [--docs PAGE] [--render JSON]

The same ``--clips`` clips of one seed, simulated in turn with 1 worker (this process)
and 2 local worker processes, round after round (each gets the median of its
rounds, so that a slow spell of a shared machine falls on both alike); then with a
Dask cluster of 2 worker processes of one thread each, its scheduler and workers on
loopback (``distributed.LocalCluster``), started and warmed by one clip before the
clock starts, as a deployed cluster would be, against 2 local workers in the same
rounds. Each time is the whole ``simulate_dataset``, writing the folder included (and,
for local workers, starting them: a run pays that). Prints the speed-up of 2 workers
over 1, what the cluster path costs per clip beyond local processes, and whether every
run wrote the same bytes. A benchmark, not a test: nothing is asserted. Needs the
``[train]`` and ``[cluster]`` extras.
"""

from __future__ import annotations

import argparse
import hashlib
import statistics
import sys
import tempfile
import time
from pathlib import Path

from docs_page import run

from sg2vec_edge.cli.arguments import usable_cpus
from sg2vec_edge.datasets.simulation import simulate_dataset
from sg2vec_edge.profiling.host import host_metadata
from sg2vec_edge.report.facts import default_export_facts
from sg2vec_edge.util.workers import Workers

TITLE = "simulate on worker processes and on a Dask cluster"  # of its section of docs/benchmarks.md
SEED = 5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=16, help="clips per run")
    parser.add_argument("--rounds", type=int, default=2, help="alternations of the candidates")
    run(parser, "workers.py", TITLE, measure, render)


def _digest(folder: Path) -> str:
    """One sha256 over every file of a dataset folder, by path."""
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        digest.update(str(path.relative_to(folder)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def _timed(scratch: Path, name: str, clips: int, workers: Workers) -> tuple[float, str]:
    out = scratch / name
    started = time.perf_counter()
    simulate_dataset(out, clips, SEED, workers=workers)
    seconds = time.perf_counter() - started
    return seconds, _digest(out)


def measure(args) -> dict:
    from distributed import LocalCluster

    candidates = {"1 worker": Workers(1), "2 local workers": Workers(2)}
    seconds: dict[str, list[float]] = {}
    digests = set()
    with (
        tempfile.TemporaryDirectory() as scratch,
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        ) as cluster,
    ):
        folder = Path(scratch)
        candidates["Dask cluster, 2 workers"] = Workers(cluster=cluster.scheduler_address)
        simulate_dataset(folder / "warm-up", 2, SEED, workers=candidates["Dask cluster, 2 workers"])
        for round_ in range(args.rounds):
            for name, workers in candidates.items():
                taken, digest = _timed(folder, f"{name}-{round_}", args.clips, workers)
                seconds.setdefault(name, []).append(taken)
                digests.add(digest)
    median = {name: statistics.median(times) for name, times in seconds.items()}
    return {
        "command": " ".join(["python benchmarks/workers.py", *sys.argv[1:]]),
        "date": time.strftime("%Y-%m-%d"),
        "host": host_metadata(),
        # The code the figures were measured with, held to today's default export by tests/test_docs.py.
        "facts": default_export_facts(),
        "cores_available": len(usable_cpus()),
        "clips": args.clips,
        "seed": SEED,
        "rounds": args.rounds,
        "seconds": seconds,
        "median_s": median,
        "speed_up_2_over_1": median["1 worker"] / median["2 local workers"],
        "cluster_adds_ms_per_clip": 1000 * (median["Dask cluster, 2 workers"] - median["2 local workers"]) / args.clips,
        "same_bytes": len(digests) == 1,
    }


def render(results: dict) -> str:
    """The figures of a run as Markdown."""
    lines = [
        f"{results['clips']} clips of seed {results['seed']} per run, {results['cores_available']} cores available "
        f"to the process; median of {results['rounds']} alternating rounds.",
        "",
        "| run | seconds (median) | clips per second | rounds (s) |",
        "|---|---|---|---|",
    ]
    for name, median in results["median_s"].items():
        rounds = ", ".join(f"{s:.1f}" for s in results["seconds"][name])
        lines.append(f"| {name} | {median:.1f} | {results['clips'] / median:.2f} | {rounds} |")
    lines += [
        "",
        f"2 local workers over 1: **{results['speed_up_2_over_1']:.2f}x**. The Dask cluster's path (tasks and results "
        f"through its scheduler) against 2 local workers: {results['cluster_adds_ms_per_clip']:+.0f} ms per clip. "
        f"Every run wrote the same bytes: {'yes' if results['same_bytes'] else 'NO'}.",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
