#!/usr/bin/env bash
# A steep-angle tag-board set (issue 14: "tags at steep angles"), beyond the ICD viewpoints:
# os_lid and workbench x far / close x N sun directions, --clutter as in scripts/tag-dataset.sh,
# the camera orbiting the board origin by a tilt drawn uniformly in [--tilt-min-deg,
# --tilt-max-deg] (default 45-70 deg) off the ICD viewpoint, random azimuth, roll +-30 deg.
# Reported by sta eval (the "tilted" columns, accuracy against viewing angle and tags visible),
# not judged against the ICD goals. Seeds: --seed S (default 1: the development range; each
# capture its own seed, S .. S + 2 N - 1 per board).
#
# scripts/tag-steep-dataset.sh OUT [-j JOBS] [--suns N] [--seed S] [--tilt-min-deg D] [--tilt-max-deg D]
#     [more sta-sim dataset options]
# OUT gets two sta-dataset/1 folders: os_lid_steep and workbench_steep. Expects a built tree
# (scripts/build.sh); STA_BINARY names another sta. An OUT that exists already is refused.
set -euo pipefail
. "$(dirname "$0")/lib/dataset-args.sh"
parse_out_arg 2,13p "$@"
shift
jobs=$(nproc) suns=10 seed=1 tmin=45 tmax=70 extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    -j|--jobs) jobs=$2; shift 2 ;;
    --suns) suns=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    --tilt-min-deg) tmin=$2; shift 2 ;;
    --tilt-max-deg) tmax=$2; shift 2 ;;
    *) extra+=("$1"); shift ;;
  esac
done
if [ -e "$out" ]; then echo "tag-steep-dataset: $out exists; not overwriting it" >&2; exit 2; fi
mkdir -p "$out"
for target in os_lid workbench; do
  "$sta" sim --icd "$root/config/icd" --config "$root/config/sim/sim.yaml" dataset --target "$target" \
    --viewpoints far,close --suns "$suns" --seeds 1 --seed-per-case --seed "$seed" -j "$jobs" --clutter \
    --tilt-min-deg "$tmin" --tilt-max-deg "$tmax" ${extra[@]+"${extra[@]}"} --out "$out/${target}_steep"
done
