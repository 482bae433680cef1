"""The hardware comparison table, checked against the paper's own derived claims."""

from __future__ import annotations

import json

import pytest

from conftest import REPO, assert_user_error, run_cli
from sg2vec_edge.report.table import load_profile, render

REFERENCE = sorted((REPO / "profiles" / "reference").glob("*.json"))


def test_reference_rows_reproduce_the_papers_claims():
    text = render([load_profile(p) for p in REFERENCE])
    assert "| sg2vec | paper (Malawade, Yu et al. 2022) | 0.2549 | 0.4828 | 331 | 2.99 | 1.44 |" in text
    assert "| DPM | paper (Malawade, Yu et al. 2022) | 1.3930 | 4.5350 | 2,764 | 4.42 | 20.00 |" in text
    # The paper: 88.0% smaller, 32.4% less power, 92.8% less energy per frame, 2,071 vs 220 frames/s,
    # "9.3x faster" (4.535 / 0.4828 = 9.39, which the paper truncates).
    assert "88.0% smaller model" in text and "32.4% less power" in text and "92.8% less energy per frame" in text
    assert "9.4x faster on px2 (2,071 vs 221 frames/s)" in text


def measured(model, target, ait, size, power=None, energy=None, runtime="onnxruntime", cpu="CPU X"):
    return {
        "schema": "sg2vec-edge.profile/1",
        "model": model,
        "runtime": runtime,
        "target": target,
        "host": {"cpu": cpu},
        "timing": {"intra_op_threads": 1},
        "ait_ms": {"mean": ait},
        "size_kb": size,
        "power_w": None if power is None else {"idle": 1.0, "run": 1.0 + power, "net": power},
        "energy_per_frame_mj": None if energy is None else {"gross": 0.0, "net": energy},
    }


def test_measured_rows_sit_beside_the_reference_and_ratios_stay_within_one_source():
    profiles = [
        measured("sg2vec", "xavier-nx", 0.5, 308, 1.0, 0.5),
        measured("dpm", "xavier-nx", 5.0, 2777, 2.0, 10.0),
        measured("dpm", "xavier-nx", 4.0, 2777, runtime="torchscript"),
    ]
    text = render(profiles + [load_profile(p) for p in REFERENCE])
    assert "10.0x faster on xavier-nx" in text and "50.0% less power" in text and "95.0% less energy" in text
    assert "torchscript" in text and text.count("sg2vec vs DPM") == 2  # the lone torchscript row gets no ratio


def test_csv_and_latex(tmp_path):
    profiles = [load_profile(p) for p in REFERENCE]
    csv_text = render(profiles, "csv")
    assert csv_text.splitlines()[0] == "Model,Source,pc AIT (ms),px2 AIT (ms),Size (KB),Power (W),Energy/frame (mJ)"
    assert 'DPM,"paper (Malawade, Yu et al. 2022)",1.3930,4.5350,2764,4.42,20.00' in csv_text
    latex = render(profiles, "latex")
    assert latex.startswith("\\begin{tabular}") and "88.0\\% smaller" in latex


def test_table_command(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(measured("sg2vec", "host", 0.2, 308)))
    result = run_cli("table", str(path), "--format", "csv")
    assert result.returncode == 0, result.stderr
    assert 'sg2vec,"measured: CPU X, onnxruntime, 1 thread(s)"' in result.stdout
    assert "paper" in result.stdout
    assert "paper" not in run_cli("table", str(path), "--no-reference").stdout


@pytest.mark.parametrize(
    "content,fragment", [("{", "is not JSON"), ('{"schema": "x"}', "is not a sg2vec-edge.profile/1")]
)
def test_bad_profiles(tmp_path, content, fragment):
    path = tmp_path / "bad.json"
    path.write_text(content)
    assert_user_error(run_cli("table", str(path)), fragment)
    assert_user_error(run_cli("table", str(tmp_path / "missing.json")), "cannot read profile")
