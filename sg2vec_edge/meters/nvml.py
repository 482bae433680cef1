"""Discrete NVIDIA GPUs through NVML (the ``nvidia-ml-py`` package, if installed)."""

from __future__ import annotations

from .base import Meter, Poller
from .energy import Samples


def _import_nvml():
    import pynvml  # provided by nvidia-ml-py

    return pynvml


class NvmlMeter(Meter):
    """The GPU's total-energy counter (Volta and newer, mJ) where it has one, else
    its power reading (mW) polled every ``interval_s``. Only the GPU: add the CPU
    side with another meter if the host's power matters. Not on Tegra iGPUs."""

    name = "nvml"
    covers = ("gpu",)

    def __init__(self, index: int = 0, interval_s: float = 0.05, nvml=None):
        self.index, self.interval_s = index, interval_s
        self._nvml = nvml

    def _lib(self):
        if self._nvml is None:
            self._nvml = _import_nvml()
        return self._nvml

    def unavailable(self) -> str | None:
        try:
            nvml = self._lib()
        except ImportError:
            return "NVML bindings are not installed: pip install nvidia-ml-py (discrete NVIDIA GPUs only)"
        try:
            nvml.nvmlInit()
        except Exception as exc:  # noqa: BLE001 - NVMLError and friends: a reason, not a crash
            return f"NVML cannot open GPU {self.index} ({exc}): no NVIDIA driver or GPU here"
        try:  # every nvmlInit has its nvmlShutdown: NVML counts them
            nvml.nvmlDeviceGetHandleByIndex(self.index)
        except Exception as exc:  # noqa: BLE001 - as above
            return f"NVML cannot open GPU {self.index} ({exc}): no NVIDIA driver or GPU here"
        finally:
            nvml.nvmlShutdown()
        return None

    def start(self) -> None:
        nvml = self._lib()
        nvml.nvmlInit()
        try:
            handle = nvml.nvmlDeviceGetHandleByIndex(self.index)
            try:
                nvml.nvmlDeviceGetTotalEnergyConsumption(handle)
                self.mode = "energy counter"
                read = lambda: {"gpu": nvml.nvmlDeviceGetTotalEnergyConsumption(handle)}  # noqa: E731 - mJ
            except Exception:  # noqa: BLE001 - not supported before Volta
                self.mode = "power"
                read = lambda: {"gpu": nvml.nvmlDeviceGetPowerUsage(handle) / 1000.0}  # noqa: E731 - mW -> W
            self._poller = Poller(read, self.interval_s, self.name)
            self._poller.start()
        except BaseException:
            nvml.nvmlShutdown()
            raise

    def stop(self) -> Samples:
        try:
            times, channels = self._poller.stop()
        finally:
            self._lib().nvmlShutdown()
        if self.mode == "power":
            return Samples("power", times, channels)
        return Samples("counter", times, channels, counter_scale_j=1e-3, counter_range={"gpu": float(2**64)})

    def describe(self, samples: Samples) -> dict:
        return {"kind": self.name, "rails": ["gpu"], "gpu_index": self.index, "mode": self.mode}
