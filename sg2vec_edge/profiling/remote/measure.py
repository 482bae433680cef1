"""One model measured on a board: what every board measures (``Work``), whether its
meter samples there, the model's plan from its runtime's runner, and its windows done
by the board's supervisor, their raw data turned into a measurement here."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from ...errors import MeterDataError, RemoteError
from ...meters import MeterOptions
from ...meters.base import Meter, NullMeter
from ...meters.energy import Window
from ...targets import Target
from ..runners import RUNTIMES
from ..runners.plan import BoardRun
from ..session import Measured, Prepared, model_to_time
from ..timing import TimingSettings
from .ssh import quoted
from .transport import JOB_LIMIT_S, Board


@dataclass(frozen=True)
class Work:
    """What every board measures, and how (the command line's, checked)."""

    target: Target
    names: tuple[str, ...]
    runtime: str
    providers: tuple[str, ...]
    device: str
    meter: str  # --meter
    meter_options: MeterOptions
    artifacts: Path
    timing: TimingSettings
    recorded: dict  # model -> RecordedClip
    trtexec: Path | None = None  # --trtexec, a path on the board
    fp16: bool = False


def meter_reason(board: Board, meter: Meter) -> str | None:
    """Why ``meter`` cannot sample on ``board`` (None: it can): it must be one that
    runs there, and its first line must say what it samples."""
    if isinstance(meter, NullMeter):
        return None
    sampled = meter.sampling()
    if sampled is None:
        return f"it samples only on the machine that runs sg2vec-edge, not on {board.destination}"
    if sampled.get("log") and not sampled["log"].startswith("/"):
        return f"give the log's path on {board.destination} from its root, not '{sampled['log']}'"
    try:
        probe = board.job(
            {"do": "probe", "meter": sampled}, f"starting {meter.name}", sampled.get("first_line_s", 0) + JOB_LIMIT_S
        )
        if probe["lines"]:
            meter.check_first_line(probe["lines"][0][1])
    except (RemoteError, MeterDataError) as exc:
        if board.connection.lost():
            raise
        return str(exc).removeprefix(f"{board.destination}: ")
    return None


@dataclass(frozen=True)
class Plan:
    """One model's measurement on a board: the model ready (its artifact, facts and
    inputs, made here as a local run makes them) and how its runtime times it there."""

    prepared: Prepared
    run: BoardRun


def plan(board: Board, model: str, work: "Work", folder: Path, tool) -> Plan:
    """What measuring ``model`` on ``board`` needs, its inputs made here (as a local
    run makes them) and written into ``folder``; ``tool``: what the runtime's
    ``ready`` gave (the harness's path on the board, its trtexec)."""
    prepared = model_to_time(model, work.runtime, work.artifacts, work.recorded.get(model))
    side = RUNTIMES[work.runtime].on_board
    artifact = f"artifacts/{prepared.path.name}"
    return Plan(prepared, side.plan(board, prepared, artifact, work.timing, folder, work, tool))


def measure(board: Board, plan: Plan, meter: Meter, timing: TimingSettings, progress) -> Measured:
    """``plan``'s windows on the board: the meter, the idle window, the timed run."""
    model, runtime = plan.prepared.model, plan.prepared.runtime
    limit, why = timing.child_limit
    run = plan.run
    job = {"do": "measure", "idle_s": timing.idle_s, "command": run.command, "limit_s": limit, "limit_why": why}
    job.update(stamped=run.stamped, files=list(run.written))
    sampled = meter.sampling()
    if sampled:
        job["meter"] = sampled
    events = {
        "idle": f"{board.destination}: {model}: idle window, {timing.idle_s:g} s",
        "run": f"{board.destination}: {model}: {runtime}, {timing.warmup_queries} warm-up queries, then at least "
        f"{timing.min_queries} queries and {timing.duration_s:g} s",
    }
    board.commands[model] = {"run": quoted(run.command), "before": quoted(run.before) if run.before else None}
    board.commands[model]["meter"] = sampled
    started = time.monotonic()
    record = board.job(job, f"the run of {model}", timing.idle_s + limit + JOB_LIMIT_S, lambda e: progress(events[e]))
    board.run_s[model] = time.monotonic() - started
    timed = run.result(record["child"], record["files"])
    idle = Window.from_dict("idle", record["windows"]["idle"])
    exited = (record.get("meter") or {}).get("exited")
    if exited is not None:
        last = record["meter"]["lines"][-1][1][:80] if record["meter"]["lines"] else ""
        raise MeterDataError(
            f"{meter.name} on {board.destination} exited during the windows (status {exited}; its last line: "
            f"'{last}'): check that it runs there"
        )
    samples = meter.parse(record["meter"]) if sampled else NullMeter().stop()
    return Measured({"idle": idle, "run": timed.window}, timed, samples)
