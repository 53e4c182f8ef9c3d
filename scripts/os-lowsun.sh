#!/usr/bin/env bash
# OS container captures under a low sun (issue 13: the cast shadows that long shadows across
# the face make for the slot detector): far / intermediate / close, sun elevation 0.3-10 deg,
# azimuths all round, each capture its own development seed (1-99: far FIRST.., intermediate
# and close the next N each; never a held-out seed), occupancy random (every 5th all full).
#
# scripts/os-lowsun.sh OUT [-n PER_VIEWPOINT (30)] [--first-seed S (10)] [-j JOBS]
#                        [--viewpoints close,intermediate,far] [--resume]
#   --viewpoints renders only those (their seeds stay the same); --resume adds the captures
#   missing from an existing OUT. Then: sta eval OUT -j 2
set -euo pipefail
. "$(dirname "$0")/lib/dataset-args.sh"
parse_out_arg 2,11p "$@"
shift
n=30
first=10
jobs=$(nproc)
only=far,intermediate,close
resume=0
while [ $# -gt 0 ]; do
  case "$1" in
    -n) n=$2; shift 2 ;;
    --first-seed) first=$2; shift 2 ;;
    -j|--jobs) jobs=$2; shift 2 ;;
    --viewpoints) only=$2; shift 2 ;;
    --resume) resume=1; shift ;;
    *) echo "os-lowsun: unknown option $1" >&2; exit 2 ;;
  esac
done
last=$((first + 3 * n - 1))
if [ "$last" -gt 99 ]; then echo "os-lowsun: seeds $first-$last leave the development range 1-99" >&2; exit 2; fi
if [ -e "$out" ] && [ "$resume" = 0 ]; then echo "os-lowsun: $out exists; not overwriting it" >&2; exit 2; fi
mkdir -p "$out"

cases() {  # one line per capture: VIEWPOINT SEED AZ EL OCCUPANCY
  local i=0 vp s
  for vp in far intermediate close; do
    for ((k = 0; k < n; ++k)); do
      s=$((first + i))
      i=$((i + 1))
      case ",$only," in *",$vp,"*) ;; *) continue ;; esac
      [ -f "$out/os_container_${vp}_lowsun_seed$s/capture.json" ] && continue
      # Golden-ratio sequences: azimuths all round, elevations spread over 0.3-10 deg.
      awk -v vp="$vp" -v s="$s" -v k="$k" 'BEGIN {
        az = -180 + 360 * ((k * 0.6180339887 + 0.1) % 1);
        el = 0.3 + 9.7 * ((s * 0.7548776662) % 1);
        printf "%s %d %.2f %.2f %s\n", vp, s, az, el, (k % 5 == 4) ? "all" : "random" }'
    done
  done
}
one() {  # VIEWPOINT SEED AZ EL OCCUPANCY
  "$sta" sim --icd "$root/config/icd" --config "$root/config/sim/sim.yaml" capture --target os_container \
    --viewpoint "$1" --seed "$2" --sun "$3,$4" --occupancy "$5" --threads 1 \
    --out "$out/os_container_$1_lowsun_seed$2" > /dev/null
}
export -f one
export sta root out
cases | xargs -P "$jobs" -L 1 bash -c 'one "$@"' _
