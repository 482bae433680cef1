"""A meter sampled as it declares itself: a command that prints a line a sample
(tegrastats), or files polled (the INA3221 sysfs monitors), each line stamped with the
monotonic clock as it comes; started, its first line awaited, and stopped once a line
past the windows came. The same code on a board (the supervisor) and on the
workstation (``meters.base.Meter``), which parse the lines alike. Python 3.5's
standard library, no f-strings or annotations: a board's copy is this file."""

import glob
import json
import os

from . import children
from .facts import read_text
from .poller import Poller


class Silent(Exception):
    """The meter gave no line within ``waited_s``; ``status``: its exit status, where it ended."""

    def __init__(self, command, waited_s, status):
        self.command, self.waited_s, self.status = command, waited_s, status
        Exception.__init__(self, "{} printed nothing in {:.1f} s".format(command[0], waited_s))


class PolledFiles(object):
    """Files read every ``interval_s``, each reading a line: the files' texts as JSON
    (relative path -> text, null where unreadable), stamped with the monotonic clock."""

    def __init__(self, spec):
        root = spec["root"]
        files = sorted(set(f for p in spec["files"] for f in glob.glob(os.path.join(root, p))))
        self.poller = Poller(
            lambda: json.dumps(dict((os.path.relpath(f, root), read_text(f)) for f in files), sort_keys=True),
            spec["interval_s"],
        )
        self.poller.start()

    @property
    def lines(self):
        return list(zip(self.poller.times, self.poller.readings))

    def alive(self):
        return self.poller.alive()

    def stop(self, grace_s=0.0):
        self.poller.stop()


def start(spec, grace_s):
    """The meter of ``spec`` (``{"command": [...]}`` or ``{"poll": {...}}``, with
    ``first_line_s``) started, once it has given its first line: one that gives none
    is stopped (``grace_s`` to exit) and raises Silent, before any window."""
    lines = PolledFiles(spec["poll"]) if spec.get("poll") else children.Lines(spec["command"])
    if not children.first_line(lines, spec["first_line_s"]):
        status = None if lines.alive() else lines.process.returncode
        lines.stop(grace_s)
        raise Silent(spec.get("command") or ["the poll"], spec["first_line_s"], status)
    return lines


def stop(lines, spec, ended, grace_s):
    """Wait, up to the spec's ``tail_s``, for a line past ``ended`` (so that the last
    window is covered), then stop the meter: its lines, and its exit status where it
    ended by itself before being stopped."""
    children.line_past(lines, ended, spec["tail_s"])
    exited = None if lines.alive() else lines.process.returncode
    lines.stop(grace_s)
    return {"lines": lines.lines, "exited": exited}
