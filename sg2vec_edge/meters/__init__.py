"""Power meters, one module each (``rapl``, ``tegrastats``, ``ina3221``, ``nvml``,
``csvlog``, with its log formats in ``csvformat``), behind one shape (``base``:
:class:`base.Meter`, and the polling loop); which Tegra rails count (``rails``);
joules from their samples, pure functions (``energy``).

``--meter`` names one: ``none``, ``rapl``, ``tegrastats``, ``ina3221``, ``nvml``,
``csv:PATH``, or ``auto``, which tries the meters the target file lists, in its
order, and takes the first this machine offers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from ..errors import MeterError
from .base import Meter, NullMeter
from .csvformat import load_format
from .csvlog import GRACE_S as CSV_GRACE_S
from .csvlog import CsvMeter
from .ina3221 import DEFAULT_ROOT as INA3221_ROOT
from .ina3221 import Ina3221Meter
from .nvml import NvmlMeter
from .rails import TOTAL_RAILS
from .rapl import DEFAULT_ROOT as RAPL_ROOT
from .rapl import RaplMeter
from .tegrastats import DEFAULT_INTERVAL_MS, TegrastatsMeter


@dataclass(frozen=True)
class MeterOptions:
    """What the command line says of meters; each meter takes the options it needs."""

    rails: tuple[str, ...] = ()
    total_rails: tuple[str, ...] = TOTAL_RAILS
    tegrastats_interval_ms: int = DEFAULT_INTERVAL_MS
    rapl_root: str = str(RAPL_ROOT)
    rapl_dram: bool = False
    ina3221_root: str = str(INA3221_ROOT)
    csv_format: str | None = None
    csv_offset_s: float = 0.0
    csv_start_s: float | None = None
    csv_grace_s: float = CSV_GRACE_S


# The meters a target file may list, by name, each built from the options. ``auto``
# tries those the target lists, in the target's order (a board's own rails first,
# then what else it may have), so this order is only the one error messages list.
METERS = {
    "rapl": lambda o: RaplMeter(o.rapl_root, include_dram=o.rapl_dram),
    "tegrastats": lambda o: TegrastatsMeter(
        interval_ms=o.tegrastats_interval_ms, rails=o.rails, total_rails=o.total_rails
    ),
    "ina3221": lambda o: Ina3221Meter(o.ina3221_root, rails=o.rails, total_rails=o.total_rails),
    "nvml": lambda o: NvmlMeter(),
}
METER_NAMES = tuple(METERS)


def build(name: str, options: MeterOptions) -> Meter:
    """The meter ``--meter NAME`` names: ``none``, ``csv:PATH`` (an external log), or one of ``METERS``."""
    if name == "none":
        return NullMeter()
    if name.startswith("csv:"):
        fmt = load_format(options.csv_format) if options.csv_format else None
        return CsvMeter(name[4:], fmt, options.csv_offset_s, options.csv_start_s, options.csv_grace_s)
    if name not in METERS:
        raise MeterError(f"unknown meter '{name}': choose auto, none, {', '.join(METER_NAMES)} or csv:PATH")
    return METERS[name](options)


def _misses(meter: Meter, device: str, rails: tuple[str, ...]) -> str | None:
    """Why ``meter`` would not measure what was asked (None: it would)."""
    if rails and not meter.picks_rails:
        return f"it has no rails for --rail {','.join(rails)} to pick (tegrastats and ina3221 have)"
    if isinstance(meter, NullMeter) or device in meter.covers:
        return None
    return (
        f"it measures the {' and '.join(d.upper() for d in meter.covers)} only, and the model runs on the "
        f"{device.upper()}: its power would not be the model's"
    )


def choose(
    spec: str,
    target_meters: tuple[str, ...],
    options: MeterOptions,
    device: str,
    unavailable: Callable[[Meter], str | None] | None = None,
    where: str = "this machine",
) -> tuple[Meter, str]:
    """The meter for ``--meter spec`` when the model runs on ``device`` ("cpu" or
    "gpu"), and one line saying why it was chosen.

    A named meter that cannot be used here, or does not cover ``device``, is an error
    (with its reason); ``auto`` takes the first of the target's meters that covers
    ``device`` and is available, else falls back to ``none`` and says what it tried.
    ``unavailable(meter)`` says why a meter cannot be used ``where`` it would sample
    (a board's, for ``profile --remote``); by default, the meter's own answer here.
    """
    unavailable = unavailable or (lambda meter: meter.unavailable())
    if spec != "auto":
        meter = build(spec, options)
        reason = _misses(meter, device, options.rails) or unavailable(meter)
        if reason:
            raise MeterError(f"meter {spec} cannot be used: {reason}")
        return meter, f"meter {meter.name}: asked for with --meter"
    tried = []
    for name in target_meters:
        meter = build(name, options)
        reason = _misses(meter, device, options.rails) or unavailable(meter)
        if reason is None:
            rest = f" ({'; '.join(tried)})" if tried else ""
            return (
                meter,
                f"meter {name}: the first of the target's meters ({', '.join(target_meters)}) {where} offers{rest}",
            )
        tried.append(f"{name}: {reason}")
    listed = "; ".join(tried) if tried else "the target lists no meter"
    return (
        NullMeter(),
        f"meter none: no meter the target lists is available on {where} ({listed}); power is not measured",
    )
