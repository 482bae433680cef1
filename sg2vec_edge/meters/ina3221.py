"""The INA3221 power monitors of Jetson boards, read from sysfs (no tegrastats needed)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import MeterDataError
from .base import Meter
from .energy import Samples
from .rails import TOTAL_RAILS, select_rails

DEFAULT_ROOT = Path("/sys/bus/i2c/drivers")


# The files of both sysfs layouts, relative to the root. JetPack 4:
# ``ina3221x/*/iio:device*/in_power<N>_input`` (mW) named by ``rail_name_<N>``; JetPack
# 5+: ``ina3221/*/hwmon/hwmon*/in<N>_label`` with ``in<N>_input`` (mV) and
# ``curr<N>_input`` (mA).
FILES = (
    "ina3221x/*/iio:device*/in_power*_input",
    "ina3221x/*/iio:device*/rail_name_*",
    "ina3221/*/hwmon/hwmon*/in*_label",
    "ina3221/*/hwmon/hwmon*/in*_input",
    "ina3221/*/hwmon/hwmon*/curr*_input",
)


def _text(path: Path) -> str | None:
    try:
        return path.read_text().strip()
    except (OSError, UnicodeDecodeError):
        return None


def listing(root: Path) -> dict[str, str | None]:
    """Every file of ``FILES`` under ``root`` (relative path -> its text, None where unreadable)."""
    return {str(p.relative_to(root)): _text(p) for pattern in FILES for p in sorted(root.glob(pattern))}


def discover(files: dict[str, str | None]) -> dict[str, tuple]:
    """rail name -> how to read it, from a ``listing`` (of this machine's or a board's sysfs)."""
    rails = {}
    for power in sorted(f for f in files if re.search(r"/in_power\w+_input$", f)):
        channel = power.rsplit("/in_power", 1)[1][: -len("_input")]
        label = files.get(f"{power.rsplit('/', 1)[0]}/rail_name_{channel}")
        if label:
            rails[label] = ("power_mw", power)
    for label in sorted(f for f in files if re.search(r"/hwmon/hwmon\w*/in\w+_label$", f)):
        folder, name = label.rsplit("/", 1)
        channel = name[len("in") : -len("_label")]
        voltage, current = f"{folder}/in{channel}_input", f"{folder}/curr{channel}_input"
        rail = files[label]
        if voltage in files and current in files and rail and rail not in ("NC", "sum of shunt voltages"):
            rails[rail] = ("volts_amps", voltage, current)
    return rails


def watts(how: tuple, text: Callable[[str], str | None]) -> float:
    """Watts of one rail, ``text(file)`` reading its files."""
    if how[0] == "power_mw":
        return int(text(how[1])) / 1000.0
    return int(text(how[1])) * int(text(how[2])) / 1e6


class Ina3221Meter(Meter):
    name = "ina3221"
    covers = ("cpu", "gpu")  # the module's input rail, as tegrastats reads it
    picks_rails = True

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

    def _read(self, file: str) -> str:
        return (self.root / file).read_text()

    def unavailable(self) -> str | None:
        rails = discover(listing(self.root))
        if not rails:
            return f"no INA3221 power monitor under {self.root}: this is not a Jetson board, or use --meter tegrastats"
        for name, how in rails.items():
            try:
                watts(how, self._read)
            except PermissionError:
                return f"the INA3221 rail {name} is readable by root only: run the profile as root"
            except (OSError, ValueError) as exc:
                return f"cannot read the INA3221 rail {name}: {exc}"
        return None

    def sampling(self) -> dict:
        poll = {"root": str(self.root), "files": list(FILES), "interval_s": self.interval_s}
        return {"poll": poll, "first_line_s": 1.0, "tail_s": 1.0 + 3 * self.interval_s}

    def check_first_line(self, line: str) -> None:
        """The first reading (here or on a board): rails there, readable, and a good --rail."""
        files = json.loads(line)
        rails = discover(files)
        if not rails:
            raise MeterDataError(f"no INA3221 power monitor under {self.root} on the board: use --meter tegrastats")
        unreadable = [name for name, how in rails.items() if None in (files[f] for f in how[1:])]
        if unreadable:
            raise MeterDataError(f"the INA3221 rail {unreadable[0]} is readable by root only: profile as root")
        select_rails(list(rails), self.rails, self.total_rails, "INA3221 sysfs")

    def parse(self, record: dict) -> Samples:
        readings = [(stamp, json.loads(line)) for stamp, line in record["lines"]]
        rails = discover(readings[0][1])
        try:
            values = {n: np.array([watts(how, files.get) for _, files in readings]) for n, how in rails.items()}
        except (TypeError, ValueError) as exc:
            raise MeterDataError(f"an INA3221 reading on the board was not a number ({exc}): check the board") from exc
        return Samples("power", np.array([stamp for stamp, _ in readings]), values)

    def channels(self, samples: Samples) -> list[str]:
        return select_rails(list(samples.channels), self.rails, self.total_rails, "INA3221 sysfs")

    def describe(self, samples: Samples) -> dict:
        return {
            "kind": self.name,
            "rails": self.channels(samples),
            "available_rails": list(samples.channels),
            "root": str(self.root),
        }
