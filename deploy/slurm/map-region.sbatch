#!/bin/bash
# One crop of a planned region per array task: `dagmap map-crop` reads SLURM_ARRAY_TASK_ID.
# Submit through deploy/slurm/submit.sh, which sizes the array from the plan and queues the
# merge after it. Extra arguments go to map-crop (--model DIR, --config FILE, --force).
#SBATCH --job-name=dagmap-crop
#SBATCH --cpus-per-task=1
set -euo pipefail
region=$1
shift
# One thread per task: the cores go to the array, not to one crop.
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
exec "${DAGMAP:-dagmap}" map-crop "$region" "$@"
