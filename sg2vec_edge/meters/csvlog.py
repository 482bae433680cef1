"""An external power meter's log (CSV), read by its format (``csvformat``) into
samples, here or from a board. The meter's clock is not the device's: ``offset_s`` is
added to every meter time.
"""

from __future__ import annotations

import csv
import io
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from ..errors import MeterDataError, UserError, first_line
from ..util.typed import finite_number
from .base import Meter
from .csvformat import _UNITS, PRESETS, CsvFormat, _zone
from .energy import Samples


def _text(path: Path) -> str:
    try:
        with open(path, newline="") as handle:
            return handle.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise _unreadable(path, exc) from exc


def detect_format(path: Path) -> CsvFormat:
    """The preset whose layout the log's first line has."""
    return format_of(_text(path), path)


def format_of(text: str, where: str | Path) -> CsvFormat:
    """The preset whose layout the first line of ``text`` (the log ``where``) has."""
    first = next((line.strip() for line in text.splitlines() if line.strip()), "")
    if not first:
        raise MeterDataError(f"the meter log {where} is empty: did the meter write during the run?")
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
        f"{where}: the first line '{first[:60]}' matches no known log layout: "
        f"name it with --csv-format ({', '.join(PRESETS)}, or a format .toml file)"
    )


def _instant(stamp: datetime, zone) -> float:
    """Unix time of a wall-clock reading in ``zone`` (None: the host's local time);
    refuses a reading that names two instants (the hour repeated when clocks go back)
    or none (the hour skipped when they go forward), which a log cannot resolve."""
    earlier, later = (stamp.replace(tzinfo=zone, fold=fold).timestamp() for fold in (0, 1))
    if earlier != later:
        what = "occurs twice" if earlier < later else "does not exist"
        raise ValueError(
            f"local time {stamp} {what} in {zone or 'the local time zone'} (a daylight-saving change): "
            "log in UTC or Unix time, or give a fixed offset as time_zone"
        )
    return earlier


def _number(text: str) -> float:
    return finite_number(float(text), f"time {text!r}", ValueError)


def _time_s(text: str, fmt: CsvFormat, start_s: float | None) -> float:
    kind = fmt.time_format[0]
    if kind == "epoch":
        return _number(text)
    if kind == "epoch_ms":
        return _number(text) / 1000.0
    if kind == "ms_since_start":
        return start_s + _number(text) / 1000.0
    for pattern in fmt.time_format:
        try:
            stamp = datetime.strptime(text.strip(), pattern)
        except ValueError:
            continue
        return _instant(stamp, _zone(fmt.time_zone))
    raise ValueError(f"time '{text}' matches none of {', '.join(fmt.time_format)}")


def _unreadable(path: Path, exc: Exception) -> MeterDataError:
    if isinstance(exc, OSError):
        return MeterDataError(f"cannot read the meter log {path}: {exc.strerror or first_line(exc)}")
    return MeterDataError(f"the meter log {path} is not a text CSV file ({first_line(exc)}): give the meter's CSV log")


def _rows(text: str, fmt: CsvFormat) -> list[dict]:
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=fmt.delimiter)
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
    _needs_start(fmt, start_s)
    return parse_text(_text(path), fmt, path, offset_s, start_s)


def _needs_start(fmt: CsvFormat, start_s: float | None) -> None:
    if fmt.time_format[0] == "ms_since_start" and start_s is None:
        raise UserError(
            f"the {fmt.name} log counts milliseconds from its start: give its start time "
            "with --csv-start (Unix seconds)"
        )


def parse_text(
    text: str, fmt: CsvFormat, path: str | Path, offset_s: float = 0.0, start_s: float | None = None
) -> Samples:
    """Samples from the text of a whole log (read here, or on a board), named ``path`` in errors."""
    _needs_start(fmt, start_s)
    try:
        rows = _rows(text, fmt)
    except csv.Error as exc:
        raise _unreadable(path, exc) from exc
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
        if len(times) > 1 and not times[-1] > times[-2]:
            # Never sorted: a clock that steps back (NTP, a daylight-saving change read
            # as local time) would pair readings with the wrong instants.
            raise MeterDataError(
                f"{path} row {number}: its time {times[-1] - offset_s:.3f} is not after the previous row's "
                f"({times[-2] - offset_s:.3f}): the meter's clock stepped back or repeated a reading; "
                "fix or re-record the log"
            )
    channel = "energy" if fmt.energy_column else "power"
    kind = "counter" if channel == "energy" else "power"  # a log's counter does not wrap
    return Samples(kind, np.array(times), {channel: np.array(values)}, clock="wall")


# How long ``stop`` waits for a live meter's log to reach past the run's end: meters
# write a little behind.
GRACE_S = 3.0


class CsvMeter(Meter):
    """Reads the log when the session stops, so the external meter may write it
    live during the run (waiting up to ``grace_s`` for it to reach past the end), or
    the log may come afterwards (``sg2vec-edge energy``)."""

    name = "csv"
    covers = ("cpu", "gpu")  # whatever supply the external meter sits on: the whole board, as the paper measured

    def __init__(
        self,
        path: str | Path,
        fmt: CsvFormat | None = None,
        offset_s: float = 0.0,
        start_s: float | None = None,
        grace_s: float = GRACE_S,
    ):
        self.path, self.fmt, self.offset_s, self.start_s, self.grace_s = Path(path), fmt, offset_s, start_s, grace_s

    def unavailable(self) -> str | None:
        """Checked before the idle window: the log may not exist yet (a live meter
        starts it during the run), but one that cannot become a readable file fails now."""
        if not self.path.parent.is_dir():
            return f"the folder of the meter log {self.path} does not exist"
        if self.path.exists():
            if not self.path.is_file():
                return f"the meter log {self.path} is not a file: give the path of the meter's CSV log"
            try:
                with open(self.path, "rb") as handle:
                    handle.read(1)
            except OSError as exc:
                return f"cannot read the meter log {self.path}: {exc.strerror}"
        return None

    def start(self) -> None:
        pass

    def read(self) -> Samples:
        """The whole log as it is now."""
        if not self.path.is_file():
            raise MeterDataError(f"no meter log at {self.path}: start the external meter's logging first")
        self.fmt = self.fmt or detect_format(self.path)
        return parse_log(self.path, self.fmt, self.offset_s, self.start_s)

    def stop(self) -> Samples:
        """The log once it reaches past now, or as it is after ``grace_s``."""
        ended, deadline = time.time(), time.monotonic() + self.grace_s
        while True:
            try:
                samples = self.read()
                if samples.times_s[-1] > ended or time.monotonic() >= deadline:
                    return samples
            except MeterDataError:
                if time.monotonic() >= deadline:
                    raise
            time.sleep(0.05)

    def sampling(self) -> dict:
        return {"log": str(self.path), "grace_s": self.grace_s}

    def parse(self, record: dict) -> Samples:
        """The log as the board read it, with the board's wall clock as the windows have it."""
        where = f"{self.path} (read from the board)"
        self.fmt = self.fmt or format_of(record["log"], where)
        return parse_text(record["log"], self.fmt, where, self.offset_s, self.start_s)

    def describe(self, samples: Samples) -> dict:
        return {
            "kind": "csv",
            "rails": list(samples.channels),
            "path": str(self.path),
            "format": self.fmt.name,
            "offset_s": self.offset_s,
            "start_s": self.start_s,
        }
