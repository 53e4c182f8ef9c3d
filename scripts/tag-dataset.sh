#!/usr/bin/env bash
# The tag-board datasets of issue 14: os_lid and workbench x far / close x 30 sun directions
# (Fibonacci lattice over the whole hemisphere, sun behind the board included), each capture its
# own seed, each with --clutter (occluders over tags, shadows across them, stray tags of the
# other layout and of unknown ids; recorded per capture in the truth), in two sets:
#   nominal: the ICD viewpoints (arm/viewpoints.yaml) exactly
#   steep:   the same seeds with the camera tilted off the board normal by up to 60 deg
#            (--tilt-max-deg 60): each steep capture is its nominal twin (sun, clutter, arm
#            and prior errors drawn alike) seen from the tilted viewpoint
# Seeds: development 1-60 (the 1-99 range we tune on); held-out 1001-1060 (--held-out-seed N:
# N..N+59), NEVER tuned on: look at them only to report, separately.
# The nominal sets (the ICD viewpoints, which the goals judge) are rendered first, both
# development and held-out, then the steep ones (reported, not judged), which may take fewer
# suns (--steep-suns N, default --suns) where time is short.
#
# scripts/tag-dataset.sh DEV_DIR HELDOUT_DIR [-j JOBS] [--suns N] [--steep-suns N] [--held-out-seed N]
#     [--tilt-max-deg DEG] [--no-steep] [more sta-sim dataset options, e.g. --effects all]
# Each of DEV_DIR and HELDOUT_DIR gets four sta-dataset/1 folders: os_lid, workbench,
# os_lid_steep, workbench_steep. Expects a built tree (scripts/build.sh); STA_BINARY names
# another sta. A folder that exists already is refused (nothing overwritten).
set -euo pipefail
tilt=60
steep=1
steep_suns=
own_option() {
  case "$1" in
    --tilt-max-deg) tilt=$2; consumed=2 ;;
    --steep-suns) steep_suns=$2; consumed=2 ;;
    --no-steep) steep=0; consumed=1 ;;
  esac
}
. "$(dirname "$0")/lib/dataset-args.sh"
parse_dataset_args tag-dataset '2,21p' "$@"
steep_suns=${steep_suns:-$suns}

run() {  # TARGET FIRST_SEED SUNS OUT [options]
  local target=$1 seed=$2 n=$3 out=$4
  shift 4
  "$sta" sim --icd "$root/config/icd" --config "$root/config/sim/sim.yaml" dataset --target "$target" \
    --viewpoints far,close --suns "$n" --seeds 1 --seed-per-case --seed "$seed" -j "$jobs" --clutter \
    "$@" ${extra[@]+"${extra[@]}"} --out "$out"
}
mkdir -p "$dev" "$held"
for set in "$dev:1" "$held:$held_seed"; do
  for target in os_lid workbench; do run "$target" "${set##*:}" "$suns" "${set%:*}/$target"; done
done
if [ "$steep" = 1 ]; then
  for set in "$dev:1" "$held:$held_seed"; do
    for target in os_lid workbench; do
      run "$target" "${set##*:}" "$steep_suns" "${set%:*}/${target}_steep" --tilt-max-deg "$tilt"
    done
  done
fi
