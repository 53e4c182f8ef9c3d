#!/usr/bin/env bash
# Builds the libFuzzer targets (tests/fuzz; clang-14, ASan + UBSan + LeakSanitizer) into
# build-fuzz/ (or STA_FUZZ_BUILD) and runs each over its committed corpus, STA_JOBS targets at a time.
#   scripts/fuzz.sh                 every target for 20 s (STA_FUZZ_SECONDS)
#   scripts/fuzz.sh -runs=1000000   every target for 10^6 inputs (the benchmark)
#   scripts/fuzz.sh -max_total_time=300 sequence daemon_config   named targets only
#   STA_FUZZ_STEP=build / run       only build the targets / only run the built ones (scripts/test.sh
#                                   builds them beside the test suite, then runs them)
# Arguments starting with '-' go to libFuzzer; the others name targets. Prints, per target,
# the inputs run, the time, exec/s and the CPU time; exits non-zero on any finding (its reproducer is left
# as build-fuzz/fuzz-artifacts-<target>-*; add it to tests/fuzz/corpus/<target>/ with the fix).
# New inputs the fuzzer keeps go to build-fuzz/fuzz-corpus/<target>, never into the committed
# corpus.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=${STA_JOBS:-$(nproc)}
B=${STA_FUZZ_BUILD:-build-fuzz}  # the build folder
[[ $B == /* ]] || B=$PWD/$B  # absolute: TMPDIR below must name it from anywhere
flags=()
targets=()
for a in "$@"; do
  if [[ $a == -* ]]; then flags+=("$a"); else targets+=("$a"); fi
done
[ ${#targets[@]} -gt 0 ] || targets=(capture_manifest daemon_config command_params sequence can_frames)
[ ${#flags[@]} -gt 0 ] || flags=("-max_total_time=${STA_FUZZ_SECONDS:-20}")

step=${STA_FUZZ_STEP:-both}
case $step in build | run | both) ;; *) echo "fuzz.sh: STA_FUZZ_STEP must be build, run or both, not '$step'" >&2; exit 2 ;; esac

if [ "$step" != run ]; then
  build_start=$(date +%s)
  cmake -S . -B "$B" -G Ninja -DSTA_FUZZ=ON -DSTA_WERROR=OFF -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCMAKE_C_COMPILER=clang-14 -DCMAKE_CXX_COMPILER=clang++-14 >/dev/null
  cmake --build "$B" -j "$jobs" --target $(printf 'fuzz_%s ' "${targets[@]}")
  echo "fuzz build: $(($(date +%s) - build_start)) s"
fi
[ "$step" != build ] || exit 0

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}

run_one() {  # target: writes $B/fuzz-<target>.log and .summary
  local t=$1 work=$B/fuzz-corpus/$1 log=$B/fuzz-$1.log rc=0 start end runs eps cpu
  mkdir -p "$work"
  # The scratch files of the file targets: libFuzzer ends with _Exit, so atexit cannot remove them.
  rm -rf "$B/fuzz-tmp/$t" && mkdir -p "$B/fuzz-tmp/$t"
  start=$(date +%s.%N)
  TMPDIR=$B/fuzz-tmp/$t "$B"/tests/fuzz/fuzz_"$t" "${flags[@]}" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$B/fuzz-artifacts-$t-" "$work" "tests/fuzz/corpus/$t" >"$log" 2>&1 || rc=$?
  end=$(date +%s.%N)
  # The fuzzer's CPU time (user + system; the builtin, in this subshell: its only child so
  # far): on a shared machine exec/s follows the load, inputs per CPU second do not.
  times >"$B/fuzz-$t.times"
  cpu=$(awk 'NR == 2 { s = 0; for (i = 1; i <= 2; ++i) { split($i, a, /[ms]/); s += a[1] * 60 + a[2] } print s }' "$B/fuzz-$t.times")
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  eps=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  printf '%-17s runs %9s  time %7.1f s  exec/s %6s  cpu %7.1f s (%s/cpu-s)  %s\n' "$t" "${runs:-?}" \
    "$(awk -v a="$start" -v b="$end" 'BEGIN{print b-a}')" "${eps:-?}" "$cpu" \
    "$(awk -v r="${runs:-0}" -v c="$cpu" 'BEGIN{printf "%.0f", (c > 0 ? r / c : 0)}')" \
    "$([ $rc -eq 0 ] && echo ok || echo "FINDING (rc $rc, see $log)")" >"$B/fuzz-$t.summary"
  return $rc
}

run_start=$(date +%s)
pids=()
for t in "${targets[@]}"; do
  while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do wait -n || true; done
  run_one "$t" &
  pids+=($!)
done
status=0
for p in "${pids[@]}"; do wait "$p" || status=1; done
echo "--- fuzz runs: $(($(date +%s) - run_start)) s, $jobs at a time (loadavg $(cut -d' ' -f1-3 /proc/loadavg))"
for t in "${targets[@]}"; do
  cat "$B/fuzz-$t.summary"
  grep -q FINDING "$B/fuzz-$t.summary" &&
    { grep -E 'ERROR|SUMMARY|terminate|what\(\)|Test unit written' "$B/fuzz-$t.log" | head -20 || true; }
done
exit $status
