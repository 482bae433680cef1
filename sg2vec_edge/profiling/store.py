"""Profiles: the schema and its history, the profile every command reads (``Profile``),
and its files: read with every field the commands use checked (``validation``),
written whole (a temporary file, then a link or rename), never over another profile;
the profiles of one run all, or none."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from ..errors import ProfileError, UserError
from ..meters.energy import Samples, Window
from ..util.files import cannot, create_folder, path_kind, read_json, staged, write_all, write_atomic
from .validation import validate

# The schema's history: /1, the first, kept no meter samples; /2 keeps them (the power
# of its windows can be drawn and checked again). An old file is read as the current
# schema with what it lacked as null (``Profile.schema`` still says which it was), and
# written back as the current.
PROFILE_SCHEMA = "sg2vec-edge.profile/2"
OLD_SCHEMAS = ("sg2vec-edge.profile/1",)


@dataclass(frozen=True)
class Ait:
    """The average inference time and its spread, in ms (None where unknown: the paper
    gave means only)."""

    mean: float
    p50: float | None = None
    p90: float | None = None
    p99: float | None = None
    std: float | None = None
    n: int | None = None  # timed queries


class Profile(Mapping):
    """One profile, as every command reads it: its figures by attribute; as a mapping,
    the file's JSON (what ``_text`` writes). Built by ``session.profile_of`` (or read by
    ``load_profile``, checked); a change is a new profile (``replace``)."""

    def __init__(self, fields: Mapping):
        self._fields = dict(fields)

    def __getitem__(self, key: str):
        return self._fields[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._fields)

    def __len__(self) -> int:
        return len(self._fields)

    def replace(self, **changes) -> Profile:
        return Profile({**self._fields, **changes})

    def _part(self, key: str) -> dict:
        """A table of the profile, empty where it has none."""
        return self._fields.get(key) or {}

    @property
    def schema(self) -> str:
        return self._fields.get("schema", PROFILE_SCHEMA)

    @property
    def model(self) -> str:
        return self._fields["model"]

    @property
    def runtime(self) -> str:
        return self._fields["runtime"]

    @property
    def target(self) -> str:
        return self._fields["target"]

    @property
    def target_label(self) -> str:
        """The target as the table names it: a board's with its destination."""
        return self._fields.get("target_label") or self.target

    @property
    def quoted(self) -> bool:
        """The paper's figures (a reference profile), not a measurement."""
        return bool(self._fields.get("reference"))

    @property
    def reference_label(self) -> str | None:
        """Where a paper's figure was quoted from; None for a measured profile."""
        return self._part("reference").get("label")

    @property
    def ait(self) -> Ait:
        ait = self._fields["ait_ms"]
        return Ait(ait["mean"], *(ait.get(key) for key in ("p50", "p90", "p99", "std", "n")))

    @property
    def latencies_ns(self) -> list[int] | None:
        return self._fields.get("latencies_ns")

    @property
    def warmup_latencies_ns(self) -> list[int] | None:
        return self._part("warmup").get("latencies_ns")

    @property
    def size_kb(self) -> float | None:
        return self._fields.get("size_kb")

    @property
    def power_w(self) -> dict | None:
        """idle, run and net watts; None without a meter."""
        return self._fields.get("power_w")

    @property
    def energy_per_frame_mj(self) -> dict | None:
        """gross and net mJ per frame; None without a meter."""
        return self._fields.get("energy_per_frame_mj")

    @property
    def meter_kind(self) -> str:
        return self._part("meter").get("kind", "none")

    @property
    def rails(self) -> list[str]:
        return self._part("meter").get("rails", [])

    @property
    def samples(self) -> Samples | None:
        """The meter's samples over both windows; None where not kept (schema /1, no meter)."""
        kept = self._fields.get("meter_samples")
        return None if kept is None else Samples.from_dict(kept)

    @property
    def windows(self) -> dict[str, Window]:
        return {name: Window.from_dict(name, window) for name, window in self._part("windows").items()}

    @property
    def cpu(self) -> str:
        return self._part("host").get("cpu", "?")

    @property
    def threads(self) -> int | None:
        return self._part("timing").get("intra_op_threads")

    @property
    def providers(self) -> list[str]:
        return self._fields.get("providers") or []

    @property
    def fp16(self) -> bool:
        """TensorRT ran in FP16 (trtexec --fp16)."""
        return bool(self._part("trtexec").get("fp16"))

    @property
    def on_board(self) -> bool:
        """Measured on a board over SSH (``profile --remote``)."""
        return bool(self._fields.get("remote"))

    @property
    def untrained(self) -> bool:
        return (self._part("artifact").get("weights") or {}).get("kind") == "untrained"

    @property
    def warnings(self) -> list[str]:
        return self._fields.get("warnings", [])


