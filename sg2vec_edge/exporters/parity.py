"""Parity of exported artifacts, judged against a float64 run of the same model.

A float32 artifact can only be as exact as float32 arithmetic at its weights: with
weights a few times the initialisation, PyTorch float32 itself is about 1e-5 off the
exact result, so a fixed float32-vs-float32 tolerance either refuses correct
artifacts or, set loose, passes wrong ones. Here every runtime (PyTorch float32
included) is compared with PyTorch float64 on the same inputs, and the bound is set
by how far PyTorch float32 itself is from float64:

    |artifact - float64| <= bound_q = max(NOISE_FACTOR * e32_q, FLOOR_ULPS * eps32 * scale_q)

per checked quantity q (each output, and each probe: an inner tensor that a wrong
graph moves more than the outputs) and per case, where e32_q is PyTorch float32's
worst difference to float64 over all cases and scale_q the largest |float64| value.
An artifact as exact as PyTorch float32 passes at any weight scale; a wrong graph
moves the result by far more than float32 noise and fails.

A quantity whose values hardly vary over the cases cannot tell a wrong graph from a
right one whatever the bound (the untrained DPM's probabilities span 2e-5): when
its spread is under WEAK_RATIO bounds, the check of it is reported as weak.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import first_line
from ..runtimes.onnx_runtime import Arrays, OnnxRuntime
from ..runtimes.torch_runtime import TorchModuleRuntime, load_torchscript

# How much worse than PyTorch float32's own rounding an artifact may be: other
# runtimes sum in other orders and use other tanh/exp approximations.
NOISE_FACTOR = 64.0
# The least bound, in float32 units in the last place of the quantity's scale, for
# quantities that PyTorch float32 happens to compute almost exactly on these cases.
FLOOR_ULPS = 16.0
# A check is weak when the tolerance covers more than 1% of what the cases span.
WEAK_RATIO = 100.0
EPS32 = float(np.finfo(np.float32).eps)
PYTORCH32 = "pytorch float32"


def noise_bound(fp32_error: float, scale: float) -> float:
    """The parity bound for a quantity (module docstring)."""
    return max(NOISE_FACTOR * fp32_error, FLOOR_ULPS * EPS32 * scale)


def _max_abs(a: np.ndarray) -> float:
    value = float(np.max(np.abs(a))) if a.size else 0.0
    return value if np.isfinite(value) else float("inf")


@dataclass(frozen=True)
class Quantity:
    """One checked tensor: its float64 scale and spread over the cases, its bound,
    and each runtime's worst difference to float64."""

    name: str
    kind: str  # "output" or "probe"
    scale: float
    spread: float
    bound: float
    max_abs_diff: dict  # runtime -> worst |runtime - float64| over the cases

    @property
    def weak(self) -> bool:
        return not self.spread >= WEAK_RATIO * self.bound

    def as_dict(self) -> dict:
        return {
            "kind": self.kind,
            "scale": self.scale,
            "spread": self.spread,
            "bound": self.bound,
            "weak": self.weak,
            "max_abs_diff": dict(self.max_abs_diff),
        }


@dataclass(frozen=True)
class ParityReport:
    cases: int
    redrawn: int  # inputs drawn again because their top-k decision lay on a knife edge
    quantities: tuple[Quantity, ...]
    failures: tuple[str, ...]

    @property
    def weak(self) -> tuple[str, ...]:
        """One sentence per weakly checked quantity."""
        return tuple(
            f"{q.name} spans only {q.spread:.2g} over the {self.cases} parity cases, {q.spread / q.bound:.0f}x its "
            f"bound {q.bound:.2g}: too little for its check to tell a wrong graph from a right one"
            for q in self.quantities
            if q.weak
        )

    def as_dict(self) -> dict:
        return {
            "reference": "pytorch float64 (the same weights and inputs)",
            "rule": (
                "|runtime - float64| <= max(NOISE_FACTOR * e32, FLOOR_ULPS * eps32 * scale) per quantity and case; "
                "e32 = worst |pytorch float32 - float64| over the cases, scale = max |float64|; weak when the "
                "float64 spread over the cases is under WEAK_RATIO bounds"
            ),
            "noise_factor": NOISE_FACTOR,
            "floor_ulps": FLOOR_ULPS,
            "weak_ratio": WEAK_RATIO,
            "cases": self.cases,
            "redrawn_knife_edge_cases": self.redrawn,
            "quantities": {q.name: q.as_dict() for q in self.quantities},
            "max_abs_diff": {
                runtime: {q.name: q.max_abs_diff[runtime] for q in self.quantities}
                for runtime in self.quantities[0].max_abs_diff
            },
            "weak": list(self.weak),
            "failures": list(self.failures),
        }


