#!/bin/bash
# After the array: status table of every case and @STATE@/campaign.json; exit 1 if any failed.
#SBATCH --job-name=@NAME@-collect
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --mem=1G
#SBATCH --time=00:10:00
@PARTITION_LINE@#SBATCH --output=@LOGS@/slurm-collect-%j.out
set -euo pipefail
cd @ROOT@
@PY@ -m drivers.campaign collect @TABLE@ --state @STATE@
