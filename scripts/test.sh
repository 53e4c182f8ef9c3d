#!/usr/bin/env bash
# Installs what is missing, builds, and runs the whole test suite with CTest, then each fuzz
# target for a bounded time (scripts/fuzz.sh: a clang-14 build of the parsers' libraries alone
# in build-fuzz/; STA_FUZZ_SECONDS per target, 10 by default, 0 skips it).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
(cd build && ctest --output-on-failure -j "${STA_TEST_JOBS:-2}" "$@")
if [ "${STA_FUZZ_SECONDS:-10}" != 0 ]; then
  STA_FUZZ_SECONDS=${STA_FUZZ_SECONDS:-10} bash scripts/fuzz.sh
fi
