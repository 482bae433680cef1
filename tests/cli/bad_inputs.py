"""The bad-input contract, command by command (``test_bad_<command>.py``): exit status
2, exactly one line on stderr, no traceback, nothing written or left behind, earlier
files intact. Each case runs through the real command line in a scratch folder that
holds a good export and a good profile; this module makes those folders and files."""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
from conftest import assert_user_error, run_cli
from filesystems import snapshot

from sg2vec_edge.datasets.format import SCHEMA as DATASET_SCHEMA
from sg2vec_edge.scenegraph.vocabulary import SG_COLLISION

T0 = 1_765_000_000.0
LONG_NAME = "x" * 300  # past NAME_MAX (255) of every Linux filesystem


def measured_profile(**changes) -> dict:
    """A profile as 'sg2vec-edge profile --meter none' writes it (the fields the
    table and energy read), with ``changes`` applied."""
    profile = {
        "schema": "sg2vec-edge.profile/2",
        "model": "sg2vec",
        "runtime": "onnxruntime",
        "target": "host",
        "host": {"cpu": "CPU X"},
        "timing": {"intra_op_threads": 1},
        "ait_ms": {"mean": 0.25, "p50": 0.25, "p90": 0.3, "p99": 0.4, "std": 0.01, "n": 4000},
        "size_kb": 310.0,
        "power_w": None,
        "energy_per_frame_mj": None,
        "meter": None,
        "meter_samples": None,
        "warnings": [],
        "windows": {
            "idle": {"start": T0, "end": T0 + 5, "start_monotonic": 100.0, "end_monotonic": 105.0},
            "run": {"start": T0 + 5, "end": T0 + 15, "start_monotonic": 105.0, "end_monotonic": 115.0},
        },
    }
    profile.update(changes)
    return profile


def metered_profile(channels: dict | None = None, clock: str = "monotonic", samples_changes=None, **changes) -> dict:
    """measured_profile with a tegrastats meter's figures and its samples, 0.5 s apart
    over the windows (monotonic 100 to 115), 2 W throughout."""
    samples = {
        "kind": "power",
        "clock": clock,
        "times_s": [99.0 + 0.5 * i for i in range(40)],
        "channels": channels or {"VDD_IN": [2.0] * 40},
        "counter_scale_j": 1.0,
        "counter_range": None,
        **(samples_changes or {}),
    }
    figures = {
        "power_w": {"idle": 2.0, "run": 2.0, "net": 0.0},
        "energy_per_frame_mj": {"gross": 0.5, "net": 0.0},
        "meter": {"kind": "tegrastats", "rails": ["VDD_IN"]},
        "meter_samples": samples,
    }
    return measured_profile(**{**figures, **changes})


def generic_log(power, times=None) -> str:
    times = times if times is not None else [T0 - 1 + 0.5 * i for i in range(len(power))]
    return "timestamp,power\n" + "".join(f"{t},{p}\n" for t, p in zip(times, power))


GOOD_POWER = [2.0] * 36  # 0.5 s apart from T0 - 1: covers both windows


def host_target(**onnx) -> str:
    table = {"exporter": '"dynamo"', "opset": "18", **onnx}
    lines = "".join(f"{k} = {v}\n" for k, v in table.items())
    return f'name = "mine"\ndescription = "x"\narch = "any"\n\n[onnx]\n{lines}'


def scene_graph_pickle(clips) -> bytes:
    return pickle.dumps((clips, ["car"]), protocol=4)


def good_frame() -> dict:
    return {
        "node_features": np.eye(6, 8, dtype=np.float32),
        "edge_index": np.array([[4, 5], [0, 4]]),
        "edge_attr": np.array([11, 0]),
    }


def dataset_folder(folder: str, clips: list[dict]) -> dict:
    """The files of a dataset folder of ``clips`` (each the arrays of one clip, as the
    format stores them), every other one a collision: name -> content."""
    files, entries = {}, []
    for number, arrays in enumerate(clips):
        archive = io.BytesIO()
        np.savez(archive, **arrays)
        file = f"clips/{number:05d}.npz"
        files[f"{folder}/{file}"] = archive.getvalue()
        frames = len(arrays["images"] if "images" in arrays else arrays["node_counts"])
        entries.append(
            {"name": f"c{number}", "label": number % 2, "impact_frame": None, "frames": frames, "file": file,
             "sha256": hashlib.sha256(archive.getvalue()).hexdigest()}
        )  # fmt: skip
    index = {"schema": DATASET_SCHEMA, "vocabulary": SG_COLLISION.as_dict(), "frame_size": 64, "fps": 15,
             "provenance": {}, "clips": entries}  # fmt: skip
    files[f"{folder}/dataset.json"] = json.dumps(index)
    return files


def dataset_arrays(**arrays) -> dict:
    """One clip of one frame as the format stores it: good_frame's arrays, ``arrays`` over them."""
    frame = good_frame()
    return {
        "node_counts": np.array([6], np.int32),
        "node_features": frame["node_features"],
        "edge_counts": np.array([2], np.int32),
        "edge_index": frame["edge_index"].astype(np.int64),
        "edge_type": frame["edge_attr"].astype(np.int64),
        **arrays,
    }


