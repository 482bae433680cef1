"""Write a model as TorchScript for LibTorch's ``torch::jit::load``, reproducibly.

Two things make ``torch.jit.save`` output differ between runs of the same model:
the order of ``Final`` constants in the generated code follows Python's randomised
string hashing, and ``.data/serialization_id`` is random. So the scripting runs
in a child interpreter with ``PYTHONHASHSEED=0``, and the id is replaced by one
derived from the archive's contents.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import struct
import subprocess
import sys
import tempfile
import warnings
import zipfile
import zlib
from pathlib import Path

from ..checkpoints import Weights, build_model

_ID_RECORD = "/.data/serialization_id"


def pin_serialization_id(path: Path) -> None:
    """Overwrite the archive's random serialization id, in place and at the same
    length (records stay 64-byte aligned), fixing its three CRC copies."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(io.BytesIO(bytes(data))) as archive:
        info = next(i for i in archive.infolist() if i.filename.endswith(_ID_RECORD))
        central = archive.start_dir
    name_len, extra_len = struct.unpack_from("<HH", data, info.header_offset + 26)
    begin = info.header_offset + 30 + name_len + extra_len
    end = begin + info.file_size
    digest = hashlib.sha256(bytes(data[:begin]) + bytes(data[end:central])).hexdigest()
    new_id = str(int(digest, 16)).rjust(info.file_size, "0")[: info.file_size].encode()
    data[begin:end] = new_id
    old_crc, new_crc = struct.pack("<I", info.CRC), struct.pack("<I", zlib.crc32(new_id))
    crc_positions = [info.header_offset + 14]  # local header
    descriptor = end + (4 if data[end : end + 4] == b"PK\x07\x08" else 0)
    crc_positions.append(descriptor)  # data descriptor (flag bit 3)
    cursor = central
    while data[cursor : cursor + 4] == b"PK\x01\x02":  # central directory records
        n, e, c = struct.unpack_from("<HHH", data, cursor + 28)
        if data[cursor + 46 : cursor + 46 + n].decode() == info.filename:
            crc_positions.append(cursor + 16)
        cursor += 46 + n + e + c
    for position in crc_positions:
        if data[position : position + 4] == old_crc:
            data[position : position + 4] = new_crc
    path.write_bytes(bytes(data))


def _script_and_save(job: dict) -> None:
    import torch

    state = torch.load(job["state_dict"], map_location="cpu", weights_only=True)
    module = build_model(job["model"], job["config"], state)
    with warnings.catch_warnings():
        # torch.jit is deprecated and warns on every call; LibTorch still loads it.
        warnings.simplefilter("ignore")
        scripted = torch.jit.script(module)
        torch.jit.save(scripted, job["out"], _extra_files=job["extra_files"])
    pin_serialization_id(Path(job["out"]))


def save_torchscript(weights: Weights, path: Path, extra_files: dict[str, str] | None = None) -> None:
    """Script the model of ``weights`` (control flow kept) and save it at ``path``,
    with ``extra_files`` readable from C++ through ``torch::jit::load``'s extra map."""
    import torch

    with tempfile.TemporaryDirectory() as scratch:
        state_path = Path(scratch) / "state_dict.pt"
        torch.save(weights.state_dict, state_path)
        config = weights.sg2vec_config.as_dict() if weights.sg2vec_config else None
        job = {
            "model": weights.model,
            "config": config,
            "state_dict": str(state_path),
            "out": str(path),
            "extra_files": extra_files or {},
        }
        env = {**os.environ, "PYTHONHASHSEED": "0"}
        done = subprocess.run(
            [sys.executable, "-m", __name__], input=json.dumps(job), env=env, text=True, capture_output=True
        )
        if done.returncode != 0:
            raise RuntimeError(f"TorchScript export failed in the child interpreter:\n{done.stderr}")


if __name__ == "__main__":
    _script_and_save(json.loads(sys.stdin.read()))
