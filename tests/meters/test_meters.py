"""Each meter through its real code path: real tegrastats lines from a stand-in
``tegrastats`` on PATH, fake sysfs trees, CSV logs in every preset, a fake NVML."""

from __future__ import annotations

import re
import sys
import time

import numpy as np
import pytest
from conftest import TESTS, make_rapl_tree, running_rapl, with_path

from sg2vec_edge.errors import MeterDataError, MeterError, RailError, UserError
from sg2vec_edge.meters import MeterOptions, choose
from sg2vec_edge.meters.csvformat import PRESETS
from sg2vec_edge.meters.csvlog import CsvMeter, detect_format, parse_log
from sg2vec_edge.meters.energy import Samples, Window, window_energy
from sg2vec_edge.meters.ina3221 import Ina3221Meter
from sg2vec_edge.meters.nvml import NvmlMeter
from sg2vec_edge.meters.rapl import RaplMeter
from sg2vec_edge.meters.tegrastats import TegrastatsMeter, parse_rails

DATA = TESTS / "data" / "tegrastats"


def real_lines(board: str) -> list[str]:
    return [
        line.rstrip("\n")
        for line in (DATA / f"{board}.txt").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]


# --- tegrastats -------------------------------------------------------------------


def test_parser_reads_the_instantaneous_value_of_every_generation():
    nano = real_lines("NANO")[0]  # L4T 32, no units
    assert parse_rails(nano) == {"POM_5V_IN": 0.920, "POM_5V_GPU": 0.0, "POM_5V_CPU": 0.119}
    orin = real_lines("ORIN_NANO")[0]  # JetPack 6: timestamp, mW, GR3D_FREQ %@[..], lowercase temps
    assert parse_rails(orin) == {"VDD_IN": 12.479, "VDD_CPU_GPU_CV": 4.667, "VDD_SOC": 2.817}
    xavier = real_lines("XAVIER_NX")[-4]  # JetPack 5, running average lagging far behind
    assert parse_rails(xavier)["VDD_IN"] == 13.353
    # JetPack 7 cur/avg/max triples (a constructed line in that documented form).
    assert parse_rails("VDD_IN 5120mW/4800mW/6100mW VDD_SOC 1200mW/1100mW/1300mW") == {"VDD_IN": 5.12, "VDD_SOC": 1.2}


def test_parser_ignores_memory_counters_and_lines_without_rails():
    for board in ("NANO", "ORIN_NANO", "TX1", "XAVIER_NX"):
        for line in real_lines(board):
            assert not {"RAM", "SWAP", "IRAM", "lfb"} & set(parse_rails(line))
    assert parse_rails(real_lines("TX1")[1]) == {}  # the pre-2018 'cpu [..]@MHz' format
    assert parse_rails(real_lines("NANO")[-1]) == {}  # a board printing no rails


