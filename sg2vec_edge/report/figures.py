"""Pictures of profiles: the latency of each query over the run, the latency
distribution, the power trace over the windows, and the comparison figure beside the
paper's rows.

Every number drawn is one the profile holds (the statistics, the window powers) or the
table computes (its ratios): none is recomputed here. The power trace is drawn from the
meter samples the profile keeps. matplotlib (the ``[plot]`` extra) is used through its
object interface, never pyplot: no display, and no global state in a caller's process.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import UserError
from ..meters.energy import power_trace
from ..models import registry
from ..profiling.store import OLD_SCHEMAS, Profile
from .table import PAIR, Setting, cell, ratio_parts, runtime_label, settings

FIGURES = ("latency", "distribution", "power", "comparison")
FORMATS = ("png", "svg", "pdf")
MEASURED, QUOTED = "tab:blue", "tab:gray"
IDLE, WARM_UP, RUN = "tab:green", "tab:orange", "tab:purple"
# What marks each statistic on the distribution (the profile's ait_ms keys), and where
# its label goes (points from the marker: the mean's to the left, as it lies near p50).
STATISTICS = {
    "mean": ("D", (-6, 4), "right"),
    "p50": ("o", (6, -10), "left"),
    "p90": ("s", (6, -10), "left"),
    "p99": ("^", (6, -10), "left"),
}
# Characters of a name (a file's, a CPU's) a figure shows; a longer one is cut, with "...".
NAME_WIDTH = 72
# The bytes of a file's name on Linux's filesystems.
NAME_MAX = 255


def require_matplotlib() -> None:
    """Raise ModuleNotFoundError (the CLI says which extra gives it) before any work."""
    import matplotlib  # noqa: F401


def _new_figure(width: float, height: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _short(text: str, width: int = NAME_WIDTH) -> str:
    return text if len(text) <= width else text[: width - 3] + "..."


def _plain_log(axis) -> None:
    """A log axis labelled 0.2, 5, 10, not 2x10^-1: a latency axis spans few decades.
    matplotlib's LogFormatter picks the ticks to label; they are written as %g."""
    from matplotlib.ticker import LogFormatter

    class Plain(LogFormatter):
        def _num_to_string(self, x, vmin, vmax):  # LogFormatter's hook for a label's text
            return f"{x:g}"

    axis.set_major_formatter(Plain(labelOnlyBase=False))
    axis.set_minor_formatter(Plain(labelOnlyBase=False, minor_thresholds=(1, 0.5)))


def _colours(count: int) -> list:
    """``count`` colours, each different (tab10, tab20, then a sampled colormap)."""
    from matplotlib import colormaps

    if count <= 10:
        return [colormaps["tab10"](i) for i in range(count)]
    if count <= 20:
        return [colormaps["tab20"](i) for i in range(count)]
    return [colormaps["turbo"](i / (count - 1)) for i in range(count)]


def _title(profile: Profile) -> str:
    return _short(f"{registry.get(profile.model).label} on {profile.target_label}, {runtime_label(profile)}")


def _latencies_ms(profile: Profile) -> np.ndarray:
    return _ms(profile.latencies_ns)


def _warmup_ms(profile: Profile) -> np.ndarray:
    return _ms(profile.warmup_latencies_ns)


def _ms(latencies_ns: list | None) -> np.ndarray:
    return np.asarray(latencies_ns or [], dtype=np.float64) / 1e6


def why_not(figure: str, profile: Profile) -> str | None:
    """Why ``profile`` cannot be in ``figure`` (None: it can)."""
    paper = profile.quoted
    if figure in ("latency", "distribution") and _latencies_ms(profile).size == 0:
        if paper:
            return "it is the paper's figures, which give no per-query latency"
        return "it keeps no per-query latencies (its runtime reported averages only)"
    if figure == "power" and profile.samples is None:
        if paper:
            return "it is the paper's figures, which give no meter samples"
        if profile.schema in OLD_SCHEMAS:
            return f"it was written as {profile.schema}, which kept no meter samples: profile again"
        return "it has no meter samples: profile with a meter (--meter) to draw its power"
    return None


