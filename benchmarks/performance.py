"""How far the exported models are from their arithmetic floors, and what else costs time.

    python benchmarks/performance.py [--json FILE] [--quick] [--data DIR] [--docs PAGE] [--render JSON]

Everything is measured in this one run on this machine, one intra-op thread, batch
size 1, each runtime through the profiler's own query, and every comparison is a ratio of times taken side by side: the candidates
of a group run in turn, round after round, and each gets the median of its rounds,
so that a slow spell of a shared machine falls on all of them alike.

1. sg2vec as exported at the default N_max, in ONNX Runtime, against its dense floor:
   one MatMul with the multiply-accumulates of the least-work dense formulation
   (``sg2vec_macs``), against the public code's torch_geometric model
   (``tests/reference_pyg.py``; same weights, same frames, each at its real size,
   unpadded), and against eager PyTorch of this project's dense model. The frames
   are simulated ones (``sg2vec-edge simulate``'s, from ``--data`` or simulated here).
   Beside them, a graph of only the export's 13 products at their shapes
   (``products_graph``): what these products cost one node each, before any of the
   rest of the model.
2. DPM likewise, its convolutions counted as the MatMuls of equal work (``dpm_macs``):
   as the model writes them, and as the export computes them (none over the zero
   initial state).
3. DPM / sg2vec AIT in each Python runtime (the paper: 5.5x on its PC, 9.4x on the PX 2).
4. The profiler's AIT with and without a meter sampling (RAPL's poller, on a powercap
   tree in a temporary folder: the real sampling thread and file reads): whole
   profiles, and the profiler's query in alternating blocks of 0.25 s, beside the
   same blocks with no meter on either side (the pairs' spread by chance).
5. sg2vec at N_max 16, 24, 32, 48 and 64, each against its own floor (and the
   products-only graph at each), and the share
   of the simulated frames each holds (the default N_max is chosen from these counts).
6. Export time of both models for each ONNX flavour the targets use, and the peak
   resident memory of ``export`` and ``profile``.

Prints the tables and writes the figures as JSON; with ``--docs`` also into the
benchmarks page. A benchmark, not a test: nothing is asserted. Needs the ``[test]`` extra (torch_geometric) and the ``[train]`` one (highway-env).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np
from docs_page import write_section

from sg2vec_edge.errors import UserError
from sg2vec_edge.exporters.pipeline import ExportRequest, run_export
from sg2vec_edge.meters.base import NullMeter
from sg2vec_edge.meters.rapl import RaplMeter
from sg2vec_edge.models import registry
from sg2vec_edge.models.config import DPM_FRAMES, DPM_HIDDEN, DPM_SIZE, Sg2vecConfig
from sg2vec_edge.models.weights import bundled_weights
from sg2vec_edge.profiling.host import host_metadata
from sg2vec_edge.profiling.inputs import RecordedClip, dataset_clips, model_inputs
from sg2vec_edge.profiling.runners import prepare_runner
from sg2vec_edge.profiling.runners.python import make_query, open_runtime
from sg2vec_edge.profiling.session import artifact_path, prepare_model, profile_model
from sg2vec_edge.profiling.timing import TimingSettings
from sg2vec_edge.report.facts import export_facts
from sg2vec_edge.runtimes.artifacts import read_facts
from sg2vec_edge.runtimes.onnx_runtime import OnnxRuntime
from sg2vec_edge.scenegraph.padding import DEFAULT_MAX_NODES, covering_nodes, suggested_max_nodes
from sg2vec_edge.targets import load_target

REPO = Path(__file__).resolve().parents[1]
TITLE = "Against the arithmetic floors"  # of its section of docs/benchmarks.md
N_MAX_SWEEP = (16, 24, 32, 48, 64)
# One target per ONNX flavour the shipped targets use: (exporter, opset).
FLAVOURS = {
    "host": "dynamo, opset 18",
    "xavier-nx": "legacy, opset 17",
    "jetson-trt8": "legacy, opset 13",
    "px2": "legacy, opset 9 -> 7, IR 3",
}
FLOOR_COLUMNS = 64  # the floor MatMul's output width: sg2vec's hidden size
PYTHON_RUNTIMES = ("onnxruntime", "eager", "torchscript")
SIM_CLIPS = 16  # clips simulated when no --data is given
TIMED_CLIPS = 3  # the clips whose frames are timed, one after the other


def rgcn_macs(nodes: int, relations: int, f_in: int, f_out: int) -> int:
    """One dense R-GCN layer in its cheaper order: aggregate first (R N^2 F_in, then
    the stacked transform N (R + 1) F_in F_out) or transform first (the stacked
    transform, then R N^2 F_out)."""
    transform = nodes * (relations + 1) * f_in * f_out
    return transform + relations * nodes * nodes * min(f_in, f_out)


def sg2vec_macs(config: Sg2vecConfig, nodes: int) -> dict[str, int]:
    """Multiply-accumulates of one frame in the least-work dense formulation."""
    r, hidden = config.num_relations, config.hidden_dim
    parts = {"degrees": r * nodes * nodes}
    dims = [config.num_features] + [hidden] * config.num_layers
    for i in range(config.num_layers):
        parts[f"conv{i}"] = rgcn_macs(nodes, r, dims[i], dims[i + 1])
    pooled = hidden * config.num_layers
    parts["scorer"] = rgcn_macs(nodes, r, pooled, 1)
    parts["readout"] = nodes * pooled
    parts["fc1"] = pooled * config.fc_dim
    parts["lstm"] = (config.fc_dim + config.lstm_dim) * 4 * config.lstm_dim
    parts["fc2"] = config.lstm_dim * config.num_classes
    return parts


def dpm_macs(zero_state_skipped: bool = False) -> dict[str, int]:
    """Multiply-accumulates of one DPM window: each ConvLSTM's strided 1x1 and 5x5
    gate convolution per step, then the two linear layers. ``zero_state_skipped``:
    without the state's share of the first step's gates (h is zero there)."""
    parts, size, channels, hidden = {}, DPM_SIZE, 1, DPM_HIDDEN
    for layer, stride in enumerate((1, 2, 2), 1):
        size //= stride
        pixels = size * size
        gate_inputs = DPM_FRAMES * (channels + hidden) - (hidden if zero_state_skipped else 0)
        parts[f"convlstm{layer}"] = DPM_FRAMES * channels * channels * pixels + 25 * gate_inputs * 4 * hidden * pixels
        channels = hidden
    parts["linear1"] = DPM_FRAMES * hidden * size * size * 64
    parts["linear2"] = 64 * 2
    return parts


def graph_query(model) -> Callable[[int], object]:
    """The query of an ONNX graph run as the profiler runs a model (one intra-op
    thread, inputs bound once), on random inputs of its shapes."""
    rng = np.random.default_rng(0)
    feed = {
        value.name: rng.random([d.dim_value for d in value.type.tensor_type.shape.dim]).astype(np.float32)
        for value in model.graph.input
    }
    return OnnxRuntime(model.SerializeToString(), intra_op_threads=1).queries([feed])


def floor_model(rows: int, macs: int, columns: int):
    """The query of one MatMul [rows, K] @ [K, columns] (constant, as weights are) with
    at least ``macs`` multiply-accumulates, and its shape."""
    from onnx import TensorProto, helper, numpy_helper

    depth = math.ceil(macs / (rows * columns))
    weight = numpy_helper.from_array(np.random.default_rng(0).standard_normal((depth, columns)).astype(np.float32), "w")
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["x", "w"], ["y"])],
        "floor",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [rows, depth])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [rows, columns])],
        [weight],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    return graph_query(model), f"MatMul [{rows}, {depth}] @ [{depth}, {columns}]"


def products_graph(config: Sg2vecConfig, nodes: int):
    """A graph of only the products the sg2vec export computes per frame, at the
    export's shapes, chained by the reshapes, concatenations and transpose between
    them, and nothing else: no normalisation, bias, activation, ranking or LSTM gate.
    Its time bounds from below what any graph of these products takes in a runtime
    that runs them one node each."""
    from onnx import TensorProto, helper, numpy_helper

    relations, hidden, pooled = config.num_relations + 1, config.hidden_dim, config.hidden_dim * config.num_layers
    rng = np.random.default_rng(0)
    constants, graph_nodes = [], []

    def weight(name: str, dims: tuple[int, ...]) -> str:
        constants.append(numpy_helper.from_array(rng.standard_normal(dims).astype(np.float32), f"{name}.weight"))
        return f"{name}.weight"

    def target_shape(name: str, dims: tuple[int, ...]) -> str:
        constants.append(numpy_helper.from_array(np.array(dims, np.int64), name))
        return name

    def node(op: str, inputs: list[str], output: str, **attributes) -> str:
        graph_nodes.append(helper.make_node(op, inputs, [output], **attributes))
        return output

    # The adjacency stacked destination-major with the identity (the root transform),
    # its degrees, and the outer product that zeroes the padded sources.
    degrees = node("MatMul", ["adjacency", "mask_column"], "degrees")
    adjacency = node("MatMul", [degrees, "mask_row"], "normalized")
    x, width, layers = "node_features", config.num_features, []
    for i in range(config.num_layers):
        aggregated = node("MatMul", [adjacency, x], f"aggregated{i}")
        stacked = node(
            "Reshape", [aggregated, target_shape(f"stacked{i}_shape", (nodes, relations * width))], f"stacked{i}"
        )
        x = node("MatMul", [stacked, weight(f"conv{i}", (relations * width, hidden))], f"conv{i}")
        layers.append(x)
        width = hidden
    features = node("Concat", layers, "features", axis=1)
    transposed = node("Transpose", [features], "features_t")
    per_relation = node("MatMul", [weight("scorer", (relations, pooled)), transposed], "per_relation")
    row = node("Reshape", [per_relation, target_shape("row_shape", (1, 1, relations * nodes))], "per_relation_row")
    score = node("MatMul", [row, adjacency], "score")
    rank = node("MatMul", [score, weight("comparisons", (nodes, nodes))], "rank")
    readout = node("MatMul", [rank, features], "readout")
    flat = node("Reshape", [readout, target_shape("flat_shape", (1, pooled))], "flat")
    fc1 = node("Gemm", [flat, weight("fc1", (config.fc_dim, pooled))], "fc1", transB=1)
    lstm_in = node("Concat", [fc1, "h"], "lstm_in", axis=1)
    node("MatMul", [lstm_in, weight("lstm", (config.fc_dim + config.lstm_dim, 4 * config.lstm_dim))], "gates")
    node("Gemm", ["h", weight("fc2", (config.num_classes, config.lstm_dim))], "logits", transB=1)
    inputs = {
        "adjacency": (1, relations * nodes, nodes),
        "mask_column": (1, nodes, 1),
        "mask_row": (1, 1, nodes),
        "node_features": (1, nodes, config.num_features),
        "h": (1, config.lstm_dim),
    }
    outputs = {"gates": (1, 4 * config.lstm_dim), "logits": (1, config.num_classes)}
    graph = helper.make_graph(
        graph_nodes,
        "products",
        [helper.make_tensor_value_info(name, TensorProto.FLOAT, dims) for name, dims in inputs.items()],
        [helper.make_tensor_value_info(name, TensorProto.FLOAT, dims) for name, dims in outputs.items()],
        constants,
    )
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])


def interleaved(candidates: dict[str, Callable[[int], object]], queries: int, rounds: int) -> dict[str, dict]:
    """Per-query time of each candidate (``query(i)``), in rounds of ``queries``
    queries each, the candidates in turn (reversed every other round): median and
    least over the rounds, in ms."""
    for query in candidates.values():
        for i in range(max(20, queries // 5)):
            query(i)
    times = {name: [] for name in candidates}
    names = list(candidates)
    for round_index in range(rounds):
        for name in names if round_index % 2 == 0 else names[::-1]:  # no candidate always first
            query = candidates[name]
            start = time.perf_counter_ns()
            for i in range(queries):
                query(i)
            times[name].append((time.perf_counter_ns() - start) / queries / 1e6)
    return {name: {"median_ms": statistics.median(t), "min_ms": min(t), "rounds_ms": t} for name, t in times.items()}


def profiler_query(folder: Path, model: str, runtime: str, inputs) -> Callable[[int], None]:
    """Query i of ``model`` in a Python runtime, exactly as the profiler's timed loop
    runs it (one intra-op thread; for sg2vec, (h, c) carried)."""
    path = artifact_path(folder, model, runtime)
    facts = read_facts(path, model)
    return make_query(open_runtime(path, runtime, (), facts, 1), facts, inputs.feeds)


def pyg_query(reference, graphs) -> Callable[[int], object]:
    """The public code's model, one frame at a time at its real size, (h, c) carried."""
    import torch
    import torch.nn.functional as F

    frames = [
        (
            torch.from_numpy(g.node_features),
            torch.from_numpy(g.edge_index),
            torch.from_numpy(g.edge_type),
            torch.zeros(g.num_nodes, dtype=torch.long),
        )
        for g in graphs
    ]
    state = {}

    def step(i: int):
        index = i % len(frames)
        with torch.inference_mode():
            x, state["hc"] = reference.lstm(
                reference.embed(*frames[index]).unsqueeze(0), None if index == 0 else state["hc"]
            )
            return F.log_softmax(reference.fc2(x.squeeze(0)), dim=-1)

    return step


