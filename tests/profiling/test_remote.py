"""``profile --remote``: boards measured from this machine over a real OpenSSH server
(``boards.py``) on loopback, whose "board" is a folder of this machine with a Python
that has only NumPy and ONNX Runtime, and the stand-in tegrastats replaying real Orin
Nano lines (tests/data/tegrastats). The supervisor runs under Python 3.6 where pyenv
has it (JetPack 4's), and is held to Python 3.5's syntax."""

from __future__ import annotations

import ast
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import tokenize
from pathlib import Path

import numpy as np
import pytest
from boards import board_python, client_key, have_sshd, start_sshd
from conftest import (
    AS_AT_A_TERMINAL,
    QUICK,
    REPO,
    TESTS,
    WARM_UP,
    assert_user_error,
    gone,
    logging_meter,
    run_cli,
    stand_in_tegrastats,
    stand_in_trtexec,
)

from sg2vec_edge import board as board_side
from sg2vec_edge.models import registry
from sg2vec_edge.profiling.host import host_metadata
from sg2vec_edge.profiling.inputs import model_inputs
from sg2vec_edge.profiling.remote import transport
from sg2vec_edge.profiling.remote.ssh import receiving
from sg2vec_edge.profiling.runners import harness_build
from sg2vec_edge.profiling.runners.python import make_query
from sg2vec_edge.profiling.store import load_profile
from sg2vec_edge.runtimes.artifacts import read_facts, tensor_names
from sg2vec_edge.runtimes.onnx_runtime import OnnxRuntime
from sg2vec_edge.util.files import file_sha256

BOARD = REPO / "sg2vec_edge" / "board"
DATA = TESTS / "data" / "tegrastats"
PYTHON36 = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions" / "3.6.15" / "bin" / "python3.6"
needs_sshd = pytest.mark.skipif(
    not have_sshd(), reason="needs root and OpenSSH's sshd (apt-get install openssh-server)"
)


def orin_nano_lines() -> dict[float, str]:
    """Real Orin Nano lines by their VDD_IN in W (12.479 and 4.824)."""
    lines = [t for t in (DATA / "ORIN_NANO.txt").read_text().splitlines() if t.strip() and not t.startswith("#")]
    return {int(re.search(r"VDD_IN (\d+)mW", t).group(1)) / 1000: t for t in lines}


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """Two boards (two sshd), the key that reaches them, their Pythons, and tegrastats."""
    if not have_sshd():
        pytest.skip("needs root and OpenSSH's sshd (apt-get install openssh-server)")
    folder = tmp_path_factory.mktemp("lab")
    key = client_key(folder / "keys")
    servers = []
    try:
        for alias in ("board-a", "board-b"):
            servers.append(start_sshd(folder / "ssh", alias, key, cache=folder / f"{alias}-home"))
        lines = orin_nano_lines()
        (folder / "idle.txt").write_text(lines[4.824] + "\n")
        (folder / "run.txt").write_text(lines[12.479] + "\n")
        yield {
            "folder": folder,
            "servers": {s.alias: s for s in servers},
            "config": servers[0].config,
            "python": board_python(folder / "python"),
            "bare_python": board_python(folder / "bare-python", ("numpy",)),
            "bin": stand_in_tegrastats(folder),
        }
    finally:
        for server in servers:
            server.stop()


def remote_args(lab, *boards: str, python: str | None = None, step: Path | None = None) -> list[str]:
    env = [f"PATH={lab['bin']}:/usr/bin:/bin", f"FAKE_TEGRASTATS_LINES={lab['folder'] / 'idle.txt'}"]
    env += [f"FAKE_TEGRASTATS_RUN_LINES={lab['folder'] / 'run.txt'}", f"FAKE_TEGRASTATS_STEP={step or '/nonexistent'}"]
    args = [arg for board in boards for arg in ("--remote", board)]
    args += ["--ssh-config", str(lab["config"]), "--remote-python", str(python or lab["python"])]
    return args + [arg for value in env for arg in ("--remote-env", value)]


def profile_remote(lab, artifacts: Path, out: Path, *args: str, boards=("board-a",), at=None, python=None, step=None):
    return run_cli(
        "profile", "--target", "orin-nano", "--artifacts", str(artifacts), "--out", str(out), *QUICK,
        *remote_args(lab, *boards, python=python, step=step), *args, at=at,
    )  # fmt: skip