def latency_figure(profile: Profile):
    """Each query's latency in the order it ran, the warm-up first and marked: drift,
    throttling and a slow start show here."""
    figure = _new_figure(8, 3.6)
    axes = figure.add_subplot()
    warmup, timed = _warmup_ms(profile), _latencies_ms(profile)
    if warmup.size:
        axes.axvspan(0.5, warmup.size + 0.5, color=WARM_UP, alpha=0.12, gid="warmup-span")
        label = f"warm-up, {warmup.size} queries (excluded)"
        axes.plot(np.arange(1, warmup.size + 1), warmup, ".", ms=2, color=WARM_UP, gid="warmup", label=label,
                  rasterized=True)  # fmt: skip
    queries = np.arange(warmup.size + 1, warmup.size + timed.size + 1)
    # A point per query: drawn as pixels in svg and pdf too (a million markers would make a file of 100 MB).
    axes.plot(queries, timed, ".", ms=2, color=MEASURED, gid="timed", label=f"timed, {timed.size} queries",
              rasterized=True)  # fmt: skip
    mean = profile.ait.mean
    axes.axhline(mean, color="black", lw=1, ls="--", gid="mean", label=f"AIT (mean) {cell(mean, 4)} ms")
    axes.set_yscale("log")
    _plain_log(axes.yaxis)
    axes.set_xlabel("query, in the order it ran")
    axes.set_ylabel("latency (ms, log scale)")
    axes.set_title(f"{_title(profile)}: latency per query")
    axes.legend(loc="upper right", fontsize="small", markerscale=4)
    return figure


def distribution_figure(named: list[tuple[str, Profile]]):
    """The latency CDF of each profile, overlaid, with its mean, p50, p90 and p99
    marked where the profile puts them."""
    figure = _new_figure(8, 4.2 + 0.18 * len(named))
    axes = figure.add_subplot()
    slowest = 0.0
    for (name, profile), colour in zip(named, _colours(len(named))):
        values = np.sort(_latencies_ms(profile))
        slowest = max(slowest, float(values[-1]))
        share = np.arange(1, values.size + 1) / values.size
        label = f"{_short(name)} (n {values.size})"
        axes.step(values, share, where="post", color=colour, gid=f"cdf:{name}", label=label)
        for statistic, (marker, offset, align) in STATISTICS.items():
            value = getattr(profile.ait, statistic)
            if value is None:
                continue
            at = np.searchsorted(values, value, side="right") / values.size
            axes.plot([value], [at], marker, color=colour, mec="black", ms=6, gid=f"{statistic}:{name}")
            axes.annotate(
                f"{statistic} {cell(value, 4)}",
                (value, at),
                xytext=offset,
                textcoords="offset points",
                ha=align,
                fontsize="x-small",
                color=colour,
                gid=f"{statistic}-text:{name}",
            )
    for statistic, (marker, _, _) in STATISTICS.items():  # the legend's key to the markers
        axes.plot([], [], marker, color="white", mec="black", label=statistic)
    axes.set_xscale("log")
    _plain_log(axes.xaxis)
    axes.set_xlim(right=slowest * 2.5)  # room for the slowest curve's labels
    axes.set_ylim(0, 1.02)
    axes.set_xlabel("latency per query (ms, log scale)")
    axes.set_ylabel("share of timed queries at or below")
    axes.set_title("latency distribution (warm-up excluded)")
    figure.legend(loc="outside lower center", ncols=2, fontsize="x-small")
    return figure


