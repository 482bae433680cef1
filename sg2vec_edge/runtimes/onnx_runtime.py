"""ONNX Runtime from Python, behind the runtimes' one interface: ``run(inputs) ->
outputs`` (dicts of name -> array), shared by the export parity check, the clip runner
and the profiler, and ``queries(feeds, carried)``, the timed loop's query: query i runs
feed ``i % len(feeds)``, each input named in ``carried`` (input -> output) taking the
previous query's output except at feed 0 (a clip's start, which gives its own)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from ..board.runner import providers_missing, queries, session_options
from ..errors import UserError

Arrays = dict[str, np.ndarray]

# ONNX Runtime's execution providers by their short names (``--providers``); those
# not named here are taken by their full names.
PROVIDERS = {"cpu": "CPUExecutionProvider", "cuda": "CUDAExecutionProvider", "tensorrt": "TensorrtExecutionProvider"}
GPU_PROVIDERS = ("CUDAExecutionProvider", "TensorrtExecutionProvider")


def provider_names(text: str, here: bool = True) -> tuple[str, ...]:
    """``--providers tensorrt,cuda,cpu`` as ONNX Runtime's names, checked against those
    this install has (``here``; a board's runner checks its own): a missing one is an
    error, never a silent fall-back to the CPU."""
    wanted = tuple(PROVIDERS.get(p.strip().lower(), p.strip()) for p in text.split(","))
    if "" in wanted:
        raise UserError(f"--providers takes names separated by commas, e.g. tensorrt,cuda,cpu, not '{text}'")
    if len(set(wanted)) != len(wanted):
        raise UserError(f"--providers names a provider twice: {text}")
    if not here:
        return wanted
    import onnxruntime as ort

    missing = providers_missing(wanted, ort.get_available_providers(), f"ONNX Runtime {ort.__version__} here")
    if missing:
        raise UserError(missing)
    return wanted


class OnnxRuntime:
    """An ONNX file in ONNX Runtime on the CPU.

    ``optimize=False`` disables every graph optimization, so the graph runs as
    written; ``True`` enables all of them, as a deployment would.
    """

    def __init__(
        self,
        path: str | Path | bytes,
        optimize: bool = True,
        intra_op_threads: int = 0,
        providers: Sequence[str] = ("CPUExecutionProvider",),
    ):
        import onnxruntime as ort

        options = session_options(ort, intra_op_threads, optimize)
        model = path if isinstance(path, bytes) else str(path)  # a file, or a serialized model
        self.session = ort.InferenceSession(model, options, providers=list(providers))
        # A provider that fails to start is dropped with a log line only: refuse that.
        dropped = [p for p in providers if p not in self.session.get_providers()]
        if dropped:
            raise UserError(
                f"ONNX Runtime could not start {', '.join(dropped)} for {path if not isinstance(path, bytes) else 'the model'} "
                "(its libraries, e.g. CUDA or TensorRT, are missing or do not match): fix that or leave it out of --providers"
            )
        self.providers = tuple(self.session.get_providers())
        self.input_names = [i.name for i in self.session.get_inputs()]
        self.output_names = [o.name for o in self.session.get_outputs()]

    def run(self, inputs: Arrays) -> Arrays:
        values = self.session.run(self.output_names, {name: inputs[name] for name in self.input_names})
        return dict(zip(self.output_names, values))

    def queries(self, feeds: Sequence[Arrays], carried: Mapping[str, str] = {}) -> Callable[[int], Arrays]:
        """The timed loop's query, as the board's runner makes it (one I/O binding per
        feed, the state carried: see ``board.runner.queries``)."""
        return queries(self.session, feeds, carried)
