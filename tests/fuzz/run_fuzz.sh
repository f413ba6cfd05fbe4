#!/usr/bin/env bash
# SPDX-License-Identifier: GPL-3.0-or-later
# Runs each libFuzzer target for a fixed budget (FUZZ_SECONDS each, default 120) from fresh seeds
# and prints one line per target: runs, corpus size, crashes. Exit 1 if any target found a crash.
set -uo pipefail
BUILD=${1:-build-fuzz}
SECONDS_EACH=${FUZZ_SECONDS:-120}
WORK="$BUILD/fuzz-work"
rm -rf "$WORK"
mkdir -p "$WORK/artifacts"
/usr/bin/python3 "$(dirname "$0")/make_seeds.py" --out "$WORK/seeds" || exit 2
status=0
for target in manifest_fuzz frame_reader_fuzz; do
  seeds="$WORK/seeds/${target%%_*}"
  [ "$target" = frame_reader_fuzz ] && seeds="$WORK/seeds/frames"
  corpus="$WORK/corpus-$target"
  mkdir -p "$corpus"
  log="$WORK/$target.log"
  # detect_leaks=0: OpenImageIO and OpenVDB keep process-lifetime caches that LSan reports.
  ASAN_OPTIONS=detect_leaks=0:allocator_may_return_null=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    "$BUILD/tests/fuzz/$target" -max_total_time="$SECONDS_EACH" -timeout=10 -rss_limit_mb=2048 -max_len=65536 \
    -artifact_prefix="$WORK/artifacts/$target-" -print_final_stats=1 "$corpus" "$seeds" >"$log" 2>&1
  rc=$?
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  crashes=$(ls "$WORK/artifacts" 2>/dev/null | grep -c "^$target-")
  echo "fuzz: $target: ${runs:-?} runs in ${SECONDS_EACH} s, corpus $(ls "$corpus" | wc -l), crashes $crashes (exit $rc)"
  if [ "$rc" -ne 0 ] || [ "$crashes" -ne 0 ]; then
    status=1
    grep -m1 -A12 'ERROR:\|==ERROR\|runtime error\|deadly signal\|terminate called' "$log" | head -20
    ls "$WORK/artifacts" | sed "s|^|fuzz: artifact $WORK/artifacts/|"
  fi
done
exit $status