def test_tegrastats_lines_read_two_at_a_time_are_real_readings_dated_back_an_interval():
    """On a busy board two lines can come in one read, with one stamp: they were
    printed an interval apart, and are both readings (not "values that are not a
    physical reading")."""
    lines = [line for line in real_lines("XAVIER_NX") if parse_rails(line)][:8]
    meter = TegrastatsMeter(interval_ms=100)
    read = [(10.0 + 0.2 * (k // 2), line) for k, line in enumerate(lines)]  # every read brings two
    samples = meter.from_lines(read)
    assert samples.times_s.tolist() == pytest.approx([9.9, 10.0, 10.1, 10.2, 10.3, 10.4, 10.5, 10.6])
    assert samples.channels["VDD_IN"].tolist() == [parse_rails(line)["VDD_IN"] for line in lines]
    window = Window("run", 10.0, 10.6, 10.0, 10.6)
    assert window_energy(samples, window, ["VDD_IN"], "tegrastats").power_w > 0  # readings, not damage
    # Lines read together right after the one before are spread between the two reads.
    close = meter.from_lines([(5.0, lines[0]), (5.05, lines[1]), (5.05, lines[2])])
    assert close.times_s.tolist() == pytest.approx([5.0, 5.025, 5.05])


def test_a_tegrastats_line_without_a_counted_rail_is_refused_naming_it():
    first, second = [line for line in real_lines("ORIN_NANO") if parse_rails(line)][:2]
    lacking = re.sub(r"VDD_IN \S+ ", "", second)
    assert "VDD_IN" not in parse_rails(lacking)
    with pytest.raises(MeterDataError, match="read at t=2.000 lacks the rail VDD_IN that its first line has"):
        TegrastatsMeter().from_lines([(1.0, first), (2.0, lacking)])


@pytest.fixture
def fake_tegrastats(tegrastats_bin, tmp_path, monkeypatch):
    """Puts the stand-in tegrastats on PATH; ``use(lines, run_lines)`` sets what it
    prints, and returns what starts the load: ``run_lines`` from then on."""
    monkeypatch.setenv("PATH", with_path(tegrastats_bin))

    def use(lines: list[str], run_lines: list[str] | None = None):
        for name, chosen in (("LINES", lines), ("RUN_LINES", run_lines or lines)):
            path = tmp_path / f"{name.lower()}.txt"
            path.write_text("\n".join(chosen) + "\n")
            monkeypatch.setenv(f"FAKE_TEGRASTATS_{name}", str(path))
        step = tmp_path / "step"
        monkeypatch.setenv("FAKE_TEGRASTATS_STEP", str(step))
        return step.touch

    return use


def measure(meter, idle_s=0.6, run_s=0.6, step=None, gap_s=0.1):
    """An idle and a run window with ``meter`` sampling; ``step()`` (a load starting)
    where the idle window ends, ``gap_s`` before the run window starts, as a warm-up
    sits between them in a profile."""
    meter.start()
    try:
        t0, m0 = time.time(), time.monotonic()
        time.sleep(idle_s)
        t1, m1 = time.time(), time.monotonic()
        if step:
            step()
            time.sleep(gap_s)
        t2, m2 = time.time(), time.monotonic()
        time.sleep(run_s)
        t3, m3 = time.time(), time.monotonic()
    finally:
        samples = meter.stop()
    return samples, Window("idle", t0, t1, m0, m1), Window("run", t2, t3, m2, m3)


def test_tegrastats_meter_counts_the_module_input_rail(fake_tegrastats):
    lines = real_lines("XAVIER_NX")
    step = fake_tegrastats([lines[0]], [lines[9]])  # 6.140 W (its average 5.510 is never used), then 13.671 W
    meter = TegrastatsMeter(interval_ms=20)
    assert meter.unavailable() is None
    samples, idle, run = measure(meter, step=step)
    assert meter.channels(samples) == ["VDD_IN"]
    result = window_energy(samples, run, meter.channels(samples), "tegrastats")
    assert result.power_w == pytest.approx(13.671, rel=1e-9)
    # The idle window's end reaches at most one 20 ms interval towards the first line after the step.
    idle_w = window_energy(samples, idle, ["VDD_IN"], "tegrastats").power_w
    assert 6.140 - 1e-9 <= idle_w <= 6.140 + 0.5 * (0.02 / idle.duration_s) * (13.671 - 6.140) + 1e-9
    # One line per --interval (20 ms; a busy machine prints fewer, never more).
    assert 0.5 * run.duration_s / 0.02 <= result.samples <= run.duration_s / 0.02 + 1


def test_tegrastats_lines_are_stamped_as_made_even_where_its_stdio_buffers(fake_tegrastats, monkeypatch):
    monkeypatch.setenv("FAKE_TEGRASTATS_BUFFERED", "1")  # into a pipe, its 20 ms lines would come 8 KiB at a time
    lines = real_lines("XAVIER_NX")
    fake_tegrastats([lines[0]])
    meter = TegrastatsMeter(interval_ms=20)
    samples, _, run = measure(meter)
    gaps = np.diff(samples.times_s)
    assert len(samples.times_s) >= 0.5 * 1.3 / 0.02 and np.median(gaps) > 0.01, gaps


def test_a_tegrastats_that_prints_nothing_or_no_rails_fails_before_any_window(fake_tegrastats):
    fake_tegrastats([])
    started = time.monotonic()
    with pytest.raises(MeterDataError, match="'tegrastats' printed nothing in 5.1 s: check that it runs on this board"):
        TegrastatsMeter(interval_ms=20).start()
    assert time.monotonic() - started < 8
    fake_tegrastats(real_lines("NANO")[-1:])  # a board that prints no rails: as a user who is not root sees it
    with pytest.raises(MeterDataError, match="tegrastats prints no power rails .* run the profile as root"):
        TegrastatsMeter(interval_ms=20).start()


def test_tegrastats_nano_uses_pom_5v_in(fake_tegrastats):
    fake_tegrastats(real_lines("NANO")[:1])
    meter = TegrastatsMeter(interval_ms=20)
    samples, _, run = measure(meter)
    assert meter.channels(samples) == ["POM_5V_IN"]
    assert window_energy(samples, run, ["POM_5V_IN"], "t").power_w == pytest.approx(0.920, rel=0.01)


def test_tegrastats_named_rails_and_their_errors(fake_tegrastats):
    fake_tegrastats(real_lines("ORIN_NANO")[:1])
    meter = TegrastatsMeter(interval_ms=20, rails=("VDD_CPU_GPU_CV", "VDD_SOC"))
    samples, _, run = measure(meter)
    power = window_energy(samples, run, meter.channels(samples), "t").power_w
    assert power == pytest.approx(4.667 + 2.817, rel=0.01)
    with pytest.raises(RailError, match="rail VDD_GPU is not in the tegrastats output"):
        TegrastatsMeter(rails=("VDD_GPU",)).channels(samples)
    with pytest.raises(RailError, match="VDD_IN is the module input and already includes VDD_SOC"):
        TegrastatsMeter(rails=("VDD_IN", "VDD_SOC")).channels(samples)


def test_a_board_without_a_module_input_rail_needs_rail(fake_tegrastats):
    # AGX Orin rail names, in a constructed JetPack 6 line.
    fake_tegrastats(
        [
            "VDD_GPU_SOC 3041mW/3041mW VDD_CPU_CV 812mW/812mW VIN_SYS_5V0 3420mW/3420mW "
            "NC 0mW/0mW VDDQ_VDD2_1V8AO 402mW/402mW"
        ]
    )
    with pytest.raises(RailError, match="no module-input rail .* --rail"):
        TegrastatsMeter(interval_ms=20).start()  # before any window is measured
    meter = TegrastatsMeter(interval_ms=20, rails=("VDD_GPU_SOC", "VDD_CPU_CV"))
    samples, _, _ = measure(meter, 0.2, 0.2)
    assert "NC" not in samples.channels
    assert meter.channels(samples) == ["VDD_GPU_SOC", "VDD_CPU_CV"]


def test_no_tegrastats_on_path(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    assert "not on PATH" in TegrastatsMeter().unavailable()


# --- RAPL ---------------------------------------------------------------------------


def test_rapl_sums_packages_only_and_survives_wraps(tmp_path):
    # 15 J: wraps every 1.5 s at 10 W (psys every 0.6 s), polled every 0.05 s. A counter
    # wraps twice in the 3 s run window, and a poll stalled for less than 0.6 s on a busy
    # machine still sees each wrap (with 3 J, a stall of 0.12 s lost one of psys's).
    with running_rapl(tmp_path, 15_000_000) as loaded:
        meter = RaplMeter(tmp_path, interval_s=0.05)
        assert meter.unavailable() is None
        # A run window of 3 s: a counter file written late by a starved writer thread (a busy
        # machine) is a smaller share of it.
        samples, idle, run = measure(meter, 1.0, 3.0, step=loaded.set)
    assert meter.channels(samples) == ["package-0"]
    assert window_energy(samples, run, ["package-0"], "rapl").power_w == pytest.approx(10.0, rel=0.03)
    assert window_energy(samples, run, ["psys"], "rapl").power_w == pytest.approx(25.0, rel=0.03)
    # The idle window's end reaches at most one 0.05 s poll into the load.
    idle_package = window_energy(samples, idle, ["package-0"], "rapl").power_w
    assert 4.0 * 0.97 <= idle_package <= 4.0 + 0.05 * (10.0 - 4.0) + 0.12
    with_dram = RaplMeter(tmp_path, include_dram=True)
    assert with_dram.channels(samples) == ["package-0", "package-0/dram"]
    assert meter.describe(samples)["reported_separately"] == ["psys"]


def test_a_rapl_counter_that_turns_to_garbage_mid_run_is_one_line_never_a_number(tmp_path):
    files = make_rapl_tree(tmp_path, 10**9)
    meter = RaplMeter(tmp_path, interval_s=0.02)
    meter.start()
    time.sleep(0.1)
    files["package-0"].write_text("garbage\n")
    time.sleep(0.1)
    with pytest.raises(UserError, match="reading the rapl meter failed while sampling .ValueError: invalid literal"):
        meter.stop()


def test_a_bad_rail_fails_when_sampling_starts(fake_tegrastats):
    fake_tegrastats(real_lines("ORIN_NANO")[:1])
    with pytest.raises(RailError, match="rail VDD_GPU is not in the tegrastats output"):
        TegrastatsMeter(interval_ms=20, rails=("VDD_GPU",)).start()


def test_rapl_unavailable_reasons(tmp_path):
    assert "no powercap tree" in RaplMeter(tmp_path / "missing").unavailable()
    (tmp_path / "empty").mkdir()
    assert "no RAPL package zone" in RaplMeter(tmp_path / "empty").unavailable()
    files = make_rapl_tree(tmp_path / "broken", 1000)
    files["package-0"].unlink()
    files["package-0"].mkdir()  # unreadable as a file
    assert "cannot read" in RaplMeter(tmp_path / "broken").unavailable()


# --- INA3221 sysfs --------------------------------------------------------------------


def test_ina3221_iio_layout_of_jetpack_4(tmp_path):
    device = tmp_path / "ina3221x" / "6-0040" / "iio:device0"
    device.mkdir(parents=True)
    for channel, (name, mw) in enumerate([("POM_5V_IN", 2793), ("POM_5V_GPU", 76), ("POM_5V_CPU", 1222)]):
        (device / f"rail_name_{channel}").write_text(name + "\n")
        (device / f"in_power{channel}_input").write_text(f"{mw}\n")
    meter = Ina3221Meter(tmp_path, interval_s=0.02)
    assert meter.unavailable() is None
    samples, _, run = measure(meter, 0.3, 0.3)
    assert meter.channels(samples) == ["POM_5V_IN"]
    assert window_energy(samples, run, ["POM_5V_IN"], "ina3221").power_w == pytest.approx(2.793)


def test_ina3221_hwmon_layout_of_jetpack_5(tmp_path):
    hwmon = tmp_path / "ina3221" / "1-0040" / "hwmon" / "hwmon3"
    hwmon.mkdir(parents=True)
    for channel, (name, mv, ma) in enumerate(
        [("VDD_IN", 5000, 1108), ("VDD_CPU_GPU_CV", 5000, 300), ("VDD_SOC", 5000, 250)], start=1
    ):
        (hwmon / f"in{channel}_label").write_text(name + "\n")
        (hwmon / f"in{channel}_input").write_text(f"{mv}\n")
        (hwmon / f"curr{channel}_input").write_text(f"{ma}\n")
    meter = Ina3221Meter(tmp_path, interval_s=0.02)
    samples, _, run = measure(meter, 0.3, 0.3)
    assert window_energy(samples, run, meter.channels(samples), "ina3221").power_w == pytest.approx(5.54)
    assert "no INA3221" in Ina3221Meter(tmp_path / "none").unavailable()


# --- NVML -------------------------------------------------------------------------------


class FakeNvml:
    """The subset of pynvml the meter calls, with a GPU drawing 50 W."""

    def __init__(self, has_energy_counter: bool):
        self.has_energy_counter, self.start = has_energy_counter, time.time()
        self.inits = 0  # NVML counts its initialisations: each needs its shutdown

    def nvmlInit(self):
        self.inits += 1

    def nvmlShutdown(self):
        assert self.inits > 0, "NVML_ERROR_UNINITIALIZED"
        self.inits -= 1

    def nvmlDeviceGetHandleByIndex(self, index):
        return index

    def nvmlDeviceGetTotalEnergyConsumption(self, handle):
        if not self.has_energy_counter:
            raise RuntimeError("NVML_ERROR_NOT_SUPPORTED")
        return int((time.time() - self.start) * 50_000)  # mJ

    def nvmlDeviceGetPowerUsage(self, handle):
        return 50_000  # mW


@pytest.mark.parametrize("has_counter", [True, False])
def test_nvml_energy_counter_or_polled_power(has_counter):
    nvml = FakeNvml(has_counter)
    meter = NvmlMeter(nvml=nvml, interval_s=0.02)
    assert meter.unavailable() is None and nvml.inits == 0
    samples, _, run = measure(meter, 0.3, 0.5)
    assert nvml.inits == 0  # left as it was found
    assert samples.kind == ("counter" if has_counter else "power")
    assert window_energy(samples, run, ["gpu"], "nvml").power_w == pytest.approx(50.0, rel=0.05)


def test_nvml_without_bindings_is_a_reason(monkeypatch):
    monkeypatch.setitem(sys.modules, "pynvml", None)
    assert "pip install nvidia-ml-py" in NvmlMeter().unavailable()


# --- CSV logs ---------------------------------------------------------------------------

T0 = 1_765_000_000.0  # a Unix time


@pytest.fixture
def berlin(monkeypatch):
    """The host's local time is Europe/Berlin (never UTC, so that reading local times
    as UTC would fail), for this test only."""
    monkeypatch.setenv("TZ", "Europe/Berlin")
    time.tzset()
    yield
    monkeypatch.undo()
    time.tzset()


def test_every_preset_is_detected_and_gives_the_hand_computed_power(tmp_path, berlin):
    from datetime import datetime

    def local(t):
        return datetime.fromtimestamp(t).astimezone()

    logs = {
        "generic": "timestamp,power\n" + "".join(f"{T0 + i * 0.5},{4.0 + (i % 2)}\n" for i in range(41)),
        "ptdaemon": "".join(
            f"Time,{local(T0 + i).strftime('%m-%d-%Y %H:%M:%S.%f')[:-3]},Watts,45.5,Volts,230.0,"
            f"Amps,0.2,PF,0.99,Mark,run\n"
            for i in range(21)
        ),
        "monsoon": "Time(ms),Main(mA),USB(mA),Aux(mA),Main Voltage(V),USB Voltage(V)\n"
        + "".join(f"{i * 200},1250.0,0,0,4.0,0\n" for i in range(101)),
        "um25c": "Date;Voltage (V);Intensity (A);Power (W);Energy (Wh)\n"
        + "".join(f"{local(T0 + i).strftime('%Y-%m-%d %H:%M:%S')};5.1;0.5;2.55;0.1\n" for i in range(21)),
    }
    expected_w = {"generic": 4.5, "ptdaemon": 45.5, "monsoon": 5.0, "um25c": 2.55}
    for name, text in logs.items():
        path = tmp_path / f"{name}.csv"
        path.write_text(text)
        fmt = detect_format(path)
        assert fmt.name == name
        samples = parse_log(path, fmt, start_s=T0 if name == "monsoon" else None)
        run = Window("run", T0 + 2.0, T0 + 12.0, 0.0, 10.0)
        assert window_energy(samples, run, ["power"], "csv").power_w == pytest.approx(expected_w[name], rel=0.01)
        if name in ("ptdaemon", "um25c"):  # local times: one hour off if read as UTC
            assert samples.times_s[0] == pytest.approx(T0, abs=1e-3)


def test_ptdaemon_day_first_and_clock_offset(tmp_path, berlin):
    from datetime import datetime

    text = "".join(
        f"Time,{datetime.fromtimestamp(T0 + i).strftime('%d-%m-%Y %H:%M:%S')}.000,Watts,10.0\n" for i in range(20)
    )
    path = tmp_path / "pt.csv"
    path.write_text(text)
    samples = parse_log(path, PRESETS["ptdaemon-dmy"], offset_s=100.0)
    assert samples.times_s[0] == pytest.approx(T0 + 100.0)


def test_cumulative_energy_column_via_a_format_file(tmp_path):
    from sg2vec_edge.meters.csvformat import load_format

    spec = tmp_path / "meter.toml"
    spec.write_text('time_column = "t_ms"\ntime_format = "epoch_ms"\nenergy_column = "mWh"\nenergy_unit = "mWh"\n')
    path = tmp_path / "log.csv"
    # 36 W: 10 mWh per second.
    path.write_text("t_ms,mWh\n" + "".join(f"{int((T0 + i * 0.1) * 1000)},{i:.1f}\n" for i in range(200)))
    samples = parse_log(path, load_format(str(spec)))
    run = Window("run", T0 + 2.0, T0 + 12.0, 0.0, 10.0)
    assert window_energy(samples, run, ["energy"], "csv").power_w == pytest.approx(36.0, rel=1e-6)


@pytest.mark.parametrize(
    "text,message",
    [
        ("", "is empty"),
        ("timestamp,power\n", "no data rows"),
        ("timestamp,power\n1.0,abc\n", "row 2 is malformed"),
        ("when,watts\n1,2\n", "matches no known log layout"),
    ],
)
def test_bad_logs(tmp_path, text, message):
    path = tmp_path / "log.csv"
    path.write_text(text)
    from sg2vec_edge.errors import MeterDataError

    with pytest.raises(MeterDataError, match=message):
        CsvMeter(path, grace_s=0.0).stop()  # nothing writes it: no need to wait


def ptdaemon_rows(stamps: list[str], watts: float = 2.0) -> str:
    return "".join(f"Time,{stamp},Watts,{watts}\n" for stamp in stamps)


def test_a_log_across_the_autumn_clock_change_is_refused_not_sorted(tmp_path, berlin):
    # Europe/Berlin went from 03:00 CEST back to 02:00 CET on 2025-10-26: a PTDaemon log
    # in local time repeats 02:00-03:00, which sorting would interleave.
    stamps = [f"10-26-2025 02:59:{s:02d}.000" for s in range(50, 60)] + [
        f"10-26-2025 02:00:{s:02d}.000" for s in range(10)
    ]
    path = tmp_path / "pt.csv"
    path.write_text(ptdaemon_rows(stamps))
    with pytest.raises(UserError, match=r"row 1 is malformed: local time 2025-10-26 02:59:50 occurs twice"):
        parse_log(path, PRESETS["ptdaemon"])


def test_a_local_time_skipped_in_spring_is_refused(tmp_path, berlin):
    path = tmp_path / "pt.csv"
    path.write_text(ptdaemon_rows(["03-30-2025 01:59:59.000", "03-30-2025 02:30:00.000"]))
    with pytest.raises(UserError, match="row 2 is malformed: local time 2025-03-30 02:30:00 does not exist"):
        parse_log(path, PRESETS["ptdaemon"])


@pytest.mark.parametrize("second", [1.0, 0.5], ids=["repeated", "backwards"])
def test_a_clock_that_repeats_or_steps_back_is_refused_with_its_row(tmp_path, second):
    path = tmp_path / "log.csv"
    path.write_text(f"timestamp,power\n{T0},2.0\n{T0 + 1.0},2.0\n{T0 + second},5.0\n{T0 + 3.0},2.0\n")
    with pytest.raises(UserError, match="row 4: its time .* is not after the previous row's"):
        parse_log(path, PRESETS["generic"])


def test_a_zone_name_from_a_format_file(tmp_path):
    from sg2vec_edge.meters.csvformat import load_format

    spec = tmp_path / "meter.toml"
    spec.write_text(
        'time_column = "t"\ntime_format = "%Y-%m-%d %H:%M:%S"\ntime_zone = "Asia/Kolkata"\npower_column = "w"\n'
    )
    path = tmp_path / "log.csv"
    path.write_text("t,w\n2025-12-06 11:16:40,3.0\n")  # T0 in India (+05:30, no daylight saving)
    assert parse_log(path, load_format(str(spec))).times_s[0] == pytest.approx(T0)


def test_host_meters_integrate_on_the_monotonic_clock():
    # The wall clock stepped one hour forward (NTP) during a 10 s run window: the
    # monotonic samples still give 2 W, and a wall-clock log is placed against the
    # window's wall-clock start plus its monotonic duration.
    window = Window("run", T0, T0 + 3610.0, 100.0, 110.0)
    ticks = np.arange(0.0, 12.5, 0.5)
    counter = Samples("counter", 99.0 + ticks, {"pkg": 2.0 * ticks}, clock="monotonic")
    assert window_energy(counter, window, ["pkg"], "rapl").power_w == pytest.approx(2.0)
    assert window_energy(counter, window, ["pkg"], "rapl").energy_j == pytest.approx(20.0)
    log = Samples("power", T0 - 1.0 + ticks, {"power": np.where(ticks <= 11.0, 2.0, 50.0)}, clock="wall")
    assert window_energy(log, window, ["power"], "csv").power_w == pytest.approx(2.0)


def test_a_binary_file_as_a_meter_log(tmp_path):
    path = tmp_path / "log.csv"
    path.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(UserError, match="is not a text CSV file"):
        CsvMeter(path).read()


@pytest.mark.parametrize(
    "toml,message",
    [
        ('delimiter = "::"\npower_column = "w"', "delimiter must be one character"),
        ("time_format = 5\npower_column = 'w'", "time_format must be an array of strings, not 5"),
        ('time_format = "%H:%M"\ntime_zone = "Mars/Olympus"\npower_column = "w"', "time_zone must be UTC, local"),
        ('time_format = "hours"\npower_column = "w"', "time_format must be one of epoch"),
        ('power_column = "w"\npower_unit = "kW"', "power_unit must be one of W, mW"),
        ('power_column = "w"\nenergy_column = "j"', "name exactly one of power_column"),
        ('voltage_column = "v"', "name exactly one of power_column"),
        ("header = 'yes'\npower_column = 'w'", "header must be true or false"),
        ('colour = "red"', "unknown key(s) colour"),
        ('power_column = "w', "cannot read CSV format file"),
    ],
)
def test_bad_format_files_are_refused_naming_the_key(tmp_path, toml, message):
    from sg2vec_edge.meters.csvformat import load_format

    spec = tmp_path / "meter.toml"
    spec.write_text(toml + "\n")
    with pytest.raises(UserError) as error:
        load_format(str(spec))
    assert message in str(error.value) and str(spec) in str(error.value)


# --- the registry ---------------------------------------------------------------------------


def test_auto_takes_the_first_available_meter_of_the_target_and_says_why(tmp_path):
    make_rapl_tree(tmp_path, 10**9)
    meter, reason = choose("auto", ("tegrastats", "rapl"), MeterOptions(rapl_root=str(tmp_path)), "cpu")
    if TegrastatsMeter().unavailable():
        assert meter.name == "rapl" and "tegrastats: 'tegrastats' is not on PATH" in reason
    none, why = choose("auto", ("rapl",), MeterOptions(rapl_root=str(tmp_path / "nothing")), "cpu")
    assert none.name == "none" and "no powercap tree" in why


def test_auto_never_picks_a_meter_that_misses_the_runtimes_device(monkeypatch, tmp_path):
    # The host target lists rapl, then nvml. With RAPL root-only (the usual case since
    # CVE-2020-8694) and a GPU present, auto must not time the CPU and report the GPU.
    monkeypatch.setattr("sg2vec_edge.meters.nvml.NvmlMeter.unavailable", lambda self: None)
    make_rapl_tree(tmp_path, 10**9)
    options = MeterOptions(rapl_root=str(tmp_path / "nothing"))
    meter, reason = choose("auto", ("rapl", "nvml"), options, "cpu")
    assert meter.name == "none"
    assert "nvml: it measures the GPU only, and the model runs on the CPU" in reason
    assert choose("auto", ("rapl", "nvml"), options, "gpu")[0].name == "nvml"
    with pytest.raises(MeterError, match="meter nvml cannot be used: it measures the GPU only"):
        choose("nvml", (), options, "cpu")
    assert choose("auto", ("nvml", "rapl"), MeterOptions(rapl_root=str(tmp_path)), "cpu")[0].name == "rapl"


def test_unknown_and_unusable_meters():
    with pytest.raises(MeterError, match="unknown meter 'joulemeter': choose auto, none, rapl, tegrastats"):
        choose("joulemeter", (), MeterOptions(), "cpu")
    with pytest.raises(MeterError, match="meter rapl cannot be used: no powercap tree"):
        choose("rapl", (), MeterOptions(rapl_root="/nonexistent"), "cpu")
