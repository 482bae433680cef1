"""What the command line accepts: one validator factory for numbers (typed, finite,
within their range, checked where they enter), the CPU list, the parser that answers
a bad argument in one line, and the option groups several commands share."""

from __future__ import annotations

import argparse
import ipaddress
import os
import re
from pathlib import Path

from ..errors import UserError
from ..meters import MeterOptions
from ..models import registry
from ..profiling.remote.connect import Route, parse_env
from ..profiling.remote.ssh import checked_destination
from ..profiling.runners import BOARD_RUNTIMES
from ..util.files import path_kind
from ..util.typed import is_number
from ..util.workers import Workers

PROG = "sg2vec-edge"


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as for every user error
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def number(
    kind: type = float,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    unit: str = "",
    why: str = "",
):
    """An argparse type: a finite ``kind`` (float, or int for a whole number) of at
    least ``low`` (more than it, with ``low_open``) and at most ``high``; ``why`` says
    what a value above ``high`` would mean."""
    noun = "whole number" if kind is int else "number"

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not a {noun}") from None
        if not is_number(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, not {text}")
        unit_ = f" {unit}" if unit else ""
        shown = str if kind is int else lambda bound: f"{bound:g}"  # 2147483647, not 2.14748e+09
        if why and high is not None and value > high:
            raise argparse.ArgumentTypeError(f"{text} is more than {shown(high)}{unit_}: {why}")
        if (low is not None and (value <= low if low_open else value < low)) or (high is not None and value > high):
            lowest = f"more than {shown(low)}" if low_open else f"at least {shown(low)}"
            if high is None or why:
                wanted = lowest
            elif unit:  # a quantity: said in words
                wanted = f"{lowest} and at most {shown(high)}"
            else:
                wanted = f"in {'(' if low_open else '['}{shown(low)}, {shown(high)}]"
            raise argparse.ArgumentTypeError(f"must be {wanted}{unit_}, got {text}")
        return value + 0 if kind is float else value  # -0.0 as 0.0: "-0" is no other number

    return parse


def usable_cpus() -> list[int]:
    """The CPUs this process may run on (its affinity, which a container or taskset narrows)."""
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))


def cpu_list(text: str) -> tuple[int, ...]:
    try:
        cpus = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a comma-separated list of CPU numbers") from None
    usable = usable_cpus()
    outside = [c for c in cpus if c not in usable]
    if outside:
        raise argparse.ArgumentTypeError(
            f"CPU {outside[0]} is not one this process may use ({', '.join(map(str, usable))})"
        )
    return cpus


def threads(text: str) -> int:
    """A thread count from 1 to the CPUs this process may use: more only contend for
    them (and 100,000 threads would never start)."""
    return number(int, 1, len(usable_cpus()), why="more threads than the CPUs this process may use only contend")(text)


def worker_count(text: str) -> int:
    """``auto`` (one per CPU this process may use) or a whole number up to that many:
    more processes only contend for the CPUs."""
    cpus = len(usable_cpus())
    if text == "auto":
        return cpus
    return number(int, 1, cpus, why="more worker processes than the CPUs this process may use only contend")(text)


# The transports of distributed a client reaches a scheduler by (inproc is one process's own).
CLUSTER_SCHEMES = ("tcp", "tls", "ws", "wss")


def cluster_address(text: str) -> str:
    """A Dask scheduler's address: ``SCHEME://HOST:PORT`` (tcp, tls, ws, wss), or
    ``HOST:PORT`` for tcp; the port from 1 to 65535."""
    found = re.fullmatch(r"(?:([a-z]+)://)?(\[[0-9a-fA-F:]+\]|[^\s:/\[\]]+):(\d{1,5})", text)
    if not found or (found[1] or "tcp") not in CLUSTER_SCHEMES or not 1 <= int(found[3]) <= 65535:
        raise argparse.ArgumentTypeError(
            f"'{text[:80]}' is not a Dask scheduler address such as tcp://HOST:8786 "
            f"({', '.join(CLUSTER_SCHEMES)}; a port from 1 to 65535)"
        )
    reason = host_problem(found[2])
    if reason:
        raise argparse.ArgumentTypeError(f"'{text[:80]}' is not a Dask scheduler address: its host {reason}")
    return text if found[1] else f"tcp://{text}"


def host_problem(host: str) -> str | None:
    """What a resolver would refuse in ``host`` (a name, an IPv4 address or a bracketed
    IPv6 one), said as ``host ...``'s end; None where it would take it."""
    if host.startswith("["):
        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            return f"{host} is not an IPv6 address"
        return None
    labels = host.removesuffix(".").split(".")
    if len(host) > 253 or any(not 1 <= len(label) <= 63 for label in labels):
        return f"{host[:80]} is no name a resolver takes: its parts, between dots, are 1 to 63 characters, 253 in all"
    try:
        host.encode("idna")
    except UnicodeError as exc:
        return f"{host[:80]} is no name a resolver takes ({exc})"
    return None


