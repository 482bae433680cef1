"""RAPL energy counters through Linux powercap sysfs (Intel, and AMD on newer kernels)."""

from __future__ import annotations

from pathlib import Path

from ..errors import MeterDataError, first_line
from .base import Meter, Poller
from .energy import Samples

DEFAULT_ROOT = Path("/sys/class/powercap")


class RaplMeter(Meter):
    """Sums the top-level ``package-*`` zones (and, if asked, their ``dram`` sub-zones);
    ``psys`` is reported on its own; ``core``/``uncore`` lie inside a package and are
    never added. Counters are polled every ``interval_s`` (far below any wrap period:
    Intel ranges last tens of minutes, AMD's minutes) and unwrapped later with
    ``max_energy_range_uj``."""

    name = "rapl"
    covers = ("cpu",)

    def __init__(self, root: str | Path = DEFAULT_ROOT, include_dram: bool = False, interval_s: float = 0.1):
        self.root = Path(root)
        self.include_dram = include_dram
        self.interval_s = interval_s
        self._poller: Poller | None = None

    def zones(self) -> dict[str, Path]:
        """zone label (``package-0``, ``package-0/dram``, ``psys``) -> its folder."""
        found = {}
        for top in sorted(self.root.glob("intel-rapl:*")):
            if top.name.count(":") != 1 or not (top / "name").is_file():
                continue
            label = (top / "name").read_text().strip()
            found[label] = top
            # Sub-zones sit inside their package and, as links, beside it (/sys/class/powercap).
            for sub in sorted(set(top.glob(f"{top.name}:*")) | set(self.root.glob(f"{top.name}:*"))):
                if (sub / "name").is_file() and (sub / "name").read_text().strip() == "dram":
                    found[f"{label}/dram"] = sub
        return found

    def _counted(self, zones: dict) -> list[str]:
        packages = [z for z in zones if z.startswith("package-") and "/" not in z]
        drams = [z for z in zones if z.endswith("/dram")] if self.include_dram else []
        return packages + drams

    def unavailable(self) -> str | None:
        if not self.root.is_dir():
            return (
                f"no powercap tree at {self.root}: RAPL needs Linux powercap with intel_rapl on bare metal "
                "(virtual machines expose none); use --meter csv:PATH with an external meter"
            )
        zones = self.zones()
        if not self._counted(zones):
            return f"no RAPL package zone under {self.root}: use --meter csv:PATH with an external meter"
        for label, folder in zones.items():
            try:
                int((folder / "energy_uj").read_text())
            except PermissionError:
                return (
                    f"{folder / 'energy_uj'} is readable by root only (kernels since the CVE-2020-8694 fix): "
                    "run as root, or grant read access with 'sudo chmod o+r "
                    f"{self.root}/intel-rapl:*/energy_uj'"
                )
            except (OSError, ValueError) as exc:
                return f"cannot read {folder / 'energy_uj'}: {exc}"
        return None

    def start(self) -> None:
        zones = self.zones()
        try:
            self._ranges = {z: float((p / "max_energy_range_uj").read_text()) for z, p in zones.items()}
        except (OSError, ValueError) as exc:
            raise MeterDataError(
                f"cannot read a RAPL max_energy_range_uj under {self.root}: {first_line(exc)}"
            ) from exc
        self._poller = Poller(
            lambda: {z: int((p / "energy_uj").read_text()) for z, p in zones.items()}, self.interval_s, self.name
        )
        self._poller.start()

    def stop(self) -> Samples:
        times, channels = self._poller.stop()
        return Samples("counter", times, channels, counter_scale_j=1e-6, counter_range=self._ranges)

    def channels(self, samples: Samples) -> list[str]:
        return self._counted(samples.channels)

    def describe(self, samples: Samples) -> dict:
        return {
            "kind": self.name,
            "rails": self.channels(samples),
            "root": str(self.root),
            "reported_separately": [z for z in samples.channels if z == "psys"],
        }