def written(out: Path) -> list[dict]:
    return [load_profile(p) for p in sorted(out.glob("*.json"))] if out.exists() else []


def board_processes(lab) -> list[str]:
    """Every process of the runs, on the boards (the supervisor, the runner, tegrastats:
    each started from, or working in, the lab's folder) and here (sg2vec-edge, ssh),
    all but this one and the servers' listeners."""
    skip = {os.getpid(), *(s.process.pid for s in lab["servers"].values())}
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) in skip:
            continue
        try:
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            folder = os.readlink(entry / "cwd")
        except OSError:
            continue  # ended meanwhile, or not ours to look at
        if str(lab["folder"]) in command or folder.startswith(str(lab["folder"])):
            found.append(f"{entry.name} {command}")
    return found


def no_board_processes(lab, within_s: float = 10.0) -> list[str]:
    deadline = time.monotonic() + within_s
    while (left := board_processes(lab)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return left


@needs_sshd
def test_a_board_profile_holds_the_boards_power_windows_and_what_was_copied(lab, default_export, tmp_path):
    out, step = tmp_path / "profiles", tmp_path / "step"
    result = profile_remote(
        lab, default_export[0], out, "--model", "sg2vec", "--meter", "tegrastats", at={WARM_UP: step.touch}, step=step
    )
    assert result.returncode == 0, result.stderr
    (profile,) = written(out)
    # The board's rail, counted over the board's windows: idle lines, then the load's.
    power = profile["power_w"]
    assert power["run"] == pytest.approx(12.479, rel=1e-9)
    assert 4.824 - 1e-9 <= power["idle"] <= 4.824 + 0.5 * 0.1 * (12.479 - 4.824) + 1e-9
    assert profile["energy_per_frame_mj"]["gross"] == pytest.approx(12.479 * profile["ait_ms"]["mean"])
    assert profile["meter"]["rails"] == ["VDD_IN"] and profile["meter"]["clock"] == "monotonic"
    windows = profile["windows"]
    assert windows["idle"]["end_monotonic"] <= windows["run"]["start_monotonic"]
    assert windows["run"]["duration_s"] >= 1.0 and profile["ait_ms"]["n"] >= 20
    # What ran there, and how it got there.
    remote = profile["remote"]
    assert remote["destination"] == "board-a" and profile["target_label"] == "orin-nano (board-a)"
    assert remote["copied"]["artifacts/sg2vec.onnx"]["sha256"] == file_sha256(default_export[0] / "sg2vec.onnx")
    assert remote["copied"]["board/runner.py"]["sha256"] == file_sha256(BOARD / "runner.py")
    command = remote["commands"]
    assert "board/runner.py --model artifacts/sg2vec.onnx" in command["run"] and command["before"] is None
    assert command["meter"]["command"] == ["tegrastats", "--interval", "100"]
    assert profile["host"]["versions"]["onnxruntime"] and profile["host"]["machine"] == os.uname().machine
    # The board is this machine: its host is described as a local profile describes it.
    local = host_metadata()
    assert set(profile["host"]) == set(local)
    same = ("hostname", "machine_id", "machine", "kernel", "os", "cpu", "cpu_count", "memory_bytes", "nvpmodel")
    assert {k: profile["host"][k] for k in same} == {k: local[k] for k in same}
    assert profile["providers"] == ["CPUExecutionProvider"]
    assert "orin-nano (board-a) AIT (ms)" in result.stdout  # the table
    assert no_board_processes(lab) == []


@needs_sshd
def test_an_external_meters_log_written_on_the_board(lab, default_export, tmp_path):
    """A meter logging at 20 Hz on the board (3 W, then 7.5 W once the idle window is
    over), its rows on the board's wall clock, read back after the run."""
    log, out = tmp_path / "meter.csv", tmp_path / "profiles"
    with logging_meter(log, 0.05) as loaded:
        result = profile_remote(lab, default_export[0], out, "--model", "sg2vec", "--meter", f"csv:{log}",
                                at={WARM_UP: loaded.set})  # fmt: skip
    assert result.returncode == 0, result.stderr
    (profile,) = written(out)
    assert profile["meter"]["kind"] == "csv" and profile["meter"]["path"] == str(log)
    assert profile["power_w"]["run"] == pytest.approx(7.5, rel=1e-9)
    assert 3.0 - 1e-3 <= profile["power_w"]["idle"] <= 3.0 + 0.5 * 0.06 * 4.5


@needs_sshd
def test_the_boards_ina3221_monitors_polled_there(lab, default_export, tmp_path):
    """A JetPack 4 board's sysfs (the iio layout: mW by rail name), read on the board."""
    device = tmp_path / "sys" / "ina3221x" / "6-0040" / "iio:device0"
    device.mkdir(parents=True)
    for channel, (name, mw) in enumerate([("POM_5V_IN", 2793), ("POM_5V_GPU", 76), ("POM_5V_CPU", 1222)]):
        (device / f"rail_name_{channel}").write_text(name + "\n")
        (device / f"in_power{channel}_input").write_text(f"{mw}\n")
    out = tmp_path / "profiles"
    result = profile_remote(lab, default_export[0], out, "--target", "nano", "--model", "sg2vec", "--meter",
                            "ina3221", "--ina3221-root", str(tmp_path / "sys"))  # fmt: skip
    assert result.returncode == 0, result.stderr
    (profile,) = written(out)
    assert profile["meter"]["rails"] == ["POM_5V_IN"]
    assert profile["power_w"]["idle"] == pytest.approx(2.793) and profile["power_w"]["run"] == pytest.approx(2.793)
    (device / "in_power0_input").unlink()  # a board whose module-input rail is gone: refused before measuring
    result = profile_remote(lab, default_export[0], out, "--target", "nano", "--meter", "ina3221", "--ina3221-root",
                            str(tmp_path / "sys"))  # fmt: skip
    assert_user_error(result, "the INA3221 sysfs output has no module-input rail (POM_5V_IN)")
    assert "idle window" not in result.stdout


@needs_sshd
def test_two_boards_at_once_side_by_side_and_nothing_copied_the_second_time(lab, default_export, tmp_path, monkeypatch):
    """Each supervisor also gives up on this end after 2 s without a heartbeat: the
    measurements, longer than that, need the heartbeats to get through."""
    monkeypatch.setattr(transport, "LIFELINE_S", 2.0)
    monkeypatch.setattr(transport, "HEARTBEAT_S", 0.3)
    runs = []
    for out in (tmp_path / "first", tmp_path / "second"):
        result = profile_remote(lab, default_export[0], out, "--model", "sg2vec", "--meter", "none", "--idle", "0.3",
                                "--duration", "0.5", boards=("board-a", "board-b"))  # fmt: skip
        assert result.returncode == 0, result.stderr
        runs.append({p["remote"]["destination"]: p for p in written(out)})
    first, second = runs
    assert sorted(first) == ["board-a", "board-b"]
    # Measured at once (the second time, when neither board waits for a copy): each
    # board's windows overlap the other's.
    a, b = (second[board]["windows"] for board in ("board-a", "board-b"))
    assert (
        a["idle"]["start_monotonic"] < b["run"]["end_monotonic"]
        and b["idle"]["start_monotonic"] < a["run"]["end_monotonic"]
    )
    assert first["board-a"]["remote"]["folder"] != first["board-b"]["remote"]["folder"]
    for board in ("board-a", "board-b"):
        copied = second[board]["remote"]["copied"]
        assert set(copied) >= {"board/supervisor.py", "board/runner.py", "artifacts/sg2vec.onnx"}
        assert not any(f["copied"] for f in copied.values()), copied
    table = result.stdout
    row = next(line for line in table.splitlines() if line.startswith("| sg2vec | measured"))
    assert "orin-nano (board-a) AIT (ms) | orin-nano (board-b) AIT (ms)" in table
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert "on boards over SSH" in cells[1] and cells[2:4] == ["-", "-"]  # the paper's pc and px2 columns
    assert [float(c) for c in cells[4:6]] == [
        pytest.approx(second[b]["ait_ms"]["mean"], abs=1e-4) for b in ("board-a", "board-b")
    ]


@needs_sshd
@pytest.mark.slow
@pytest.mark.needs_cmake
@pytest.mark.skipif(not (shutil.which("cmake") and shutil.which("c++")), reason="needs cmake and a C++17 compiler")
def test_the_cpp_harness_built_on_the_board_times_it_with_its_power(lab, default_export, tmp_path, request):
    """The board's ONNX Runtime: a release folder (include/, lib/) as a Jetson has one unpacked.
    DPM's 40 warm-up queries (0.4 s) leave tegrastats time to step to the load's lines
    before the run window, which the harness starts at once."""
    cache = request.config.cache.mkdir("sg2vec-edge-harness")
    saved = os.environ.get("SG2VEC_EDGE_CACHE")
    os.environ["SG2VEC_EDGE_CACHE"] = str(cache)
    try:
        headers = harness_build.fetched_headers(print)
    finally:
        os.environ.pop("SG2VEC_EDGE_CACHE") if saved is None else os.environ.update(SG2VEC_EDGE_CACHE=saved)
    root = tmp_path / "onnxruntime"
    (root / "lib").mkdir(parents=True)
    (root / "include").symlink_to(headers)
    library = harness_build._onnxruntime_library()
    (root / "lib" / library.name).symlink_to(library)
    (root / "lib" / "libonnxruntime.so").symlink_to(library.name)  # as a release's lib/ has it
    out, step = tmp_path / "profiles", tmp_path / "step"
    result = profile_remote(
        lab, default_export[0], out, "--model", "dpm", "--runtime", "cpp-onnxruntime", "--meter", "tegrastats",
        "--remote-env", f"ONNXRUNTIME_ROOT={root}", "--warmup", "40", at={WARM_UP: step.touch}, step=step,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    (profile,) = written(out)
    assert (
        profile["harness"]["library"] == "onnxruntime" and "/harness/cpp-onnxruntime-" in profile["harness"]["binary"]
    )
    assert profile["power_w"]["run"] == pytest.approx(12.479, rel=1e-9)
    assert set(profile["remote"]["copied"]) >= {"cpp/harness.hpp", "cpp/CMakeLists.txt", "inputs/dpm/inputs.txt"}
    assert profile["ait_ms"]["n"] >= 20
    assert no_board_processes(lab) == []


@needs_sshd
@pytest.mark.needs_cmake
@pytest.mark.skipif(not (shutil.which("cmake") and shutil.which("c++")), reason="needs cmake and a C++17 compiler")
def test_a_board_without_onnx_runtime_s_headers_is_one_line_naming_the_setting(lab, default_export, tmp_path):
    """What the harness's CMakeLists.txt did not find, phrased for a board: the setting
    to give over --remote-env, and nothing built or left running."""
    empty = tmp_path / "not-a-release"
    empty.mkdir()
    result = profile_remote(
        lab, default_export[0], tmp_path / "profiles", "--model", "sg2vec", "--runtime", "cpp-onnxruntime",
        "--meter", "none", "--remote-env", f"ONNXRUNTIME_ROOT={empty}",
    )  # fmt: skip
    assert_user_error(
        result,
        f"the board lacks ONNX Runtime's C++ headers (onnxruntime_cxx_api.h) under ONNXRUNTIME_ROOT={empty}: "
        "give --remote-env ONNXRUNTIME_ROOT=FOLDER, an unpacked ONNX Runtime release (include/, lib/",
    )
    assert written(tmp_path / "profiles") == [] and no_board_processes(lab) == []


@needs_sshd
@pytest.mark.skipif(not PYTHON36.exists(), reason="needs pyenv's Python 3.6")
def test_trtexec_on_a_board_with_python_36_and_no_onnxruntime(lab, default_export, tmp_path):
    """A JetPack 4 board with trtexec and tegrastats alone: the engine built there
    outside the windows, the run window trtexec's own timing trace, the board's rail."""
    fixture, step, out = tmp_path / "fixture", tmp_path / "step", tmp_path / "profiles"
    fixture.mkdir()
    trtexec_data = DATA.parent / "trtexec"
    banner = (trtexec_data / "banners.txt").read_text().splitlines()[1]
    (fixture / "help.txt").write_text((trtexec_data / "trt86-help-options.txt").read_text())
    trace = [
        "[I] Starting inference",
        "[I] Warmup completed 6 queries over 200 ms",
        "[I] Timing trace has 40 queries over 0.5 s",
    ]
    (fixture / "run.log").write_text("\n".join([banner, *trace]) + "\n")
    (fixture / "run.sleep").write_text("1.0")  # a warm-up, then 0.5 s of timed queries
    (fixture / "times.json").write_text((trtexec_data / "trt8-mobilenet-qat.times.json").read_text())
    bin_dir = stand_in_trtexec(tmp_path)
    result = profile_remote(
        lab, default_export[0], out, "--model", "sg2vec", "--runtime", "trtexec", "--meter", "tegrastats",
        "--tegrastats-interval", "50", "--remote-env", f"TRTEXEC_FIXTURE={fixture}",
        "--remote-env", f"PATH={bin_dir}:{lab['bin']}:/usr/bin:/bin",
        python=str(PYTHON36), at={WARM_UP: step.touch}, step=step,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    (profile,) = written(out)
    recorded = [r["latencyMs"] for r in json.loads((fixture / "times.json").read_text())]
    assert profile["ait_ms"]["n"] == 40 and profile["ait_ms"]["mean"] == pytest.approx(np.mean(recorded), rel=1e-6)
    assert profile["windows"]["run"]["duration_s"] == pytest.approx(0.5, abs=1e-6)
    assert profile["power_w"]["run"] == pytest.approx(12.479, rel=1e-9)
    assert profile["host"]["python"] == "3.6.15" and profile["trtexec"]["path"] == str(bin_dir / "trtexec")
    assert profile["host"]["versions"]["tensorrt"] == profile["trtexec"]["version"] == "8.2.1"
    build, run = (fixture / "calls").read_text().splitlines()[1:]
    assert "--onnx=artifacts/sg2vec.onnx" in build and "--saveEngine=inputs/sg2vec/model.engine" in build
    assert "--loadEngine=inputs/sg2vec/model.engine" in run and "--exportTimes=inputs/sg2vec/times.json" in run
    assert no_board_processes(lab) == []


def _started(lab, artifacts: Path, out: Path, *args: str) -> subprocess.Popen:
    """``profile --remote board-a`` in a new interpreter, once it is measuring on the board."""
    process = subprocess.Popen(
        [sys.executable, "-c", AS_AT_A_TERMINAL, "profile", "--target", "orin-nano", "--artifacts", str(artifacts),
         "--out", str(out), "--model", "sg2vec", "--meter", "tegrastats", "--duration", "60", "--idle", "1",
         *remote_args(lab, "board-a"), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
        env={**os.environ, "PYTHONFAULTHANDLER": "1"},  # a hang ended with SIGABRT shows where every thread was
    )  # fmt: skip
    for line in process.stdout:
        if WARM_UP in line:
            break
    else:
        raise AssertionError(process.communicate()[1])
    time.sleep(1.0)  # the runner and tegrastats running on the board
    running = "\n".join(board_processes(lab))
    assert all(p in running for p in ("board/supervisor.py", "board/runner.py", "bin/tegrastats")), running
    return process


def _ended(process: subprocess.Popen, within_s: float) -> str:
    """Its standard error once it has ended; if it has not within ``within_s``, where it hangs."""
    try:
        return process.communicate(timeout=within_s)[1]
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGABRT)
        raise AssertionError(f"still running after {within_s} s:\n{process.communicate()[1]}") from None


@needs_sshd
def test_ctrl_c_stops_everything_on_the_board_and_writes_no_profile(lab, default_export, tmp_path):
    out = tmp_path / "profiles"
    process = _started(lab, default_export[0], out)
    process.send_signal(signal.SIGINT)
    stderr = _ended(process, 30)
    assert process.returncode == 130
    assert stderr.strip().splitlines() == ["sg2vec-edge: interrupted; nothing half-written was left behind"]
    assert no_board_processes(lab) == []
    assert written(out) == []


@needs_sshd
@pytest.mark.parametrize("number", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_a_kill_or_a_hangup_stops_everything_on_the_board_as_ctrl_c_does(lab, default_export, tmp_path, number):
    out = tmp_path / "profiles"
    process = _started(lab, default_export[0], out)
    process.send_signal(number)
    stderr = _ended(process, 30)
    assert process.returncode == 128 + number
    name = signal.Signals(number).name
    assert stderr.strip().splitlines() == [f"sg2vec-edge: stopped by {name}; nothing half-written was left behind"]
    assert no_board_processes(lab) == []
    assert written(out) == []


@needs_sshd
def test_a_supervisor_killed_on_the_board_takes_what_it_started_with_it(lab, default_export, tmp_path):
    """As the out-of-memory killer ends it: SIGKILL, none of its own code runs. Its
    reaper ends the runner and tegrastats (which lead sessions of their own)."""
    out = tmp_path / "profiles"
    process = _started(lab, default_export[0], out)
    (supervisor,) = [int(p.split()[0]) for p in board_processes(lab) if "board/supervisor.py" in p and "ssh" not in p]
    os.kill(supervisor, signal.SIGKILL)
    stderr = _ended(process, 60)
    assert process.returncode == 2
    assert stderr.strip().splitlines() == [
        "sg2vec-edge: error: the board-side supervisor on board-a was killed during the run of sg2vec (a signal: the "
        "out-of-memory killer, or a kill on the board); what it started there was ended with it"
    ]
    assert no_board_processes(lab) == []
    assert written(out) == []


@needs_sshd
def test_a_connection_killed_mid_run_stops_the_board_and_says_so(lab, default_export, tmp_path):
    out = tmp_path / "profiles"
    process = _started(lab, default_export[0], out)
    for pid in lab["servers"]["board-a"].connection_pids():
        os.kill(pid, signal.SIGKILL)  # the board's end of the connection
    stderr = _ended(process, 60)
    assert process.returncode == 2
    (line,) = stderr.strip().splitlines()
    assert "the connection to board-a was lost during the run of sg2vec" in line
    assert no_board_processes(lab) == []
    assert written(out) == []


@needs_sshd
@pytest.mark.parametrize(
    "host_block,message",
    [
        (
            "IdentityFile {other}\n  IdentitiesOnly yes\n  UserKnownHostsFile {known}",
            "board-x refused this machine's key",
        ),
        (
            "IdentityFile {key}\n  IdentitiesOnly yes\n  UserKnownHostsFile {empty}",
            "has a host key this machine does not know",
        ),
        ("Port 1\n  IdentityFile {key}", "board-x is unreachable: nothing accepts SSH there"),
    ],
    ids=["wrong key", "unknown host key", "nothing listening"],
)
def test_a_board_that_cannot_be_reached_is_one_line(lab, default_export, tmp_path, host_block, message):
    server = lab["servers"]["board-a"]
    config = tmp_path / "ssh_config"
    other = client_key(tmp_path / "other")
    (tmp_path / "empty").write_text("")
    block = host_block.format(other=other, known=server.folder / "known_hosts", empty=tmp_path / "empty",
                              key=lab["folder"] / "keys" / "id_test")  # fmt: skip
    config.write_text(
        f"Host board-x\n  HostName 127.0.0.1\n  {block}\n  Port {server.port}\n  User root\n  HostKeyAlias board-a\n"
        "  StrictHostKeyChecking yes\n"  # the first value ssh reads of an option is the one it takes
    )
    result = run_cli("profile", "--target", "orin-nano", "--artifacts", str(default_export[0]), "--out",
                     str(tmp_path / "out"), "--remote", "board-x", "--ssh-config", str(config), *QUICK)  # fmt: skip
    assert_user_error(result, message)
    assert not (tmp_path / "out").exists()


@needs_sshd
def test_one_board_under_two_names_is_refused(lab, default_export, tmp_path):
    config = tmp_path / "ssh_config"
    text = lab["config"].read_text()
    block = text[text.index("Host board-a\n") : text.index("Host board-b\n")]
    config.write_text(text + block.replace("Host board-a\n", "Host board-a-again\n"))
    result = run_cli("profile", "--target", "orin-nano", "--artifacts", str(default_export[0]), "--out",
                     str(tmp_path / "out"), *QUICK, *remote_args(lab, "board-a", "board-a-again"), "--meter", "none",
                     "--ssh-config", str(config))  # fmt: skip
    assert_user_error(result, "are one board (machine id")
    assert not (tmp_path / "out").exists() and no_board_processes(lab) == []


@needs_sshd
def test_a_board_python_without_onnxruntime_says_what_to_install(lab, default_export, tmp_path):
    result = profile_remote(lab, default_export[0], tmp_path / "out", "--meter", "none", python=lab["bare_python"])
    assert_user_error(result, "cannot import onnxruntime: install it there (pip3 install numpy onnxruntime")
    result = profile_remote(lab, default_export[0], tmp_path / "out", "--meter", "none", "--providers", "cuda,cpu")
    assert_user_error(result, "ONNX Runtime on board-a has no CUDAExecutionProvider: it has")
    assert "idle window" not in result.stdout
    assert no_board_processes(lab) == []


@pytest.mark.parametrize("model", registry.NAMES)
def test_the_board_runner_gives_the_outputs_of_the_local_runtime(default_export, tmp_path, model):
    """The board-side runner (its own protocol: the feeds, the state carried) answers each
    query as sg2vec-edge's ONNX Runtime runtime does, in a Python without sg2vec-edge."""
    path = default_export[0] / f"{model}.onnx"
    facts = read_facts(path, model)
    queries = registry.get(model).queries
    feeds = model_inputs(registry.get(model), facts).feeds[:6]
    start = queries.start_state(facts)
    np.savez(
        tmp_path / "feeds.npz", **{f"{i}/{k}": v for i, feed in enumerate(feeds) for k, v in {**feed, **start}.items()}
    )
    python = board_python(tmp_path / "python")
    done = subprocess.run(
        [str(python), str(BOARD / "runner.py"), "--model", str(path), "--feeds", str(tmp_path / "feeds.npz"),
         "--carried", json.dumps(queries.carried), "--warmup", "0", "--min-queries", "1", "--duration", "0"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    got = np.array(json.loads(done.stdout)["outputs"])
    query = make_query(OnnxRuntime(path, intra_op_threads=1), facts, feeds)
    first_output = tensor_names(facts)[1][0]
    local = [np.array(query(i)[first_output]).reshape(-1) for i in range(len(feeds))]
    np.testing.assert_allclose(got, np.array(local), rtol=1e-6, atol=1e-7)


# --- the supervisor, on the oldest Python at hand, and its syntax held to Python 3.5's -------


def _later_syntax(source: str, python36: bool) -> list[str]:
    """What of ``source`` is syntax after Python 3.5 (``python36``: after 3.6)."""
    tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    strings = [t.string for t in tokens if t.type == tokenize.STRING and re.match(r"(?i)[rb]*f", t.string)]
    strings += [t.string for t in tokens if getattr(tokenize, "FSTRING_START", None) == t.type]
    found = [] if python36 else strings
    tree = ast.parse(source)
    later = (ast.AnnAssign, ast.NamedExpr) + (() if python36 else (ast.AsyncFunctionDef, ast.Await))
    found += [type(n).__name__ for n in ast.walk(tree) if isinstance(n, later)]
    found += [
        n.name
        for n in ast.walk(tree)
        if isinstance(n, ast.FunctionDef) and (n.returns or any(a.annotation for a in n.args.args))
    ]
    found += [
        str(ast.get_source_segment(source, n))
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, int) and "_" in str(ast.get_source_segment(source, n))
    ]
    return found


@pytest.mark.parametrize("name", [*board_side.SUPERVISOR, board_side.RUNNER])
def test_the_board_side_is_python_35_and_its_runner_36(name):
    """No f-strings, annotations or other syntax after Python 3.5 (a DRIVE PX 2's) in
    the supervisor's modules, nor after 3.6 (JetPack 4's) in the runner's; and no import
    of the package's other rooms, which a board does not have."""
    source = (BOARD / name).read_text()
    assert not _later_syntax(source, python36=name == board_side.RUNNER)
    tree = ast.parse(source)
    modules = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    modules += [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0]
    allowed = set(sys.stdlib_module_names) | ({"numpy", "onnxruntime"} if name == board_side.RUNNER else set())
    assert not [m for m in modules if m.split(".")[0] not in allowed]
    assert not [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level > 1]


def _supervise(python: str, job: dict, tmp_path: Path, bin_dir: Path) -> subprocess.Popen:
    """The supervisor given ``job``, its standard input left open."""
    process = subprocess.Popen(
        [python, str(BOARD / "supervisor.py")], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        env={"PATH": f"{bin_dir}:/usr/bin:/bin", "FAKE_TEGRASTATS_LINES": str(tmp_path / "lines.txt")}, cwd=tmp_path,
    )  # fmt: skip
    process.stdin.write((json.dumps(job) + "\n").encode())
    process.stdin.flush()
    return process


@pytest.mark.skipif(not PYTHON36.exists(), reason="needs pyenv's Python 3.6")
def test_the_supervisor_measures_on_python_36(tmp_path):
    bin_dir = stand_in_tegrastats(tmp_path)
    (tmp_path / "lines.txt").write_text(orin_nano_lines()[4.824] + "\n")
    job = {"do": "measure", "idle_s": 0.5, "limit_s": 30, "command": ["sh", "-c", "sleep 0.3; echo ran"],
           "meter": {"command": ["tegrastats", "--interval", "50"], "first_line_s": 5, "tail_s": 1}}  # fmt: skip
    process = _supervise(str(PYTHON36), job, tmp_path, bin_dir)
    records = [json.loads(process.stdout.readline())]
    while "event" in records[-1]:
        records.append(json.loads(process.stdout.readline()))
    process.stdin.close()  # as the workstation does once it has the result
    assert process.wait(timeout=10) == 0, process.stderr.read()
    *events, result = records
    assert [e["event"] for e in events] == ["idle", "run"]
    idle, child = result["windows"]["idle"], result["child"]
    assert idle["end_monotonic"] - idle["start_monotonic"] == pytest.approx(0.5, abs=0.05)
    assert child["stdout"] == "ran\n" and idle["end_monotonic"] <= child["started"] < child["ended"]
    stamps = [t for t, _ in result["meter"]["lines"]]
    assert stamps[0] < idle["start_monotonic"] and stamps[-1] > child["ended"]  # both windows covered
    assert all("VDD_IN 4824mW" in line for _, line in result["meter"]["lines"])


def test_the_supervisor_ends_everything_it_started_when_its_input_ends(tmp_path):
    """What happens on the board when its SSH session goes away."""
    bin_dir = stand_in_tegrastats(tmp_path)
    (tmp_path / "lines.txt").write_text(orin_nano_lines()[4.824] + "\n")
    marker = tmp_path / "child-pid"
    job = {"do": "measure", "idle_s": 0, "limit_s": 600, "command": ["sh", "-c", f"echo $$ > {marker}; exec sleep 600"],
           "meter": {"command": ["tegrastats", "--interval", "50"], "first_line_s": 5, "tail_s": 1}}  # fmt: skip
    process = _supervise(sys.executable, job, tmp_path, bin_dir)
    deadline = time.monotonic() + 20
    while not (marker.exists() and marker.read_text().strip()) and time.monotonic() < deadline:
        time.sleep(0.05)
    child = int(marker.read_text())
    meter = subprocess.run(["pgrep", "-f", str(bin_dir / "tegrastats")], capture_output=True, text=True).stdout.split()
    assert len(meter) == 1
    process.stdin.close()
    assert process.wait(timeout=10) == -signal.SIGKILL
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and not all(gone(pid) for pid in (child, int(meter[0]))):
        time.sleep(0.05)
    assert gone(child) and gone(int(meter[0]))


def test_the_supervisor_ends_everything_when_the_heartbeats_stop(tmp_path):
    """A dropped link sends no end of file: the supervisor's lifeline runs out instead."""
    marker = tmp_path / "child-pid"
    job = {
        "do": "exec",
        "limit_s": 600,
        "lifeline_s": 1.0,
        "command": ["sh", "-c", f"echo $$ > {marker}; exec sleep 600"],
    }
    process = _supervise(sys.executable, job, tmp_path, stand_in_tegrastats(tmp_path))
    started = time.monotonic()
    assert process.wait(timeout=10) == -signal.SIGKILL  # its input still open, but silent
    assert 1.0 <= time.monotonic() - started < 5
    assert gone(int(marker.read_text()))


@pytest.mark.parametrize("sent", [0, 1000, 4095, 4096])
def test_a_copy_cut_short_leaves_no_file_and_a_whole_one_takes_its_name(tmp_path, sent):
    """The board's side of a copy, given what a session that ended mid-copy delivers."""
    (tmp_path / "artifacts").mkdir()
    (tmp_path / "artifacts" / "sg2vec.onnx").write_bytes(b"old")
    data = os.urandom(4096)
    done = subprocess.run(["sh", "-c", receiving(str(tmp_path), "artifacts/sg2vec.onnx", len(data))], input=data[:sent])
    kept = (tmp_path / "artifacts" / "sg2vec.onnx").read_bytes()
    assert (done.returncode, kept) == ((0, data) if sent == len(data) else (1, b"old"))
    assert [p.name for p in (tmp_path / "artifacts").iterdir()] == ["sg2vec.onnx"]  # no part left


@needs_sshd
def test_the_connection_ends_with_this_process_however_it_ends(lab):
    """SIGKILL can not be caught: the master's lifeline (its input, a pipe from the
    process that opened it) ends it anyway."""
    opener = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from sg2vec_edge.profiling.remote.ssh import Connection; "
         f"c = Connection('board-a', {str(lab['config'])!r}); c.open(); print(c.master.pid, flush=True); time.sleep(600)"],
        stdout=subprocess.PIPE, text=True, cwd=REPO,
    )  # fmt: skip
    master = int(opener.stdout.readline())
    opener.kill()
    opener.wait()
    deadline = time.monotonic() + 10
    while not gone(master) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert gone(master)
