"""TOML files (targets, CSV formats): the standard library's reader from Python 3.11,
the same parser as the tomli package on 3.10, behind one error for whatever the
document is wrong in."""

from __future__ import annotations

from pathlib import Path

from .files import read_input

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10 (JetPack 6)
    import tomli as tomllib


class TomlError(ValueError):
    """A document that is not UTF-8, not TOML, or nested deeper than the parser recurses."""


def read_toml(path: Path, what: str = "TOML file") -> dict:
    """The table of a TOML file (read as :func:`~.files.read_input` reads one); raises
    UserError for the file, TomlError for its content."""
    return parse_toml(read_input(path, what))


def parse_toml(content: bytes) -> dict:
    """The table of a TOML document (UTF-8, as TOML is); raises TomlError."""
    try:
        return tomllib.loads(content.decode())
    except UnicodeDecodeError as exc:
        raise TomlError(f"byte {exc.start} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise TomlError(str(exc)) from None
    except RecursionError:  # arrays or inline tables nested thousands deep
        raise TomlError("its arrays or tables nest deeper than a TOML file can be read") from None
