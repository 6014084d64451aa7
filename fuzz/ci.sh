#!/usr/bin/env bash
# Bounded fuzz campaign for CI (.ci/run): build the harness (clang installed
# with apt-get if missing), replay the committed corpus, then fuzz for
# FUZZ_TIME seconds (default 120). Exits non-zero on any crash, sanitizer
# report or invariant break (the failing input is left in WORK as crash-*).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
WORK="${WORK:-$(mktemp -d)}"
FUZZ_TIME="${FUZZ_TIME:-120}"
BIN="$("$ROOT/fuzz/build.sh" "${BUILD:-$WORK/build}")"
mkdir -p "$WORK/corpus"
cp "$ROOT"/fuzz/corpus/* "$WORK/corpus/"
# every committed input once (the regressions), then a time-limited campaign
"$BIN" -runs=0 -artifact_prefix="$WORK/" "$WORK/corpus"
rc=0
"$BIN" -max_len=1024 -max_total_time="$FUZZ_TIME" -print_final_stats=1 -artifact_prefix="$WORK/" \
  "$WORK/corpus" > "$WORK/fuzz.log" 2>&1 || rc=$?
grep -E "^#[0-9]+ +(INITED|DONE)|^stat::" "$WORK/fuzz.log" || true
if [ "$rc" -ne 0 ]; then
  tail -n 80 "$WORK/fuzz.log"
  echo "fuzz: FAILED (status $rc); inputs: $(ls "$WORK"/crash-* "$WORK"/oom-* "$WORK"/timeout-* 2>/dev/null)"
  exit "$rc"
fi
echo "fuzz: no crash, sanitizer report or invariant break in ${FUZZ_TIME} s"
