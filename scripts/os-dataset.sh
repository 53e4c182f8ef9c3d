#!/usr/bin/env bash
# The OS container datasets of issue 13: far / intermediate / close x 30 sun directions, each
# capture its own seed (served slot, occupancy, prior error), every 5th capture with all slots
# but the served one full (sta-sim dataset), prior errors uniform up to the ICD / sim-config
# bounds.
#   development: seeds 1-90 (the 1-99 range we tune on)
#   held-out:    seeds 1001-1090 (--held-out-seed N: N..N+89). NEVER tuned on: look at them
#                only to report, separately. Session 6 reports 2001-2090: a few captures of
#                1001-1008 were looked at while the slot detector was developed.
#
# scripts/os-dataset.sh DEV_DIR HELDOUT_DIR [-j JOBS] [--suns N] [more sta-sim dataset options]
#   e.g. --prior-error-exact, --prior-bound-translation-m 0.2 --prior-bound-rotation-deg 20,
#   --effects all, --supersample 4. Expects a built tree (scripts/build.sh); STA_BINARY names
#   another sta. Either folder that exists already is refused by sta-sim (nothing overwritten).
set -euo pipefail
. "$(dirname "$0")/lib/dataset-args.sh"
parse_dataset_args os-dataset '2,13p' "$@"

run() {  # FIRST_SEED OUT
  "$sta" sim --icd "$root/config/icd" --config "$root/config/sim/sim.yaml" dataset --target os_container \
    --viewpoints far,intermediate,close --suns "$suns" --seeds 1 --seed-per-case --seed "$1" -j "$jobs" \
    "${extra[@]}" --out "$2"
}
run 1 "$dev"
run "$held_seed" "$held"
