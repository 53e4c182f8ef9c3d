#!/usr/bin/env bash
#SBATCH --job-name=sta-campaign
#SBATCH --cpus-per-task=1
# One task of an evaluation campaign as a Slurm job array: the task's shard of the dataset
# rendered (sta sim dataset --shard I/N) and evaluated (sta eval), I and N from the array.
#   sbatch --array=0-31 scripts/campaign-array.sh OUT SIM_DATASET_ARGS...
#   sbatch --dependency=afterok:JOBID --wrap "sta eval --merge OUT/eval-* --label NAME --out OUT/eval"
# STA: the sta binary (default: sta on PATH); STA_EVAL_ARGS: more sta eval options
# (default --no-timing: shards on unlike nodes, and the merged report byte-identical to an
# unsharded run's). docs/evaluation-campaigns.md.
set -euo pipefail
out=${1:?usage: campaign-array.sh OUT SIM_DATASET_ARGS...}
shift
i=${SLURM_ARRAY_TASK_ID:?run it as a Slurm array task (sbatch --array=0-N-1)}
n=${SLURM_ARRAY_TASK_COUNT:?run it as a Slurm array task (sbatch --array=0-N-1)}
sta=${STA:-sta}
"$sta" sim dataset "$@" --shard "$i/$n" --out "$out/shard-$i"
# Exit 1 from sta eval is a finding (a capture failed or was confidently wrong; the report says
# which), not a broken task: the shard's report is written and the merge must still run.
rc=0
# shellcheck disable=SC2086  # STA_EVAL_ARGS is a list of options
"$sta" eval "$out/shard-$i" ${STA_EVAL_ARGS:---no-timing} --out "$out/eval-$i" || rc=$?
[ "$rc" -le 1 ] || exit "$rc"
