"""Side-by-side AIT ratios on this machine, measured in one run.

    python benchmarks/ait_ratios.py [--duration S]

Prints, for the host target: DPM / sg2vec (the paper's "x faster"), sg2vec at
N_max = 16 and 64 against the default 32 (the cost of the dense padding), and
TorchScript and eager PyTorch against ONNX Runtime. Each figure is the ratio of
mean AITs measured back to back here, so the machine's speed cancels out; it is a
benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from sg2vec_edge.checkpoints import default_weights
from sg2vec_edge.exporters.pipeline import ExportRequest, run_export
from sg2vec_edge.meters.base import NullMeter
from sg2vec_edge.models import Sg2vecConfig
from sg2vec_edge.profiling.session import TimingSettings, prepare_runtime, profile_model
from sg2vec_edge.targets import load_target


def ait(folder: Path, model: str, runtime: str, timing: TimingSettings) -> float:
    """Mean AIT of ``model`` in ``runtime``, measured by the profiler itself (no meter)."""
    setup = prepare_runtime(runtime, (), None, False, print)
    profile = profile_model(
        model, setup, folder, load_target("host"), NullMeter(), "benchmark", timing, lambda message: None
    )
    return profile["ait_ms"]["mean"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0, help="run window per measurement, s")
    args = parser.parse_args()
    timing = TimingSettings(duration_s=args.duration, idle_s=0.01, warmup_queries=50, min_queries=200)
    target = load_target("host")
    with tempfile.TemporaryDirectory() as scratch:
        folders = {}
        for n_max in (16, 32, 64):
            folders[n_max] = Path(scratch) / f"n{n_max}"
            models = ("sg2vec", "dpm") if n_max == 32 else ("sg2vec",)
            weights = tuple(default_weights(m, Sg2vecConfig()) for m in models)
            run_export(ExportRequest(weights, target, folders[n_max], n_max))
        base = folders[32]
        sg2vec = ait(base, "sg2vec", "onnxruntime", timing)
        dpm = ait(base, "dpm", "onnxruntime", timing)
        print(f"sg2vec {sg2vec:.4f} ms, DPM {dpm:.4f} ms (ONNX Runtime, 1 thread)")
        print(f"DPM / sg2vec AIT: {dpm / sg2vec:.2f}x (paper: 5.5x on its PC, 9.4x on the PX2)")
        for n_max in (16, 64):
            print(
                f"sg2vec N_max={n_max} / N_max=32 AIT: {ait(folders[n_max], 'sg2vec', 'onnxruntime', timing) / sg2vec:.2f}"
            )
        for runtime in ("torchscript", "eager"):
            for model, reference in (("sg2vec", sg2vec), ("dpm", dpm)):
                print(f"{model} {runtime} / onnxruntime AIT: {ait(base, model, runtime, timing) / reference:.2f}")


if __name__ == "__main__":
    main()
