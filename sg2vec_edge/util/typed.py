"""Declarative tables (target files, CSV formats) read into frozen dataclasses, with
types: every key is one the dataclass declares, every value has the declared type.

One reader for every such file, so a wrong type gets the same one-line answer
everywhere (file, key, what was found, what is wanted) instead of a traceback later.
"""

from __future__ import annotations

import json
import math
import types
import typing
from dataclasses import MISSING, fields, is_dataclass

from ..errors import UserError

_WANTED = {str: "a string", int: "a whole number", float: "a number", bool: "true or false"}
_PLURAL = {str: "strings", int: "whole numbers", float: "numbers", bool: "booleans"}


def is_number(value) -> bool:
    """A finite int or float from JSON or TOML (a bool is no number)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int past any float
        return False


def finite_number(value, where: str, error: type[Exception] = UserError) -> float:
    """``value`` as a float if it is a finite number (from JSON or TOML, or parsed from
    text), else ``error``: ``where`` must be a finite number, not what it is."""
    if not is_number(value):
        raise error(f"{where} must be a finite number, not {json.dumps(value)[:40]}")
    return float(value)


def _describe(value) -> str:
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    kind = {str: "a string", bool: "a boolean", int: "a whole number", float: "a number"}
    return f"{value!r} ({kind.get(type(value), type(value).__name__)})"


def _convert(value, hint, file: str, key: str, error: type[UserError]):
    """``value`` as ``hint`` (str, int, float, bool, tuple[X, ...], X | None, or a
    dataclass); raises ``error`` naming the file and the key."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return _convert(value, next(a for a in args if a is not type(None)), file, key, error)
    if is_dataclass(hint):
        if not isinstance(value, dict):
            raise error(f"{file}: {key} must be a table, not {_describe(value)}")
        return hint(**read_table(value, hint, file, error, prefix=f"{key}."))
    if origin is tuple:
        if not isinstance(value, list):
            raise error(f"{file}: {key} must be an array of {_PLURAL[args[0]]}, not {_describe(value)}")
        return tuple(_convert(item, args[0], file, f"{key}[{i}]", error) for i, item in enumerate(value))
    ok = isinstance(value, hint) and not (hint is int and isinstance(value, bool))
    if hint is float:
        ok = is_number(value)
        value = float(value) if ok else value
    if not ok:
        raise error(f"{file}: {key} must be {_WANTED[hint]}, not {_describe(value)}")
    return value


def read_table(
    table: dict, cls, file: str, error: type[UserError] = UserError, given: tuple[str, ...] = (), prefix: str = ""
) -> dict:
    """The keyword arguments of ``cls`` from ``table`` (read from ``file``); ``given``
    names fields the caller fills in, not read from the file."""
    declared = {f.name: f for f in fields(cls) if f.name not in given}
    hints = typing.get_type_hints(cls)
    unknown = sorted(set(table) - set(declared))
    if unknown:
        allowed = ", ".join(prefix + n for n in sorted(declared))
        raise error(f"{file}: unknown key(s) {', '.join(prefix + n for n in unknown)}; allowed: {allowed}")
    missing = sorted(prefix + n for n, f in declared.items() if n not in table and f.default is MISSING)
    if missing:
        raise error(f"{file}: missing key(s) {', '.join(missing)}")
    return {name: _convert(value, hints[name], file, prefix + name, error) for name, value in table.items()}
