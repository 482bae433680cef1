"""Reaching a board: ``--remote``'s route, the first commands that find the board's
folder and Python, the board side put there, and what the board is (its facts)."""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path

from ... import board as board_side
from ...errors import RemoteError, telling_line
from ...util.versions import parse_version
from .ssh import Connection, quoted
from .transport import JOB_LIMIT_S, Board

# The board's folder, unless --remote-dir: under the remote user's cache folder.
CACHE_FOLDER = "sg2vec-edge/board"
SUPERVISOR_PYTHON = (3, 5)  # the DRIVE PX 2's Ubuntu 16.04
_ENV_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def parse_env(values: list[str]) -> dict[str, str]:
    """``--remote-env NAME=VALUE`` options, checked."""
    env = {}
    for value in values:
        name, sign, text = value.partition("=")
        if not sign or not _ENV_NAME.match(name):
            raise RemoteError(f"--remote-env takes NAME=VALUE, e.g. LD_LIBRARY_PATH=/usr/local/lib, not '{value}'")
        env[name] = text
    return env


@dataclass(frozen=True)
class Route:
    """How to reach the boards: ``--remote`` (each an ssh destination), ``--ssh-config``,
    ``--remote-dir``, ``--remote-env``, ``--remote-python``."""

    destinations: tuple[str, ...]
    ssh_config: Path | None
    folder: str | None
    env: dict
    python: str


# What the first command on a board prints, each line marked so that what its login
# shell prints too is left aside: its login folder, its cache folder, its Python's version.
_MARK = "sg2vec-edge:"
_WHERE = f'printf "{_MARK}%s\\n" "$PWD" "${{XDG_CACHE_HOME:-$HOME/.cache}}"'
_VERSION = f'printf "{_MARK}"; exec "$@" -c "import sys; print(sys.version.split()[0])"'


def _marked(done, count: int, destination: str) -> list[str]:
    """The ``count`` marked lines of what a first command printed."""
    marked = [line[len(_MARK) :] for line in done.stdout.splitlines() if line.startswith(_MARK)]
    if len(marked) != count:
        raise RemoteError(
            f"{destination} did not run a POSIX shell command ({telling_line(done.stderr)}): check its login shell"
        )
    return marked


def _on_board_path(path: str, login: str) -> str:
    """``path`` as the board's commands see it from its folder: relative ones (``venv/bin/python3``,
    ``~/x``) taken from the login folder, as a user typing them there means them."""
    if path.startswith("~/"):
        return f"{login}/{path[2:]}"
    if "/" in path and not path.startswith("/"):
        return f"{login}/{path}"
    return path


def open_board(connection: Connection, route: "Route", progress) -> Board:
    """Connect, find the board's folder and Python, put the supervisor there and read
    what the board is."""
    destination, env = connection.destination, route.env
    try:
        progress(f"{destination}: connecting over SSH")
        connection.open()
        where = _marked(connection.run(f"sh -c {shlex.quote(_WHERE)}"), 2, destination)
        login, cache = where
        python = _on_board_path(route.python, login)
        env_words = ["env", *(f"{k}={v}" for k, v in env.items())]
        done = connection.run(f"sh -c {shlex.quote(_VERSION)} sh {quoted([*env_words, python])}")
        (said,) = _marked(done, 1, destination)
        version = parse_version(said)
        if version is None:
            raise RemoteError(
                f"{destination} has no Python '{route.python}' ({telling_line(done.stderr)}): install python3 on the "
                "board (apt-get install python3), or name its Python with --remote-python"
            )
        if version[:2] < SUPERVISOR_PYTHON:
            raise RemoteError(
                f"{route.python} on {destination} is Python {said}: the board side needs Python 3.5 or later; "
                "name another with --remote-python"
            )
        wanted = _on_board_path(route.folder, login) if route.folder else f"{cache}/{CACHE_FOLDER}"
        made = connection.run(f"mkdir -p -- {shlex.quote(wanted)} && cd -- {shlex.quote(wanted)} && pwd -P")
        if made.returncode != 0 or not made.stdout.strip():
            raise RemoteError(
                f"{destination}: cannot make the folder {wanted} ({telling_line(made.stderr)}): give another --remote-dir"
            )
        folder = made.stdout.strip().splitlines()[-1]
        board = Board(destination, connection, folder, env, python, str(route.ssh_config) if route.ssh_config else None)
        board.sync({f"board/{name}": Path(board_side.FOLDER) / name for name in board_side.SUPERVISOR})
        board.host = _host(board.job({"do": "facts"}, "reading what the board is", JOB_LIMIT_S), said)
        return board
    except BaseException:
        connection.close()
        raise


def _host(facts: dict, python: str) -> dict:
    """The profile's ``host`` of a board: what its supervisor read (each fact may be missing)."""
    host = {k: v for k, v in facts.items() if k != "schema"}
    host["versions"] = {"python": python}
    return host
