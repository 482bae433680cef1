"""The C++ harness built on first use, into a cache keyed by its sources, the library
it links and the toolchain: cmake and a compiler found here; ONNX Runtime or LibTorch
found by its CMakeLists.txt, told only what this process adds (Python's own ONNX Runtime
library, or Debian's headers fetched where CMake finds none); each step a child with a
time limit, its failure one line naming what CMake did not find or what the build's
output names first."""

from __future__ import annotations

import glob
import hashlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Callable

from ...data import bundled
from ...errors import HarnessError, telling_line
from ...util import children
from ...util.files import cannot, file_sha256

BINARIES = {"cpp-onnxruntime": "harness_onnxruntime", "cpp-libtorch": "harness_libtorch"}
HEADER = "onnxruntime_cxx_api.h"
# What a failed build's output names first: a missing header, a CMake error (with its message line).
BUILD_FAILURE_MARKERS = ("fatal error:", "CMake Error", "error:", "No such file")
TOOL_LIMIT_S = 60
# The harness builds in about 30 s here (2 cores) and in minutes on a Jetson Nano; a
# configure, fetch or build still running after this long has hung.
BUILD_LIMIT_S = 1800
BUILD_LIMIT = "the most a step of the harness's build is given; it takes minutes on a Jetson Nano"


