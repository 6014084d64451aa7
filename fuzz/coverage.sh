#!/usr/bin/env bash
# Line coverage of the link code by a corpus (default fuzz/corpus): builds the
# harness with clang source-based coverage, runs every input once and prints
# llvm-cov's report for link.c, twip.c and params.c.
#   fuzz/coverage.sh [CORPUS_DIR ...]
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BUILD="${BUILD:-$ROOT/fuzz/build-cov}"
CORPORA=("$@")
[ ${#CORPORA[@]} -eq 0 ] && CORPORA=("$ROOT/fuzz/corpus")
COV="-fprofile-instr-generate -fcoverage-mapping"
CC=clang cmake -S "$ROOT/firmware" -B "$BUILD" -DTWIP_FUZZ=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_C_FLAGS="$COV" -DCMAKE_EXE_LINKER_FLAGS="$COV" \
  -DPython3_EXECUTABLE="$(command -v python3)" >/dev/null
cmake --build "$BUILD" --target twip_fuzz_link >/dev/null
rm -f "$BUILD"/*.profraw
LLVM_PROFILE_FILE="$BUILD/cov-%p.profraw" "$BUILD/twip_fuzz_link" -runs=0 "${CORPORA[@]}" >/dev/null 2>&1
llvm-profdata merge -sparse "$BUILD"/cov-*.profraw -o "$BUILD/cov.profdata"
llvm-cov report "$BUILD/twip_fuzz_link" -instr-profile="$BUILD/cov.profdata" \
  "$ROOT/firmware/src/link.c" "$ROOT/firmware/src/twip.c" "$ROOT/firmware/src/params.c"
