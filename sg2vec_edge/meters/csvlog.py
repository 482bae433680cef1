"""An external power meter's log (CSV), described declaratively.

A format says how to find time and power in a row: the delimiter; the time column
and its format (Unix seconds, a strptime format in a time zone, or milliseconds
since the log's start plus a start time); and a power column, or voltage and
current columns, or a cumulative energy column, each with its unit. The meter's
clock is not the device's: ``offset_s`` is added to every meter time.
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass, fields
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

from ..energy import MeterDataError, Samples
from ..errors import UserError
from ..tomlfile import TOMLDecodeError, read_toml
from .base import Meter

_UNITS = {
    "W": 1.0,
    "mW": 1e-3,
    "V": 1.0,
    "mV": 1e-3,
    "A": 1.0,
    "mA": 1e-3,
    "J": 1.0,
    "mJ": 1e-3,
    "Wh": 3600.0,
    "mWh": 3.6,
}


@dataclass(frozen=True)
class CsvFormat:
    name: str
    delimiter: str = ","
    header: bool = True  # the first row names the columns
    key_value: bool = False  # rows of alternating name,value pairs (PTDaemon)
    time_column: str = "timestamp"
    # "epoch" (Unix s), "epoch_ms", "ms_since_start" (needs a start time), or strptime formats
    time_format: tuple[str, ...] = ("epoch",)
    time_zone: str = "UTC"  # for strptime times: "UTC", "local", or an offset like "+02:00"
    power_column: str | None = None
    power_unit: str = "W"
    voltage_column: str | None = None
    voltage_unit: str = "V"
    current_column: str | None = None
    current_unit: str = "A"
    energy_column: str | None = None  # cumulative
    energy_unit: str = "J"


PRESETS = {
    "generic": CsvFormat("generic", power_column="power"),
    # SPEC PTDaemon with a Yokogawa: Time,<date time.ms>,Watts,<W>,Volts,...; date order varies.
    "ptdaemon": CsvFormat(
        "ptdaemon",
        header=False,
        key_value=True,
        time_column="Time",
        time_format=("%m-%d-%Y %H:%M:%S.%f", "%m-%d-%Y %H:%M:%S"),
        time_zone="local",
        power_column="Watts",
    ),
    "ptdaemon-dmy": CsvFormat(
        "ptdaemon-dmy",
        header=False,
        key_value=True,
        time_column="Time",
        time_format=("%d-%m-%Y %H:%M:%S.%f", "%d-%m-%Y %H:%M:%S"),
        time_zone="local",
        power_column="Watts",
    ),
    # Monsoon via PyMonsoon: P = Main Voltage x Main current.
    "monsoon": CsvFormat(
        "monsoon",
        time_column="Time(ms)",
        time_format=("ms_since_start",),
        voltage_column="Main Voltage(V)",
        current_column="Main(mA)",
        current_unit="mA",
    ),
    # RDTech UM24C/UM25C via pyummeter.
    "um25c": CsvFormat(
        "um25c",
        delimiter=";",
        time_column="Date",
        time_format=("%Y-%m-%d %H:%M:%S.%f", "%Y-%m-%d %H:%M:%S"),
        time_zone="local",
        power_column="Power (W)",
    ),
}


def load_format(name_or_path: str) -> CsvFormat:
    """A preset by name, or a TOML file with the keys of :class:`CsvFormat`."""
    if name_or_path in PRESETS:
        return PRESETS[name_or_path]
    path = Path(name_or_path)
    if path.suffix != ".toml":
        raise UserError(
            f"unknown CSV format '{name_or_path}': choose one of {', '.join(PRESETS)} or give a format .toml file"
        )
    try:
        table = read_toml(path)
    except (OSError, TOMLDecodeError) as exc:
        raise UserError(f"cannot read CSV format file {path}: {exc}") from exc
    allowed = {f.name for f in fields(CsvFormat)}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise UserError(f"{path}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    if isinstance(table.get("time_format"), str):
        table["time_format"] = (table["time_format"],)
    return CsvFormat(**{"name": path.stem, **table, "time_format": tuple(table.get("time_format", ("epoch",)))})


def detect_format(path: Path) -> CsvFormat:
    """The preset whose layout the log's first line has."""
    try:
        with open(path, newline="") as handle:
            first = next((line.strip() for line in handle if line.strip()), "")
    except OSError as exc:
        raise MeterDataError(f"cannot read the meter log {path}: {exc.strerror}") from exc
    if not first:
        raise MeterDataError(f"the meter log {path} is empty: did the meter write during the run?")
    cells = [c.strip() for c in first.split(";" if ";" in first else ",")]
    if cells[0] == "Time" and "Watts" in cells:
        return PRESETS["ptdaemon"]
    if cells[0] == "Time(ms)":
        return PRESETS["monsoon"]
    if "Power (W)" in cells and "Date" in cells:
        return PRESETS["um25c"]
    if "timestamp" in cells and "power" in cells:
        return PRESETS["generic"]
    raise MeterDataError(
        f"{path}: the first line '{first[:60]}' matches no known log layout: "
        f"name it with --csv-format ({', '.join(PRESETS)}, or a format .toml file)"
    )


