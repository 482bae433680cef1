"""The formats of external power meters' CSV logs, described declaratively: the
presets and a format file's (TOML) checks.

A format says how to find time and power in a row: the delimiter; the time column
and its format (Unix seconds, a strptime format in a time zone, or milliseconds
since the log's start plus a start time); and a power column, or voltage and
current columns, or a cumulative energy column, each with its unit.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import timedelta, timezone
from pathlib import Path
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from ..errors import UserError, first_line
from ..util.tomlfile import TomlError, read_toml
from ..util.typed import read_table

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
    time_zone: str = "UTC"  # for strptime times: "UTC", "local", an offset like "+02:00", or a zone name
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


_QUANTITIES = {"power": ("W", "mW"), "voltage": ("V", "mV"), "current": ("A", "mA"), "energy": ("J", "mJ", "Wh", "mWh")}
_TIME_KINDS = ("epoch", "epoch_ms", "ms_since_start")


def _check_format(fmt: CsvFormat, where: str) -> CsvFormat:
    """Refuse a format whose values cannot describe a log (the types are checked on reading)."""
    if len(fmt.delimiter) != 1:
        raise UserError(f"{where}: delimiter must be one character, not {fmt.delimiter!r}")
    if not fmt.time_format:
        raise UserError(f"{where}: time_format must name at least one format")
    kinds = [k for k in fmt.time_format if k in _TIME_KINDS]
    if kinds and len(fmt.time_format) > 1:
        raise UserError(f"{where}: time_format {kinds[0]} must be the only time format")
    if not kinds and not all("%" in k for k in fmt.time_format):
        raise UserError(
            f"{where}: time_format must be one of {', '.join(_TIME_KINDS)} or strptime patterns such as "
            f"'%Y-%m-%d %H:%M:%S', not {list(fmt.time_format)}"
        )
    _zone(fmt.time_zone, where)
    for quantity, units in _QUANTITIES.items():
        unit = getattr(fmt, f"{quantity}_unit")
        if unit not in units:
            raise UserError(f"{where}: {quantity}_unit must be one of {', '.join(units)}, not {unit!r}")
    sources = [bool(fmt.power_column), bool(fmt.voltage_column and fmt.current_column), bool(fmt.energy_column)]
    if sources.count(True) != 1 or bool(fmt.voltage_column) != bool(fmt.current_column):
        raise UserError(
            f"{where}: name exactly one of power_column, voltage_column with current_column, or energy_column"
        )
    return fmt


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
        table = read_toml(path, "CSV format file")
    except TomlError as exc:
        raise UserError(f"cannot read CSV format file {path}: {first_line(exc)}") from exc
    if isinstance(table.get("time_format"), str):  # one format may be written without brackets
        table["time_format"] = [table["time_format"]]
    return _check_format(
        CsvFormat(**{"name": path.stem, **read_table(table, CsvFormat, str(path), given=("name",))}), str(path)
    )


_OFFSET = re.compile(r"([+-])(\d{2}):?(\d{2})?")


def _zone(spec: str, where: str = "the CSV format"):
    """The tzinfo of a format's ``time_zone``: UTC, an offset, an IANA name, or None
    for the host's local time."""
    if spec == "UTC":
        return timezone.utc
    if spec == "local":
        return None
    offset = _OFFSET.fullmatch(spec)
    if offset:
        sign = -1 if offset.group(1) == "-" else 1
        return timezone(sign * timedelta(hours=int(offset.group(2)), minutes=int(offset.group(3) or 0)))
    try:
        return ZoneInfo(spec)
    except (ValueError, ZoneInfoNotFoundError):
        raise UserError(
            f"{where}: time_zone must be UTC, local, an offset such as +02:00, or a zone name such as "
            f"Europe/Berlin, not {spec!r}"
        ) from None
