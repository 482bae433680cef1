"""The C++ harness built on first use, into a cache keyed by its sources and the
library it links: cmake and a compiler found, ONNX Runtime's headers and library or
LibTorch found (or Debian's ONNX Runtime headers fetched), each step a child with a
time limit, its failure one line naming what the build's output names first."""

from __future__ import annotations

import glob
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

from ...data import bundled
from ...errors import HarnessError, telling_line
from ...util import children
from ...util.files import cannot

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


def _onnxruntime_headers(progress: Callable[[str], None]) -> Path:
    """ONNX Runtime's C++ headers: ``$ONNXRUNTIME_ROOT``, the system's, or Debian's
    libonnxruntime-dev fetched into the cache (the pip wheel ships none)."""
    root = os.environ.get("ONNXRUNTIME_ROOT")
    if root:
        for folder in (Path(root) / "include", Path(root) / "include" / "onnxruntime"):
            if (folder / HEADER).is_file():
                return folder
        raise HarnessError(f"ONNXRUNTIME_ROOT={root} has no include/{HEADER}: point it at an ONNX Runtime release")
    fetched = cache_root() / "onnxruntime-headers" / "include"
    for folder in (Path("/usr/include/onnxruntime"), Path("/usr/local/include/onnxruntime"), fetched):
        if (folder / HEADER).is_file():
            return folder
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
    """The library Python's ONNX Runtime loads (so both harnesses time one build of
    it), or ``$ONNXRUNTIME_ROOT/lib``'s."""
    import onnxruntime

    root = os.environ.get("ONNXRUNTIME_ROOT")
    pattern = (
        os.path.join(root, "lib", "libonnxruntime.so*")
        if root and os.path.isdir(os.path.join(root, "lib"))
        else os.path.join(os.path.dirname(onnxruntime.__file__), "capi", "libonnxruntime.so.*")
    )
    found = sorted(p for p in glob.glob(pattern) if not os.path.islink(p))
    if not found:
        raise HarnessError(f"no ONNX Runtime library matches {pattern}: reinstall onnxruntime or set ONNXRUNTIME_ROOT")
    return Path(found[-1]).resolve()


def _configuration(runtime: str, progress: Callable[[str], None]) -> tuple[list[str], dict]:
    """CMake options for ``runtime`` and what they link (part of the cache key)."""
    if runtime == "cpp-onnxruntime":
        headers, library = _onnxruntime_headers(progress), _onnxruntime_library()
        options = [f"-DONNXRUNTIME_INCLUDE_DIR={headers}", f"-DONNXRUNTIME_LIBRARY={library}"]
        digest = hashlib.sha256((headers / "onnxruntime_c_api.h").read_bytes()).hexdigest()
        return options, {"library": str(library), "library_bytes": library.stat().st_size, "headers": digest}
    prefix = os.environ.get("LIBTORCH")
    if not prefix:
        try:
            import torch.utils

            prefix = torch.utils.cmake_prefix_path
        except ModuleNotFoundError:
            raise HarnessError(
                "cpp-libtorch needs LibTorch: install torch in this environment or set LIBTORCH to an unpacked "
                "libtorch folder (its share/cmake)"
            ) from None
    # torch.utils.cmake_prefix_path holds Torch/; an unpacked libtorch, share/cmake/Torch/.
    configs = [Path(prefix, *sub, "Torch", "TorchConfigVersion.cmake") for sub in ((), ("share", "cmake"))]
    config = next((c for c in configs if c.is_file()), None)
    if not config:
        raise HarnessError(f"no LibTorch CMake config (Torch/TorchConfigVersion.cmake) under {prefix}: set LIBTORCH")
    return [f"-DCMAKE_PREFIX_PATH={config.parent.parent}"], {"libtorch": prefix, "version_file": config.read_text()}


def build(runtime: str, progress: Callable[[str], None]) -> Path:
    """The harness binary for ``runtime``, built once per sources, library and toolchain."""
    tools = _tools()
    options, linked = _configuration(runtime, progress)
    source = sources()
    files = source_files()
    key = hashlib.sha256(
        json.dumps(
            {"runtime": runtime, "tools": tools, "linked": linked, "sources": {p.name: p.read_text() for p in files}},
            sort_keys=True,
        ).encode()
    ).hexdigest()[:16]
    folder = cache_root() / "harness" / f"{runtime}-{key}"
    binary = folder / BINARIES[runtime]
    if binary.is_file():
        return binary
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".build-"))
    except OSError as exc:
        raise cannot(
            "build the C++ harness in", folder.parent, exc, "set SG2VEC_EDGE_CACHE to a writable folder"
        ) from exc
    progress(f"building the C++ harness for {runtime} (once; cached in {folder})")
    library = "onnxruntime" if runtime == "cpp-onnxruntime" else "libtorch"
    log = folder.parent / f"{folder.name}.build.log"
    try:
        for command in (
            [
                "cmake",
                "-S",
                str(source),
                "-B",
                str(work),
                "-DCMAKE_BUILD_TYPE=Release",
                f"-DHARNESS={library}",
                *options,
            ],
            ["cmake", "--build", str(work), "-j", str(os.cpu_count() or 1)],
        ):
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
        try:
            os.rename(work, folder)
        except OSError as exc:
            if not binary.is_file():  # not another profile that built it meanwhile
                raise cannot("move the built harness into", folder, exc) from exc
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return binary