def _zone(spec: str):
    if spec == "UTC":
        return timezone.utc
    if spec == "local":
        return None
    sign = -1 if spec.startswith("-") else 1
    hours, _, minutes = spec.lstrip("+-").partition(":")
    return timezone(sign * timedelta(hours=int(hours), minutes=int(minutes or 0)))


def _time_s(text: str, fmt: CsvFormat, start_s: float | None) -> float:
    kind = fmt.time_format[0]
    if kind == "epoch":
        return float(text)
    if kind == "epoch_ms":
        return float(text) / 1000.0
    if kind == "ms_since_start":
        return start_s + float(text) / 1000.0
    for pattern in fmt.time_format:
        try:
            stamp = datetime.strptime(text.strip(), pattern)
        except ValueError:
            continue
        zone = _zone(fmt.time_zone)
        return (stamp.replace(tzinfo=zone) if zone else stamp.astimezone()).timestamp()
    raise ValueError(f"time '{text}' matches none of {', '.join(fmt.time_format)}")


def _rows(path: Path, fmt: CsvFormat) -> list[dict]:
    with open(path, newline="") as handle:
        reader = csv.reader(handle, delimiter=fmt.delimiter)
        rows = [[c.strip() for c in row] for row in reader if any(c.strip() for c in row)]
    if fmt.key_value:
        return [dict(zip(row[0::2], row[1::2])) for row in rows]
    if not fmt.header:
        raise UserError(f"CSV format {fmt.name}: a log without a header needs key_value rows")
    header, body = rows[0] if rows else [], rows[1:]
    return [dict(zip(header, row)) for row in body]


def parse_log(path: str | Path, fmt: CsvFormat, offset_s: float = 0.0, start_s: float | None = None) -> Samples:
    """Samples (host clock = meter clock + ``offset_s``) from a whole log."""
    path = Path(path)
    if fmt.time_format[0] == "ms_since_start" and start_s is None:
        raise UserError(
            f"the {fmt.name} log counts milliseconds from its start: give its start time "
            "with --csv-start (Unix seconds)"
        )
    try:
        rows = _rows(path, fmt)
    except OSError as exc:
        raise MeterDataError(f"cannot read the meter log {path}: {exc.strerror}") from exc
    if not rows:
        raise MeterDataError(f"the meter log {path} has no data rows: did the meter write during the run?")
    times, values = [], []
    for number, row in enumerate(rows, start=2 if fmt.header else 1):
        try:
            times.append(_time_s(row[fmt.time_column], fmt, start_s) + offset_s)
            if fmt.power_column:
                values.append(float(row[fmt.power_column]) * _UNITS[fmt.power_unit])
            elif fmt.voltage_column and fmt.current_column:
                values.append(
                    float(row[fmt.voltage_column])
                    * _UNITS[fmt.voltage_unit]
                    * float(row[fmt.current_column])
                    * _UNITS[fmt.current_unit]
                )
            else:
                values.append(float(row[fmt.energy_column]) * _UNITS[fmt.energy_unit])
        except KeyError as exc:
            raise MeterDataError(
                f"{path} row {number} has no column {exc} (format {fmt.name}): check --csv-format"
            ) from None
        except (TypeError, ValueError) as exc:
            raise MeterDataError(f"{path} row {number} is malformed: {exc}") from None
    order = np.argsort(np.array(times), kind="stable")
    channel = "energy" if fmt.energy_column and not fmt.power_column else "power"
    data = {channel: np.array(values)[order]}
    if channel == "energy":
        return Samples("counter", np.array(times)[order], data)  # a log's counter does not wrap
    return Samples("power", np.array(times)[order], data)


class CsvMeter(Meter):
    """Reads the log when the session stops, so the external meter may write it
    live during the run, or the log may come afterwards (``sg2vec-edge energy``)."""

    name = "csv"

    def __init__(
        self, path: str | Path, fmt: CsvFormat | None = None, offset_s: float = 0.0, start_s: float | None = None
    ):
        self.path, self.fmt, self.offset_s, self.start_s = Path(path), fmt, offset_s, start_s

    def unavailable(self) -> str | None:
        if not self.path.parent.is_dir():
            return f"the folder of the meter log {self.path} does not exist"
        return None

    def start(self) -> None:
        pass

    def read(self) -> Samples:
        """The whole log as it is now."""
        if not self.path.is_file():
            raise MeterDataError(f"no meter log at {self.path}: start the external meter's logging first")
        self.fmt = self.fmt or detect_format(self.path)
        return parse_log(self.path, self.fmt, self.offset_s, self.start_s)

    def stop(self, grace_s: float = 3.0) -> Samples:
        """The log once it reaches past now (a live meter writes a little behind),
        or as it is after ``grace_s``."""
        ended, deadline = time.time(), time.monotonic() + grace_s
        while True:
            try:
                samples = self.read()
                if samples.times_s[-1] > ended or time.monotonic() >= deadline:
                    return samples
            except MeterDataError:
                if time.monotonic() >= deadline:
                    raise
            time.sleep(0.05)

    def describe(self, samples: Samples) -> dict:
        return {
            "kind": "csv",
            "rails": list(samples.channels),
            "path": str(self.path),
            "format": self.fmt.name,
            "offset_s": self.offset_s,
            "start_s": self.start_s,
        }
