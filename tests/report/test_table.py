"""The hardware comparison table, checked against the paper's own derived claims."""

from __future__ import annotations

import json

import pytest
from conftest import REPO, assert_user_error, run_cli

from sg2vec_edge.profiling.store import Profile, load_profile
from sg2vec_edge.report.table import render

REFERENCE = sorted((REPO / "profiles" / "reference").glob("*.json"))


def test_reference_rows_reproduce_the_papers_claims():
    text = render([load_profile(p) for p in REFERENCE])
    assert "| sg2vec | paper (Malawade, Yu et al. 2022) | 0.2549 | 0.4828 | 331 | 2.99 | 1.44 |" in text
    assert "| DPM | paper (Malawade, Yu et al. 2022) | 1.3930 | 4.5350 | 2,764 | 4.42 | 20.00 |" in text
    # The paper: 88.0% smaller, 32.4% less power, 92.8% less energy per frame, 2,071 vs 220 frames/s,
    # "9.3x faster" (4.535 / 0.4828 = 9.39, which the paper truncates).
    assert (
        "paper (Malawade, Yu et al. 2022), on px2: sg2vec vs DPM: 9.4x faster (2,071 vs 221 frames/s), "
        "88.0% smaller model, 32.4% less power, 92.8% less energy per frame"
    ) in text
    assert "on pc: sg2vec vs DPM: 5.5x faster (3,923 vs 718 frames/s)" in text


def measured(model, target, ait, size, power=None, energy=None, runtime="onnxruntime", cpu="CPU X", meter="rapl"):
    return Profile(
        {
            "schema": "sg2vec-edge.profile/2",
            "model": model,
            "runtime": runtime,
            "target": target,
            "host": {"cpu": cpu},
            "timing": {"intra_op_threads": 1},
            "ait_ms": {"mean": ait},
            "size_kb": size,
            "power_w": None if power is None else {"idle": 1.0, "run": 1.0 + power, "net": power},
            "energy_per_frame_mj": None if energy is None else {"gross": 0.0, "net": energy},
            "meter": None if power is None else {"kind": meter},
            "meter_samples": None,
        }
    )


def test_measured_rows_sit_beside_the_reference_and_ratios_stay_within_one_source():
    profiles = [
        measured("sg2vec", "xavier-nx", 0.5, 308, 1.0, 0.5),
        measured("dpm", "xavier-nx", 5.0, 2777, 2.0, 10.0),
        measured("dpm", "xavier-nx", 4.0, 2777, runtime="torchscript"),
    ]
    text = render(profiles + [load_profile(p) for p in REFERENCE])
    assert "on xavier-nx: sg2vec vs DPM: 10.0x faster" in text
    assert "50.0% less power" in text and "95.0% less energy" in text
    assert text.count("sg2vec vs DPM") == 3  # one measured pair, the paper's pc and px2; the lone torchscript row none
    assert "no ratio for DPM of measured: CPU X, TorchScript from Python, 1 thread(s) on xavier-nx" in text


@pytest.mark.parametrize(
    "dpm",
    [
        measured("dpm", "px2", 5.0, 2777, 5.0, 25.0),  # another board
        measured("dpm", "host", 5.0, 2777, 2.0, 10.0, meter="csv"),  # another meter
        measured("dpm", "host", 5.0, 2777),  # no meter at all
    ],
    ids=["target", "meter", "no meter"],
)
def test_no_ratio_across_targets_or_meters_and_the_skip_is_said(dpm):
    text = render([measured("sg2vec", "host", 0.5, 308, 1.0, 0.5), dpm])
    assert "sg2vec vs DPM" not in text and "less power" not in text
    assert (
        "no ratio for sg2vec of measured: CPU X, ONNX Runtime from Python, 1 thread(s) on host (runtime onnxruntime, meter rapl)"
        in text
    )
    assert "no DPM profile of the same source, target, runtime and meter" in text


def test_csv_and_latex(tmp_path):
    profiles = [load_profile(p) for p in REFERENCE]
    csv_text = render(profiles, "csv")
    assert csv_text.splitlines()[0] == "Model,Source,pc AIT (ms),px2 AIT (ms),Size (KB),Power (W),Energy/frame (mJ)"
    assert 'DPM,"paper (Malawade, Yu et al. 2022)",1.3930,4.5350,2764,4.42,20.00' in csv_text
    latex = render(profiles, "latex")
    assert latex.startswith("\\begin{tabular}") and "88.0\\% smaller" in latex


