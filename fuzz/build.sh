#!/usr/bin/env bash
# Build the libFuzzer link harness (fuzz/fuzz_link.c) from the firmware's one
# CMake source list: CC=clang, -DTWIP_FUZZ=ON (ASan + UBSan). Installs clang
# with apt-get when it is missing. Prints the harness path.
#   fuzz/build.sh [BUILD_DIR]      (default: fuzz/build)
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BUILD="${1:-$ROOT/fuzz/build}"
if ! command -v clang >/dev/null 2>&1; then
  apt-get update -qq >&2
  apt-get install -y -qq clang >&2
fi
command -v cmake >/dev/null 2>&1 || python3 -m pip install -q cmake ninja >&2
GEN=()
command -v ninja >/dev/null 2>&1 && GEN=(-G Ninja)
CC=clang cmake -S "$ROOT/firmware" -B "$BUILD" "${GEN[@]}" -DTWIP_FUZZ=ON -DTWIP_LINK=ON -DTWIP_TESTS=OFF \
  -DCMAKE_BUILD_TYPE=RelWithDebInfo -DPython3_EXECUTABLE="$(command -v python3)" >&2
cmake --build "$BUILD" --target twip_fuzz_link >&2
echo "$BUILD/twip_fuzz_link"
