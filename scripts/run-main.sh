#!/usr/bin/env bash
# The main job: install, build, then run the hardware-layer demonstration on the
# simulated camera and arm (see README).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
./build/server/sta icd