def power_figure(profile: Profile):
    """The counted channels' power over the idle window, the warm-up and the run
    window, the windows shaded and their mean power drawn as the profile gives it."""
    samples, windows = profile.samples, profile.windows
    origin = windows["idle"].edges(samples.clock)[0]  # seconds from the idle window's start
    begin, idle_end, run_start, run_end = (e - origin for w in ("idle", "run") for e in windows[w].edges(samples.clock))
    rails = profile.rails
    times, watts = power_trace(samples, rails)
    figure = _new_figure(8, 4.2)
    axes = figure.add_subplot()
    axes.axvspan(begin, idle_end, color=IDLE, alpha=0.12, label="idle window", gid="idle-span")
    # The warm-up between the windows is marked in the legend only where it can be seen.
    shown = run_start - idle_end >= 0.01 * (run_end - begin)
    axes.axvspan(idle_end, run_start, color=WARM_UP, alpha=0.15, label="warm-up" if shown else None, gid="warmup-span")
    axes.axvspan(run_start, run_end, color=RUN, alpha=0.10, label="run window", gid="run-span")
    power, energy = profile.power_w, profile.energy_per_frame_mj
    axes.hlines(power["idle"], begin, idle_end, color=IDLE, lw=2, ls="--", zorder=2, gid="idle-mean",
                label="idle window's power")  # fmt: skip
    axes.hlines(power["run"], run_start, run_end, color=RUN, lw=2, ls="--", zorder=2, gid="run-mean",
                label="run window's power")  # fmt: skip
    label = _short(f"{' + '.join(rails)} ({profile.meter_kind})")
    # Pixels in svg and pdf too: an external meter's log can give 100,000 samples.
    axes.plot(
        times - origin, watts, ".-", ms=3, lw=1, color="black", zorder=3, gid="trace", label=label, rasterized=True
    )
    axes.text(
        0.01,
        0.97,
        f"idle {cell(power['idle'], 3)} W, run (gross) {cell(power['run'], 3)} W, net {cell(power['net'], 3)} W\n"
        f"energy per frame: gross {cell(energy['gross'], 3)} mJ, net {cell(energy['net'], 3)} mJ",
        transform=axes.transAxes,
        va="top",
        fontsize="small",
        bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "none"},
        gid="window-powers",
    )
    axes.set_xlabel(f"time since the idle window began (s, {samples.clock} clock)")
    axes.set_ylabel("power (W)")
    axes.set_title(f"{_title(profile)}: power")
    figure.legend(loc="outside lower center", ncols=3, fontsize="x-small")
    highest = max(float(np.max(watts)), power["run"], power["idle"])
    axes.set_ylim(0, 1.35 * highest if highest > 0 else 1.0)  # room above the trace for the window powers
    return figure


def _groups(profiles: list[Profile]) -> list[tuple[Setting, dict]]:
    """The table's settings, the paper's first, then by source and target."""
    return sorted(
        settings(profiles).items(), key=lambda s: (s[0].source.startswith("measured"), s[0].source, s[0].target)
    )


def _caption(setting: Setting, quoted: bool) -> str:
    """A setting as the figure names it under its bars: source and target, and for a
    measured one the meter too (two settings of one source differ in runtime or meter,
    and the source names the runtime)."""
    text = f"{_short(setting.source)}, on {_short(setting.target, 24)}" + ("" if quoted else f", meter {setting.meter}")
    return textwrap.fill(_short(text, 4 * 34), 34)