class ProbedOnnx:
    """An ONNX file in ONNX Runtime: its outputs from the file as written, its probes
    from ``probed`` (a parity-only copy of the same graph with the probe tensors as
    extra outputs, serialized, and probe name -> tensor name), if any."""

    def __init__(self, path, probed: tuple[bytes, dict[str, str]] | None, optimize: bool):
        self.artifact = OnnxRuntime(path, optimize=optimize)
        self.probes, self.tensor_names = None, {}
        if probed:
            copied, self.tensor_names = probed
            self.probes = OnnxRuntime(copied, optimize=optimize)

    def run(self, case: Arrays) -> Arrays:
        values = self.artifact.run(case)
        if self.probes:
            probed = self.probes.run(case)
            values.update({probe: probed[tensor] for probe, tensor in self.tensor_names.items()})
        return values


def with_probe_outputs(model, probes) -> tuple[object, dict[str, str]]:
    """A copy of ``model`` that also outputs each probe (name, shape): the last tensor
    of that shape the graph computes that is not already an output. Returns the copy
    and probe name -> tensor name. A wrong pick cannot pass silently: the probe is
    compared with the float64 model's, and would differ."""
    import onnx
    from onnx import helper

    inferred = onnx.shape_inference.infer_shapes(model)
    shapes = {}
    for info in inferred.graph.value_info:
        dims = info.type.tensor_type.shape.dim
        if all(d.HasField("dim_value") for d in dims):
            shapes[info.name] = tuple(d.dim_value for d in dims)
    outputs = {o.name for o in model.graph.output}
    copied = onnx.ModelProto.FromString(model.SerializeToString())
    names = {}
    for probe, shape in probes:
        found = [t for node in model.graph.node for t in node.output if shapes.get(t) == tuple(shape)]
        found = [t for t in found if t not in outputs]
        if not found:
            raise ValueError(f"no tensor of shape {list(shape)} for probe {probe}")
        names[probe] = found[-1]
        copied.graph.output.append(helper.make_tensor_value_info(found[-1], onnx.TensorProto.FLOAT, list(shape)))
    return copied, names


def check_parity(oracle, runtimes: dict, cases: list[Arrays], probe_names=(), redrawn: int = 0) -> ParityReport:
    """Run every case through the float64 ``oracle`` and each runtime (``runtimes``
    must include PyTorch float32 under PYTORCH32); collect every quantity of every
    case that is out of bounds (nothing stops at the first)."""
    expected = [oracle.run(case) for case in cases]
    got = {name: [runtime.run(case) for case in cases] for name, runtime in runtimes.items()}
    diffs = {
        runtime: {
            q: [_max_abs(np.asarray(g[q], np.float64) - e[q]) for g, e in zip(outs, expected)] for q in expected[0]
        }
        for runtime, outs in got.items()
    }
    quantities, failures = [], []
    for name in expected[0]:
        stacked = np.stack([e[name] for e in expected])
        if not np.isfinite(stacked).all():
            failures.append(f"the model itself (PyTorch float64) computes non-finite {name} on the parity inputs")
        scale = _max_abs(stacked)
        spread = float(np.max(np.ptp(stacked, axis=0))) if stacked.size else 0.0
        bound = noise_bound(max(diffs[PYTORCH32][name]), scale)
        quantities.append(
            Quantity(
                name=name,
                kind="probe" if name in probe_names else "output",
                scale=scale,
                spread=spread,
                bound=bound,
                max_abs_diff={runtime: max(d[name]) for runtime, d in diffs.items()},
            )
        )
        for runtime, per_quantity in diffs.items():
            for index, diff in enumerate(per_quantity[name]):
                if runtime != PYTORCH32 and not diff <= bound < float("inf"):
                    failures.append(
                        f"{runtime} {name} differs from float64 by {diff:.3g} on case {index} (bound {bound:.3g}, "
                        f"PyTorch float32 is within {max(diffs[PYTORCH32][name]):.3g})"
                    )
    return ParityReport(len(cases), redrawn, tuple(quantities), tuple(failures))


