#!/usr/bin/env bash
# ONNX Runtime's C/C++ headers for building harness_onnxruntime against the pip
# wheel's libonnxruntime.so (the wheel ships no headers). Debian bookworm has no
# onnxruntime package; trixie's libonnxruntime-dev does, and an older header API
# works with a newer library (the C API is versioned through OrtGetApiBase).
# Fetched into DEST without touching the system's apt state.
#   export/cpp/fetch-onnxruntime-headers.sh DEST   -> DEST/include/onnxruntime_cxx_api.h ...
set -euo pipefail
dest=$(realpath -m "${1:?usage: fetch-onnxruntime-headers.sh DEST}")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/lists/partial" "$work/cache/archives/partial" "$dest"
echo "deb [signed-by=/usr/share/keyrings/debian-archive-keyring.gpg] http://deb.debian.org/debian trixie main" \
  > "$work/trixie.list"
apt_options=(-o "Dir::Etc::SourceList=$work/trixie.list" -o Dir::Etc::SourceParts=/dev/null
             -o "Dir::State::Lists=$work/lists" -o "Dir::Cache=$work/cache" -o Dir::State::Status=/dev/null
             -o APT::Sandbox::User=root)
apt-get "${apt_options[@]}" -qq update
(cd "$work" && apt-get "${apt_options[@]}" -qq download libonnxruntime-dev)
dpkg-deb -x "$work"/libonnxruntime-dev_*.deb "$work/unpacked"
headers=$(dirname "$(find "$work/unpacked" -name onnxruntime_cxx_api.h | head -n 1)")
mkdir -p "$dest/include"
cp "$headers"/*.h "$dest/include/"
echo "$dest/include"