def test_table_command(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(dict(measured("sg2vec", "host", 0.2, 308))))
    result = run_cli("table", str(path), "--format", "csv")
    assert result.returncode == 0, result.stderr
    assert 'sg2vec,"measured: CPU X, ONNX Runtime from Python, 1 thread(s)"' in result.stdout
    assert "paper" in result.stdout
    assert "paper" not in run_cli("table", str(path), "--no-reference").stdout


@pytest.mark.parametrize(
    "content,fragment", [("{", "is not JSON"), ('{"schema": "x"}', "is not a sg2vec-edge.profile/2")]
)
def test_bad_profiles(tmp_path, content, fragment):
    path = tmp_path / "bad.json"
    path.write_text(content)
    assert_user_error(run_cli("table", str(path)), fragment)
    assert_user_error(run_cli("table", str(tmp_path / "missing.json")), "cannot read profile")


# A CPU name (one line, as profiles hold) with every character LaTeX or Markdown reads.
AWKWARD_CPU = r"CPU | X #1 $5 {a} ~b ^c \d 50% a_b & <e> *f* `g` [h]"
LATEX_WORDS = {
    "textbackslash": "\\",
    "textasciitilde": "~",
    "textasciicircum": "^",
    "textless": "<",
    "textgreater": ">",
    "textbar": "|",
}


def latex_cells(line: str) -> list[str]:
    """A tabular row's cells as LaTeX prints them; an unescaped special character fails."""
    assert line.endswith(" \\\\"), line
    cells, text, i, line = [], "", 0, line[: -len(" \\\\")]
    while i < len(line):
        char = line[i]
        if char == "\\" and line[i + 1].isalpha():
            end = i + 1
            while end < len(line) and line[end].isalpha():
                end += 1
            word = line[i + 1 : end]
            assert word in LATEX_WORDS and line[end : end + 2] == "{}", (word, line)
            text, i = text + LATEX_WORDS[word], end + 2
        elif char == "\\":
            assert line[i + 1] in "{}#$%&_", line[i:]
            text, i = text + line[i + 1], i + 2
        elif char == "&":
            cells, text, i = cells + [text.strip()], "", i + 1
        else:
            assert char not in "#$%^_~{}|<>", (char, line)
            text, i = text + char, i + 1
    return cells + [text.strip()]


def markdown_cells(line: str) -> list[str]:
    """A GitHub table row's cells as shown: a backslash escapes, a bare pipe ends a cell."""
    assert line.startswith("| ") and line.endswith(" |"), line
    cells, text, i, line = [], "", 0, line[2:-2]
    while i < len(line):
        if line[i] == "\\":
            text, i = text + line[i + 1], i + 2
        elif line[i] == "|":
            cells, text, i = cells + [text.strip()], "", i + 1
        else:
            assert line[i] not in "`*_~[]<&$", (line[i], line)  # would mark the text up
            text, i = text + line[i], i + 1
    return cells + [text.strip()]


def csv_cells(text: str) -> list[list[str]]:
    import csv
    import io

    return [row for row in csv.reader(io.StringIO(text)) if row and not row[0].startswith("#")]


@pytest.mark.parametrize("fmt", ["markdown", "latex", "csv"])
def test_every_cell_is_escaped_so_an_awkward_cpu_name_keeps_the_columns(tmp_path, fmt):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(dict(measured("sg2vec", "host", 0.2, 308, cpu=AWKWARD_CPU))))
    result = run_cli("table", str(path), "--format", fmt, "--no-reference")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    if fmt == "markdown":
        rows = [markdown_cells(line) for line in lines[:1] + lines[2:3]]
    elif fmt == "latex":
        rows = [latex_cells(line) for line in (lines[2], lines[4])]  # the header and the row, between rules
    else:
        rows = csv_cells(result.stdout)
    header, (row,) = rows[0], rows[1:]
    assert header[-3:] == ["Size (KB)", "Power (W)", "Energy/frame (mJ)"] and len(row) == len(header) == 6
    assert row[:2] == ["sg2vec", f"measured: {AWKWARD_CPU}, ONNX Runtime from Python, 1 thread(s)"]
    assert row[2:] == ["0.2000", "308", "-", "-"]


@pytest.mark.parametrize("net", [0.0, -1.0], ids=["zero", "negative"])
def test_no_ratio_of_a_net_power_of_zero_or_less_and_the_line_says_why(net):
    """A ratio with a non-positive net power read "202.1% less power"."""
    text = render([measured("sg2vec", "host", 0.5, 308, net, net * 0.5), measured("dpm", "host", 5.0, 2777, 2.0, 10.0)])
    assert "less power" not in text and "less energy" not in text
    assert "no power ratio: a net power of 0 or less (a run window that drew no more than the idle one)" in text
    assert "no energy ratio: a net energy of 0 or less" in text and "10.0x faster" in text
