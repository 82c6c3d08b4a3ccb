#!/usr/bin/env bash
# Map a planned region on Slurm: a job array of `dagmap map-crop` over the plan's crops, then
# `dagmap merge` once every task succeeded.
#
#   deploy/slurm/submit.sh REGION OUT.geojson [merge flags, e.g. --lanelet2 OUT.osm]
#
# Environment: DAGMAP (the binary, default `dagmap` on PATH), CROP_ARGS (extra map-crop flags,
# e.g. "--model /models/cpu-roi"), WAIT=1 to block until the merge ends (sbatch --wait), and
# anything sbatch itself reads (SBATCH_PARTITION, SBATCH_ACCOUNT, ...). Prints the two job ids.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
region=$1
out=$2
shift 2
plan="$region/plan.json"
[ -f "$plan" ] || { echo "error: $plan: no region plan (run dagmap plan first)" >&2; exit 1; }
# Each crop of the pretty-printed plan has one `"index": N` line; nothing else does.
n=$(grep -c '"index":' "$plan")
[ "$n" -gt 0 ] || { echo "error: $plan holds no crop" >&2; exit 1; }
mkdir -p "$region/logs"
export DAGMAP="${DAGMAP:-dagmap}"
# shellcheck disable=SC2086 # CROP_ARGS is a list of flags
array=$(sbatch --parsable --array="0-$((n - 1))" --output="$region/logs/slurm-%A_%a.log" \
  "$here/map-region.sbatch" "$region" ${CROP_ARGS:-})
wait_flag=()
[ "${WAIT:-0}" = 1 ] && wait_flag=(--wait)
merge=$(sbatch --parsable "${wait_flag[@]}" --dependency="afterok:${array%%;*}" \
  --output="$region/logs/slurm-merge-%j.log" "$here/merge.sbatch" "$region" "$out" "$@")
echo "array $array ($n crops), merge $merge"
