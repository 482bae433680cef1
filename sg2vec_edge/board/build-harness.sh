#!/bin/sh
# Builds sg2vec-edge's C++ harness on a board, for 'profile --remote ... --runtime cpp-*',
# from the harness sources the workstation copied, against the board's own library:
#   build-harness.sh onnxruntime|libtorch SOURCES BUILD PYTHON
# ONNX Runtime: $ONNXRUNTIME_ROOT (an unpacked release: include/, lib/), else /usr.
# LibTorch: $LIBTORCH (an unpacked libtorch), else the torch package of PYTHON.
# Prints the binary's path. Exit 3 and one line on stderr when something is missing;
# exit 4 and CMake's output when the build fails. BUILD is made whole or not at all,
# and holds what it was built with (its toolchain and library), so that a binary of
# another compiler or library is built again.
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
case $harness in
onnxruntime)
    root=${ONNXRUNTIME_ROOT:-/usr}
    include=""
    for folder in "$root/include" "$root/include/onnxruntime"; do
        if [ -f "$folder/onnxruntime_cxx_api.h" ]; then
            include=$folder
            break
        fi
    done
    [ -n "$include" ] || missing "ONNX Runtime's C++ headers (onnxruntime_cxx_api.h) under $root: unpack an ONNX Runtime release for the board and give --remote-env ONNXRUNTIME_ROOT=ITS_FOLDER"
    library=$(ls "$root"/lib/libonnxruntime.so* "$root"/lib/*/libonnxruntime.so* 2>/dev/null | head -n 1)
    [ -n "$library" ] || missing "ONNX Runtime's library (libonnxruntime.so) under $root/lib: give --remote-env ONNXRUNTIME_ROOT=AN_ONNX_RUNTIME_RELEASE"
    set -- "-DONNXRUNTIME_INCLUDE_DIR=$include" "-DONNXRUNTIME_LIBRARY=$library"
    linked="$library $(wc -c <"$library")"
    ;;
libtorch)
    prefix=${LIBTORCH:-$("$python" -c 'import torch.utils; print(torch.utils.cmake_prefix_path)' 2>/dev/null)}
    [ -n "$prefix" ] || missing "LibTorch: install NVIDIA's PyTorch wheel for the board's Python, or give --remote-env LIBTORCH=AN_UNPACKED_LIBTORCH"
    if [ -f "$prefix/share/cmake/Torch/TorchConfigVersion.cmake" ]; then prefix="$prefix/share/cmake"; fi
    [ -f "$prefix/Torch/TorchConfigVersion.cmake" ] || missing "LibTorch's CMake config (Torch/TorchConfigVersion.cmake) under $prefix: give --remote-env LIBTORCH=AN_UNPACKED_LIBTORCH"
    set -- "-DCMAKE_PREFIX_PATH=$prefix"
    linked="$prefix $(cat "$prefix/Torch/TorchConfigVersion.cmake" | wc -c)"
    ;;
*)
    echo "unknown harness $harness" >&2
    exit 2
    ;;
esac
stamp="$("$compiler" --version | head -n 1); $(cmake --version | head -n 1); $linked"
if [ -x "$binary" ] && [ "$(cat "$build/built-with" 2>/dev/null)" = "$stamp" ]; then
    echo "$binary"
    exit 0
fi
work="$build.partial.$$"
rm -rf "$work"
mkdir -p "$work"
if ! { cmake -S "$sources" -B "$work" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER="$compiler" \
    "-DHARNESS=$harness" "$@" && cmake --build "$work" -j "$(nproc 2>/dev/null || echo 1)"; } >"$work.log" 2>&1; then
    cat "$work.log" >&2
    rm -rf "$work" "$work.log"
    exit 4
fi
rm -f "$work.log"
printf '%s\n' "$stamp" >"$work/built-with"
rm -rf "$build"
mv "$work" "$build"
echo "$binary"