def public_reference(state_dict: dict):
    sys.path.insert(0, str(REPO / "tests"))
    from reference_pyg import PublicMRGCN

    reference = PublicMRGCN().eval()
    missing, unexpected = reference.load_state_dict(state_dict, strict=False)
    assert not unexpected and all(k.startswith(("attn.", "lstm_decoder.")) for k in missing)
    return reference


def simulated_graphs(data: Path | None, seed: int = 0) -> list[list]:
    """Each clip's scene graphs: those of the dataset at ``data``, else of clips
    simulated here as ``sg2vec-edge simulate --seed 0`` makes them."""
    if data is not None:
        return [clip.source for clip in dataset_clips(data, registry.SG2VEC)]
    from sg2vec_edge.datasets.simulation import simulate, to_clip

    return [to_clip(clip, f"{i:05d}").graphs for i, clip in enumerate(simulate(SIM_CLIPS, seed))]


def coverage(clips: list[list]) -> dict:
    counts = np.array([g.num_nodes for graphs in clips for g in graphs])
    return {
        "frames": int(counts.size),
        "clips": len(clips),
        "nodes": {str(n): int((counts == n).sum()) for n in np.unique(counts)},
        "covering_99_9": covering_nodes(counts),
        "suggested_n_max": suggested_max_nodes(counts),
        "default_n_max": DEFAULT_MAX_NODES,
        "share_held": {str(n): float((counts <= n).mean()) for n in N_MAX_SWEEP},
    }


