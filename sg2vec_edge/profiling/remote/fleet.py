"""Every board of a ``--remote`` run at once, each board's models one after another:
an error on one board, or Ctrl-C, SIGTERM or SIGHUP (``util.signals``), ends every
board's run."""

from __future__ import annotations

import shutil
import tempfile
import threading
from pathlib import Path

from ...errors import RemoteError
from ...meters import choose
from ..runners import RUNTIMES
from ..session import check_windows, profile_of
from ..store import Profile
from .connect import Route, open_board
from .measure import Work, measure, meter_reason, plan
from .ssh import Connection
from .transport import Board


def _profile_board(connection: Connection, route: Route, work: Work, progress, claim, scratch: Path) -> list[Profile]:
    """Every model of ``work`` measured on one board, in order: their profiles, its
    inputs made in ``scratch``. ``claim(board)`` refuses a board that another destination
    of the run also reaches."""
    board = open_board(connection, route, progress)
    claim(board)
    where = connection.destination
    meter, reason = choose(
        work.meter, work.target.power.meters, work.meter_options, work.device, lambda m: meter_reason(board, m), where
    )
    check_windows(meter, work.timing)
    tool = RUNTIMES[work.runtime].on_board.ready(board, work, progress)
    plans = []
    for name in work.names:
        (scratch / name).mkdir()
        plans.append(plan(board, name, work, scratch / name, tool))
    for each in plans:
        board.sync(each.run.files)
        if each.run.build:  # an engine built from the file just copied, outside the windows
            each.run.build(progress)
    progress(f"{where}: {reason}")
    profiles = []
    for each in plans:
        measured = measure(board, each, meter, work.timing, progress)
        host = dict(board.host, versions=dict(board.host["versions"], **_versions(measured.timed.facts)))
        on = {
            "remote": board.record(each.prepared.model, each.run.files),
            "target_label": f"{work.target.name} ({where})",
        }
        profiles.append(profile_of(each.prepared, measured, work.target, meter, reason, work.timing, host, on))
    return profiles


def _versions(facts: dict) -> dict:
    """The library versions a board's runtime reported of itself."""
    ran = facts.get("runner") or facts.get("harness") or {}
    versions = {ran["library"]: ran.get("library_version")} if ran.get("library") else {}
    if ran.get("numpy_version"):
        versions["numpy"] = ran["numpy_version"]
    if (facts.get("trtexec") or {}).get("version"):
        versions["tensorrt"] = facts["trtexec"]["version"]
    return versions


def profile_boards(route: Route, work: Work, progress) -> list[Profile]:
    """``work`` on every board of ``route`` at once, each board's models one after
    another: every profile, boards in the order given, or the first error. An error on
    one board, or Ctrl-C, ends every board's run (closing a connection ends what ran
    on that board)."""
    connections = [Connection(d, route.ssh_config) for d in route.destinations]
    results: dict[int, list] = {}
    errors: list[BaseException] = []
    lock = threading.Lock()
    claimed: dict[tuple, str] = {}

    def claim(board: Board) -> None:
        """One board's folder under two names would be measured twice at once, each run the other's load."""
        key = (board.host.get("machine_id") or board.host.get("hostname"), board.folder)
        with lock:
            other = claimed.setdefault(key, board.destination)
        if other != board.destination:
            raise RemoteError(
                f"{other} and {board.destination} are one board (machine id {key[0]}, folder {key[1]}): give it once"
            )

    def close_all() -> None:
        for connection in connections:
            connection.close()

    def work_on(index: int) -> None:
        try:
            scratch = Path(folder) / str(index)
            scratch.mkdir()
            results[index] = _profile_board(connections[index], route, work, progress, claim, scratch)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            with lock:
                errors.append(exc)
            close_all()

    threads = [threading.Thread(target=work_on, args=(i,), daemon=True) for i in range(len(connections))]
    # The inputs made here, in a folder this thread removes whatever happens to the boards' threads.
    folder = tempfile.mkdtemp(prefix="sg2vec-edge-board-")
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            while thread.is_alive():
                thread.join(0.1)  # a join with a timeout lets Ctrl-C reach this thread
    except BaseException:
        close_all()
        for thread in threads:
            thread.join(timeout=30)  # their sessions ended: they end at once (and are daemons if not)
        raise
    finally:
        close_all()
        shutil.rmtree(folder, ignore_errors=True)
    if errors:
        raise errors[0]
    return [profile for i in range(len(connections)) for profile in results[i]]
