"""The paper's hardware comparison table from profile files.

Rows are (source, model): one source per measured setting (host, runtime, threads)
and one per reference (the paper's figures); AIT has a column per target. Ratios
(x faster, % smaller, % less power, % less energy per frame) compare an sg2vec and a
DPM profile only when they share source, target, runtime and meter, so a ratio never
mixes hosts, boards, runtimes or meters; the footer says which profiles got none.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..errors import UserError
from ..models import registry
from ..profiling.runners import RUNTIMES
from ..profiling.store import Profile

FORMATS = ("markdown", "csv", "latex")

# The two models the paper compares, in its order.
PAIR = (registry.PROPOSED.name, registry.BASELINE.name)

# Every character that means something to LaTeX in text, written so that it prints
# itself: ten specials, and < > | which the default OT1 font sets as other glyphs.
LATEX = {
    "\\": r"\textbackslash{}",
    "{": r"\{",
    "}": r"\}",
    "#": r"\#",
    "$": r"\$",
    "%": r"\%",
    "&": r"\&",
    "_": r"\_",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "<": r"\textless{}",
    ">": r"\textgreater{}",
    "|": r"\textbar{}",
}
_LATEX_SPECIAL = re.compile(f"[{re.escape(''.join(LATEX))}]")
# Markdown (GitHub's tables): a pipe ends a cell unless escaped, the backslash escapes,
# and these mark up text inline (code, emphasis, strikethrough, links, HTML, entities,
# math).
MARKDOWN_SPECIAL = re.compile(r"([\\|`*_~\[\]<&$])")


def latex_text(text: str) -> str:
    """``text`` as LaTeX that prints it, in one pass (no escape is escaped again)."""
    return _LATEX_SPECIAL.sub(lambda m: LATEX[m.group()], text)


def markdown_text(text: str) -> str:
    """``text`` as a Markdown table cell that shows it and splits no cell."""
    return MARKDOWN_SPECIAL.sub(r"\\\1", text)


def runtime_label(profile: Profile) -> str:
    """The runtime as the table names it: C++ and TensorRT rows apart from Python's,
    with the execution providers or precision that ran."""
    known = RUNTIMES.get(profile.runtime)
    label = known.label if known else profile.runtime
    providers = [p.replace("ExecutionProvider", "") for p in profile.providers]
    if providers and providers != ["CPU"]:
        label += f" [{', '.join(providers)}]"
    if profile.fp16:
        label += " FP16"
    return label


def source_of(profile: Profile) -> str:
    if profile.quoted:
        return profile.reference_label
    # A board's column names it (its target and destination): boards of one run share a row.
    where = "on boards over SSH" if profile.on_board else profile.cpu
    return f"measured: {where}, {runtime_label(profile)}, {profile.threads} thread(s)"


@dataclass
class Row:
    source: str
    model: str
    ait_ms: dict  # target -> mean AIT
    size_kb: float | None
    power_w: float | None  # net
    energy_mj: float | None  # net per frame


def build_rows(profiles: list[Profile]) -> tuple[list[Row], list[str]]:
    rows: dict[tuple[str, str], Row] = {}
    notes = []
    for profile in profiles:
        key = (source_of(profile), profile.model)
        row = rows.setdefault(key, Row(key[0], key[1], {}, None, None, None))
        target = profile.target_label
        if target in row.ait_ms:
            notes.append(f"{key[0]}: more than one {profile.model} profile for {target}; the last one is shown")
        row.ait_ms[target] = profile.ait.mean
        row.size_kb = profile.size_kb if profile.size_kb is not None else row.size_kb
        if profile.power_w:
            row.power_w = profile.power_w["net"]
            row.energy_mj = profile.energy_per_frame_mj["net"]
    ordered = sorted(
        rows.values(), key=lambda r: (r.source.startswith("measured"), r.source, registry.NAMES.index(r.model))
    )
    return ordered, notes


@dataclass(frozen=True)
class Setting:
    """What two profiles must share for a ratio of theirs to mean anything."""

    source: str
    target: str
    runtime: str
    meter: str

    @classmethod
    def of(cls, profile: Profile) -> "Setting":
        return cls(source_of(profile), profile.target_label, profile.runtime, profile.meter_kind)


def settings(profiles: list[Profile]) -> dict[Setting, dict]:
    """The profiles by setting, each as model -> profile (the last of a model wins, as in the table)."""
    groups: dict[Setting, dict] = {}
    for profile in profiles:
        groups.setdefault(Setting.of(profile), {})[profile.model] = profile
    return groups


def ratio_parts(pair: dict) -> dict[str, str]:
    """The paper's derived claims between the sg2vec and the DPM profile of ``pair``
    (model -> profile, one setting), by kind: speed, size, power, energy (those the
    profiles allow)."""
    sg, dpm = (pair[name] for name in PAIR)
    sg_ait, dpm_ait = sg.ait.mean, dpm.ait.mean
    parts = {"speed": f"{dpm_ait / sg_ait:.1f}x faster ({1000 / sg_ait:,.0f} vs {1000 / dpm_ait:,.0f} frames/s)"}
    if sg.size_kb and dpm.size_kb:
        parts["size"] = f"{100 * (1 - sg.size_kb / dpm.size_kb):.1f}% smaller model"
    for kind, figure, label in (
        ("power", lambda p: p.power_w, "less power"),
        ("energy", lambda p: p.energy_per_frame_mj, "less energy per frame"),
    ):
        ours, theirs = ((figure(p) or {}).get("net") for p in (sg, dpm))
        if ours is None or theirs is None:
            continue
        if ours > 0 and theirs > 0:
            parts[kind] = f"{100 * (1 - ours / theirs):.1f}% {label}"
        else:  # a ratio of them would read as "202.1% less power"
            parts[kind] = (
                f"no {kind} ratio: a net {kind} of 0 or less (a run window that drew no more than the idle one)"
            )
    return parts


def ratios(profiles: list[Profile]) -> list[str]:
    """The paper's derived claims, between an sg2vec and a DPM profile of one source,
    target, runtime and meter; then each profile left without such a partner."""
    present = {p.model for p in profiles}
    lines, skipped = [], []
    for setting, pair in settings(profiles).items():
        if set(pair) == set(PAIR):
            proposed, baseline = (registry.get(name) for name in PAIR)
            lines.append(
                f"{setting.source}, on {setting.target}: {proposed.label} vs {baseline.label}: "
                + ", ".join(ratio_parts(pair).values())
            )
        elif set(PAIR) <= present:
            (model,) = pair
            other = next(m for m in PAIR if m != model)
            skipped.append(
                f"no ratio for {registry.get(model).label} of {setting.source} on {setting.target} "
                f"(runtime {setting.runtime}, meter {setting.meter}): "
                f"no {registry.get(other).label} profile of the same source, target, runtime and meter"
            )
    return lines + skipped


def cell(value: float | None, digits: int, grouping: str = ",") -> str:
    if value is None:
        return "-"
    return f"{value:,.{digits}f}" if grouping else f"{value:.{digits}f}"


def render(profiles: list[Profile], fmt: str = "markdown") -> str:
    if fmt not in FORMATS:
        raise UserError(f"unknown table format '{fmt}': choose one of {', '.join(FORMATS)}")
    rows, notes = build_rows(profiles)
    targets = list(dict.fromkeys(t for r in rows for t in r.ait_ms))
    header = ["Model", "Source"] + [f"{t} AIT (ms)" for t in targets] + ["Size (KB)", "Power (W)", "Energy/frame (mJ)"]
    grouping = "" if fmt == "csv" else ","
    body = [
        [registry.get(r.model).label, r.source]
        + [cell(r.ait_ms.get(t), 4, grouping) for t in targets]
        + [cell(r.size_kb, 0, grouping), cell(r.power_w, 2, grouping), cell(r.energy_mj, 2, grouping)]
        for r in rows
    ]
    footer = (
        [
            "AIT: mean time per frame at batch size 1, model only (inputs prepared beforehand). "
            "Size: artifact bytes / 1000. Power: net W, run window minus idle window. "
            "Energy/frame: net power x AIT, in mJ.",
        ]
        + ratios(profiles)
        + notes
    )
    for source in sorted({source_of(p) for p in profiles if p.untrained}):
        footer.append(
            f"{source}: UNTRAINED weights (time, size and power do not depend on the weight values; predictions would)"
        )
    if fmt == "csv":
        import csv
        import io

        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(body)
        return buffer.getvalue() + "".join(f"# {line}\n" for line in footer)
    if fmt == "latex":
        lines = [
            "\\begin{tabular}{ll" + "r" * (len(header) - 2) + "}",
            "\\hline",
            " & ".join(latex_text(h) for h in header) + " \\\\",
            "\\hline",
        ]
        lines += [" & ".join(latex_text(c) for c in row) + " \\\\" for row in body]
        lines += ["\\hline", "\\end{tabular}"] + [f"% {latex_text(line)}" for line in footer]
        return "\n".join(lines) + "\n"
    lines = ["| " + " | ".join(markdown_text(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(markdown_text(c) for c in row) + " |" for row in body]
    return "\n".join(lines) + "\n\n" + "\n".join(f"- {line}" for line in footer) + "\n"
