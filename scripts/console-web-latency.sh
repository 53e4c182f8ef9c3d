#!/usr/bin/env bash
# The web console's figures (docs/consoles.md, "The web console"), in one run against one
# `sta egsed` on the simulated hardware (config/server/sim.yaml at quarter scale):
#   - command-to-result latency of a `ping`: through the web console (POST /api/commands?wait,
#     the HTTP round trip as curl times it, and the console's own sent -> result) and through the
#     CLI console (`sta console send ping`: its elapsed_s, send -> result, without its start-up);
#   - the delay of a Status from the server's stamp to a reader of the event stream (curl -N),
#     for the periodic heartbeats and for the changes that set_exposure commands cause.
# Needs curl and jq. DDS uses a fixed domain: run it in a private network namespace:
#   unshare -n sh -c 'ip link set lo up && bash scripts/console-web-latency.sh [N] [BUILD_DIR]'
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-20}
build=${2:-build}
sta="$build/server/sta"
domain=199
for tool in curl jq; do command -v $tool >/dev/null || { echo "$0: needs $tool" >&2; exit 1; }; done
[ -x "$sta" ] || { echo "$0: $sta not built" >&2; exit 1; }
dir=$(mktemp -d /tmp/console-web-latency.XXXXXX)
src=$(pwd)/config
sed -e "s#icd_dir: ../icd#icd_dir: $src/icd#" -e "s#config: ../dds/loopback.xml#config: $src/dds/loopback.xml#" \
    -e "s#model: ../icd/#model: $src/icd/#" -e "s#archive_dir: .*#archive_dir: $dir/archive#" \
    -e "s#domain: 0#domain: $domain#" -e "s#sim_scale: 1.0#sim_scale: 0.25#" -e "s#server_id: egsed-sim#server_id: egsed-latency#" \
    config/server/sim.yaml > "$dir/egsed.yaml"
"$sta" egsed --config "$dir/egsed.yaml" > "$dir/egsed.out" 2> "$dir/egsed.err" &
egsed=$!
"$sta" console-web --listen 127.0.0.1:0 --domain $domain --wait-server 60 > "$dir/web.out" 2> "$dir/web.err" &
web=$!
trap 'kill $web $egsed 2>/dev/null; wait 2>/dev/null; rm -rf "$dir"' EXIT
for _ in $(seq 600); do grep -q "listening on" "$dir/web.out" 2>/dev/null && break; sleep 0.1; done
url=$(sed -n 's#.*listening on \(http://[0-9.:]*/\).*#\1#p' "$dir/web.out")
[ -n "$url" ] || { echo "$0: the web console did not start: $(cat "$dir/web.err")" >&2; exit 1; }
for _ in $(seq 600); do curl -s "${url}api/state" | jq -e '.servers["egsed-latency"]' >/dev/null && break; sleep 0.1; done
post() { curl -s -w '\n%{time_total}\n' -X POST -H 'Content-Type: application/json' -d "$1" "${url}api/commands?wait=60"; }
post '{"kind": "ping"}' > /dev/null  # the first starts the console's command lane (discovery)

median() { sort -g | awk '{a[NR]=$1} END {if (NR) print a[int((NR+1)/2)]; else print "none"}'; }

# The event stream, each line stamped on arrival ($EPOCHREALTIME: no fork per line).
curl -sN "${url}api/stream" | while IFS= read -r line; do
  case "$line" in "data: {\"active_command"*) printf '%s %s\n' "${EPOCHREALTIME/./}" "${line#data: }" ;; esac
done > "$dir/status.lines" &
reader=$!
http_ms=() console_ms=() cli_ms=()
for _ in $(seq "$n"); do
  out=$(post '{"kind": "ping"}')
  echo "$out" | head -1 | jq -e '.state == "succeeded"' >/dev/null || { echo "$0: ping through the web console: $out" >&2; exit 1; }
  http_ms+=("$(echo "$out" | tail -1 | awk '{print $1 * 1000}')")
  console_ms+=("$(echo "$out" | head -1 | jq '(.result_received_ns - .sent_ns) / 1e6')")
  cli_ms+=("$("$sta" console --json --domain $domain send ping 2>/dev/null | tail -1 | jq '.elapsed_s * 1000')")
  post '{"kind": "set_exposure", "params": {"exposure_us": 2000}}' > /dev/null  # a Status change (busy, idle)
done
sleep 2  # the last Status changes reach the stream reader
kill $reader 2>/dev/null || true
echo "load: $(cat /proc/loadavg)"
echo "ping, $n each, median [ms]:"
echo "  web console, HTTP round trip (curl):      $(printf '%s\n' "${http_ms[@]}" | median)"
echo "  web console, sent -> result (its Client): $(printf '%s\n' "${console_ms[@]}" | median)"
echo "  CLI console, sent -> result (elapsed_s):  $(printf '%s\n' "${cli_ms[@]}" | median)"
# Status delay: arrival at the stream reader minus the server's stamp (one host, one clock).
delays() { awk '{ match($0, /"stamp_ns":[0-9]+/); s = substr($0, RSTART + 11, RLENGTH - 11); printf "%.3f\n", ($1 * 1000 - s) / 1e6 }'; }
echo "Status, server stamp -> event stream reader, median [ms] (count):"
echo "  changes:    $(grep '"periodic":false' "$dir/status.lines" | delays | median) ($(grep -c '"periodic":false' "$dir/status.lines"))"
echo "  heartbeats: $(grep '"periodic":true' "$dir/status.lines" | delays | median) ($(grep -c '"periodic":true' "$dir/status.lines"))"
