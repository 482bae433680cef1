#!/bin/sh
# Builds sg2vec-edge's C++ harness on a board, for 'profile --remote ... --runtime cpp-*',
# from the harness sources the workstation copied, against the board's own library:
#   build-harness.sh onnxruntime|libtorch SOURCES BUILD PYTHON
# Its CMakeLists.txt finds the library: ONNX Runtime under $ONNXRUNTIME_ROOT (an unpacked
# release: include/, lib/), else the system's; LibTorch under $LIBTORCH (an unpacked
# libtorch), else the torch package of PYTHON, which this script names to it.
# Prints the binary's path. Exit 3 and one line on stderr when something is missing;
# exit 4 and CMake's output when the build fails. BUILD is made whole or not at all,
# and holds what it was built with (its toolchain and what CMake found), so that a
# binary of another compiler or library is built again.
set -u
harness=$1 sources=$2 build=$3 python=$4
binary="$build/harness_$harness"
missing() {
    echo "the board lacks $*" >&2
    exit 3
}
command -v cmake >/dev/null 2>&1 || missing "cmake 3.18 or later, which builds the C++ harness: pip3 install cmake"
version=$(cmake --version | sed -n 's/^cmake version \([0-9]*\)\.\([0-9]*\).*/\1 \2/p')
set -- $version
if [ "${1:-0}" -lt 3 ] || { [ "${1:-0}" -eq 3 ] && [ "${2:-0}" -lt 18 ]; }; then
    missing "cmake 3.18 or later (it has $(cmake --version | head -n 1)): pip3 install cmake"
fi
compiler=${CXX:-$(command -v c++ || command -v g++ || command -v clang++)}
[ -n "$compiler" ] || missing "a C++17 compiler: apt-get install g++"
set --
if [ "$harness" = libtorch ] && [ -z "${LIBTORCH:-}" ]; then
    prefix=$("$python" -c 'import torch.utils; print(torch.utils.cmake_prefix_path)' 2>/dev/null)
    [ -z "$prefix" ] || set -- "-DLIBTORCH=$prefix"
fi
work="$build.partial.$$"
rm -rf "$work"
mkdir -p "$work"
if ! cmake -S "$sources" -B "$work" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER="$compiler" \
    "-DHARNESS=$harness" "$@" >"$work.log" 2>&1; then
    if [ -f "$work/missing.txt" ]; then
        what=$(sed -n 2p "$work/missing.txt") variable=$(sed -n 3p "$work/missing.txt")
        points_at=$(sed -n 4p "$work/missing.txt")
        rm -rf "$work" "$work.log"
        missing "$what: give --remote-env $variable=FOLDER, $points_at"
    fi
    cat "$work.log" >&2
    rm -rf "$work" "$work.log"
    exit 4
fi
# What CMake found, each file with its size: a new library there builds the harness again.
found=$(sed -n 's/^\(ONNXRUNTIME_INCLUDE_DIR\|ONNXRUNTIME_LIBRARY\|Torch_DIR\):[A-Z]*=//p' "$work/CMakeCache.txt")
linked=$(for path in $found; do
    [ -d "$path" ] && path="$path/$(ls "$path" | grep -m 1 -e onnxruntime_c_api.h -e TorchConfigVersion.cmake)"
    echo "$path $(wc -c <"$path")"
done)
stamp="$("$compiler" --version | head -n 1); $(cmake --version | head -n 1); $linked"
if [ -x "$binary" ] && [ "$(cat "$build/built-with" 2>/dev/null)" = "$stamp" ]; then
    rm -rf "$work" "$work.log"
    echo "$binary"
    exit 0
fi
if ! cmake --build "$work" -j "$(nproc 2>/dev/null || echo 1)" >"$work.log" 2>&1; then
    cat "$work.log" >&2
    rm -rf "$work" "$work.log"
    exit 4
fi
rm -f "$work.log"
printf '%s\n' "$stamp" >"$work/built-with"
rm -rf "$build"
mv "$work" "$build"
echo "$binary"
