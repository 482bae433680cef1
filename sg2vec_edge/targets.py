"""Hardware targets: one declarative TOML file each in ``targets/``.

Adding a board means adding a file. A file with an unknown or missing key is
refused, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import os
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path

from .errors import TargetError
from .meters import METER_NAMES
from .tomlfile import TOMLDecodeError, read_toml

EXPORTERS = ("dynamo", "legacy")


@dataclass(frozen=True)
class OnnxFlavour:
    exporter: str  # "dynamo" (torch.export based) or "legacy" (TorchScript based)
    opset: int  # the opset the artifact must carry
    # Opset the exporter is asked for when it cannot write ``opset`` itself;
    # onnx.version_converter then brings the graph to ``opset``.
    export_opset: int | None = None
    ir_version: int | None = None  # None: what the exporter writes
    allowed_ops: tuple[str, ...] | None = None  # None: any standard op

    @property
    def exporter_opset(self) -> int:
        return self.export_opset or self.opset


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
    path: str  # the file it was read from
    tensorrt: str | None = None  # TensorRT version(s) the board runs
    jetpack: str | None = None  # the JetPack / DRIVE OS release the flavour is for
    power: PowerSpec = PowerSpec()

    def as_dict(self) -> dict:
        settings = asdict(self)
        settings["onnx"]["allowed_ops"] = list(self.onnx.allowed_ops) if self.onnx.allowed_ops else None
        settings["power"] = self.power.as_dict()
        return settings


def targets_dir() -> Path:
    """``$SG2VEC_EDGE_TARGETS``, else the ``targets/`` folder of this checkout."""
    env = os.environ.get("SG2VEC_EDGE_TARGETS")
    return Path(env) if env else Path(__file__).resolve().parent.parent / "targets"


def known_targets() -> list[str]:
    return sorted(p.stem for p in targets_dir().glob("*.toml"))


def _check_keys(table: dict, cls, where: str) -> None:
    declared = {f.name: f for f in fields(cls) if f.name != "path"}
    unknown = sorted(set(table) - set(declared))
    if unknown:
        raise TargetError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(declared))}")
    missing = sorted(n for n, f in declared.items() if n not in table and f.default is MISSING)
    if missing:
        raise TargetError(f"{where}: missing key(s) {', '.join(missing)}")


def load_target(name_or_path: str) -> Target:
    """A target by name (a file in ``targets/``) or by the path of a .toml file."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = targets_dir() / f"{name_or_path}.toml"
        if not path.is_file():
            raise TargetError(
                f"unknown target '{name_or_path}': choose one of {', '.join(known_targets())} "
                "or give the path of a target .toml file"
            )
    try:
        table = read_toml(path)
    except (OSError, TOMLDecodeError) as exc:
        raise TargetError(f"cannot read target file {path}: {exc}") from exc
    _check_keys(table, Target, str(path))
    onnx_table = table["onnx"]
    _check_keys(onnx_table, OnnxFlavour, f"{path} [onnx]")
    flavour = OnnxFlavour(
        **{**onnx_table, "allowed_ops": tuple(onnx_table["allowed_ops"]) if "allowed_ops" in onnx_table else None}
    )
    if flavour.exporter not in EXPORTERS:
        raise TargetError(f"{path}: onnx.exporter must be one of {', '.join(EXPORTERS)}, not '{flavour.exporter}'")
    power_table = table.get("power", {})
    _check_keys(power_table, PowerSpec, f"{path} [power]")
    unknown_meters = sorted(set(power_table.get("meters", ())) - set(METER_NAMES))
    if unknown_meters:
        raise TargetError(f"{path}: unknown meter(s) {', '.join(unknown_meters)}; known: {', '.join(METER_NAMES)}")
    power = PowerSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in power_table.items()})
    if table["name"] != path.stem:
        raise TargetError(f"{path}: name '{table['name']}' must match the file name '{path.stem}'")
    return Target(**{**table, "onnx": flavour, "power": power, "path": str(path)})