def ambiguous_top_k(z64: np.ndarray, z32: np.ndarray, pooled64: np.ndarray, ratio: float) -> bool:
    """Whether a top-k decision lies within float32 noise of a tie that matters.

    ``z64``, ``z32`` [n]: the scorer's pre-activation of the n valid nodes in float64
    and float32; ``pooled64`` [n, F]: their pooled rows x * tanh(z). The kept set is
    that of k = ceil(ratio * n) highest z. When the k-th and (k+1)-th z are closer than
    float32 can resolve (NOISE_FACTOR times float32's error on z, at least FLOOR_ULPS
    ulps of max|z|), a runtime may keep either; that matters unless every node near the
    boundary has the same pooled row (symmetric nodes: any choice sums the same).
    """
    n = z64.shape[0]
    k = int(np.ceil(np.float32(ratio) * np.float32(n)))
    if k >= n or not np.isfinite(z64).all():
        return False  # no decision, or no number to decide on: parity reports the latter
    resolution = noise_bound(_max_abs(z32.astype(np.float64) - z64), _max_abs(z64))
    ordered = np.sort(z64)[::-1]
    if ordered[k - 1] - ordered[k] > 2 * resolution:
        return False
    middle = (ordered[k - 1] + ordered[k]) / 2
    near = pooled64[np.abs(z64 - middle) <= resolution + (ordered[k - 1] - ordered[k]) / 2]
    return _max_abs(near - near[0]) > FLOOR_ULPS * EPS32 * max(_max_abs(pooled64), 1e-30)


def knife_edge(top_k, module32, module64) -> Callable[[Arrays], bool]:
    """Whether a case's ``top_k`` decision (a ``models.specs.TopK``) is a knife edge,
    from the float32 module and its float64 copy."""
    import torch

    def view(module, case: Arrays, dtype):
        tensors = [torch.from_numpy(np.asarray(case[n], dtype)) for n in top_k.inputs]
        with torch.inference_mode():
            scores, pooled = getattr(module, top_k.method)(*tensors)
        return scores[0].numpy(), pooled[0].numpy()

    def decide(case: Arrays) -> bool:
        n = int(case[top_k.mask].sum())
        z32, _ = view(module32, case, np.float32)
        z64, pooled64 = view(module64, case, np.float64)
        return ambiguous_top_k(z64[:n], z32[:n], pooled64[:n], top_k.ratio)

    return decide


def parity_cases(spec, module32, module64, seed: int) -> tuple[list[Arrays], int]:
    """The spec's parity inputs, drawn with ``seed``, knife edges drawn again."""
    decide = knife_edge(spec.top_k, module32, module64) if spec.top_k else (lambda case: False)
    return spec.parity_inputs(np.random.default_rng(seed), decide)


def verify(module, spec, onnx_path=None, torchscript_path=None, seed: int = 0) -> tuple[ParityReport, list[str]]:
    """Parity of the artifacts at the given paths with ``module`` (its float32 self
    and a float64 copy), on the spec's cases: the report, plus the problems that kept
    a runtime from running at all."""
    module64 = copy.deepcopy(module).double()
    cases, redrawn = parity_cases(spec, module, module64, seed)
    names = (spec.input_names, spec.output_names, spec.probe_names)
    runtimes = {PYTORCH32: TorchModuleRuntime(module, *names)}
    problems = []
    if torchscript_path is not None:
        runtimes["torchscript"] = TorchModuleRuntime(load_torchscript(torchscript_path), *names)
    if onnx_path is not None:
        try:
            probed = None
            if spec.probes:
                import onnx

                copied, tensor_names = with_probe_outputs(onnx.load(str(onnx_path)), spec.probes)
                probed = (copied.SerializeToString(), tensor_names)
            for label, optimize in (("optimizations off", False), ("all optimizations", True)):
                runtimes[f"onnxruntime ({label})"] = ProbedOnnx(onnx_path, probed, optimize)
        except Exception as exc:  # noqa: BLE001 - any load failure is a validation failure to report
            problems.append(f"ONNX Runtime cannot run it: {first_line(exc)}")
            runtimes = {k: v for k, v in runtimes.items() if not k.startswith("onnxruntime")}
    oracle = TorchModuleRuntime(module64, *names, dtype=np.float64)
    return check_parity(oracle, runtimes, cases, spec.probe_names, redrawn), problems
