"""Bad inputs of ``plot``: profiles without what a figure draws, and figure options: each
exits 2 with one line and leaves everything as it was (``bad_inputs.refused``)."""

from __future__ import annotations

import json

import pytest
from bad_inputs import (
    measured_profile,
    metered_profile,
    names_too_long,
    refused,
)
from conftest import REPO

# A reference profile: the paper's figures, as the package ships them.
PAPER_PROFILE = (REPO / "sg2vec_edge" / "data" / "reference_profiles" / "paper-px2-sg2vec.json").read_text()

# Each case: (id, files to create in the scratch folder: name -> text or bytes, argv, the line).
# The scratch folder already holds export/ (a good export of both models) and good.json.
CASES = [
    # plot: files that are not profiles, figures a profile cannot give, damaged samples, bad folders
    ("plot: not a profile", {"p.json": '{"schema": "x"}'}, ["plot", "p.json"], "p.json is not a sg2vec-edge.profile/2"),
    ("plot: a model file", {}, ["plot", "export/sg2vec.onnx"], "sg2vec.onnx is not JSON"),
    (
        "plot: a power trace of a profile without a meter",
        {},
        ["plot", "good.json", "--figure", "power"],
        "no power figure of good: it has no meter samples: profile with a meter (--meter)",
    ),
    (
        "plot: a latency figure of the paper's figures",
        {"p.json": PAPER_PROFILE},
        ["plot", "p.json", "--figure", "latency"],
        "no latency figure of p: it is the paper's figures, which give no per-query latency",
    ),
    (
        "plot: meter samples of two lengths",
        {"p.json": json.dumps(metered_profile(channels={"VDD_IN": [2.0] * 5}))},
        ["plot", "p.json"],
        "meter_samples.channels must be a table of lists as long as times_s",
    ),
    (
        "plot: a negative watt among the meter samples",
        {"p.json": json.dumps(metered_profile(channels={"VDD_IN": [2.0] * 10 + [-2.0] + [2.0] * 29}))},
        ["plot", "p.json"],
        "meter_samples: the tegrastats samples of VDD_IN hold 1 values that are not a physical reading",
    ),
    (
        "plot: a counted rail the samples lack",
        {"p.json": json.dumps(metered_profile(meter={"kind": "tegrastats", "rails": ["VDD_GPU"]}))},
        ["plot", "p.json"],
        "meter.rails must be channels of meter_samples",
    ),
    (
        "plot: an unknown clock",
        {"p.json": json.dumps(metered_profile(clock="gps"))},
        ["plot", "p.json"],
        "meter_samples.clock must be monotonic or wall",
    ),
    (
        "plot: latencies that are not whole ns",
        {"p.json": json.dumps(measured_profile(latencies_ns=[250_000, "fast"]))},
        ["plot", "p.json"],
        "latencies_ns must be a list of whole numbers of ns",
    ),
    (
        "plot: a warm-up that is not a table",
        {"p.json": json.dumps(measured_profile(warmup="cold"))},
        ["plot", "p.json"],
        "warmup must be a table",
    ),
    (
        "plot: samples whose meter has no kind",
        {"p.json": json.dumps(metered_profile(meter={"rails": ["VDD_IN"]}))},
        ["plot", "p.json"],
        "no meter.kind",
    ),
    (
        "plot: samples without windows",
        {"p.json": json.dumps(metered_profile(windows=None))},
        ["plot", "p.json"],
        "no windows.idle.start",
    ),
    (
        "plot: samples without power figures",
        {"p.json": json.dumps(metered_profile(power_w=None))},
        ["plot", "p.json"],
        "power_w must be a table, not null",
    ),
    (
        "plot: an edited run power",
        {
            "p.json": json.dumps(
                metered_profile(  # net and energy per frame follow the edit: only the samples tell
                    power_w={"idle": 2.0, "run": 50.0, "net": 48.0}, energy_per_frame_mj={"gross": 12.5, "net": 12.0}
                )
            )
        },
        ["plot", "p.json"],
        "meter_samples: they give the run window 2 W, the profile states 50 W: the file is damaged or was altered",
    ),
    (
        "plot: monotonic samples said to be on the wall clock",
        {"p.json": json.dumps(metered_profile(clock="wall"))},
        ["plot", "p.json"],
        "do not cover the idle window",
    ),
    (
        "plot: a rail counted twice",
        {"p.json": json.dumps(metered_profile(meter={"kind": "tegrastats", "rails": ["VDD_IN", "VDD_IN"]}))},
        ["plot", "p.json"],
        "meter.rails must be channels of meter_samples, each once",
    ),
    (
        "plot: a counter whose scale gives no physical power",
        {
            "p.json": json.dumps(
                metered_profile(
                    samples_changes={
                        "kind": "counter",
                        "counter_scale_j": 1e308,
                        "channels": {"VDD_IN": list(range(40))},
                    }
                )
            )
        },
        ["plot", "p.json"],
        "they give a power outside 0 to 100000 W",
    ),  # fmt: skip
    (
        "plot: a percentile that is text",
        {"p.json": json.dumps(measured_profile(ait_ms={"mean": 0.25, "p50": "fast", "n": 4}))},
        ["plot", "p.json"],
        "ait_ms.p50 must be a number of ms, 0 or more",
    ),
    (
        "plot: an edited p90",
        {
            "p.json": json.dumps(
                measured_profile(
                    latencies_ns=[250_000] * 4, ait_ms={"mean": 0.25, "p50": 0.25, "p90": 0.1, "p99": 0.25, "n": 4}
                )
            )
        },
        ["plot", "p.json"],
        "ait_ms.p90 is 0.1 ms, but its latencies_ns give 0.25 ms: the file was altered",
    ),  # fmt: skip
    (
        "plot: a latency past any float",
        {"p.json": json.dumps(measured_profile(latencies_ns=[10**400]))},
        ["plot", "p.json"],
        "latencies_ns must be a list of whole numbers of ns",
    ),
    (
        "plot: two profiles of one name",
        {"a/x.json": json.dumps(measured_profile()), "b/x.json": json.dumps(measured_profile())},
        ["plot", "a/x.json", "b/x.json"],
        "a/x.json and b/x.json are both named x: their figures would have one name; rename one",
    ),
    (
        "plot: a power trace of the paper's figures",
        {"p.json": PAPER_PROFILE},
        ["plot", "p.json", "--figure", "power"],
        "no power figure of p: it is the paper's figures, which give no meter samples",
    ),
    (
        "plot: a profile named too long for its figures' names",
        {("p" * 245) + ".json": json.dumps(measured_profile())},
        ["plot", ("p" * 245) + ".json"],
        "longer than a file's name may be: rename the profile",
    ),
    ("plot: --out is a file", {"taken": "x"}, ["plot", "good.json", "--out", "taken"], "taken is not a folder"),
    (
        "plot: a folder where a figure goes",
        {"figures/good-comparison.png/x": "x"},
        ["plot", "good.json", "--out", "figures"],
        "figures/good-comparison.png is not a file: move it away",
    ),
    *names_too_long("plot"),
]


@pytest.mark.parametrize("files,argv,message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_bad_input_of_plot_exits_2_with_one_line_and_leaves_everything_as_it_was(
    default_export, tmp_path, files, argv, message
):
    refused(default_export[0], tmp_path, files, argv, message)
