#!/bin/bash
# The merge of a region's crops, queued by deploy/slurm/submit.sh after the whole array
# succeeded (--dependency=afterok). Extra arguments go to merge (--lanelet2 FILE).
#SBATCH --job-name=dagmap-merge
#SBATCH --cpus-per-task=1
set -euo pipefail
region=$1
out=$2
shift 2
exec "${DAGMAP:-dagmap}" merge "$region" -o "$out" "$@"
