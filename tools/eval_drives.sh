#!/usr/bin/env bash
# Map every area's cloud of a `dagmap synth --clouds` dataset along its trajectory, score it on
# its ground truth with the sensor logs' observed-road rule, and pool the scores by length:
#   bash tools/eval_drives.sh MODEL DATASET OUT [--config MAP.json]
# A development set for sensor-log settings (issue 24): the road surface runs here as on a log.
set -euo pipefail
model=$1 data=$2 out=$3
shift 3
bin=${DAGMAP:-target/release/dagmap}
mkdir -p "$out"
for laz in "$data"/clouds/area*.laz; do
  a=$(basename "$laz" .laz)
  "$bin" map --model "$model" "$laz" -o "$out/$a.geojson" --along "$data/clouds/${a}_trajectory.csv" \
    --gt "$data/clouds/${a}_gt.geojson" --json "$out/$a.json" --observed sparse "$@" > "$out/$a.log" 2>&1
done
python3 "$(dirname "$0")/pool_scores.py" "$out"/area*.json
