#!/usr/bin/env bash
# The main job: sta-egsed on the simulated camera and arm (the camera renders what the arm
# sees), the Bit Carousel progressive-approach sequence run from sta-console, the result table
# (far / intermediate / close errors against the simulator's truth, graded by sta-console from
# the true pose the server passes through; the server computes no error), then a clean shutdown.
# Expects a built tree (scripts/build.sh). Output under out/main-job/.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
sta=${STA_BINARY:-$root/build/server/sta}
out=$root/out/main-job
domain=${STA_MAIN_DOMAIN:-42}
rm -rf "$out"
mkdir -p "$out"

# The shipped simulation configuration, with this run's archive and DDS domain.
sed -e "s|archive_dir: .*|archive_dir: $out/archive|" -e "s|domain: 0|domain: $domain|" \
    -e "s|icd_dir: ../icd|icd_dir: $root/config/icd|" -e "s|config: ../dds/|config: $root/config/dds/|" \
    -e "s|model: ../icd/|model: $root/config/icd/|" config/server/sim.yaml > "$out/egsed.yaml"
# STA_MAIN_EXACT=1: no arm telemetry noise, so that two runs are bit-identical (docs/daemon.md).
if [ "${STA_MAIN_EXACT:-0}" = 1 ]; then
  sed -i "s|arm_telemetry_noise: .*|arm_telemetry_noise: {position_m: 0, rotation_deg: 0}|" "$out/egsed.yaml"
fi

"$sta" egsed --config "$out/egsed.yaml" 2> "$out/egsed.log" &
server=$!
stop_server() {
  if kill -0 "$server" 2>/dev/null; then
    kill -TERM "$server"
    for _ in $(seq 1 100); do kill -0 "$server" 2>/dev/null || break; sleep 0.1; done
    kill -0 "$server" 2>/dev/null && kill -KILL "$server"
  fi
  wait "$server" 2>/dev/null || true
}
trap stop_server EXIT

echo "main-job: sta-egsed (pid $server) on DDS domain $domain, simulated camera and arm"
rc=0
"$sta" console --domain "$domain" --wait-server 60 run sequences/bit_carousel_approach.yaml \
  --report "$out/report" --junit "$out/report/junit.xml" || rc=$?
stop_server
trap - EXIT
echo
echo "main-job: report  $out/report/index.html"
echo "main-job: junit   $out/report/junit.xml"
echo "main-job: archive $out/archive ($(grep -c . "$out/archive/index.jsonl" 2>/dev/null || echo 0) captures, index.jsonl)"
echo "main-job: server log $out/egsed.log"
exit $rc
