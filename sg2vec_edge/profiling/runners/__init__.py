"""What ``profile --runtime`` can time: one entry per name, with the artifact format it
runs, the device it computes on and how the table labels it, and the runner that times
it. The Python runtimes run in this process (``python``); the C++ harness
(``cpp_harness``, built by ``harness_build``) and trtexec (``trtexec``) run as child
processes that report their timed run. Every runner has one shape, ``Runner``, and gives one result, ``TimedRun``;
a runtime that can time a model on a board says how (``plan``: ``OnBoard``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol, Sequence

from ...errors import UserError
from ...runtimes.onnx_runtime import GPU_PROVIDERS
from ..timing import TimedRun, TimingSettings
from . import cpp_harness, harness_build, trtexec
from .plan import OnBoard
from .python import PythonRunner, RunnerOnBoard


@dataclass(frozen=True)
class RuntimeInfo:
    artifact: str  # the format it runs: "onnx" or "torchscript"
    device: str  # what it computes on, which a meter must cover for its power to be the model's
    label: str  # how the table names it: C++ and TensorRT rows apart from Python's
    on_board: OnBoard | None = None  # how it times a model on a board (profile --remote); None: here only


# ``profile --runtime`` names.
RUNTIMES = {
    "onnxruntime": RuntimeInfo("onnx", "cpu", "ONNX Runtime from Python", RunnerOnBoard()),
    "torchscript": RuntimeInfo("torchscript", "cpu", "TorchScript from Python"),
    "eager": RuntimeInfo("torchscript", "cpu", "eager PyTorch"),
    "cpp-onnxruntime": RuntimeInfo("onnx", "cpu", "ONNX Runtime from the C++ harness", cpp_harness.HarnessOnBoard()),
    "cpp-libtorch": RuntimeInfo("torchscript", "cpu", "LibTorch from the C++ harness", cpp_harness.HarnessOnBoard()),
    "trtexec": RuntimeInfo("onnx", "gpu", "TensorRT (trtexec)", trtexec.TrtexecOnBoard()),
}
# What a board can time (PyTorch runs only on the workstation).
BOARD_RUNTIMES = tuple(name for name, info in RUNTIMES.items() if info.on_board)


def runtime_device(runtime: str, providers: Sequence[str] = ()) -> str:
    """What ``runtime`` computes on: the GPU when ONNX Runtime is given a GPU provider
    first; the CPU for a runtime this version does not name (an older profile's)."""
    if providers and providers[0] in GPU_PROVIDERS:
        return "gpu"
    return RUNTIMES[runtime].device if runtime in RUNTIMES else "cpu"


class Runner(Protocol):
    """What ``profile`` times with: ``prepare`` does everything that can fail or takes
    time before the windows (load the model and make its query, write the harness's
    inputs, build a TensorRT engine) and returns the timed run, which ``profile`` calls
    inside its run window while the meter samples."""

    name: str  # the ``--runtime`` name

    def prepare(
        self, artifact: Path, facts: dict, inputs, timing: TimingSettings, folder: Path, progress: Callable[[str], None]
    ) -> Callable[[], TimedRun]: ...


def check_options(name: str, providers: tuple[str, ...], fp16: bool) -> None:
    """The options of one runtime given only with it."""
    if providers and name != "onnxruntime":
        raise UserError("--providers chooses ONNX Runtime's execution providers: it needs --runtime onnxruntime")
    if fp16 and name != "trtexec":
        raise UserError("--fp16 builds a TensorRT engine in half precision: it needs --runtime trtexec")


def prepare_runner(
    name: str, providers: tuple[str, ...], trtexec_path: Path | None, fp16: bool, progress: Callable[[str], None]
) -> Runner:
    """Build or find what ``name`` needs, so that nothing is missing after a model was measured."""
    check_options(name, providers, fp16)
    if name in harness_build.BINARIES:
        return cpp_harness.HarnessRunner(name, harness_build.build(name, progress))
    if name == "trtexec":
        return trtexec.find(trtexec_path, fp16)
    return PythonRunner(name, providers)
