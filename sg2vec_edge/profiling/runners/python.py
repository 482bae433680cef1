"""``--runtime onnxruntime``, ``torchscript`` and ``eager``: the warm-up and the timed
SingleStream run in this process, through the runtimes' ``queries``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ...models import registry
from ...runtimes.artifacts import tensor_names
from ...runtimes.onnx_runtime import OnnxRuntime
from ...runtimes.torch_runtime import TorchModuleRuntime, load_torchscript
from ..timing import TimedRun, TimingSettings, single_stream, timed_window, warm_up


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
