#!/usr/bin/env bash
# Installs what is missing, builds, and runs the whole test suite with CTest, then each fuzz
# target for a bounded time (scripts/fuzz.sh: a clang-14 build of the parsers' libraries alone
# in build-fuzz/; STA_FUZZ_SECONDS per target, 10 by default, 0 skips it).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
fuzz_seconds=${STA_FUZZ_SECONDS:-10}
fuzz_build=
if [ "$fuzz_seconds" != 0 ]; then
  # The fuzz build runs beside the suite at low priority: many test cases wait on processes and
  # sockets and leave a core idle, which the compile then uses (the suite passes beside two
  # full-priority CPU burners: scripts/stress-test.sh). Its output is shown only if it fails.
  mkdir -p build
  STA_FUZZ_STEP=build nice -n 15 bash scripts/fuzz.sh >build/fuzz-build.log 2>&1 &
  fuzz_build=$!
fi
status=0
(cd build && ctest --output-on-failure -j "${STA_TEST_JOBS:-2}" "$@") || status=$?
if [ -n "$fuzz_build" ]; then
  if ! wait "$fuzz_build"; then
    cat build/fuzz-build.log
    echo "test.sh: the fuzz build failed (log above)" >&2
    exit 1
  fi
  tail -1 build/fuzz-build.log
  [ $status -ne 0 ] || STA_FUZZ_STEP=run STA_FUZZ_SECONDS=$fuzz_seconds bash scripts/fuzz.sh || status=$?
fi
exit $status
