"""ONNX Runtime from Python, behind the runtimes' one interface: ``run(inputs) ->
outputs`` (dicts of name -> array), shared by the export parity check, the clip runner
and the profiler, and ``queries(feeds, carried)``, the timed loop's query: query i runs
feed ``i % len(feeds)``, each input named in ``carried`` (input -> output) taking the
previous query's output except at feed 0 (a clip's start, which gives its own)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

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

    available = ort.get_available_providers()
    missing = [p for p in wanted if p not in available]
    if missing:
        raise UserError(
            f"ONNX Runtime {ort.__version__} here has no {', '.join(missing) or 'provider named'}: it has "
            f"{', '.join(available)} (a Jetson needs NVIDIA's onnxruntime-gpu wheel for CUDA and TensorRT)"
        )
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

        options = ort.SessionOptions()
        options.graph_optimization_level = (
            ort.GraphOptimizationLevel.ORT_ENABLE_ALL if optimize else ort.GraphOptimizationLevel.ORT_DISABLE_ALL
        )
        options.intra_op_num_threads = intra_op_threads
        options.log_severity_level = 3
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
        """``queries`` through one I/O binding per feed, made beforehand: the inputs
        bound to the feed's arrays and the outputs to arrays allocated once, so that a
        query converts and allocates nothing (``run`` wraps every input and output
        anew on each call). The outputs a query returns are overwritten by the next."""
        outputs = {name: np.empty_like(value) for name, value in self.run(feeds[0]).items()}
        state = {name: np.array(feeds[0][name]) for name in carried}  # one buffer each, bound in every binding
        bindings = []  # each with the arrays it points at, kept alive with it
        for feed in feeds:
            binding = self.session.io_binding()
            arrays = [state[name] if name in state else np.ascontiguousarray(feed[name]) for name in self.input_names]
            for name, array in zip(self.input_names, arrays):
                binding.bind_cpu_input(name, array)
            for name, array in outputs.items():
                binding.bind_output(name, "cpu", 0, array.dtype, list(array.shape), array.ctypes.data)
            bindings.append((binding, arrays))

        def query(i: int) -> Arrays:
            index = i % len(bindings)
            for name, output in carried.items():
                np.copyto(state[name], feeds[0][name] if index == 0 else outputs[output])
            self.session.run_with_iobinding(bindings[index][0])
            return outputs

        return query