def _upgraded(path: Path, profile) -> dict:
    """``profile`` with what the current schema has: an old one gains what it lacked,
    as null (its ``schema`` stays the old one; it is written back as the current)."""
    schema = profile.get("schema") if isinstance(profile, dict) else None
    if schema in OLD_SCHEMAS:
        return {**profile, "meter_samples": None}
    if schema != PROFILE_SCHEMA:
        raise ProfileError(f"{path} is not a {PROFILE_SCHEMA} profile: give a file written by 'sg2vec-edge profile'")
    return profile


def load_profile(path: str | Path) -> Profile:
    path = Path(path)
    return Profile(validate(path, _upgraded(path, read_json(path, "profile"))))


def _text(profile: Mapping) -> str:
    """The file of ``profile``, in the current schema (one read from an old file holds
    what the current one has). allow_nan=False: NaN is not JSON, and no profile number
    may be NaN or inf."""
    return json.dumps({**profile, "schema": PROFILE_SCHEMA}, indent=1, sort_keys=True, allow_nan=False) + "\n"


def write_profiles(profiles: list[Profile], out_dir: Path) -> list[Path]:
    """Write every one of ``profiles`` as a new file in ``out_dir``, or none: each is
    staged whole in a temporary file first, then all are put in place; a failure takes
    back the ones already placed. Never over an existing profile."""
    try:
        created = create_folder(out_dir)
    except OSError as exc:
        raise cannot("create", out_dir, exc, "choose another --out") from exc
    stems = [
        f"{p.model}-{p.runtime}-{p.target}-" + time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(p.windows["run"].start_s))
        for p in profiles
    ]
    return write_all(
        out_dir,
        [_text(p) for p in profiles],
        lambda temporary, number: _place_new(temporary, out_dir, stems[number]),
        created,
        ".profile-",
        "write a profile into",
    )


# What link() gives on a filesystem without hard links (vfat, exFAT: a board's SD
# card or USB stick).
_NO_LINKS = (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.ENOSYS)


def _place_new(temporary: str, out_dir: Path, stem: str) -> Path:
    """``temporary`` under the first free name ``stem[-N].json``."""
    names = [out_dir / (f"{stem}.json" if n == 1 else f"{stem}-{n}.json") for n in range(1, 1000)]
    placed = _place(temporary, names)
    if placed is None:
        raise UserError(f"too many profiles named {stem}* in {out_dir}")
    return placed


def _place(temporary: str, names: list[Path]) -> Path | None:
    """``temporary`` under the first of ``names`` that is free (None if none is):
    linked, which fails rather than replace; where the filesystem has no links, the
    name is taken by an exclusive create and the whole file renamed onto it."""
    for final in names:
        try:
            os.link(temporary, final)
            return final
        except FileExistsError:
            continue
        except OSError as exc:
            if exc.errno not in _NO_LINKS:
                raise cannot("write", final, exc) from exc
        try:
            os.close(os.open(final, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            continue
        except OSError as exc:
            raise cannot("write", final, exc) from exc
        try:
            os.replace(temporary, final)
        except OSError as exc:
            final.unlink()
            raise cannot("write", final, exc) from exc
        return final
    return None


def check_new(path: Path) -> None:
    """Refuse a path that exists: a second version of a profile never replaces a file."""
    if path_kind(path, "--out") != "missing":
        raise UserError(f"{path} exists: --out writes a new file, never over one; choose another name")


def write_updated(profile: Profile, path: Path, new: bool) -> None:
    """``profile`` into ``path`` whole (filling in power afterwards): over the profile it
    was read from, or, if ``new``, as a new file, never over one that exists."""
    if not path.parent.is_dir():
        raise UserError(f"no folder {path.parent} for {path}: create it or choose another --out")
    if not new:
        write_atomic(path, _text(profile))
        return
    check_new(path)
    temporary = staged(path.parent, _text(profile), ".profile-")
    try:
        if _place(temporary, [path]) is None:  # made since it was checked
            check_new(path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
