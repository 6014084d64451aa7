#!/usr/bin/env bash
# The long fuzz campaign of the link (docs/security.md): builds the harness,
# seeds a working corpus with fuzz/corpus/ and fresh fuzz/make_corpus.py
# output, and runs libFuzzer until RUNS executions (default 10 million) or
# MAX_TIME seconds (default 0 = no limit). Any crash, sanitizer report or
# invariant break (abort in the harness) stops it with a non-zero status and a
# crash-* file in WORK.
#   fuzz/run_long.sh                       # 10 M executions, one process
#   RUNS=50000000 JOBS=2 fuzz/run_long.sh   # more, on two cores (-fork)
#   WORK=/tmp/fz MAX_TIME=3600 fuzz/run_long.sh
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
WORK="${WORK:-$(mktemp -d)}"
RUNS="${RUNS:-10000000}"
MAX_TIME="${MAX_TIME:-0}"
JOBS="${JOBS:-1}"
BIN="$("$ROOT/fuzz/build.sh" "${BUILD:-$ROOT/fuzz/build}")"
mkdir -p "$WORK/corpus" "$WORK/seed"
PYTHONPATH="$ROOT" python3 "$ROOT/fuzz/make_corpus.py" "$WORK/seed"
cp -n "$ROOT"/fuzz/corpus/* "$WORK/corpus/" 2>/dev/null || true
echo "work dir: $WORK" >&2
ARGS=(-max_len=1024 -print_final_stats=1 -artifact_prefix="$WORK/")
if [ "$MAX_TIME" != 0 ]; then ARGS+=(-max_total_time="$MAX_TIME"); fi
if [ "$JOBS" -gt 1 ]; then ARGS+=(-fork="$JOBS"); fi
"$BIN" "${ARGS[@]}" -runs="$RUNS" "$WORK/corpus" "$WORK/seed"
