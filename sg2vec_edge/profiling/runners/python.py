"""``--runtime onnxruntime``, ``torchscript`` and ``eager``: the warm-up and the timed
SingleStream run in this process, through the runtimes' ``queries``; and
``onnxruntime`` on a board (``profile --remote``), by the board side's runner."""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ... import board as board_side
from ...board.runner import providers_missing
from ...errors import RemoteError
from ...models import registry
from ...runtimes.artifacts import tensor_names
from ...runtimes.onnx_runtime import OnnxRuntime
from ...runtimes.torch_runtime import TorchModuleRuntime, load_torchscript
from ...util.versions import parse_version
from ..timing import TimedRun, TimingSettings, single_stream, timed_window, warm_up
from . import cpp_harness
from .plan import Board, BoardRun

RUNNER_PYTHON = (3, 6)  # JetPack 4's; the board side's runner needs no later


def open_runtime(path: Path, name: str, providers: tuple[str, ...], facts: dict, threads: int):
    """The artifact at ``path`` in the Python runtime ``name``, as the timed run uses it."""
    if name == "onnxruntime":
        return OnnxRuntime(
            path, optimize=True, intra_op_threads=threads, providers=providers or ("CPUExecutionProvider",)
        )
    import torch  # only the torch runtimes need it: a board timing ONNX files has none

    torch.set_num_threads(threads)
    module = load_torchscript(path)
    if name == "eager":
        # The TorchScript file holds the exported weights; eager runs them in the Python model.
        module = registry.get(facts["model"]).build(facts.get("config"), dict(module.state_dict()))
    return TorchModuleRuntime(module, *tensor_names(facts))


def make_query(runtime, facts: dict, feeds: list) -> Callable[[int], object]:
    """Query i of the timed loop: feed i (cycled), with the model's state carried from
    query to query (sg2vec's LSTM state), from its start state at the clip's first frame."""
    queries = registry.get(facts["model"]).queries
    start = queries.start_state(facts)
    return runtime.queries([{**feed, **start} for feed in feeds], queries.carried)


@dataclass(frozen=True)
class PythonRunner:
    name: str
    providers: tuple[str, ...] = ()  # ONNX Runtime's execution providers, in order

    def prepare(self, artifact: Path, facts: dict, inputs, timing: TimingSettings, folder: Path, progress):
        """Load the artifact and make the query now; return the timed run."""
        session = open_runtime(artifact, self.name, self.providers, facts, timing.threads)
        query = make_query(session, facts, inputs.feeds)
        ran = {"providers": list(session.providers)} if self.name == "onnxruntime" else {}

        def report(queries: int, seconds: float) -> None:
            progress(
                f"{facts['model']}: {seconds:.0f} s, {queries} queries (runs to {timing.duration_s:g} s and "
                f"{timing.min_queries} queries)"
            )

        def timed() -> TimedRun:
            warm = warm_up(query, timing.warmup_queries)
            window, measurement = timed_window(
                "run",
                lambda: single_stream(
                    query, timing.min_queries, timing.duration_s, first_index=len(warm), progress=report
                ),
            )
            return TimedRun(warm, measurement, window, ran)

        return timed


class RunnerOnBoard:
    """``--runtime onnxruntime`` on a board: the board side's runner
    (``board/runner.py``) in the board's Python, on feeds made here."""

    def ready(self, board: Board, work, progress: Callable[[str], None]) -> None:
        """The board's Python runs the runner: 3.6 or later, with NumPy and ONNX Runtime,
        which has ``work.providers``."""
        version = board.host["versions"]["python"]
        if parse_version(version)[:2] < RUNNER_PYTHON:
            raise RemoteError(
                f"{board.python} on {board.destination} is Python {version}: the ONNX Runtime runner needs 3.6 or "
                "later (JetPack 4's); give --remote-python, or time the board with --runtime trtexec"
            )
        providers_there = "import json, numpy, onnxruntime; print(json.dumps(onnxruntime.get_available_providers()))"
        done = board.run([board.python, "-c", providers_there], "importing ONNX Runtime")
        if done["returncode"] != 0:
            missing = re.search(r"No module named '?([\w.]+)", done["stderr"])
            name = missing.group(1) if missing else "numpy or onnxruntime"
            raise RemoteError(
                f"{board.python} on {board.destination} cannot import {name}: install it there (pip3 install numpy "
                "onnxruntime, or NVIDIA's onnxruntime-gpu wheel for JetPack), or give --remote-python"
            )
        available = json.loads(done["stdout"].strip().splitlines()[-1])
        missing = providers_missing(work.providers, available, f"ONNX Runtime on {board.destination}")
        if missing:
            raise RemoteError(missing)

    def plan(self, board: Board, prepared, artifact: str, timing: TimingSettings, folder: Path, work, tool) -> BoardRun:
        model, inputs = prepared.model, prepared.inputs
        queries = registry.get(model).queries
        start = queries.start_state(prepared.facts)
        feeds = folder / "feeds.npz"
        np.savez(
            feeds, **{f"{i}/{name}": a for i, feed in enumerate(inputs.feeds) for name, a in {**feed, **start}.items()}
        )
        runner = f"board/{board_side.RUNNER}"
        local = Path(board_side.FOLDER) / board_side.RUNNER
        files = {runner: local, artifact: prepared.path, f"inputs/{model}/feeds.npz": feeds}
        command = [board.python, runner, "--model", artifact, "--feeds", f"inputs/{model}/feeds.npz"]
        command += ["--carried", json.dumps(queries.carried)]
        command += ["--providers", ",".join(work.providers or ("CPUExecutionProvider",))]
        label = f"{board.destination}:{board.folder}/{runner}"
        parsed = cpp_harness.board_result(label, len(inputs.feeds), timing, "report a bug", "the ONNX Runtime runner")

        def result(child: dict, written: dict) -> TimedRun:
            timed = parsed(child, written)
            ran = timed.facts["harness"]
            return dataclasses.replace(timed, facts={"providers": str(ran.pop("providers")).split(","), "runner": ran})

        return BoardRun(files, command + cpp_harness.timing_options(timing), result)
