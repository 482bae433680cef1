"""Write a model as TorchScript for LibTorch's ``torch::jit::load``, reproducibly.

Three things make ``torch.jit.save`` output differ for the same model: the order of
``Final`` constants in the generated code follows Python's randomised string hashing;
``.data/serialization_id`` is random; and the debug information (``*.debug_pkl``)
records the absolute path of every source file scripted, this package's and torch's,
so the bytes would depend on where both are installed. So the scripting runs in a
child interpreter with ``PYTHONHASHSEED=0``, one per export, which the export asks
to script a model and, later, to save it again with its facts embedded; the scripted
module is saved, loaded back without its debug records and kept, so that what is
saved names only the archive's own code (an error in LibTorch then points at the
TorchScript code in the file, not at Python sources); and the id is replaced by one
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
import traceback
import warnings
import zipfile
import zlib
from pathlib import Path

from ..models import registry
from ..models.weights import Weights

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


class _Child:
    """The child's side: requests on stdin, one JSON object a line; one reply line
    each on the real stdout (anything else the libraries print goes to stderr)."""

    def __init__(self):
        import torch

        self.torch = torch
        self.scripted = {}  # model -> its scripted module, as loaded back without debug records

    def script(self, job: dict) -> None:
        torch = self.torch
        state = torch.load(job["state_dict"], map_location="cpu", weights_only=True)
        module = registry.get(job["model"]).build(job["config"], state)
        with warnings.catch_warnings():
            # torch.jit is deprecated and warns on every call; LibTorch still loads it.
            warnings.simplefilter("ignore")
            saved = io.BytesIO()
            torch.jit.save(torch.jit.script(module), saved)
            self.scripted[job["model"]] = torch.jit.load(io.BytesIO(_without_debug_records(saved.getvalue())))
        self.save(job)

    def save(self, job: dict) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.torch.jit.save(self.scripted[job["model"]], job["out"], _extra_files=job["extra_files"])
        pin_serialization_id(Path(job["out"]))

    def serve(self, requests, replies) -> None:
        for line in requests:
            job = json.loads(line)
            try:
                getattr(self, job["op"])(job)
                replies.write(json.dumps({"ok": True}) + "\n")
            except Exception:  # noqa: BLE001 - handed to the parent, which raises it as a bug
                replies.write(json.dumps({"ok": False, "error": traceback.format_exc()}) + "\n")
            replies.flush()


def _without_debug_records(archive: bytes) -> bytes:
    """A TorchScript archive without its ``*.debug_pkl`` records (which LibTorch and
    torch.jit.load treat as optional)."""
    source, copied = zipfile.ZipFile(io.BytesIO(archive)), io.BytesIO()
    with zipfile.ZipFile(copied, "w") as target:
        for info in source.infolist():
            if not info.filename.endswith(".debug_pkl"):
                target.writestr(info.filename, source.read(info.filename))
    return copied.getvalue()


class TorchScriptWriter:
    """The child interpreter that scripts and saves the models of one export."""

    def __enter__(self) -> TorchScriptWriter:
        self._scratch = tempfile.TemporaryDirectory(prefix="sg2vec-edge-torchscript-")
        self._log = tempfile.TemporaryFile(mode="w+")  # the child's stderr, shown if it fails
        self._child = subprocess.Popen(
            [sys.executable, "-m", __name__],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
            env={**os.environ, "PYTHONHASHSEED": "0"},
        )
        return self

    def __exit__(self, *exc) -> None:
        self._child.stdin.close()
        try:
            self._child.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self._child.kill()
            self._child.wait()
        self._log.close()
        self._scratch.cleanup()

    def _ask(self, job: dict) -> None:
        try:
            self._child.stdin.write(json.dumps(job) + "\n")
            self._child.stdin.flush()
            reply = self._child.stdout.readline()
        except BrokenPipeError:
            reply = ""
        if not reply:
            self._log.seek(0)
            raise RuntimeError(f"the TorchScript child interpreter ended:\n{self._log.read()}")
        answer = json.loads(reply)
        if not answer["ok"]:
            raise RuntimeError(f"TorchScript export failed in the child interpreter:\n{answer['error']}")

    def script(self, weights: Weights, path: Path) -> None:
        """Script the model of ``weights`` (control flow kept) and save it at ``path``."""
        import torch

        state_path = Path(self._scratch.name) / f"{weights.model}.pt"
        torch.save(weights.state_dict, state_path)
        config = weights.config.as_dict() if weights.config else None
        self._ask(
            {
                "op": "script",
                "model": weights.model,
                "config": config,
                "state_dict": str(state_path),
                "out": str(path),
                "extra_files": {},
            }
        )

    def save(self, model: str, path: Path, extra_files: dict[str, str]) -> None:
        """Save the module scripted for ``model`` again at ``path``, with ``extra_files``
        readable from C++ through ``torch::jit::load``'s extra map."""
        self._ask({"op": "save", "model": model, "out": str(path), "extra_files": extra_files})


if __name__ == "__main__":
    replies = os.fdopen(os.dup(sys.stdout.fileno()), "w")
    sys.stdout = sys.stderr  # only replies on the real stdout
    _Child().serve(sys.stdin, replies)
