"""Host metadata for a profile. Each collector is allowed to fail: a missing fact is
recorded as an error string, never raised (as pyperf's collectors)."""

from __future__ import annotations

import os
import platform
import socket
from pathlib import Path

from ..util.versions import library_versions


def _cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.lower().startswith(("model name", "hardware", "cpu model")):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def _tegra_release() -> str | None:
    path = Path("/etc/nv_tegra_release")
    return path.read_text().splitlines()[0].strip() if path.is_file() else None


def _governor() -> str | None:
    path = Path("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor")
    return path.read_text().strip() if path.is_file() else None


def _memory_bytes() -> int:
    import psutil

    return psutil.virtual_memory().total


def _safe(collect):
    try:
        return collect()
    except Exception as exc:  # noqa: BLE001 - metadata must never break a profile
        return f"unavailable: {type(exc).__name__}: {exc}"


def host_metadata() -> dict:
    return {
        "hostname": _safe(socket.gethostname),
        "machine": _safe(platform.machine),
        "cpu": _safe(_cpu_model),
        "cpu_count": _safe(os.cpu_count),
        "memory_bytes": _safe(_memory_bytes),
        "os": _safe(platform.platform),
        "tegra_release": _safe(_tegra_release),
        "cpu_governor": _safe(_governor),
        "versions": _safe(library_versions),
        "env": {
            k: os.environ[k]
            for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OPENBLAS_CORETYPE")
            if k in os.environ
        },
    }
