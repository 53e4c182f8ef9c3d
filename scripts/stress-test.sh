#!/usr/bin/env bash
# The whole test suite under load: three runs in a row of what scripts/test.sh runs (ctest -j2
# over build/), with two CPU-bound processes beside them on the same cores. A suite that waits
# on conditions instead of sleeping a fixed time passes every run; exits non-zero if any fails.
#
#   bash scripts/stress-test.sh [extra ctest arguments]
#   STA_STRESS_RUNS=3 STA_STRESS_BURNERS=2 STA_STRESS_RUN_LIMIT_S=2400 (defaults)
#
# Logs: build/stress/run-N.log. Prints per run: passed / failed / total, wall time and load
# average; then a summary line.
# The GigE tests (label aravis, sim-gige) serve on 127.0.0.1:3956, one per machine: CTest's
# RESOURCE_LOCK keeps this suite's apart, but another checkout's tests running at the same time
# take the port and fail them here ("UDP port 3956 on 127.0.0.1 is already taken").
set -uo pipefail
cd "$(dirname "$0")/.."

runs=${STA_STRESS_RUNS:-3}
burners=${STA_STRESS_BURNERS:-2}
run_limit_s=${STA_STRESS_RUN_LIMIT_S:-2400}  # per run; CI's whole suite takes about 2 min idle
jobs=${STA_TEST_JOBS:-2}

if [[ ! -f build/CTestTestfile.cmake ]]; then
  echo "stress-test: no build/ (run scripts/build.sh or scripts/test.sh first)" >&2
  exit 2
fi
logs=build/stress
mkdir -p "$logs"

# The burners die with this script (trap), and on their own after the longest it can take
# (timeout), so that even a SIGKILLed script leaves nothing spinning.
burner_pids=()
cleanup() {
  for p in "${burner_pids[@]}"; do kill "$p" 2>/dev/null; done
  for p in "${burner_pids[@]}"; do wait "$p" 2>/dev/null; done
}
trap cleanup EXIT
trap 'exit 130' INT TERM
for ((i = 0; i < burners; ++i)); do
  timeout $((runs * run_limit_s + 60)) sh -c 'while :; do :; done' &
  burner_pids+=($!)
done
echo "stress-test: $burners CPU-bound processes (pids ${burner_pids[*]}), $runs runs of ctest -j$jobs; load $(cut -d' ' -f1-3 /proc/loadavg)"

failed_runs=0
summary=()
for ((r = 1; r <= runs; ++r)); do
  log=$logs/run-$r.log
  t0=$(date +%s)
  (cd build && timeout -k 30 "$run_limit_s" ctest --output-on-failure -j "$jobs" "$@") >"$log" 2>&1
  rc=$?
  wall=$(($(date +%s) - t0))
  load=$(cut -d' ' -f1-3 /proc/loadavg)
  # "100% tests passed, 0 tests failed out of 304"
  line=$(grep -E '[0-9]+% tests passed, [0-9]+ tests? failed out of [0-9]+' "$log" | tail -1)
  total=$(sed -E 's/.* out of ([0-9]+).*/\1/' <<<"$line")
  nfail=$(sed -E 's/.*passed, ([0-9]+) tests? failed.*/\1/' <<<"$line")
  if [[ -z "$line" ]]; then total='?'; nfail='?'; fi
  npass=$([[ "$total" != '?' ]] && echo $((total - nfail)) || echo '?')
  verdict=PASS
  if [[ $rc -ne 0 ]]; then
    verdict=FAIL
    failed_runs=$((failed_runs + 1))
    [[ $rc -eq 124 || $rc -eq 137 ]] && verdict="FAIL (over ${run_limit_s} s)"
  fi
  echo "run $r: $verdict  passed $npass  failed $nfail  of $total  wall ${wall} s  load $load  ($log)"
  grep -A200 'The following tests FAILED' "$log" | grep -E '^\s+[0-9]+ - ' || true
  summary+=("$npass/$total ${wall}s")
done

if [[ $failed_runs -eq 0 ]]; then
  echo "stress-test: PASS, $runs/$runs runs green beside $burners CPU burners (${summary[*]})"
else
  echo "stress-test: FAIL, $failed_runs of $runs runs failed beside $burners CPU burners (${summary[*]})"
fi
[[ $failed_runs -eq 0 ]]
