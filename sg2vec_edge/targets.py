"""Hardware targets: one declarative TOML file each in ``targets/``.

Adding a board means adding a file. A file with an unknown or missing key is
refused, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass
from pathlib import Path

from .data import bundled
from .errors import TargetError, first_line
from .meters import METER_NAMES
from .util.files import read_input
from .util.tomlfile import TomlError, parse_toml
from .util.typed import read_table

EXPORTERS = ("dynamo", "legacy")
# Opsets each exporter writes these models at (docs/export.md: dynamo's op library
# starts at 18 and breaks the ConvLSTM at 16-17; the legacy exporter works at 9-17),
# and the range onnx.version_converter may take the result to.
EXPORTER_OPSETS = {"dynamo": (18, 23), "legacy": (9, 17)}
MIN_OPSET = 7  # TensorRT 4's
IR_VERSIONS = (3, 10)  # ONNX 1.3 (TensorRT 4) to what ONNX Runtime 1.20 reads


@dataclass(frozen=True)
class OnnxFlavour:
    exporter: str  # "dynamo" (torch.export based) or "legacy" (TorchScript based)
    opset: int  # the opset the artifact must carry
    # Opset the exporter is asked for when it cannot write ``opset`` itself;
    # onnx.version_converter then brings the graph to ``opset``.
    export_opset: int | None = None
    ir_version: int | None = None  # None: what the exporter writes
    allowed_ops: tuple[str, ...] | None = None  # None: any standard op
    # What ``check`` holds any ONNX file to (docs/check.md): the highest opset the
    # board's parser takes (None: ``opset``), and TopK's limits.
    max_opset: int | None = None
    topk_max_k: int | None = None
    topk_k_constant: bool = False  # K must be an initializer or Constant

    @property
    def exporter_opset(self) -> int:
        return self.export_opset or self.opset

    @property
    def highest_opset(self) -> int:
        return self.max_opset or self.opset


@dataclass(frozen=True)
class PowerSpec:
    # Meters ``--meter auto`` tries, in this order (names of sg2vec_edge.meters).
    meters: tuple[str, ...] = ()
    # Rails that are the whole module's input, first found is counted; empty when
    # the board has none or its names are unknown (then --rail is required).
    total_rails: tuple[str, ...] = ()
    note: str = ""  # advice printed with every profile of this target

    def as_dict(self) -> dict:
        return {"meters": list(self.meters), "total_rails": list(self.total_rails), "note": self.note}


@dataclass(frozen=True)
class Target:
    name: str
    description: str
    arch: str  # platform.machine() of the board, e.g. "aarch64"; "any" for the host
    onnx: OnnxFlavour
    path: str  # the file it was read from, for messages: never recorded, it is the machine's
    sha256: str  # of the file's contents: with the name, what manifests and profiles record
    tensorrt: str | None = None  # TensorRT version(s) the board runs
    jetpack: str | None = None  # the JetPack / DRIVE OS release the flavour is for
    power: PowerSpec = PowerSpec()

    def as_dict(self) -> dict:
        """The settings as manifests and profiles record them: the file by its name and
        the sha256 of its contents, so that two machines exporting alike write alike."""
        settings = asdict(self)
        del settings["path"]
        settings["onnx"]["allowed_ops"] = list(self.onnx.allowed_ops) if self.onnx.allowed_ops else None
        settings["power"] = self.power.as_dict()
        return settings


def targets_dir():
    """``$SG2VEC_EDGE_TARGETS``, else the target files shipped with the package."""
    env = os.environ.get("SG2VEC_EDGE_TARGETS")
    return Path(env) if env else bundled("targets")


def known_targets() -> list[str]:
    return sorted(p.name[: -len(".toml")] for p in targets_dir().iterdir() if p.name.endswith(".toml"))


def _check_opsets(flavour: OnnxFlavour, path: str) -> None:
    low, high = EXPORTER_OPSETS[flavour.exporter]
    if not low <= flavour.exporter_opset <= high:
        key = "onnx.export_opset" if flavour.export_opset else "onnx.opset"
        raise TargetError(
            f"{path}: {key} is {flavour.exporter_opset}, but the {flavour.exporter} exporter writes these models "
            f"at opsets {low} to {high} only: export at one of those (onnx.export_opset) and convert to onnx.opset"
        )
    if not MIN_OPSET <= flavour.opset <= high:
        raise TargetError(f"{path}: onnx.opset must be from {MIN_OPSET} to {high}, not {flavour.opset}")
    if flavour.opset != flavour.exporter_opset and flavour.export_opset is None:
        raise TargetError(f"{path}: onnx.opset differs from what is exported: set onnx.export_opset")
    if flavour.max_opset is not None and flavour.max_opset < flavour.opset:
        raise TargetError(f"{path}: onnx.max_opset {flavour.max_opset} is below onnx.opset {flavour.opset}")
    if flavour.ir_version is not None and not IR_VERSIONS[0] <= flavour.ir_version <= IR_VERSIONS[1]:
        raise TargetError(
            f"{path}: onnx.ir_version must be from {IR_VERSIONS[0]} to {IR_VERSIONS[1]}, not {flavour.ir_version}"
        )


def load_target(name_or_path: str) -> Target:
    """A target by name (a shipped file, or one in ``$SG2VEC_EDGE_TARGETS``) or by the
    path of a .toml file."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = targets_dir() / f"{name_or_path}.toml"
        if not path.is_file():
            raise TargetError(
                f"unknown target '{name_or_path}': choose one of {', '.join(known_targets())} "
                "or give the path of a target .toml file"
            )
    where = str(path)
    content = read_input(path, "target file")
    try:
        table = parse_toml(content)
    except TomlError as exc:
        raise TargetError(f"cannot read target file {where}: {first_line(exc)}") from exc
    fields = read_table(table, Target, where, TargetError, given=("path", "sha256"))
    target = Target(**fields, path=where, sha256=hashlib.sha256(content).hexdigest())
    if target.onnx.exporter not in EXPORTERS:
        raise TargetError(f"{where}: onnx.exporter must be one of {', '.join(EXPORTERS)}, not '{target.onnx.exporter}'")
    _check_opsets(target.onnx, where)
    if target.onnx.allowed_ops == ():
        raise TargetError(
            f"{where}: onnx.allowed_ops is empty: list the ops the board's importer takes, or drop the key"
        )
    unknown_meters = sorted(set(target.power.meters) - set(METER_NAMES))
    if unknown_meters:
        raise TargetError(f"{where}: unknown meter(s) {', '.join(unknown_meters)}; known: {', '.join(METER_NAMES)}")
    stem = path.name[: -len(".toml")]
    if target.name != stem:
        raise TargetError(f"{where}: name '{target.name}' must match the file name '{stem}'")
    return target
