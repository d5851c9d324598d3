#!/usr/bin/env bash
# A sharded `tinydt eval` as a Slurm job array, then the merge as a job that waits for it.
#
#   sbatch --array=0-7 deploy/slurm/eval-array.sh POLICY.tdt OUT_DIR [EPISODES] [SEED]
#   sbatch --dependency=afterok:<array job id> deploy/slurm/eval-array.sh --merge OUT_DIR
#
# Every array task evaluates its share of the episodes (`--shard auto` reads
# SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_COUNT and SLURM_ARRAY_TASK_MIN) into
# OUT_DIR/part-<task>.json; the merge prints exactly what one unsharded `tinydt eval --json`
# prints and writes it to OUT_DIR/eval.json. TINYDT names the binary (default: tinydt on PATH).
#SBATCH --job-name=tinydt-eval
#SBATCH --cpus-per-task=2
#SBATCH --time=02:00:00
#SBATCH --output=tinydt-eval-%A_%a.log
set -euo pipefail
tinydt="${TINYDT:-tinydt}"

if [[ "${1:-}" == "--merge" ]]; then
    out="${2:?usage: eval-array.sh --merge OUT_DIR}"
    shopt -s nullglob
    parts=("$out"/part-*.json)
    if (( ${#parts[@]} == 0 )); then
        echo "eval-array.sh: no parts in $out" >&2
        exit 1
    fi
    "$tinydt" eval --merge "${parts[@]}" --json > "$out/eval.json.partial"
    mv "$out/eval.json.partial" "$out/eval.json"
    cat "$out/eval.json"
    exit 0
fi

policy="${1:?usage: eval-array.sh POLICY OUT_DIR [EPISODES] [SEED]}"
out="${2:?usage: eval-array.sh POLICY OUT_DIR [EPISODES] [SEED]}"
episodes="${3:-250}"
seed="${4:-0}"
: "${SLURM_ARRAY_TASK_ID:?run this with sbatch --array=0-N (SLURM_ARRAY_TASK_ID is not set)}"
mkdir -p "$out"
threads="${SLURM_CPUS_PER_TASK:-0}"
"$tinydt" eval --policy "$policy" --episodes "$episodes" --seed "$seed" --threads "$threads" \
    --shard auto --out "$out/part-$SLURM_ARRAY_TASK_ID.json"
