"""Power meters, one module each, behind one shape (:class:`base.Meter`).

``--meter`` names one: ``none``, ``rapl``, ``tegrastats``, ``ina3221``, ``nvml``,
``csv:PATH``, or ``auto``, which tries the meters the target file lists, in its
order, and takes the first this machine offers.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import UserError
from . import ina3221, rapl
from .base import Meter, NullMeter
from .rails import TOTAL_RAILS

# Names a target file may list; ``auto`` probes them in the target's order.
METER_NAMES = ("rapl", "tegrastats", "ina3221", "nvml")


class MeterError(UserError):
    pass


@dataclass(frozen=True)
class MeterOptions:
    rails: tuple[str, ...] = ()
    total_rails: tuple[str, ...] = TOTAL_RAILS
    tegrastats_interval_ms: int = 100
    rapl_root: str = str(rapl.DEFAULT_ROOT)
    rapl_dram: bool = False
    ina3221_root: str = str(ina3221.DEFAULT_ROOT)
    csv_format: str | None = None
    csv_offset_s: float = 0.0
    csv_start_s: float | None = None


def build(name: str, options: MeterOptions) -> Meter:
    if name == "none":
        return NullMeter()
    if name.startswith("csv:"):
        from .csvlog import CsvMeter, load_format

        fmt = load_format(options.csv_format) if options.csv_format else None
        return CsvMeter(name[4:], fmt, options.csv_offset_s, options.csv_start_s)
    if name == "rapl":
        return rapl.RaplMeter(options.rapl_root, include_dram=options.rapl_dram)
    if name == "tegrastats":
        from .tegrastats import TegrastatsMeter

        return TegrastatsMeter(
            interval_ms=options.tegrastats_interval_ms, rails=options.rails, total_rails=options.total_rails
        )
    if name == "ina3221":
        return ina3221.Ina3221Meter(options.ina3221_root, rails=options.rails, total_rails=options.total_rails)
    if name == "nvml":
        from .nvml import NvmlMeter

        return NvmlMeter()
    raise MeterError(f"unknown meter '{name}': choose auto, none, {', '.join(METER_NAMES)} or csv:PATH")


def _misses(meter: Meter, device: str) -> str | None:
    if isinstance(meter, NullMeter) or device in meter.covers:
        return None
    return (
        f"it measures the {' and '.join(d.upper() for d in meter.covers)} only, and the model runs on the "
        f"{device.upper()}: its power would not be the model's"
    )


def choose(spec: str, target_meters: tuple[str, ...], options: MeterOptions, device: str) -> tuple[Meter, str]:
    """The meter for ``--meter spec`` when the model runs on ``device`` ("cpu" or
    "gpu"), and one line saying why it was chosen.

    A named meter that cannot be used here, or does not cover ``device``, is an error
    (with its reason); ``auto`` takes the first of the target's meters that covers
    ``device`` and is available, else falls back to ``none`` and says what it tried.
    """
    if spec != "auto":
        meter = build(spec, options)
        reason = _misses(meter, device) or meter.unavailable()
        if reason:
            raise MeterError(f"meter {spec} cannot be used: {reason}")
        return meter, f"meter {meter.name}: asked for with --meter"
    tried = []
    for name in target_meters:
        meter = build(name, options)
        reason = _misses(meter, device) or meter.unavailable()
        if reason is None:
            rest = f" ({'; '.join(tried)})" if tried else ""
            return (
                meter,
                f"meter {name}: the first of the target's meters ({', '.join(target_meters)}) this machine offers{rest}",
            )
        tried.append(f"{name}: {reason}")
    listed = "; ".join(tried) if tried else "the target lists no meter"
    return NullMeter(), f"meter none: no meter the target lists is available here ({listed}); power is not measured"