def comparison_figure(profiles: list[Profile]):
    """AIT and energy per frame of each model, per setting (source, target, runtime and
    meter, as the table pairs them), measured in one colour, quoted from the paper in
    another, with the table's speed-up and energy ratios written over each pair."""
    from matplotlib.patches import Patch

    groups = _groups(profiles)
    figure = _new_figure(max(6.0, 2.4 * len(groups)), 7.0)
    ait_axes, energy_axes = figure.subplots(2, 1, sharex=True)
    ticks, labels = [], []
    for number, (setting, pair) in enumerate(groups):
        centre = 3.0 * number + 0.5
        quoted = all(p.quoted for p in pair.values())
        parts = ratio_parts(pair) if set(pair) == set(PAIR) else {}
        for offset, name in enumerate(PAIR):
            if name not in pair:
                continue
            profile, at = pair[name], centre + offset - 0.5
            colour = QUOTED if profile.quoted else MEASURED
            hatch = "//" if name == registry.BASELINE.name else None
            ticks.append(at)
            labels.append(registry.get(name).label)
            gid = f"{number}:{name}"
            bar = ait_axes.bar(at, profile.ait.mean, color=colour, hatch=hatch, edgecolor="black", gid=gid)
            ait_axes.bar_label(bar, [cell(profile.ait.mean, 4)], fontsize="x-small")
            energy = (profile.energy_per_frame_mj or {}).get("net")
            if energy is None:
                energy_axes.text(at, 0.04, "not reported" if profile.quoted else "no meter", rotation=90,
                                 transform=energy_axes.get_xaxis_transform(), ha="center", va="bottom",
                                 fontsize="x-small", color=colour, gid=f"no-energy:{gid}")  # fmt: skip
            else:
                bar = energy_axes.bar(at, energy, color=colour, hatch=hatch, edgecolor="black", gid=gid)
                energy_axes.bar_label(bar, [cell(energy, 2)], fontsize="x-small")
        energy_axes.text(centre, -0.14, _caption(setting, quoted), transform=energy_axes.get_xaxis_transform(),
                         ha="center", va="top", fontsize="x-small", gid=f"setting:{number}")  # fmt: skip
        if len(pair) == 1:
            (alone,) = pair
            parts["speed"] = f"no ratio: no {registry.get(next(m for m in PAIR if m != alone)).label} of this setting"
        for axes, kind in ((ait_axes, "speed"), (energy_axes, "energy")):
            if kind in parts:
                axes.text(centre, 0.97, parts[kind].replace(" (", "\n(").replace(": ", ":\n"),
                          transform=axes.get_xaxis_transform(), ha="center", va="top", fontsize="x-small",
                          gid=f"{kind}:{number}")  # fmt: skip
    ait_axes.set_yscale("log")
    _plain_log(ait_axes.yaxis)
    ait_axes.set_ylabel("AIT (ms, log scale)")
    ait_axes.margins(y=0.5)
    if energy_axes.patches:
        if all(bar.get_height() > 0 for bar in energy_axes.patches):  # a log axis has no place for 0 or less
            energy_axes.set_yscale("log")
            _plain_log(energy_axes.yaxis)
            energy_axes.set_ylabel("energy per frame, net (mJ, log scale)")
        else:
            energy_axes.set_ylabel("energy per frame, net (mJ)")
            energy_axes.axhline(0, color="black", lw=0.8)
        energy_axes.margins(y=0.5)
    else:
        energy_axes.text(0.5, 0.5, "no profile has energy per frame: profile with a meter (--meter)",
                         transform=energy_axes.transAxes, ha="center", gid="no-energy")  # fmt: skip
        energy_axes.set_yticks([])
    energy_axes.set_xticks(ticks, labels, fontsize="small")
    ait_axes.set_title("sg2vec and DPM: average inference time and energy per frame, batch size 1")
    figure.legend(
        handles=[
            Patch(facecolor=MEASURED, edgecolor="black", label="measured"),
            Patch(facecolor=QUOTED, edgecolor="black", label="quoted from the paper"),
            Patch(facecolor="white", edgecolor="black", hatch="//", label=f"{registry.BASELINE.label} (hatched)"),
        ],
        loc="outside lower center",
        ncols=3,
        fontsize="small",
    )
    return figure


_PER_PROFILE = {"latency": latency_figure, "power": power_figure}


@dataclass(frozen=True)
class Planned:
    name: str  # the file's name without its suffix
    draw: Callable[[], object]


def plan(
    named: list[tuple[str, Profile]], references: list[Profile], wanted: tuple[str, ...], asked: bool
) -> tuple[list[Planned], list[str]]:
    """The figures to draw of ``named`` profiles ((name, profile), named after their
    files), and one note per profile left out of one. A figure ``asked`` for by name
    (not by default) that a profile cannot give is a user error."""
    planned, notes = [], []
    usable = {}
    for figure in wanted:
        usable[figure] = []
        for name, profile in named:
            reason = why_not(figure, profile)
            if reason and asked:
                raise UserError(f"no {figure} figure of {name}: {reason}; or leave out --figure {figure}")
            if reason:
                notes.append(f"no {figure} figure of {name}: {reason}")
            else:
                usable[figure].append((name, profile))
    for figure, draw in _PER_PROFILE.items():
        for name, profile in usable.get(figure, []):
            planned.append(Planned(f"{name}-{figure}", lambda d=draw, p=profile: d(p)))
    if usable.get("distribution"):
        shown = usable["distribution"]
        planned.append(Planned(f"{_stem(shown)}-distribution", lambda: distribution_figure(shown)))
    if "comparison" in wanted:
        everything = [p for _, p in named] + references
        planned.append(Planned(f"{_stem(named)}-comparison", lambda: comparison_figure(everything)))
    return planned, notes


def _stem(named: list[tuple[str, Profile]]) -> str:
    """A figure of several profiles is named after the first it shows, +N counting the others."""
    return named[0][0] if len(named) == 1 else f"{named[0][0]}+{len(named) - 1}"
