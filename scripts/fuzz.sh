#!/usr/bin/env bash
# Builds the libFuzzer targets (tests/fuzz; clang-14, ASan + UBSan + LeakSanitizer) into
# build-fuzz/ and runs each over its committed corpus.
#   scripts/fuzz.sh                 every target for 20 s (STA_FUZZ_SECONDS)
#   scripts/fuzz.sh -runs=1000000   every target for 10^6 inputs (the benchmark)
#   scripts/fuzz.sh -max_total_time=300 sequence daemon_config   named targets only
# Arguments starting with '-' go to libFuzzer; the others name targets. Prints, per target,
# the inputs run, the time and exec/s; exits non-zero on any finding (its reproducer is left
# as build-fuzz/fuzz-artifacts-<target>-*). New inputs the fuzzer keeps go to
# build-fuzz/fuzz-corpus/<target>, never into the committed corpus.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=${STA_JOBS:-$(nproc)}
flags=()
targets=()
for a in "$@"; do
  if [[ $a == -* ]]; then flags+=("$a"); else targets+=("$a"); fi
done
[ ${#targets[@]} -gt 0 ] || targets=(capture_manifest daemon_config command_params sequence can_frames)
[ ${#flags[@]} -gt 0 ] || flags=("-max_total_time=${STA_FUZZ_SECONDS:-20}")

cmake -S . -B build-fuzz -G Ninja -DSTA_FUZZ=ON -DSTA_WERROR=OFF -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_C_COMPILER=clang-14 -DCMAKE_CXX_COMPILER=clang++-14 >/dev/null
cmake --build build-fuzz -j "$jobs" --target $(printf 'fuzz_%s ' "${targets[@]}")

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
status=0
summary=()
for t in "${targets[@]}"; do
  work=build-fuzz/fuzz-corpus/$t
  mkdir -p "$work"
  log=build-fuzz/fuzz-$t.log
  start=$(date +%s.%N)
  rc=0
  build-fuzz/tests/fuzz/fuzz_"$t" "${flags[@]}" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="build-fuzz/fuzz-artifacts-$t-" "$work" "tests/fuzz/corpus/$t" >"$log" 2>&1 || rc=$?
  end=$(date +%s.%N)
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  eps=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  line=$(printf '%-17s runs %9s  time %7.1f s  exec/s %6s  %s' "$t" "${runs:-?}" "$(awk -v a="$start" -v b="$end" 'BEGIN{print b-a}')" "${eps:-?}" \
    "$([ $rc -eq 0 ] && echo ok || echo "FINDING (rc $rc, see $log)")")
  echo "$line"
  summary+=("$line")
  [ $rc -eq 0 ] || { status=1; grep -E 'ERROR|SUMMARY|terminate|what\(\)|Test unit written' "$log" | head -20 || true; }
done
echo "--- fuzz summary (loadavg $(cut -d' ' -f1-3 /proc/loadavg))"
printf '%s\n' "${summary[@]}"
exit $status