def cache_root() -> Path:
    """``$SG2VEC_EDGE_CACHE``, else ``$XDG_CACHE_HOME/sg2vec-edge`` (``~/.cache``)."""
    if os.environ.get("SG2VEC_EDGE_CACHE"):
        return Path(os.environ["SG2VEC_EDGE_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "sg2vec-edge"


def sources() -> Path:
    return Path(str(bundled("cpp")))


def source_files() -> list[Path]:
    """What the harness is built from (the fetch script is not)."""
    return sorted(p for p in sources().iterdir() if p.suffix in (".hpp", ".cpp") or p.name == "CMakeLists.txt")


def _first_line(command: list[str]) -> str:
    done = children.run(command, TOOL_LIMIT_S, "the most a --version is given", HarnessError)
    return (done.stdout or done.stderr).strip().splitlines()[0] if done.returncode == 0 else ""


def _tools() -> dict:
    """cmake and the C++ compiler, or one line saying which is missing."""
    compiler = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")
    missing = [name for name, found in (("cmake", shutil.which("cmake")), ("a C++17 compiler", compiler)) if not found]
    if missing:
        raise HarnessError(
            f"the C++ harness needs {' and '.join(missing)}, which this machine lacks: install them "
            "(Debian, Ubuntu, JetPack: apt-get install cmake g++)"
        )
    return {"cmake": _first_line(["cmake", "--version"]), "compiler": _first_line([compiler, "--version"])}


def fetched_headers(progress: Callable[[str], None]) -> Path:
    """Debian's libonnxruntime-dev headers, fetched into the cache once (the pip wheel
    ships none): the folder that holds them."""
    fetched = cache_root() / "onnxruntime-headers" / "include"
    if (fetched / HEADER).is_file():
        return fetched
    if not (shutil.which("apt-get") and shutil.which("dpkg-deb")):
        raise HarnessError(
            f"ONNX Runtime's C++ headers ({HEADER}) are not on this machine: set ONNXRUNTIME_ROOT to an "
            "unpacked ONNX Runtime release (github.com/microsoft/onnxruntime/releases) with include/"
        )
    progress(f"fetching ONNX Runtime's C++ headers (Debian's libonnxruntime-dev) into {fetched.parent}")
    done = children.run(
        ["bash", str(sources() / "fetch-onnxruntime-headers.sh"), str(fetched.parent)],
        BUILD_LIMIT_S,
        BUILD_LIMIT,
        HarnessError,
    )
    if done.returncode != 0 or not (fetched / HEADER).is_file():
        reason = telling_line(done.stderr)
        raise HarnessError(
            f"cannot fetch ONNX Runtime's C++ headers from Debian ({reason}): set ONNXRUNTIME_ROOT to an "
            "unpacked ONNX Runtime release with include/"
        )
    return fetched


def _onnxruntime_library() -> Path:
    """The library Python's ONNX Runtime loads, so that both harnesses time one build of it."""
    import onnxruntime

    pattern = os.path.join(os.path.dirname(onnxruntime.__file__), "capi", "libonnxruntime.so.*")
    found = sorted(p for p in glob.glob(pattern) if not os.path.islink(p))
    if not found:
        raise HarnessError(f"no ONNX Runtime library matches {pattern}: reinstall onnxruntime or set ONNXRUNTIME_ROOT")
    return Path(found[-1]).resolve()


def _hints(runtime: str) -> list[str]:
    """What this process tells CMake beyond what it finds itself (CMakeLists.txt): where
    ``$ONNXRUNTIME_ROOT`` or ``$LIBTORCH`` is unset, Python's own ONNX Runtime library
    and the headers fetched earlier, or Python's LibTorch."""
    if runtime == "cpp-onnxruntime":
        if os.environ.get("ONNXRUNTIME_ROOT"):
            return []
        fetched = cache_root() / "onnxruntime-headers" / "include"
        return [f"-DONNXRUNTIME_LIBRARY={_onnxruntime_library()}", f"-DONNXRUNTIME_FALLBACK_INCLUDE={fetched}"]
    if os.environ.get("LIBTORCH"):
        return []
    try:
        import torch.utils
    except ModuleNotFoundError:
        return []  # CMake names what is missing
    return [f"-DLIBTORCH={torch.utils.cmake_prefix_path}"]


def _cmake(command: list[str], runtime: str, log: Path) -> None:
    """A cmake step; its failure one line naming what its output names first, the whole
    output in ``log``."""
    done = children.run(command, BUILD_LIMIT_S, BUILD_LIMIT, HarnessError, merge=True)
    if done.returncode != 0:
        try:  # cmake's whole output, for the user to read; the line below says what it is about
            log.write_text(done.stdout)
            whole = f"cmake's output is in {log}"
        except OSError:
            whole = "cmake's output could not be saved"
        raise HarnessError(
            f"building the C++ harness for {runtime} failed ({whole}): "
            f"{telling_line(done.stdout, BUILD_FAILURE_MARKERS)}"
        )


def _missing(work: Path) -> list[str] | None:
    """What CMake did not find (key, what, variable, what it points at), if it said so."""
    try:
        return (work / "missing.txt").read_text().splitlines()[:4]
    except FileNotFoundError:
        return None


def _configure(runtime: str, work: Path, log: Path, progress: Callable[[str], None]) -> dict[str, str]:
    """CMake configured in ``work`` for ``runtime``: what it found, from its cache. Where
    it finds no ONNX Runtime headers, Debian's are fetched once and it looks again."""
    library = "onnxruntime" if runtime == "cpp-onnxruntime" else "libtorch"
    command = ["cmake", "-S", str(sources()), "-B", str(work), "-DCMAKE_BUILD_TYPE=Release", f"-DHARNESS={library}"]
    command += _hints(runtime)
    for attempt in (1, 2):
        (work / "missing.txt").unlink(missing_ok=True)
        try:
            _cmake(command, runtime, log)
            break
        except HarnessError:
            missing = _missing(work)
            if not missing:
                raise
            log.unlink(missing_ok=True)  # the line below says it all
            key, what, variable, points_at = missing
            if key != "headers" or attempt == 2 or os.environ.get("ONNXRUNTIME_ROOT"):
                raise HarnessError(f"{what} not found: set {variable} to {points_at}") from None
            fetched_headers(progress)
    cache = (work / "CMakeCache.txt").read_text()
    return dict(re.findall(r"^(ONNXRUNTIME_INCLUDE_DIR|ONNXRUNTIME_LIBRARY|Torch_DIR):\w+=(.*)$", cache, re.M))


def _linked(found: dict[str, str]) -> dict:
    """What the harness links, as a part of the cache key: a new library or its headers
    builds it again."""
    if "Torch_DIR" in found:
        return {
            "libtorch": found["Torch_DIR"],
            "version_file": (Path(found["Torch_DIR"]) / "TorchConfigVersion.cmake").read_text(),
        }
    library = Path(found["ONNXRUNTIME_LIBRARY"]).resolve()
    headers = Path(found["ONNXRUNTIME_INCLUDE_DIR"]) / "onnxruntime_c_api.h"
    return {"library": str(library), "library_bytes": library.stat().st_size, "headers": file_sha256(headers)}


def build(runtime: str, progress: Callable[[str], None]) -> Path:
    """The harness binary for ``runtime``, built once per sources, library and toolchain."""
    tools = _tools()
    try:
        cache_root().joinpath("harness").mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(dir=cache_root() / "harness", prefix=".build-"))
    except OSError as exc:
        raise cannot(
            "build the C++ harness in", cache_root() / "harness", exc, "set SG2VEC_EDGE_CACHE to a writable folder"
        ) from exc
    try:
        log = work.parent / f"{runtime}.build.log"
        linked = _linked(_configure(runtime, work, log, progress))
        key = hashlib.sha256(
            json.dumps(
                {
                    "runtime": runtime,
                    "tools": tools,
                    "linked": linked,
                    "sources": {p.name: p.read_text() for p in source_files()},
                },
                sort_keys=True,
            ).encode()
        ).hexdigest()[:16]
        folder = work.parent / f"{runtime}-{key}"
        binary = folder / BINARIES[runtime]
        if binary.is_file():
            return binary
        progress(f"building the C++ harness for {runtime} (once; cached in {folder})")
        _cmake(
            ["cmake", "--build", str(work), "-j", str(os.cpu_count() or 1)],
            runtime,
            folder.parent / f"{folder.name}.build.log",
        )
        try:
            os.rename(work, folder)
        except OSError as exc:
            if not binary.is_file():  # not another profile that built it meanwhile
                raise cannot("move the built harness into", folder, exc) from exc
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return binary