def timed_clip(clips: list[list]) -> RecordedClip:
    """The first clips' frames as one clip: the frames each query runs in turn."""
    frames = [g for graphs in clips[:TIMED_CLIPS] for g in graphs]
    return RecordedClip("simulated", 0, frames, "sg2vec-edge simulate")


def export(folder: Path, models: tuple[str, ...], max_nodes: int = DEFAULT_MAX_NODES, target: str = "host") -> Path:
    weights = tuple(bundled_weights(m) for m in models)
    run_export(ExportRequest(weights, load_target(target), folder, max_nodes))
    return folder


def sg2vec_group(folder: Path, clip: RecordedClip, queries: int, rounds: int) -> dict:
    facts = read_facts(folder / "sg2vec.onnx", "sg2vec")
    inputs = model_inputs(registry.SG2VEC, facts, clip)
    module = bundled_weights("sg2vec").build()
    theirs = pyg_query(public_reference(module.state_dict()), inputs.source)
    # The same frames through both, one clip from a zero state: the same log-probabilities.
    runtime = OnnxRuntime(folder / "sg2vec.onnx", intra_op_threads=1)
    agreement, state = 0.0, {name: np.zeros((1, 1, module.config.lstm_dim), np.float32) for name in ("h0", "c0")}
    for i, feed in enumerate(inputs.feeds):
        out = runtime.run({**feed, **state})
        state = {"h0": out["h1"], "c0": out["c1"]}
        agreement = max(agreement, float(np.abs(out["log_probs"] - theirs(i).numpy()).max()))
    macs = sg2vec_macs(module.config, facts["n_max"])
    floor, floor_shape = floor_model(facts["n_max"], sum(macs.values()), FLOOR_COLUMNS)
    candidates = {
        "floor": floor,
        "products only": graph_query(products_graph(module.config, facts["n_max"])),
        "torch_geometric": theirs,
    }
    for runtime_name in PYTHON_RUNTIMES:
        candidates[runtime_name] = profiler_query(folder, "sg2vec", runtime_name, inputs)
    return {
        "macs": macs,
        "floor": floor_shape,
        "frames": len(inputs.feeds),
        "pyg_max_abs_log_prob_diff": agreement,
        "times": interleaved(candidates, queries, rounds),
    }


