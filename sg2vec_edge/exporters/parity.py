"""Parity of exported artifacts against the PyTorch model they came from."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

# optimum's fp32 tolerance. Applied as |a - b| <= TOL * max(1, max|reference|),
# i.e. absolute for outputs of order one (log-probabilities, probabilities,
# LSTM states) and relative for larger ones.
FP32_TOLERANCE = 1e-5


@dataclass(frozen=True)
class ParityReport:
    reference: str
    tolerance: float
    rule: str
    cases: int
    # runtime -> output -> worst |a - b| over all cases
    max_abs_diff: dict
    failures: tuple[str, ...]

    def as_dict(self) -> dict:
        report = asdict(self)
        report["failures"] = list(self.failures)
        return report


def check_parity(reference, candidates: dict, cases: list[dict], tolerance: float = FP32_TOLERANCE) -> ParityReport:
    """Run every case through the reference and each candidate runtime; collect every
    output that differs by more than the tolerance (nothing stops at the first)."""
    expected = [reference.run(case) for case in cases]
    worst: dict = {}
    failures = []
    for runtime_name, runtime in candidates.items():
        worst[runtime_name] = {}
        for index, (case, want) in enumerate(zip(cases, expected)):
            got = runtime.run(case)
            for output, value in want.items():
                diff = float(np.max(np.abs(got[output].astype(np.float64) - value))) if value.size else 0.0
                if not np.isfinite(diff):
                    diff = float("inf")
                worst[runtime_name][output] = max(worst[runtime_name].get(output, 0.0), diff)
                bound = tolerance * max(1.0, float(np.max(np.abs(value))))
                if not diff <= bound:
                    failures.append(
                        f"{runtime_name} {output} differs by {diff:.3g} on case {index} (allowed {bound:.3g})"
                    )
    return ParityReport(
        reference="pytorch eager",
        tolerance=tolerance,
        rule="|artifact - pytorch| <= tolerance * max(1, max|pytorch|), per output and case",
        cases=len(cases),
        max_abs_diff=worst,
        failures=tuple(failures),
    )
