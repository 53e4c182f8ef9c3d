#!/usr/bin/env bash
# The main job: install, build, then run sta-egsed on the simulated camera and arm and drive
# the Bit Carousel progressive-approach acceptance sequence from sta-console (see README).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
bash scripts/main-job.sh
