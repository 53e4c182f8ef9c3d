#!/usr/bin/env bash
# Configures and builds the project into build/ (Release with debug info, Ninja).
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=${STA_JOBS:-$(nproc)}
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo ${STA_CMAKE_ARGS:-} >/dev/null
cmake --build build -j "$jobs"