def add_workers(parser: argparse.ArgumentParser, what: str) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=worker_count,
        metavar="N",
        help=f"local processes that run {what} (default 1; auto: one per CPU this process may use); the output is "
        "the same bytes whatever N",
    )
    where.add_argument(
        "--cluster",
        type=cluster_address,
        metavar="ADDRESS",
        help=f"run {what} on the Dask cluster whose scheduler is at ADDRESS (e.g. tcp://HOST:8786; its workers need "
        "this sg2vec-edge installed: pip install 'sg2vec-edge[cluster]')",
    )


def chosen_workers(args) -> Workers:
    # --workers has no default for argparse, which would take a given "1" for none and
    # let it pass beside --cluster.
    return Workers(args.workers or 1, args.cluster)


def given_path(text: str) -> Path:
    """A path the OS can look at (not too long, no loop of links, no NUL); whether it
    must exist is for the command to say."""
    given = Path(text)
    try:
        path_kind(given)  # the walk to it meets any parent's error too
    except UserError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return given


def add_models(parser: argparse.ArgumentParser, all_too: bool = True, **options) -> None:
    """``--model``: one of the registry's models (or ``all`` of them)."""
    choices = (*registry.NAMES, "all") if all_too else registry.NAMES
    parser.add_argument("--model", choices=choices, **({"default": "all"} if all_too else {}), **options)


def chosen_models(name: str) -> tuple[str, ...]:
    return registry.NAMES if name == "all" else (name,)


def add_meter_options(parser: argparse.ArgumentParser) -> None:
    defaults = MeterOptions()
    group = parser.add_argument_group("meter options")
    group.add_argument(
        "--csv-format",
        help="the log's layout: generic, ptdaemon, ptdaemon-dmy, monsoon, um25c, "
        "or a format .toml file (default: detected from the first line)",
    )
    group.add_argument(
        "--csv-offset", type=number(), default=defaults.csv_offset_s, help="seconds to add to the meter's clock"
    )
    group.add_argument("--csv-start", type=number(), help="Unix time of the log's start (Monsoon's ms-since-start)")
    group.add_argument(
        "--tegrastats-interval",
        type=number(int, 1),
        default=defaults.tegrastats_interval_ms,
        help=f"ms (default {defaults.tegrastats_interval_ms})",
    )
    # Where a test puts its sysfs trees, and how long it lets a bad log be waited for.
    group.add_argument("--csv-grace", type=number(float, 0), default=defaults.csv_grace_s, help=argparse.SUPPRESS)
    group.add_argument("--rapl-root", default=defaults.rapl_root, help=argparse.SUPPRESS)
    group.add_argument("--rapl-dram", action="store_true", help="add the RAPL dram zones to the packages")
    group.add_argument("--ina3221-root", default=defaults.ina3221_root, help=argparse.SUPPRESS)


def meter_options(args, total_rails: tuple[str, ...] | None = None) -> MeterOptions:
    """The meter options given; ``total_rails`` the target's module-input rails, if a
    target is known."""
    defaults = MeterOptions()
    return MeterOptions(
        rails=tuple(args.rail),
        total_rails=defaults.total_rails if total_rails is None else tuple(total_rails),
        tegrastats_interval_ms=getattr(args, "tegrastats_interval", defaults.tegrastats_interval_ms),
        rapl_root=args.rapl_root,
        rapl_dram=args.rapl_dram,
        ina3221_root=args.ina3221_root,
        csv_format=args.csv_format,
        csv_offset_s=args.csv_offset,
        csv_start_s=args.csv_start,
        csv_grace_s=args.csv_grace,
    )


def remote_route(args) -> Route | None:
    """The boards to measure on (``--remote``), or None for this machine; the SSH
    options checked against what they go with."""
    given = [o for o, v in (("--ssh-config", args.ssh_config), ("--remote-dir", args.remote_dir),
                            ("--remote-env", args.remote_env), ("--remote-python", args.remote_python)) if v]  # fmt: skip
    if not args.remote:
        if given:
            raise UserError(f"{given[0]} says how to reach a board: it needs --remote DEST")
        return None
    if args.runtime not in BOARD_RUNTIMES:
        raise UserError(
            f"--runtime {args.runtime} runs PyTorch, which stays on the workstation: on a board, time "
            f"{', '.join(BOARD_RUNTIMES)}"
        )
    if args.cpus:
        raise UserError("--cpus pins this machine's CPUs, not a board's: leave it out with --remote")
    for destination in args.remote:
        checked_destination(destination)
    if args.remote_dir is not None and (not args.remote_dir or not args.remote_dir.isprintable()):
        raise UserError(f"--remote-dir {args.remote_dir!r} is not a folder's name: give one without control characters")
    if (args.remote_python or "").startswith("-"):
        raise UserError(
            f"--remote-python '{args.remote_python}' is not a program: give the board's Python, e.g. python3"
        )
    if len(set(args.remote)) != len(args.remote):
        raise UserError("--remote names a board twice: give each once")
    if args.ssh_config is not None and path_kind(args.ssh_config, "--ssh-config") != "file":
        raise UserError(f"--ssh-config {args.ssh_config} is not a file: give your ssh config's path")
    return Route(
        tuple(args.remote),
        args.ssh_config,
        args.remote_dir,
        parse_env(args.remote_env or []),
        args.remote_python or "python3",
    )
