"""TorchScript files and eager PyTorch modules behind the runtimes' one interface,
``run(inputs) -> outputs`` and the timed loop's ``queries(feeds, carried)``."""

from __future__ import annotations

import io
import warnings
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from ..errors import UserError, first_line
from .onnx_runtime import Arrays


class TorchModuleRuntime:
    """A torch module (eager or TorchScript) fed positionally in ``input_names`` order,
    the inputs cast to ``dtype`` (a float64 copy of a model takes float64). Beside its
    outputs it returns what each of ``methods`` (other methods of the module, taking
    the same inputs) gives, under the method's name."""

    def __init__(
        self,
        module: Callable,
        input_names: Sequence[str],
        output_names: Sequence[str],
        methods: Sequence[str] = (),
        dtype=np.float32,
    ):
        self.module = module
        self.input_names = list(input_names)
        self.output_names = list(output_names)
        self.methods = tuple(methods)
        self.dtype = dtype

    def run(self, inputs: Arrays) -> Arrays:
        import torch

        tensors = [torch.from_numpy(np.asarray(inputs[name], self.dtype)) for name in self.input_names]
        with torch.inference_mode():
            outputs = self.module(*tensors)
            extra = {name: getattr(self.module, name)(*tensors) for name in self.methods}
        if not isinstance(outputs, (tuple, list)):
            outputs = (outputs,)
        values = {**dict(zip(self.output_names, outputs)), **extra}
        return {name: out.numpy() for name, out in values.items()}

    def queries(self, feeds: Sequence[Arrays], carried: Mapping[str, str] = {}) -> Callable[[int], Arrays]:
        """``queries``, each a ``run``."""
        state = {}

        def query(i: int) -> Arrays:
            index = i % len(feeds)
            out = self.run({**feeds[index], **(state if index else {})})
            state.update({name: out[output] for name, output in carried.items()})
            return out

        return query


def load_torchscript(path: str | Path, data: bytes | None = None):
    """The TorchScript module of the file at ``path``, or of its bytes ``data`` read
    elsewhere (a worker without the file); ``path`` names it in errors."""
    import torch

    with warnings.catch_warnings():
        # torch.jit is deprecated and warns on every call; its C++ loader is
        # still the LibTorch path this artifact exists for.
        warnings.simplefilter("ignore")
        try:
            return torch.jit.load(str(path) if data is None else io.BytesIO(data), map_location="cpu")
        except (RuntimeError, ValueError) as exc:
            raise UserError(
                f"cannot load {path} as TorchScript ({first_line(exc)}): the file is damaged; "
                "export it again with 'sg2vec-edge export'"
            ) from exc
