"""The signals that stop a run: Ctrl-C (SIGINT, to the terminal's whole process
group), a kill (SIGTERM) and a closed terminal (SIGHUP). While a command runs, SIGTERM
and SIGHUP raise ``Stopped`` as Ctrl-C raises KeyboardInterrupt, so that every way of
stopping ends the workers, the boards' sessions and the writes in the same order, and
the command exits 128 + the signal's number with one line (``cli``)."""

from __future__ import annotations

import contextlib
import signal
import threading

STOPPING = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread as Ctrl-C is."""

    def __init__(self, number: int):
        super().__init__(signal.Signals(number).name)
        self.number = number


def _stop(number, frame) -> None:
    raise Stopped(number)


@contextlib.contextmanager
def stopped_as_ctrl_c():
    """SIGTERM and SIGHUP raise ``Stopped`` while this runs (in the main thread only,
    where Python runs handlers); their handlers as they were afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {number: signal.signal(number, _stop) for number in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


@contextlib.contextmanager
def held():
    """Hold every stopping signal back while child processes are spawned, then deliver
    the first to this process. Blocked in this thread, so that the children inherit the
    mask (a worker ignores SIGINT and unblocks the others once it runs); deferred in
    Python too, as another thread (tqdm's monitor, torch's) may take the signal: raised
    inside ``Process.start``, it would leave a child reading its start data from a
    closed pipe (multiprocessing's EOFError traceback on stderr)."""
    caught: list[int] = []
    previous = {number: signal.signal(number, lambda number, _: caught.append(number)) for number in STOPPING}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, set(STOPPING))
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        # signal.signal runs the handlers of signals pending, ours included, before it swaps.
        for number, handler in previous.items():
            signal.signal(number, handler)
    if caught:
        signal.raise_signal(caught[0])
