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
#
# scripts/tag-dataset.sh DEV_DIR HELDOUT_DIR [-j JOBS] [--suns N] [--held-out-seed N]
#     [--tilt-max-deg DEG] [--no-steep] [more sta-sim dataset options, e.g. --effects all]
# Each of DEV_DIR and HELDOUT_DIR gets four sta-dataset/1 folders: os_lid, workbench,
# os_lid_steep, workbench_steep. Expects a built tree (scripts/build.sh); STA_BINARY names
# another sta. A folder that exists already is refused (nothing overwritten).
set -euo pipefail
tilt=60
steep=1
own_option() {
  case "$1" in
    --tilt-max-deg) tilt=$2; consumed=2 ;;
    --no-steep) steep=0; consumed=1 ;;
  esac
}
. "$(dirname "$0")/lib/dataset-args.sh"
parse_dataset_args tag-dataset '2,17p' "$@"

run() {  # TARGET FIRST_SEED OUT [options]
  local target=$1 seed=$2 out=$3
  shift 3
  "$sta" sim --icd "$root/config/icd" --config "$root/config/sim/sim.yaml" dataset --target "$target" \
    --viewpoints far,close --suns "$suns" --seeds 1 --seed-per-case --seed "$seed" -j "$jobs" --clutter \
    "$@" ${extra[@]+"${extra[@]}"} --out "$out"
}
for set in "$dev:1" "$held:$held_seed"; do
  dir=${set%:*}
  seed=${set##*:}
  mkdir -p "$dir"
  for target in os_lid workbench; do
    run "$target" "$seed" "$dir/$target"
    if [ "$steep" = 1 ]; then run "$target" "$seed" "$dir/${target}_steep" --tilt-max-deg "$tilt"; fi
  done
done
