"""sg2vec-edge's board-side ONNX Runtime runner, run by ``profile --remote ...
--runtime onnxruntime`` on a board where sg2vec-edge is not installed: it needs
Python 3.6 or later, NumPy and the board's own ONNX Runtime (e.g. NVIDIA's
onnxruntime-gpu wheel for JetPack), nothing else.

It is the C++ harness's protocol in Python (``harness.hpp``): the queries are the
feeds the workstation made (``--feeds``, a NumPy ``.npz`` of ``QUERY/INPUT`` arrays,
read without pickle), run in order and cycled, the inputs named in ``--carried``
(input -> output) taking the previous query's output except at feed 0; the warm-up,
then the SingleStream run until both ``--min-queries`` and ``--duration`` are reached;
one JSON object on stdout (``sg2vec-edge.harness/1``), or one line on stderr and exit 2.
The session and the query are those of sg2vec-edge's own ONNX Runtime runtime
(``session_options``, ``queries``: the runtime imports them from here), so that the
timed call is the same call.
"""

import argparse
import json
import sys
import time

SCHEMA = "sg2vec-edge.harness/1"
# Python 3.6 has no perf_counter_ns; its float seconds hold nanoseconds for days of uptime.
CLOCK_NS = getattr(time, "perf_counter_ns", None) or (lambda: int(time.perf_counter() * 1e9))


def fail(message):
    sys.stderr.write(message + "\n")
    sys.exit(2)


def load_feeds(path):
    import numpy as np

    with np.load(path, allow_pickle=False) as stored:
        feeds = {}
        for key in stored.files:
            index, name = key.split("/", 1)
            feeds.setdefault(int(index), {})[name] = stored[key]
    return [feeds[i] for i in range(len(feeds))]


def providers_missing(wanted, available, where):
    """The line for the providers of ``wanted`` that ``available`` lacks, or None where
    none is lacking (``where`` names the ONNX Runtime): never a silent fall-back to the CPU."""
    missing = [p for p in wanted if p not in available]
    if not missing:
        return None
    return "{} has no {}: it has {} (a Jetson needs NVIDIA's onnxruntime-gpu wheel for CUDA and TensorRT)".format(
        where, ", ".join(missing), ", ".join(available)
    )


def session_options(ort, threads, optimize=True):
    """The options of every session sg2vec-edge makes (this runner's, and its own ONNX
    Runtime runtime's): every graph optimization, as a deployment runs (or none,
    ``optimize=False``: the graph as written), ``threads`` intra-op threads, errors only."""
    options = ort.SessionOptions()
    level = ort.GraphOptimizationLevel
    options.graph_optimization_level = level.ORT_ENABLE_ALL if optimize else level.ORT_DISABLE_ALL
    options.intra_op_num_threads = threads
    options.log_severity_level = 3
    return options


def session(model, providers, threads):
    import onnxruntime as ort

    missing = providers_missing(providers, ort.get_available_providers(), "the board's ONNX Runtime " + ort.__version__)
    if missing:
        fail(missing)
    try:
        made = ort.InferenceSession(model, session_options(ort, threads), providers=providers)
    except Exception as exc:  # ONNX Runtime's own errors have no common class before 1.x
        fail(
            "the board's ONNX Runtime {} cannot load {}: {}".format(
                ort.__version__, model, (str(exc).splitlines() or [type(exc).__name__])[0]
            )
        )
    dropped = [p for p in providers if p not in made.get_providers()]
    if dropped:
        fail(
            "the board's ONNX Runtime could not start {} (its libraries, e.g. CUDA or TensorRT, are missing or do "
            "not match): fix that on the board or leave it out of --providers".format(", ".join(dropped))
        )
    return made


