"""The INA3221 power monitors of Jetson boards, read from sysfs (no tegrastats needed)."""

from __future__ import annotations

from pathlib import Path

from .base import Meter, Poller
from .energy import Samples
from .rails import TOTAL_RAILS, select_rails

DEFAULT_ROOT = Path("/sys/bus/i2c/drivers")


def discover(root: Path) -> dict[str, tuple]:
    """rail name -> how to read it. JetPack 4: ``ina3221x/*/iio:device*/in_power<N>_input``
    (mW) named by ``rail_name_<N>``; JetPack 5+: ``ina3221/*/hwmon/hwmon*/in<N>_label``
    with ``in<N>_input`` (mV) and ``curr<N>_input`` (mA)."""
    rails = {}
    for power in sorted(root.glob("ina3221x/*/iio:device*/in_power*_input")):
        channel = power.name[len("in_power") : -len("_input")]
        label = power.parent / f"rail_name_{channel}"
        if label.is_file():
            rails[label.read_text().strip()] = ("power_mw", power)
    for label in sorted(root.glob("ina3221/*/hwmon/hwmon*/in*_label")):
        channel = label.name[len("in") : -len("_label")]
        voltage, current = label.parent / f"in{channel}_input", label.parent / f"curr{channel}_input"
        name = label.read_text().strip()
        if voltage.is_file() and current.is_file() and name not in ("NC", "sum of shunt voltages"):
            rails[name] = ("volts_amps", voltage, current)
    return rails


def _read(how: tuple) -> float:
    """Watts from one rail."""
    if how[0] == "power_mw":
        return int(how[1].read_text()) / 1000.0
    return int(how[1].read_text()) * int(how[2].read_text()) / 1e6


class Ina3221Meter(Meter):
    name = "ina3221"
    covers = ("cpu", "gpu")  # the module's input rail, as tegrastats reads it

    def __init__(
        self,
        root: str | Path = DEFAULT_ROOT,
        rails: tuple[str, ...] = (),
        total_rails: tuple[str, ...] = TOTAL_RAILS,
        interval_s: float = 0.1,
    ):
        self.root, self.rails, self.total_rails, self.interval_s = (
            Path(root),
            tuple(rails),
            tuple(total_rails),
            interval_s,
        )

    def unavailable(self) -> str | None:
        rails = discover(self.root)
        if not rails:
            return f"no INA3221 power monitor under {self.root}: this is not a Jetson board, or use --meter tegrastats"
        for name, how in rails.items():
            try:
                _read(how)
            except PermissionError:
                return f"the INA3221 rail {name} is readable by root only: run the profile as root"
            except (OSError, ValueError) as exc:
                return f"cannot read the INA3221 rail {name}: {exc}"
        return None

    def start(self) -> None:
        rails = discover(self.root)
        select_rails(list(rails), self.rails, self.total_rails, "INA3221 sysfs")  # a bad --rail fails now
        self._poller = Poller(lambda: {n: _read(how) for n, how in rails.items()}, self.interval_s, self.name)
        self._poller.start()

    def stop(self) -> Samples:
        times, channels = self._poller.stop()
        return Samples("power", times, channels)

    def channels(self, samples: Samples) -> list[str]:
        return select_rails(list(samples.channels), self.rails, self.total_rails, "INA3221 sysfs")

    def describe(self, samples: Samples) -> dict:
        return {
            "kind": self.name,
            "rails": self.channels(samples),
            "available_rails": list(samples.channels),
            "root": str(self.root),
        }
