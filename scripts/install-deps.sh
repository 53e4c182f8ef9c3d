#!/usr/bin/env bash
# Installs every Debian package the project needs. Idempotent: packages already
# present are left alone, and a second run changes nothing.
set -euo pipefail

PACKAGES=(
  build-essential cmake pkg-config git ninja-build
  libopencv-dev libopencv-contrib-dev libdeflate-dev zlib1g-dev
  libeigen3-dev libceres-dev
  libapriltag-dev
  cyclonedds-dev cyclonedds-tools
  libfastrtps-dev fastddsgen default-jre-headless  # the Fast DDS interop test (docs/consoles.md)
  libaravis-dev aravis-tools aravis-tools-cli
  libusb-1.0-0-dev libv4l-dev
  libyaml-cpp-dev nlohmann-json3-dev libcli11-dev libspdlog-dev libfmt-dev
  libgtest-dev libgmock-dev
  libcpp-httplib-dev  # the web console's HTTP server (server/console/web)
  chromium  # the web console's page test in a real browser (tests/server/console/web/page; skips without it)
  procps ccache
  lld  # links the test binaries in a fifth of GNU ld's time (CMakeLists.txt)
  clang-14 libclang-rt-14-dev  # the libFuzzer targets (scripts/fuzz.sh, tests/fuzz)
)
# Opt-in: a single-node Slurm for the campaign job-array test (docs/evaluation-campaigns.md).
# Not by default: measured here, about 45 s to install and about 60 s of test time, against a
# CI run of about 15 minutes; without it that test skips and the shard-merge test covers it.
if [ "${STA_WITH_SLURM:-0}" = 1 ]; then PACKAGES+=(slurmctld slurmd slurm-client munge); fi

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
echo "install-deps: done"
