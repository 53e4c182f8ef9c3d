# Sourced by the dataset scripts. parse_dataset_args: os-dataset.sh and tag-dataset.sh, their shared command line
#   DEV_DIR HELDOUT_DIR [-j JOBS] [--suns N] [--held-out-seed N] [own options] [sta-sim dataset options]
# parse_dataset_args NAME USAGE_LINES "$@" sets root, sta, dev, held, jobs, suns, held_seed and
# extra (what is left for sta-sim dataset). A script's own options: define own_option, which
# looks at "$@" and sets `consumed` to how many words it took (0: not its own).
# Either folder that exists already is refused: nothing is overwritten.
parse_dataset_args() {
  local name=$1 usage_lines=$2
  shift 2
  root=$(cd "$(dirname "$0")/.." && pwd)
  sta=${STA_BINARY:-$root/build/server/sta}
  if [ $# -lt 2 ] || [ "${1:0:1}" = - ] || [ "${2:0:1}" = - ]; then
    sed -n "$usage_lines" "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
  fi
  dev=$1
  held=$2
  shift 2
  jobs=$(nproc)
  suns=30
  held_seed=1001
  extra=()
  while [ $# -gt 0 ]; do
    consumed=0
    if declare -F own_option > /dev/null; then own_option "$@"; fi
    if [ "$consumed" -gt 0 ]; then shift "$consumed"; continue; fi
    case "$1" in
      -j|--jobs) jobs=$2; shift 2 ;;
      --suns) suns=$2; shift 2 ;;
      --held-out-seed) held_seed=$2; shift 2 ;;
      *) extra+=("$1"); shift ;;
    esac
  done
  local d
  for d in "$dev" "$held"; do
    if [ -e "$d" ]; then echo "$name: $d exists; not overwriting it" >&2; exit 2; fi
  done
}

# parse_out_arg USAGE_LINES "$@", for the scripts that render one OUT folder
# (os-lowsun.sh, tag-steep-dataset.sh): sets root, sta and out (the first word), or prints the
# usage (lines USAGE_LINES of the calling script) and exits 2. The caller then shifts 1.
parse_out_arg() {
  local usage_lines=$1
  shift
  root=$(cd "$(dirname "$0")/.." && pwd)
  sta=${STA_BINARY:-$root/build/server/sta}
  if [ $# -lt 1 ] || [ "${1:0:1}" = - ]; then
    sed -n "$usage_lines" "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
  fi
  out=$1
}