def dpm_group(folder: Path, queries: int, rounds: int) -> dict:
    inputs = model_inputs(registry.DPM, read_facts(folder / "dpm.onnx", "dpm"))
    full, least = sum(dpm_macs().values()), sum(dpm_macs(zero_state_skipped=True).values())
    rows = (DPM_SIZE // 2) ** 2  # the middle layer's im2col: output pixels x (kernel x channels)
    floor, floor_shape = floor_model(rows, full, 32)
    least_floor, least_shape = floor_model(rows, least, 32)
    candidates = {"floor": floor, "floor (zero state skipped)": least_floor}
    for runtime_name in PYTHON_RUNTIMES:
        candidates[runtime_name] = profiler_query(folder, "dpm", runtime_name, inputs)
    return {
        "macs": dpm_macs(),
        "macs_zero_state_skipped": least,
        "floor": floor_shape,
        "floor_zero_state_skipped": least_shape,
        "times": interleaved(candidates, queries, rounds),
    }


def padding_group(scratch: Path, clip: RecordedClip, queries: int, rounds: int) -> dict:
    config, candidates, shapes = Sg2vecConfig(), {}, {}
    for n_max in N_MAX_SWEEP:
        folder = export(scratch / f"n{n_max}", ("sg2vec",), n_max)
        inputs = model_inputs(registry.SG2VEC, read_facts(folder / "sg2vec.onnx", "sg2vec"), clip)
        candidates[f"sg2vec N_max={n_max}"] = profiler_query(folder, "sg2vec", "onnxruntime", inputs)
        candidates[f"floor N_max={n_max}"], shapes[n_max] = floor_model(
            n_max, sum(sg2vec_macs(config, n_max).values()), FLOOR_COLUMNS
        )
        candidates[f"products only N_max={n_max}"] = graph_query(products_graph(config, n_max))
    return {"floors": shapes, "times": interleaved(candidates, queries, rounds)}


def fake_powercap(root: Path) -> Path:
    zone = root / "intel-rapl:0"
    zone.mkdir(parents=True)
    (zone / "name").write_text("package-0\n")
    (zone / "energy_uj").write_text("1000\n")
    (zone / "max_energy_range_uj").write_text("262143328850\n")
    return root


def ait(folder: Path, model: str, runtime: str, timing: TimingSettings, meter=None) -> float:
    """Mean AIT of ``model`` in ``runtime``, measured by the profiler itself."""
    runner = prepare_runner(runtime, (), None, False, lambda message: None)
    with tempfile.TemporaryDirectory(prefix="sg2vec-edge-inputs-") as scratch:
        prepared = prepare_model(model, runner, folder, timing, Path(scratch), lambda message: None)
        profile = profile_model(
            prepared, load_target("host"), meter or NullMeter(), "benchmark", timing, lambda message: None
        )
    return profile["ait_ms"]["mean"]


def sampling_blocks(query: Callable[[int], object], meter, pairs: int, block_s: float) -> list[float]:
    """Per-query time of ``query`` in back-to-back blocks of ``block_s`` with ``meter``
    sampling and without (the order swapped every other pair): each pair's ratio.
    Blocks a fraction of a second long see nearly the same host, where whole profiles
    seconds apart do not."""
    done = 0

    def block() -> float:
        nonlocal done
        start, queries = time.perf_counter_ns(), 0
        while time.perf_counter_ns() - start < block_s * 1e9:
            query(done + queries)
            queries += 1
        done += queries
        return (time.perf_counter_ns() - start) / queries

    ratios = []
    for pair in range(pairs):
        times = {}
        for sampling in (True, False) if pair % 2 == 0 else (False, True):
            if sampling:
                meter.start()
            times[sampling] = block()
            if sampling:
                meter.stop()
        ratios.append(times[True] / times[False])
    return ratios


def median_interval(values: list[float], resamples: int = 10_000) -> tuple[float, float]:
    """A 95% bootstrap interval of the median of ``values`` (seeded: the same run, the same interval)."""
    draws = np.random.default_rng(0).choice(values, (resamples, len(values)))
    low, high = np.quantile(np.median(draws, axis=1), [0.025, 0.975])
    return float(low), float(high)


def meter_group(folder: Path, scratch: Path, duration: float, rounds: int, pairs: int) -> dict:
    """The profiler's own mean AIT of sg2vec, with no meter and with RAPL's poller;
    the profiler's query in short blocks with the poller sampling and without; and
    what one of the poller's readings costs, which bounds its share of the time."""
    timing = TimingSettings(duration_s=duration, idle_s=0.6, warmup_queries=100, min_queries=200)
    root = fake_powercap(scratch / "powercap")
    rapl = RaplMeter(root)
    meters = {"no meter": NullMeter(), "rapl poller (0.1 s)": rapl}
    means = {name: [] for name in meters}
    for round_index in range(rounds):
        for name, meter in meters.items() if round_index % 2 == 0 else reversed(meters.items()):
            means[name].append(ait(folder, "sg2vec", "onnxruntime", timing, meter))
    inputs = model_inputs(
        registry.SG2VEC, read_facts(folder / "sg2vec.onnx", "sg2vec")
    )  # the profile's own synthetic clip
    query = profiler_query(folder, "sg2vec", "onnxruntime", inputs)
    # The same blocks with no meter on either side: how far pairs differ by chance alone.
    blocks = {
        "RAPL's poller sampling in one block of each pair": sampling_blocks(query, rapl, pairs, 0.25),
        "no meter in either block (chance alone)": sampling_blocks(query, NullMeter(), pairs, 0.25),
    }
    counter = rapl.zones()["package-0"] / "energy_uj"  # what each of the poller's readings reads
    reads = []
    for _ in range(1000):
        start = time.perf_counter_ns()
        int(counter.read_text())
        reads.append((time.perf_counter_ns() - start) / 1e3)
    result = {name: {"median_ms": statistics.median(v), "rounds_ms": v} for name, v in means.items()}
    result["blocks"] = {
        name: {"block_s": 0.25, "ratios": r, "median": statistics.median(r), "interval_95": median_interval(r)}
        for name, r in blocks.items()
    }
    result["reading_us"] = statistics.median(reads)
    result["reading_share"] = statistics.median(reads) * 1e-6 / rapl.interval_s
    return result


# Runs the CLI as its child and reports the child's wall time and peak RSS. A process
# forked from this benchmark would start with this benchmark's peak as its own (Linux
# keeps the peak across exec), so a small launcher forks it instead.
LAUNCHER = """
import json, os, sys, time
start = time.monotonic()
pid = os.fork()
if pid == 0:
    os.execv(sys.executable, [sys.executable, "-m", "sg2vec_edge", *sys.argv[1:]])
_, status, usage = os.wait4(pid, 0)
print(json.dumps({"status": os.waitstatus_to_exitcode(status), "wall_s": time.monotonic() - start,
                  "peak_rss_mib": usage.ru_maxrss / 1024}))
"""


def measured_command(args: list[str]) -> dict:
    """Wall time and peak resident memory of one CLI run (its TorchScript child included)."""
    done = subprocess.run([sys.executable, "-c", LAUNCHER, *args], capture_output=True, text=True)
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if result.pop("status") != 0:
        raise SystemExit(f"sg2vec-edge {' '.join(args)} failed: {done.stderr.strip().splitlines()[-1]}")
    return result


def commands_group(scratch: Path, flavours: dict) -> dict:
    exports = {
        target: measured_command(["export", "--target", target, "--out", str(scratch / f"cli-{target}")])
        for target in flavours
    }
    profile = measured_command(
        [
            "profile",
            "--target",
            "host",
            "--artifacts",
            str(scratch / "cli-host"),
            "--duration",
            "2",
            "--idle",
            "0.5",
            "--meter",
            "none",
            "--out",
            str(scratch / "p"),
        ]
    )
    return {"export": exports, "profile": profile}


def ratio(times: dict, a: str, b: str) -> float:
    """The median over rounds of a's time over b's in the same round: on a shared
    machine whose speed drifts over seconds, the two of one round saw the same state."""
    return statistics.median(x / y for x, y in zip(times[a]["rounds_ms"], times[b]["rounds_ms"]))


def render(results: dict) -> str:
    """The figures of a run as Markdown: what ``main`` prints, and what ``--docs`` writes
    into the benchmarks page."""
    s, d, c = results["sg2vec"], results["dpm"], results["coverage"]
    st, dt = s["times"], d["times"]
    # By node count, not by the text of the JSON's keys ("10" sorts before "9").
    counts = ", ".join(f"{n}: {c['nodes'][n]:,}" for n in sorted(c["nodes"], key=int))
    lines = [
        f"{results['host']['cpu']}, {results['host']['cpu_count']} cores; 1 intra-op thread, batch 1; "
        f"median of {results['rounds']} interleaved rounds.",
        "",
        f"Simulated frames: {c['frames']:,} of {c['clips']} clips, node counts {counts}; "
        f"99.9% have at most {c['covering_99_9']} nodes, "
        f"so N_max {c['suggested_n_max']} is suggested (the default is {c['default_n_max']}).",
        "",
        f"sg2vec, N_max={c['default_n_max']}, {s['frames']} simulated frames: {sum(s['macs'].values()):,} "
        f"multiply-accumulates ({', '.join(f'{k} {v:,}' for k, v in s['macs'].items())}); floor {s['floor']}.",
        "",
        "| sg2vec | AIT (ms) | / floor | torch_geometric / this |",
        "|---|---|---|---|",
    ]
    for name in ("floor", "products only", "onnxruntime", "eager", "torchscript", "torch_geometric"):
        lines.append(
            f"| {name} | {st[name]['median_ms']:.4f} | {ratio(st, name, 'floor'):.2f} | "
            f"{ratio(st, 'torch_geometric', name):.2f} |"
        )
    lines += [
        "",
        f"The export and torch_geometric agree on every frame's log-probabilities to "
        f"{s['pyg_max_abs_log_prob_diff']:.2g}.",
        "",
        f"DPM: {sum(d['macs'].values()):,} multiply-accumulates as the convolutions are written "
        f"({d['macs_zero_state_skipped']:,} as the export computes them, none over the zero state); floor {d['floor']}.",
        "",
        "| DPM | AIT (ms) | / floor | / floor, zero state skipped |",
        "|---|---|---|---|",
    ]
    for name in ("floor", "floor (zero state skipped)", "onnxruntime", "eager", "torchscript"):
        lines.append(
            f"| {name} | {dt[name]['median_ms']:.3f} | {ratio(dt, name, 'floor'):.2f} | "
            f"{ratio(dt, name, 'floor (zero state skipped)'):.2f} |"
        )
    lines += ["", "| runtime | DPM / sg2vec AIT |", "|---|---|"]
    for name in ("onnxruntime", "eager", "torchscript"):
        lines.append(f"| {name} | {dt[name]['median_ms'] / st[name]['median_ms']:.1f}x |")
    lines += ["", "(The paper: 5.5x on its PC, 9.4x on the PX 2.)", ""]
    m = results["meter"]
    paired = [a / b for a, b in zip(m["rapl poller (0.1 s)"]["rounds_ms"], m["no meter"]["rounds_ms"])]
    quartiles = statistics.quantiles(paired, n=4)
    lines.append(
        f"The profiler's AIT of sg2vec: {m['no meter']['median_ms']:.4f} ms with no meter, "
        f"{m['rapl poller (0.1 s)']['median_ms']:.4f} ms with RAPL's poller sampling: "
        f"{100 * (ratio(m, 'rapl poller (0.1 s)', 'no meter') - 1):+.1f}% (median of {len(paired)} paired "
        f"rounds; quartiles {100 * (quartiles[0] - 1):+.1f}% and {100 * (quartiles[2] - 1):+.1f}%); one reading "
        f"takes {m['reading_us']:.1f} us, {100 * m['reading_share']:.3f}% of each 0.1 s."
    )
    for name, b in m["blocks"].items():
        lines.append(
            f"The profiler's query in {len(b['ratios'])} pairs of {b['block_s']:g} s blocks, {name}: "
            f"{100 * (b['median'] - 1):+.2f}% (median; 95% interval "
            f"{100 * (b['interval_95'][0] - 1):+.2f}% to {100 * (b['interval_95'][1] - 1):+.2f}%)."
        )
    p, default = results["padding"]["times"], f"sg2vec N_max={c['default_n_max']}"
    lines += [
        "",
        f"| N_max | simulated frames held | sg2vec AIT (ms) | / floor | products only / floor | / N_max={c['default_n_max']} |",
        "|---|---|---|---|---|---|",
    ]
    for n in N_MAX_SWEEP:
        lines.append(
            f"| {n} | {100 * c['share_held'][str(n)]:.2f}% | {p[f'sg2vec N_max={n}']['median_ms']:.4f} "
            f"| {ratio(p, f'sg2vec N_max={n}', f'floor N_max={n}'):.2f} "
            f"| {ratio(p, f'products only N_max={n}', f'floor N_max={n}'):.2f} "
            f"| {ratio(p, f'sg2vec N_max={n}', default):.2f} |"
        )
    commands = results["commands"]
    lines += ["", "| command | wall time (s) | peak memory (MiB) |", "|---|---|---|"]
    for target, value in commands["export"].items():
        lines.append(
            f"| export --target {target} ({FLAVOURS[target]}) | {value['wall_s']:.1f} | {value['peak_rss_mib']:.0f} |"
        )
    profile = commands["profile"]
    lines.append(f"| profile (both models, 2 s each) | {profile['wall_s']:.1f} | {profile['peak_rss_mib']:.0f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=Path("performance.json"), help="write the figures here")
    parser.add_argument("--quick", action="store_true", help="few rounds and short runs: checks that it works")
    parser.add_argument(
        "--data", type=Path, help=f"a dataset of sg2vec-edge simulate (default: {SIM_CLIPS} clips simulated here)"
    )
    parser.add_argument("--docs", type=Path, help="also write the figures into this page (docs/benchmarks.md)")
    parser.add_argument("--render", type=Path, metavar="JSON", help="no measuring: the figures of this earlier run")
    args = parser.parse_args()
    if args.render:
        results = json.loads(args.render.read_text())
    else:
        results = measure(args)
        args.json.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    print(render(results))
    if args.docs:
        write_section(args.docs, "performance.py", TITLE, results, render(results))
        print(f"wrote {args.docs}")
    if not args.render:
        print(f"wrote {args.json}")


def measure(args) -> dict:
    """Every group of the benchmark, measured now."""
    rounds = 3 if args.quick else 15
    import torch

    torch.set_num_threads(1)  # as ONNX Runtime's one intra-op thread: eager, TorchScript and torch_geometric alike
    try:
        clips = simulated_graphs(args.data)
    except UserError as exc:
        print(f"performance.py: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    clip = timed_clip(clips)
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        folder = export(scratch / "default", ("sg2vec", "dpm"))
        results = {
            "command": " ".join(["python benchmarks/performance.py", *sys.argv[1:]]),
            "date": time.strftime("%Y-%m-%d"),
            "host": host_metadata(),
            # What the figures were measured with, held to today's default export by tests/test_docs.py.
            "facts": export_facts(json.loads((folder / "manifest.json").read_text())),
            "rounds": rounds,
            "coverage": coverage(clips),
            "sg2vec": sg2vec_group(folder, clip, 50 if args.quick else 400, rounds),
            "dpm": dpm_group(folder, 3 if args.quick else 20, rounds),
            "meter": meter_group(
                folder, scratch, 0.8 if args.quick else 1.0, 2 if args.quick else 21, 4 if args.quick else 150
            ),
            "padding": padding_group(scratch, clip, 50 if args.quick else 400, rounds),
            "commands": commands_group(scratch, {"host": FLAVOURS["host"]} if args.quick else FLAVOURS),
        }
    return results


if __name__ == "__main__":
    main()
