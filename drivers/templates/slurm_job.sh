#!/bin/bash
# SLURM array job of campaign @TABLE_SOURCE@ (written by drivers.campaign --slurm from
# drivers/templates/slurm_job.sh: its tokens, a name between two at-signs, are filled in; nothing else changes).
# Task k (1..@N@) runs the k-th case line of the table: its fill first if missing (under a
# file lock: one task per fill group fills, the others wait), then its discharge -- skipped
# when finished, resumed from the checkpoint when an earlier attempt was killed.
#SBATCH --job-name=@NAME@
#SBATCH --array=1-@N@
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=@THREADS@
#SBATCH --mem=@MEM@
#SBATCH --time=@TIME_LIMIT@
@PARTITION_LINE@#SBATCH --output=@LOGS@/slurm-%A_%a.out
set -euo pipefail
ROOT=@ROOT@
PY=@PY@
SCENE=$ROOT/yade_scripts/tube_discharge.py
TABLE=@TABLE@
LINES=@LINES@
NAMES=@NAMES@
OUTS=@OUTS@
THREADS=@THREAD_LIST@
task=${SLURM_ARRAY_TASK_ID:?run as a SLURM array task, or set SLURM_ARRAY_TASK_ID=1..@N@}
if [ "$task" -lt 1 ] || [ "$task" -gt @N@ ]; then echo "task $task outside 1..@N@" >&2; exit 2; fi
line=${LINES[$task]}
out=${OUTS[$task]}
log=@LOGS@/${NAMES[$task]}.log
export OMP_NUM_THREADS=${THREADS[$task]}
export HDF5_USE_FILE_LOCKING=FALSE        # a reader of a running samples.h5 must not make the scene fail
export YADE_BATCH="$TABLE:$line"          # the scene reads exactly this table line
cd "$ROOT"
scene() { "@YADE@" -n --threads="$OMP_NUM_THREADS" -x "$SCENE" "$@"; }
echo "[slurm] task $task = $TABLE:$line (${NAMES[$task]}) on $(hostname)"
mkdir -p "$out"
# 1. the fill of this line's 'out', once
exec 9>"$out/.fill.lock"
flock 9
if ! "$PY" -m drivers.campaign fill-ready "$TABLE" "$line"; then
    echo "[slurm] filling $out/fill"
    scene --stage fill > "@LOGS@/fill.${NAMES[$task]}.log" 2>&1 || { echo "fill failed: see @LOGS@/fill.${NAMES[$task]}.log" >&2; exit 3; }
fi
flock -u 9
# 2. the discharge: done / resume / fresh
plan=$("$PY" -m drivers.campaign case-plan "$TABLE" "$line")
echo "[slurm] case ${NAMES[$task]}: $plan"
case "$plan" in
    done)   exit 0 ;;
    resume) scene --resume >> "$log" 2>&1 ;;
    fresh)  scene --stage discharge >> "$log" 2>&1 ;;
    *)      echo "unexpected plan '$plan'" >&2; exit 1 ;;
esac
