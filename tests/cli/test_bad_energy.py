"""Bad inputs of ``energy``: meter logs and their formats: each exits 2 with one line and
leaves everything as it was (``bad_inputs.refused``)."""

from __future__ import annotations

import json

import pytest
from bad_inputs import (
    GOOD_POWER,
    T0,
    generic_log,
    measured_profile,
    names_too_long,
    refused,
)
from conftest import REPO

# Each case: (id, files to create in the scratch folder: name -> text or bytes, argv, the line).
# The scratch folder already holds export/ (a good export of both models) and good.json.
CASES = [
    (
        "energy: --out onto another file",
        {"log.csv": generic_log(GOOD_POWER), "other.json": json.dumps(measured_profile(model="dpm"))},
        ["energy", "good.json", "--meter", "csv:log.csv", "--out", "other.json"],
        "other.json exists: --out writes a new file, never over one; choose another name",
    ),
    (
        "energy: --out onto a file is refused before the log is read",
        {"log.csv": "not a meter log\n", "other.json": "x"},
        ["energy", "good.json", "--meter", "csv:log.csv", "--out", "other.json"],
        "other.json exists: --out writes a new file, never over one; choose another name",
    ),
    (
        "energy: --out onto its own meter log",
        {"log.csv": generic_log(GOOD_POWER)},
        ["energy", "good.json", "--meter", "csv:log.csv", "--out", "log.csv"],
        "log.csv exists: --out writes a new file",
    ),
    # energy: profiles without windows, bad destinations, damaged logs
    (
        "energy: no windows",
        {"p.json": json.dumps(measured_profile(windows=None)), "log.csv": generic_log(GOOD_POWER)},
        ["energy", "p.json", "--meter", "csv:log.csv"],
        "no windows.idle.start",
    ),
    (
        "energy: --out into a missing folder",
        {"log.csv": generic_log(GOOD_POWER)},
        ["energy", "good.json", "--meter", "csv:log.csv", "--out", "missing/p.json"],
        "no folder missing",
    ),
    ("energy: not a csv meter", {}, ["energy", "good.json", "--meter", "rapl"], "give --meter csv:PATH"),
    (
        "energy: binary log",
        {"log.csv": bytes(range(256)) * 4},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "is not a text CSV file",
    ),
    (
        "energy: NaN watts",
        {"log.csv": generic_log(GOOD_POWER[:10] + ["nan"] + GOOD_POWER[11:])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "not a physical reading",
    ),
    (
        "energy: inf watts",
        {"log.csv": generic_log(GOOD_POWER[:10] + ["inf"] + GOOD_POWER[11:])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "not a physical reading",
    ),
    (
        "energy: negative watts",
        {"log.csv": generic_log(GOOD_POWER[:10] + [-5.0] + GOOD_POWER[11:])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "not a physical reading",
    ),
    (
        "energy: a megawatt",
        {"log.csv": generic_log(GOOD_POWER[:10] + [2e6] + GOOD_POWER[11:])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "not a physical reading",
    ),
    (
        "energy: a cumulative energy column that falls",
        {
            "fmt.toml": 'time_column = "t"\nenergy_column = "j"\n',
            "log.csv": "t,j\n" + "".join(f"{T0 - 1 + 0.5 * i},{30 - i if i == 12 else i}\n" for i in range(36)),
        },
        ["energy", "good.json", "--meter", "csv:log.csv", "--csv-format", "fmt.toml"],
        "not a physical reading",
    ),
    (
        "energy: clock steps back",
        {"log.csv": generic_log(GOOD_POWER, [T0 - 1 + 0.5 * i - (3.0 if i > 20 else 0) for i in range(36)])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "is not after the previous row's",
    ),
    (
        "energy: log ends early",
        {"log.csv": generic_log(GOOD_POWER[:12])},
        ["energy", "good.json", "--meter", "csv:log.csv"],
        "do not cover the idle window",
    ),
    (
        "energy: a reference profile",
        {"log.csv": generic_log(GOOD_POWER)},
        [
            "energy",
            str(REPO / "profiles" / "reference" / "paper-px2-dpm.json"),
            "--meter",
            "csv:log.csv",
            "--out",
            "x.json",
        ],
        "is a reference profile",
    ),
    *names_too_long("energy"),
]


@pytest.mark.parametrize("files,argv,message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_bad_input_of_energy_exits_2_with_one_line_and_leaves_everything_as_it_was(
    default_export, tmp_path, files, argv, message
):
    refused(default_export[0], tmp_path, files, argv, message)
