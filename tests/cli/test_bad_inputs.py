"""The bad-input contract across commands: one bad input of each command through a
new interpreter, as a user meets it; hypothesis feeding the readers of CSV logs,
target files and profiles with malformed inputs in-process, where no damaged meter log
may give a number; full and read-only filesystems as real tmpfs mounts (as root;
skipped elsewhere); and what reading the code found. The catalogue of bad inputs, one
file per command, is ``test_bad_<command>.py``."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from bad_inputs import (
    GOOD_POWER,
    T0,
    frames_dataset,
    generic_log,
    materialize,
    measured_profile,
    scratch,
)
from conftest import QUICK, REPO, TESTS, assert_user_error, run_cli, run_in_new_interpreter
from filesystems import fill, snapshot, tmpfs
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sg2vec_edge.errors import UserError
from sg2vec_edge.meters.csvformat import PRESETS
from sg2vec_edge.meters.csvlog import parse_log
from sg2vec_edge.meters.energy import Window, window_energy
from sg2vec_edge.profiling.store import load_profile
from sg2vec_edge.report.table import render
from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION
from sg2vec_edge.targets import load_target
from sg2vec_edge.util.tomlfile import read_toml

# One bad input per command through a new interpreter, as a user meets it: the cases
# above run in this one (``run_cli``), where a stray warning would not reach stderr.
CONTRACT = [
    ("export", {"mine.toml": 'name = "mine"\ndescription = "x"\narch = "any"\nonnx = 5\n'},
     ["export", "--target", "mine.toml", "--out", "new"], "onnx must be a table, not 5"),
    ("profile", {"export/sg2vec.onnx": "TRUNCATE"},
     ["profile", "--target", "host", "--model", "sg2vec", "--meter", "none", *QUICK], "the file is damaged"),
    ("table", {"p.json": "{"}, ["table", "p.json"], "is not JSON"),
    ("plot", {}, ["plot", "good.json", "--figure", "power"], "it has no meter samples"),
    ("energy", {"log.csv": generic_log(GOOD_POWER[:10] + ["nan"] + GOOD_POWER[11:])},
     ["energy", "good.json", "--meter", "csv:log.csv"], "not a physical reading"),
    ("check", {"bad.onnx": b"\x00garbage"}, ["check", "--target", "px2", "bad.onnx"], "is not an ONNX file"),
    ("simulate", {"taken/x": "x"}, ["simulate", "--clips", "1", "--out", "taken"], "taken already exists"),
    ("extract", {"d.json": "{"}, ["extract", "d.json", "--out", "new"], "d.json is not JSON"),
    ("convert", {"sg.pkl": b"garbage"}, ["convert", "--scene-graphs", "sg.pkl", "--out", "new"],
     "sg.pkl is not a readable dataset pickle"),
    ("train", {"ds/x": "x"}, ["train", "--model", "sg2vec", "--data", "ds", "--out", "run"], "ds is not a dataset"),
    ("evaluate", {}, ["evaluate", "nothing.onnx", "--data", "ds"], "nothing.onnx does not exist"),
]  # fmt: skip


@pytest.mark.parametrize("files,argv,message", [c[1:] for c in CONTRACT], ids=[c[0] for c in CONTRACT])
def test_each_command_keeps_the_contract_in_a_new_interpreter(default_export, tmp_path, files, argv, message):
    before = scratch(default_export[0], tmp_path, files)
    result = run_in_new_interpreter(*argv, cwd=tmp_path)
    assert_user_error(result, message)
    assert result.stdout == ""
    assert snapshot(tmp_path) == before


def test_the_contract_covers_every_command():
    from sg2vec_edge.cli import build_parser

    commands = build_parser()._subparsers._group_actions[0].choices
    assert sorted(commands) == sorted(case[0] for case in CONTRACT)


# --- generated malformed inputs, in-process ---------------------------------------------------

_CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10, 10**10).map(str),
    st.sampled_from(["", "nan", "inf", "-inf", "1e309", "abc", "2.0", "-5", " ", '"', "1,2"]),
    st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=6),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    rows=st.lists(st.tuples(_CELL, _CELL), min_size=0, max_size=40),
    good_rows=st.integers(0, 40),
)
def test_a_malformed_csv_log_gives_a_finite_physical_number_or_one_line(tmp_path, rows, good_rows):
    window = Window("run", T0, T0 + 5, 0.0, 5.0)
    path = tmp_path / "log.csv"
    path.write_text(generic_log(GOOD_POWER))  # the log unharmed: read, and exactly its 2 W
    assert window_energy(parse_log(path, PRESETS["generic"]), window, ["power"], "csv").power_w == pytest.approx(2.0)
    lines = [(repr(T0 - 1 + 0.5 * i), "2.0") for i in range(good_rows)] + list(rows)
    path.write_text("timestamp,power\n" + "".join(f"{t},{p}\n" for t, p in lines))
    try:
        energy = window_energy(parse_log(path, PRESETS["generic"]), window, ["power"], "csv")
    except UserError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    assert math.isfinite(energy.power_w) and energy.power_w >= 0
    assert math.isfinite(energy.energy_j) and energy.energy_j >= 0


_TOML_VALUE = st.one_of(
    st.integers(-5, 100),
    st.floats(allow_nan=False, allow_infinity=False, width=32),
    st.booleans(),
    st.text(alphabet="abcdefghijklmnopqrstuvwxyz-_ ", max_size=10),
    st.lists(st.integers(0, 30), max_size=3),
    st.lists(st.text(alphabet="abcdefgrapl", max_size=6), max_size=3),
)


def _toml_scalar(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_scalar(v) for v in value) + "]"
    return repr(value)


def _toml(table: dict) -> str:
    top = "".join(f"{k} = {_toml_scalar(v)}\n" for k, v in table.items() if not isinstance(v, dict))
    sections = "".join(
        f"\n[{k}]\n" + "".join(f"{kk} = {_toml_scalar(vv)}\n" for kk, vv in v.items())
        for k, v in table.items()
        if isinstance(v, dict)
    )
    return top + sections


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    target=st.sampled_from(["host", "px2", "nano", "agx-orin"]),
    key=st.sampled_from(
        [
            "name",
            "description",
            "arch",
            "tensorrt",
            "colour",
            "onnx",
            "power",
            "onnx.exporter",
            "onnx.opset",
            "onnx.export_opset",
            "onnx.ir_version",
            "onnx.allowed_ops",
            "onnx.extra",
            "power.meters",
            "power.total_rails",
            "power.note",
        ]
    ),
    value=st.one_of(st.none(), _TOML_VALUE),
)
def test_a_mutated_target_file_loads_or_gives_one_line(tmp_path, target, key, value):
    table = read_toml(REPO / "targets" / f"{target}.toml")
    table = {k: dict(v) if isinstance(v, dict) else v for k, v in table.items()}
    path = tmp_path / f"{target}.toml"
    path.write_text(_toml(table))  # the file unharmed, as this test writes it: loads as the shipped one
    assert load_target(str(path)).as_dict() == {
        **load_target(target).as_dict(),
        "sha256": load_target(str(path)).sha256,
    }
    head, _, tail = key.partition(".")
    holder, name = (table.setdefault(head, {}), tail) if tail else (table, head)
    assume(isinstance(holder, dict))  # a key inside a value that is no table: nothing to mutate
    if value is None:
        holder.pop(name, None)
    else:
        holder[name] = value
    path.write_text(_toml(table))
    try:
        loaded = load_target(str(path))
    except UserError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
        return
    assert isinstance(loaded.onnx.opset, int) and all(isinstance(m, str) for m in loaded.power.meters)


_JSON_SCALAR = st.one_of(st.none(), st.booleans(), st.integers(-3, 10**6), st.floats(-1e6, 1e6), st.text(max_size=5))
_JSON_VALUE = st.one_of(
    _JSON_SCALAR,
    st.lists(_JSON_SCALAR, max_size=3),
    st.dictionaries(st.sampled_from(["mean", "net", "idle", "run", "kind", "label", "cpu", "x"]), _JSON_SCALAR),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    key=st.sampled_from(
        [
            "schema",
            "model",
            "runtime",
            "target",
            "host",
            "host.cpu",
            "timing",
            "timing.intra_op_threads",
            "ait_ms",
            "ait_ms.mean",
            "size_kb",
            "power_w",
            "power_w.net",
            "power_w.idle",
            "energy_per_frame_mj",
            "energy_per_frame_mj.net",
            "meter",
            "meter.kind",
            "target_label",
            "reference",
            "reference.label",
        ]
    ),
    value=st.one_of(st.just("DELETE"), _JSON_VALUE),
)
def test_a_mutated_profile_renders_or_gives_one_line(tmp_path, key, value):
    profile = measured_profile(
        power_w={"idle": 1.0, "run": 3.0, "net": 2.0},
        energy_per_frame_mj={"gross": 0.75, "net": 0.5},
        meter={"kind": "rapl"},
    )
    path = tmp_path / "p.json"
    path.write_text(json.dumps(profile))  # the profile unharmed: its row shows its figures
    assert "| sg2vec | measured: CPU X, ONNX Runtime from Python, 1 thread(s) | 0.2500 | 310 | 2.00 | 0.50 |" in render(
        [load_profile(path)]
    )
    head, _, tail = key.partition(".")
    holder, name = (profile.get(head), tail) if tail else (profile, head)
    assume(isinstance(holder, dict))  # a key inside a value that is no table: nothing to mutate
    if value == "DELETE":
        holder.pop(name, None)
    else:
        holder[name] = value
    path.write_text(json.dumps(profile))
    try:
        text = render([load_profile(path), load_profile(path)], "csv")
    except UserError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    body = [row for row in csv.reader(io.StringIO(text)) if row and not row[0].startswith("#")][1:]
    for row in body:
        assert all(cell == "-" or math.isfinite(float(cell)) for cell in row[2:]), row


# --- full and read-only filesystems ---------------------------------------------------------------


@pytest.mark.needs_root
@pytest.mark.parametrize("state", ["read-only", "full", "too small for the export"])
def test_export_onto_a_filesystem_that_cannot_take_it(tmp_path, state):
    size = "2m" if state == "too small for the export" else "1m"
    with tmpfs(size, readonly=state == "read-only") as mountpoint:
        if state == "full":
            fill(mountpoint)
        before = snapshot(mountpoint)
        result = run_cli("export", "--out", str(mountpoint / "export"), cwd=tmp_path)
        expected = {
            "read-only": "Read-only file system",
            "full": "No space left",
            "too small for the export": "No space left",
        }
        assert_user_error(result, str(mountpoint), expected[state])
        assert snapshot(mountpoint) == before


OLD_PROFILES = sorted((TESTS / "data" / "profiles").glob("*.json"))


@pytest.mark.needs_root
@pytest.mark.parametrize("state", ["read-only", "full", "too small for the figures"])
def test_plot_onto_a_filesystem_that_cannot_take_the_figures_writes_none(tmp_path, state):
    # Four figures of about 50 KB each; the probe of 64 KB fits in 150 KB, they do not.
    with tmpfs("150k" if state == "too small for the figures" else "1m", readonly=state == "read-only") as mountpoint:
        if state == "full":
            fill(mountpoint)
        before = snapshot(mountpoint)
        result = run_cli("plot", *map(str, OLD_PROFILES), "--out", str(mountpoint / "figures"), cwd=tmp_path)
        assert_user_error(result, str(mountpoint), "Read-only" if state == "read-only" else "No space left")
        assert snapshot(mountpoint) == before


@pytest.mark.needs_root
@pytest.mark.parametrize("state", ["read-only", "full"])
def test_profile_refuses_an_unwritable_out_before_measuring(default_export, tmp_path, state):
    with tmpfs("1m", readonly=state == "read-only") as mountpoint:
        if state == "full":
            fill(mountpoint)
        before = snapshot(mountpoint)
        result = run_cli(
            "profile",
            "--target",
            "host",
            "--meter",
            "none",
            "--artifacts",
            str(default_export[0]),
            "--out",
            str(mountpoint / "profiles"),
            *QUICK,
            cwd=tmp_path,
        )
        assert_user_error(result, str(mountpoint), "Read-only" if state == "read-only" else "No space left")
        assert "idle window" not in result.stdout
        assert snapshot(mountpoint) == before


@pytest.mark.needs_root
def test_energy_into_a_read_only_folder_leaves_the_profile_as_it_was(tmp_path):
    (tmp_path / "log.csv").write_text(generic_log(GOOD_POWER))
    with tmpfs("1m") as mountpoint:
        (mountpoint / "p.json").write_text(json.dumps(measured_profile()))
        subprocess.run(["mount", "-o", "remount,ro", str(mountpoint)], check=True)
        before = snapshot(mountpoint)
        result = run_cli("energy", str(mountpoint / "p.json"), "--meter", f"csv:{tmp_path / 'log.csv'}", cwd=tmp_path)
        assert_user_error(result, str(mountpoint), "Read-only file system")
        assert snapshot(mountpoint) == before


# --- found by reading the code ------------------------------------------------------------------------


def test_a_new_file_gets_the_umask_without_the_process_umask_being_swapped(tmp_path, monkeypatch):
    """os.umask can only swap the mask: between the two calls, a thread creating a
    file would get mode 0o666."""
    from sg2vec_edge.util.files import staged

    mask = int(next(line for line in open("/proc/self/status") if line.startswith("Umask:")).split()[1], 8)
    monkeypatch.setattr(os, "umask", lambda value: pytest.fail("the process umask was swapped"))
    path = Path(staged(tmp_path, "x", ".t-"))
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask


def test_a_file_is_hashed_in_chunks_not_read_whole(tmp_path, monkeypatch):
    from sg2vec_edge.util.files import HASH_CHUNK, file_sha256

    data = os.urandom(3 * HASH_CHUNK + 17)
    (tmp_path / "big.pkl").write_bytes(data)
    monkeypatch.setattr(Path, "read_bytes", lambda self: pytest.fail("read whole into memory"))
    assert file_sha256(tmp_path / "big.pkl") == hashlib.sha256(data).hexdigest()


def test_an_untrained_export_whose_seed_or_config_was_altered_is_refused(untrained_export, tmp_path):
    from sg2vec_edge.models import registry

    export = tmp_path / "export"
    shutil.copytree(untrained_export[0], export)
    materialize(tmp_path, frames_dataset("ds", [7, 7]))
    import onnx

    from sg2vec_edge.runtimes.artifacts import METADATA_KEY

    model = onnx.load(str(export / "dpm.onnx"))
    entry = next(p for p in model.metadata_props if p.key == METADATA_KEY)
    facts = json.loads(entry.value)
    facts["weights"]["seed"] = "zero"
    entry.value = json.dumps(facts)
    onnx.save(model, str(export / "dpm.onnx"))
    result = run_cli("evaluate", "export/dpm.onnx", "--data", "ds", cwd=tmp_path)
    assert_user_error(result, 'gives the untrained weights\' seed as "zero", not a whole number')
    with pytest.raises(UserError, match=r"a configuration no sg2vec can have \(fc_dim must be a whole number"):
        registry.get("sg2vec").config({"fc_dim": 10**9})  # before a module of 10^9 units is allocated
    with pytest.raises(UserError, match="no sg2vec can have"):
        registry.get("sg2vec").config({"num_layers": -1, "colour": "red"})


def test_an_old_manifest_entry_that_is_a_link_out_of_the_folder_is_not_kept(tmp_path):
    from sg2vec_edge.exporters.pipeline import MANIFEST_SCHEMA, _previous_entries
    from sg2vec_edge.util.files import file_sha256

    (tmp_path / "outside.onnx").write_bytes(b"x")
    out = tmp_path / "export"
    out.mkdir()
    (out / "sg2vec.onnx").symlink_to(tmp_path / "outside.onnx")
    (out / "dpm.onnx").write_bytes(b"y")
    entries = [{"model": m, "file": f"{m}.onnx", "sha256": file_sha256(out / f"{m}.onnx")} for m in ("sg2vec", "dpm")]
    (out / "manifest.json").write_text(json.dumps({"schema": MANIFEST_SCHEMA, "artifacts": entries, "models": {}}))
    _, kept = _previous_entries(out, set())
    assert [a["file"] for a in kept] == ["dpm.onnx"]


def test_a_new_dataset_folder_has_the_permissions_of_a_new_folder(tmp_path):
    from sg2vec_edge.datasets.format import write_dataset

    mask = int(next(line for line in open("/proc/self/status") if line.startswith("Umask:")).split()[1], 8)
    write_dataset(tmp_path / "ds", [], SG_COLLISION, 15, {})
    assert (tmp_path / "ds").stat().st_mode & 0o777 == 0o777 & ~mask  # not mkdtemp's 0700


@pytest.mark.needs_root
def test_a_late_error_of_simulate_is_the_only_line_on_stderr(tmp_path):
    with tmpfs("68k") as mountpoint:  # room for the 64 KB probe, not for 20 clips of a 4 KB page or more each
        result = run_in_new_interpreter(
            "simulate", "--clips", "20", "--seed", "1", "--workers", "2", "--out", str(mountpoint / "ds")
        )
        assert_user_error(result, f"cannot write the dataset {mountpoint / 'ds'}: No space left on device")
        assert snapshot(mountpoint) == {}


def test_minus_zero_is_read_as_zero():
    """``--horizon -0`` wrote ``horizon_s: -0.0`` into a dataset's provenance."""
    from sg2vec_edge.cli.arguments import number

    read = number(float, 0, 2)("-0")
    assert read == 0 and math.copysign(1, read) == 1
