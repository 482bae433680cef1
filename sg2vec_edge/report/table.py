"""The paper's hardware comparison table from profile files.

Rows are (source, model): one source per measured setting (host, runtime, threads)
and one per reference (the paper's figures); AIT has a column per target. Ratios
(x faster, % smaller, % less power, % less energy per frame) compare sg2vec with DPM
only inside one source, so a ratio never mixes hosts or runtimes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..artifacts import MODELS
from ..errors import UserError
from ..profiling import PROFILE_SCHEMA

FORMATS = ("markdown", "csv", "latex")
LABELS = {"sg2vec": "sg2vec", "dpm": "DPM"}


def load_profile(path: str | Path) -> dict:
    path = Path(path)
    try:
        profile = json.loads(path.read_text())
    except OSError as exc:
        raise UserError(f"cannot read profile {path}: {exc.strerror}") from exc
    except ValueError as exc:
        raise UserError(f"{path} is not JSON ({exc}): give profile files written by 'sg2vec-edge profile'") from exc
    if not isinstance(profile, dict) or profile.get("schema") != PROFILE_SCHEMA:
        raise UserError(f"{path} is not a {PROFILE_SCHEMA} profile")
    if profile.get("model") not in MODELS:
        raise UserError(f"{path}: unknown model {profile.get('model')!r}")
    return profile


def source_of(profile: dict) -> str:
    if profile.get("reference"):
        return profile["reference"]["label"]
    host = profile.get("host", {})
    threads = profile.get("timing", {}).get("intra_op_threads")
    return f"measured: {host.get('cpu', '?')}, {profile['runtime']}, {threads} thread(s)"


@dataclass
class Row:
    source: str
    model: str
    ait_ms: dict  # target -> mean AIT
    size_kb: float | None
    power_w: float | None  # net
    energy_mj: float | None  # net per frame
    power_target: str | None


def _untrained(profile: dict) -> bool:
    return ((profile.get("artifact") or {}).get("weights") or {}).get("kind") == "untrained"


def build_rows(profiles: list[dict]) -> tuple[list[Row], list[str]]:
    rows: dict[tuple[str, str], Row] = {}
    notes = []
    for profile in profiles:
        key = (source_of(profile), profile["model"])
        row = rows.setdefault(key, Row(key[0], key[1], {}, None, None, None, None))
        target = profile.get("target_label") or profile["target"]
        if target in row.ait_ms:
            notes.append(f"{key[0]}: more than one {profile['model']} profile for {target}; the last one is shown")
        row.ait_ms[target] = profile["ait_ms"]["mean"]
        row.size_kb = profile["size_kb"] if profile.get("size_kb") is not None else row.size_kb
        if profile.get("power_w"):
            row.power_w = profile["power_w"]["net"]
            row.energy_mj = profile["energy_per_frame_mj"]["net"]
            row.power_target = target
    ordered = sorted(rows.values(), key=lambda r: (r.source.startswith("measured"), r.source, MODELS.index(r.model)))
    return ordered, notes


def ratios(rows: list[Row]) -> list[str]:
    """The paper's derived claims, per source that has both models."""
    lines = []
    for source in dict.fromkeys(r.source for r in rows):
        pair = {r.model: r for r in rows if r.source == source}
        if set(pair) != set(MODELS):
            continue
        sg, dpm = pair["sg2vec"], pair["dpm"]
        parts = []
        for target in sg.ait_ms:
            if target in dpm.ait_ms:
                parts.append(
                    f"{dpm.ait_ms[target] / sg.ait_ms[target]:.1f}x faster on {target} "
                    f"({1000 / sg.ait_ms[target]:,.0f} vs {1000 / dpm.ait_ms[target]:,.0f} frames/s)"
                )
        if sg.size_kb and dpm.size_kb:
            parts.append(f"{100 * (1 - sg.size_kb / dpm.size_kb):.1f}% smaller model")
        if sg.power_w is not None and dpm.power_w:
            parts.append(f"{100 * (1 - sg.power_w / dpm.power_w):.1f}% less power")
        if sg.energy_mj is not None and dpm.energy_mj:
            parts.append(f"{100 * (1 - sg.energy_mj / dpm.energy_mj):.1f}% less energy per frame")
        if parts:
            lines.append(f"{source}: sg2vec vs DPM: " + ", ".join(parts))
    return lines


def _number(value: float | None, digits: int, grouping: str = ",") -> str:
    if value is None:
        return "-"
    return f"{value:,.{digits}f}" if grouping else f"{value:.{digits}f}"


def render(profiles: list[dict], fmt: str = "markdown") -> str:
    if fmt not in FORMATS:
        raise UserError(f"unknown table format '{fmt}': choose one of {', '.join(FORMATS)}")
    rows, notes = build_rows(profiles)
    targets = list(dict.fromkeys(t for r in rows for t in r.ait_ms))
    header = ["Model", "Source"] + [f"{t} AIT (ms)" for t in targets] + ["Size (KB)", "Power (W)", "Energy/frame (mJ)"]
    grouping = "" if fmt == "csv" else ","
    body = [
        [LABELS[r.model], r.source]
        + [_number(r.ait_ms.get(t), 4, grouping) for t in targets]
        + [_number(r.size_kb, 0, grouping), _number(r.power_w, 2, grouping), _number(r.energy_mj, 2, grouping)]
        for r in rows
    ]
    footer = (
        [
            "AIT: mean time per frame at batch size 1, model only (inputs prepared beforehand). "
            "Size: artifact bytes / 1000. Power: net W, run window minus idle window. "
            "Energy/frame: net power x AIT, in mJ.",
        ]
        + ratios(rows)
        + notes
    )
    for source in sorted({source_of(p) for p in profiles if _untrained(p)}):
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

        def escape(text: str) -> str:
            return text.replace("\\", "\\textbackslash{}").replace("&", "\\&").replace("%", "\\%").replace("_", "\\_")

        lines = [
            "\\begin{tabular}{ll" + "r" * (len(header) - 2) + "}",
            "\\hline",
            " & ".join(escape(h) for h in header) + " \\\\",
            "\\hline",
        ]
        lines += [" & ".join(escape(c) for c in row) + " \\\\" for row in body]
        lines += ["\\hline", "\\end{tabular}"] + [f"% {escape(line)}" for line in footer]
        return "\n".join(lines) + "\n"
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + "\n\n" + "\n".join(f"- {line}" for line in footer) + "\n"