def dataset_files(folder: str, **arrays) -> dict:
    """A dataset folder whose one clip, of one frame, holds ``arrays`` over good_frame's."""
    return dataset_folder(folder, [dataset_arrays(**arrays)])


def edited_dataset(folder: str, **changes) -> dict:
    """A dataset folder of two clips (a safe one of scene graphs, a collision of 3
    frames), its index changed: ``impact_frame`` of the collision clip, ``provenance``,
    ``fps`` (NaN written as Python's json writes it)."""
    files = dataset_folder(folder, [dataset_arrays(), {"images": np.zeros((3, 64, 64), np.uint8)}])
    index = json.loads(files[f"{folder}/dataset.json"])
    if "impact_frame" in changes:
        index["clips"][1]["impact_frame"] = changes.pop("impact_frame")
    files[f"{folder}/dataset.json"] = json.dumps({**index, **changes})
    return files


def forged_header_dataset(folder: str) -> dict:
    """A dataset folder of one clip whose node_features member's header claims 10^12
    rows, while the member holds 64 bytes."""
    files = dataset_files(folder)
    source = zipfile.ZipFile(io.BytesIO(files[f"{folder}/clips/00000.npz"]))
    forged = io.BytesIO()
    with zipfile.ZipFile(forged, "w") as archive:
        for info in source.infolist():
            data = source.read(info)
            if info.filename == "node_features.npy":
                header = io.BytesIO()
                np.lib.format.write_array_header_1_0(
                    header, {"descr": "<f4", "fortran_order": False, "shape": (10**12, 8)}
                )
                data = header.getvalue() + bytes(64)
            archive.writestr(info.filename, data)
    index = json.loads(files[f"{folder}/dataset.json"])
    index["clips"][0]["sha256"] = hashlib.sha256(forged.getvalue()).hexdigest()
    return {f"{folder}/dataset.json": json.dumps(index), f"{folder}/clips/00000.npz": forged.getvalue()}


# A level camera 4 ft up, focal length 500 px, its horizon the row v = 240.
PINHOLE = {
    "image_points": [[20, 440], [620, 440], [395, 290], [245, 290]],
    "ground_points": [[10, -6], [10, 6], [40, 6], [40, -6]],
}


def frames_dataset(folder: str, lengths: list[int]) -> dict:
    """A dataset folder of frames-only clips of ``lengths`` frames, clip k's all of grey k."""
    return dataset_folder(folder, [{"images": np.full((n, 64, 64), k, np.uint8)} for k, n in enumerate(lengths)])


# Paths the OS refuses: one line at the option, for every command that takes a path.
PATH_OPTIONS = (
    (["export"], "--out"),
    (["simulate", "--clips", "1"], "--out"),
    (["train", "--model", "sg2vec", "--data", "ds"], "--out"),
    (["evaluate", "export/sg2vec.onnx"], "--data"),
    (["profile", "--target", "host", "--meter", "none"], "--clip"),
    (["profile", "--target", "host", "--meter", "none"], "--out"),
)


def names_too_long(*commands: str) -> list[tuple]:
    """The cases of a name too long at each path option of ``commands``."""
    return [
        (
            f"a name too long for {argv[0]} {option}",
            {},
            [*argv, option, LONG_NAME + "/x"],
            f"argument {option}: cannot use",
        )
        for argv, option in PATH_OPTIONS
        if argv[0] in commands
    ]


def _with_facts(path: Path, change: str) -> None:
    """The ONNX file at ``path`` with one of its embedded facts changed: ``key=value``
    (a JSON value; None removes the key)."""
    import onnx

    from sg2vec_edge.runtimes.artifacts import METADATA_KEY

    key, _, value = change.partition("=")
    model = onnx.load(str(path))
    entry = next(p for p in model.metadata_props if p.key == METADATA_KEY)
    facts = json.loads(entry.value)
    if value == "None":
        facts.pop(key)
    else:
        facts[key] = json.loads(value)
    entry.value = json.dumps(facts)
    onnx.save(model, str(path))


def materialize(scratch: Path, files: dict) -> None:
    for name, content in files.items():
        path = scratch / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if content == "FIFO":
            path.unlink(missing_ok=True)
            os.mkfifo(path)
        elif isinstance(content, str) and content.startswith("FACTS "):
            _with_facts(path, content[6:])
        elif content == "TRUNCATE":
            path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
        elif isinstance(content, str) and content.startswith("COPY "):
            shutil.copyfile(scratch / content[5:], path)
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)


def scratch(good_export: Path, folder: Path, files: dict) -> dict[str, str]:
    """``folder`` holding a good export, a good profile and ``files``: its snapshot."""
    shutil.copytree(good_export, folder / "export")
    (folder / "good.json").write_text(json.dumps(measured_profile()))
    materialize(folder, files)
    return snapshot(folder)


def refused(good_export: Path, tmp_path: Path, files: dict, argv: list[str], message: str) -> None:
    """``argv`` run in a scratch folder with ``files`` exits 2 with one line naming
    ``message``, before any measuring, and leaves the folder as it was."""
    before = scratch(good_export, tmp_path, files)
    result = run_cli(*argv, cwd=tmp_path)
    assert_user_error(result, message)
    assert "idle window" not in result.stdout  # refused before any measuring
    assert snapshot(tmp_path) == before  # nothing written, nothing left behind, nothing damaged