def queries(made, feeds, carried):
    """The timed loop's query of the ONNX Runtime session ``made`` (this runner's, and
    sg2vec-edge's own ONNX Runtime runtime's): query i runs feed ``i % len(feeds)``
    through one I/O binding per feed, made beforehand, the inputs bound to the feed's
    arrays and the outputs to arrays allocated once, so that a query converts and
    allocates nothing; each input named in ``carried`` (input -> output) takes the
    previous query's output except at feed 0 (a clip's start, which gives its own).
    The outputs a query returns (name -> array) are overwritten by the next."""
    import numpy as np

    names = [i.name for i in made.get_inputs()]
    output_names = [o.name for o in made.get_outputs()]
    first = made.run(output_names, dict((name, feeds[0][name]) for name in names))
    outputs = dict((name, np.empty_like(value)) for name, value in zip(output_names, first))
    state = dict((name, np.array(feeds[0][name])) for name in carried)  # one buffer each, bound in every binding
    bindings = []  # each with the arrays it points at, kept alive with it
    for feed in feeds:
        binding = made.io_binding()
        arrays = [state[name] if name in state else np.ascontiguousarray(feed[name]) for name in names]
        for name, array in zip(names, arrays):
            binding.bind_cpu_input(name, array)
        for name, array in outputs.items():
            binding.bind_output(name, "cpu", 0, array.dtype, list(array.shape), array.ctypes.data)
        bindings.append((binding, arrays))

    def query(i):
        index = i % len(bindings)
        for name, output in carried.items():
            np.copyto(state[name], feeds[0][name] if index == 0 else outputs[output])
        made.run_with_iobinding(bindings[index][0])
        return outputs

    return query


def single_stream(query, first, count, warmup, min_queries, duration_s):
    """As ``harness.hpp``'s single_stream: the warm-up, the timed run, and the output
    ``first`` of each of the ``count`` inputs."""
    run = {"warmup_ns": [], "latencies_ns": [], "outputs": []}
    i = 0

    def timed():
        nonlocal i
        begin = CLOCK_NS()
        out = query(i)
        latency = CLOCK_NS() - begin
        if i < count:
            run["outputs"].append([float(v) for v in out[first].reshape(-1)])
        i += 1
        return latency

    for _ in range(warmup):
        run["warmup_ns"].append(timed())
    start_system, start = time.time(), time.monotonic()
    while True:
        run["latencies_ns"].append(timed())
        if len(run["latencies_ns"]) >= min_queries and time.monotonic() - start >= duration_s:
            break
    end, end_system = time.monotonic(), time.time()
    while i < count:
        timed()
    run["window"] = {
        "start_steady_ns": int(start * 1e9),
        "end_steady_ns": int(end * 1e9),
        "start_system_ns": int(start_system * 1e9),
        "end_system_ns": int(end_system * 1e9),
    }
    return run


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--feeds", required=True)
    parser.add_argument("--carried", default="{}", help="JSON: input -> the output it takes from the query before")
    parser.add_argument("--providers", default="CPUExecutionProvider")
    parser.add_argument("--warmup", type=int, default=100)
    parser.add_argument("--min-queries", type=int, default=1024)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    try:
        import numpy
        import onnxruntime
    except ImportError as exc:
        fail(
            "the board's Python {} cannot import {}: install it there (pip3 install numpy onnxruntime, or NVIDIA's "
            "onnxruntime-gpu wheel for JetPack)".format(sys.version.split()[0], exc.name)
        )
    feeds = load_feeds(args.feeds)
    made = session(args.model, args.providers.split(","), args.threads)
    query = queries(made, feeds, json.loads(args.carried))
    first = made.get_outputs()[0].name
    run = single_stream(query, first, len(feeds), args.warmup, args.min_queries, args.duration)
    run.update(
        schema=SCHEMA,
        library="onnxruntime",
        library_version=onnxruntime.__version__,
        numpy_version=numpy.__version__,
        python=sys.version.split()[0],
        providers=",".join(made.get_providers()),
        intra_op_threads=args.threads,
    )
    sys.stdout.write(json.dumps(run) + "\n")


if __name__ == "__main__":
    main()
