"""Bad inputs of ``table``: profiles that are not profiles, or not physical: each exits 2
with one line and leaves everything as it was (``bad_inputs.refused``)."""

from __future__ import annotations

import json

import pytest
from bad_inputs import (
    T0,
    measured_profile,
    metered_profile,
    names_too_long,
    refused,
)

# Each case: (id, files to create in the scratch folder: name -> text or bytes, argv, the line).
# The scratch folder already holds export/ (a good export of both models) and good.json.
CASES = [
    # files that are well-formed but hostile: nested past any parser, or a FIFO that would block a read
    ("a profile nested 100,000 deep", {"p.json": "[" * 100_000}, ["table", "p.json"], "nests 100000 levels deep"),
    ("a profile that is a FIFO", {"p.json": "FIFO"}, ["table", "p.json"], "p.json: it is not a regular file"),
    # table: what no format can escape (a line break splits any row) is refused
    (
        "table: a CPU name of two lines",
        {"p.json": json.dumps(measured_profile(host={"cpu": "CPU | X #1\n$5 {a} ~b ^c"}))},
        ["table", "p.json", "--format", "latex"],
        "host.cpu must be one line of text",
    ),
    (
        "a profile whose AIT was edited",
        {
            "p.json": json.dumps(
                measured_profile(
                    latencies_ns=[250_000] * 4,
                    ait_ms={"mean": 1e308, "p50": 0.25, "p90": 0.3, "p99": 0.4, "std": 0.01, "n": 4},
                )
            )
        },
        ["table", "p.json"],
        "ait_ms.mean is 1e+308 ms, but its latencies_ns give 0.25 ms: the file was altered",
    ),
    # table: profiles that are not ones this tool wrote
    ("table: not JSON", {"p.json": "{"}, ["table", "p.json"], "is not JSON"),
    ("table: binary", {"p.json": bytes(range(256))}, ["table", "p.json"], "is not JSON"),
    ("table: missing file", {}, ["table", "nothing.json"], "cannot read profile nothing.json"),
    ("table: a folder", {"p.json/x": "x"}, ["table", "p.json"], "cannot read profile p.json"),
    (
        "table: no ait_ms",
        {"p.json": json.dumps({**measured_profile(), "ait_ms": None})},
        ["table", "p.json"],
        "ait_ms.mean",
    ),
    (
        "table: string for a number",
        {"p.json": json.dumps(measured_profile(size_kb="big"))},
        ["table", "p.json"],
        "size_kb must be a positive number",
    ),
    (
        "table: NaN literal",
        {"p.json": json.dumps(measured_profile()).replace("0.25", "NaN", 1)},
        ["table", "p.json"],
        "NaN is not a number JSON allows",
    ),
    (
        "table: negative idle watts",
        {
            "p.json": json.dumps(
                measured_profile(
                    power_w={"idle": -1.0, "run": 2.0, "net": 3.0}, energy_per_frame_mj={"gross": 1.0, "net": 1.0}
                )
            )
        },
        ["table", "p.json"],
        "power_w.idle must be watts, 0 or more",
    ),
    (
        "table: unknown model",
        {"p.json": json.dumps(measured_profile(model="yolo"))},
        ["table", "p.json"],
        "model must be one of sg2vec, dpm",
    ),
    (
        "table: a file name with a line break",
        {"a\nb.json": "{"},
        ["table", "a\nb.json"],
        "a\\nb.json is not JSON",
    ),
    (
        "table: an edited net power",
        {"p.json": json.dumps(metered_profile(power_w={"idle": 2.0, "run": 2.0, "net": 123.0}))},
        ["table", "p.json"],
        "power_w.net is 123.0, but the profile's other numbers give 0: the file was altered",
    ),
    (
        "table: an edited energy per frame",
        {"p.json": json.dumps(metered_profile(energy_per_frame_mj={"gross": 0.5, "net": 999.0}))},
        ["table", "p.json"],
        "energy_per_frame_mj.net is 999.0, but the profile's other numbers give 0: the file was altered",
    ),
    (
        "table: a size past any float",
        {"p.json": json.dumps(measured_profile(size_kb=10**400))},
        ["table", "p.json"],
        "size_kb must be a positive number",
    ),
    (
        "table: an edited size",
        {"p.json": json.dumps(measured_profile(size_kb=1.0, artifact={"bytes": 310_200}))},
        ["table", "p.json"],
        "size_kb is 1.0, but the profile's other numbers give 310.2: the file was altered",
    ),
    (
        "table: a run window that starts inside the idle window",
        {
            "p.json": json.dumps(
                measured_profile(
                    windows={
                        "idle": {"start": T0, "end": T0 + 5, "start_monotonic": 100.0, "end_monotonic": 105.0},
                        "run": {"start": T0 + 4, "end": T0 + 15, "start_monotonic": 104.0, "end_monotonic": 115.0},
                    }
                )
            )
        },
        ["table", "p.json"],
        "windows.run starts before windows.idle ends: the file is damaged",
    ),  # fmt: skip
    (
        "a measured profile that claims to be the paper's",
        {"p.json": json.dumps(measured_profile(reference={"label": "paper (Malawade, Yu et al. 2022)"}))},
        ["table", "p.json"],
        "has a reference block (the paper's figures) and measured timing, windows, ait_ms.p50",
    ),
    *names_too_long("table"),
]


@pytest.mark.parametrize("files,argv,message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_bad_input_of_table_exits_2_with_one_line_and_leaves_everything_as_it_was(
    default_export, tmp_path, files, argv, message
):
    refused(default_export[0], tmp_path, files, argv, message)
