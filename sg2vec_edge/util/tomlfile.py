"""TOML files (targets, CSV formats): the standard library's reader from Python 3.11,
the same parser as the tomli package on 3.10."""

from __future__ import annotations

from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10 (JetPack 6)
    import tomli as tomllib

TOMLDecodeError = tomllib.TOMLDecodeError


def read_toml(path: Path) -> dict:
    """The table of a TOML file; raises OSError, UnicodeDecodeError or TOMLDecodeError."""
    return parse_toml(path.read_bytes())


def parse_toml(content: bytes) -> dict:
    """The table of a TOML document (UTF-8, as TOML is); raises UnicodeDecodeError or TOMLDecodeError."""
    return tomllib.loads(content.decode())
