"""What a profile's ``host`` says of the machine that measured (this one, or a board
over SSH): one collector for both, so that the same machine profiled locally and with
``--remote`` gives the same keys with the same meanings. Each fact is None where it
cannot be read (a missing fact never breaks a profile). Python 3.5's standard library,
no f-strings or annotations: a board's copy is this file."""

import os
import sys

from . import children

CPU = "/sys/devices/system/cpu"
# Thread settings of the numerical libraries, which change a timed query's speed.
THREAD_SETTINGS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OPENBLAS_CORETYPE")


def read_text(path):
    try:
        with open(path) as handle:
            return handle.read().strip()
    except (OSError, UnicodeDecodeError):
        return None


def command_output(command):
    """What ``command`` printed, where it ran and exited 0 within 10 s."""
    try:
        done = children.run(command, 10)
    except (children.CannotRun, children.PastLimit):
        return None
    return (done["stdout"] + done["stderr"]).strip() if done["returncode"] == 0 else None


def first_field(text, prefixes):
    """The value of the first ``name: value`` line of ``text`` whose name starts with one of ``prefixes``."""
    for line in (text or "").splitlines():
        if line.lower().startswith(prefixes):
            return line.split(":", 1)[1].strip()
    return None


def pretty_name(os_release):
    for line in (os_release or "").splitlines():
        if line.startswith("PRETTY_NAME="):
            return line.split("=", 1)[1].strip().strip('"')
    return None


def memory_bytes():
    total = first_field(read_text("/proc/meminfo"), ("memtotal",))
    try:
        return int(total.split()[0]) * 1024
    except (AttributeError, IndexError, ValueError):
        return None


def cpu_clocks():
    """Each CPU's clock now (kHz), by name (cpu0_khz, ...)."""
    clocks = {}
    for name in sorted(os.listdir(CPU)) if os.path.isdir(CPU) else []:
        value = read_text(os.path.join(CPU, name, "cpufreq", "scaling_cur_freq"))
        if name.startswith("cpu") and value:
            clocks[name + "_khz"] = value
    return clocks or None


def host_facts():
    info = os.uname()
    tegra = read_text("/etc/nv_tegra_release")
    return {
        "hostname": info[1],
        "machine_id": read_text("/etc/machine-id"),
        "machine": info[4],
        "kernel": info[2],
        "os": pretty_name(read_text("/etc/os-release")),
        "cpu": first_field(read_text("/proc/cpuinfo"), ("model name", "hardware", "cpu model")) or "unknown",
        "cpu_count": os.cpu_count(),
        "memory_bytes": memory_bytes(),
        "tegra_release": tegra.splitlines()[0].strip() if tegra else None,
        "cpu_governor": read_text(os.path.join(CPU, "cpu0", "cpufreq", "scaling_governor")),
        "cpu_clocks": cpu_clocks(),
        "nvpmodel": command_output(["nvpmodel", "-q"]),
        "python": sys.version.split()[0],
        "env": dict((k, os.environ[k]) for k in THREAD_SETTINGS if k in os.environ),
    }
