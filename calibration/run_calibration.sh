#!/usr/bin/env bash
# The whole calibration at a reduced scale (~15-20 min on one core):
#
#   calibration/run_calibration.sh OUT_DIR
#
#   1. angle of repose -> particle-particle friction (quick-scale heaps, 2 seeds per point)
#   2. that material -> particle-wall friction tuned against the thesis' Beverloo curve at the
#      quick scale (quick preset, 2 orifices, shortened discharges)
#   3. Beverloo C vs friction sensitivity sweeps at the tiny scale (3 + 3 friction values)
#   4. the closing note OUT_DIR/calibration_report.md
#
# Writes OUT_DIR/material.json (the calibrated material: use it with
# `yade -n -x yade_scripts/tube_discharge.py --preset quick --material OUT_DIR/material.json`),
# OUT_DIR/aor/ (angle_vs_friction.png, calibration.h5, calibration.json, runs/),
# OUT_DIR/tuning/ (tuning_history.png, tuning.h5, tuning.json, runs/),
# OUT_DIR/sensitivity/ (C_vs_friction_pw.png, C_vs_friction_pp.png, sensitivity.h5/.json/.md, runs/).
# Every run is kept: running the script again resumes an interrupted calibration and costs
# nothing once it has finished. One YADE process at a time.
#
# Knobs (environment variables; the defaults are the reduced scale, docs/calibration.md gives
# the full-scale settings):
#   TARGET_ANGLE (26)  AOR_PRESET (quick)  AOR_SEEDS (2)  AOR_MAX_RUNS (10)  AOR_TOL (0.05)
#   AOR_INITIAL (0.25,0.5,1.0)  AOR_SETS ("": heap overrides, e.g. "container_radius=0.016")
#   TUNE_PRESET (quick)  TUNE_TARGETS (calibration/targets_data/quick_beverloo.csv)
#   TUNE_MAX_IT (3)  TUNE_TOL (0.05)  TUNE_MAX_STEP (0.45)
#   TUNE_SETS ("discharge_time_max=0.25 min_discharge_time=0.12 snapshot_interval=0.0 checkpoint_interval=0.0")
#   SENS_PRESET (tiny)  SENS_PW (0.1,0.5,0.9)  SENS_PP (0.3,0.55,0.8)  SENS_ORIFICES (0.004,0.005)
#   SENS_SETS ("snapshot_interval=0.0 settle_time_max=1.0 settle_kinetic_energy=0.002")  SKIP_SENSITIVITY (0)
#     (tiny fills keep a few rattlers moving at low friction: the kinetic-energy ratio stalls at
#     3e-4 - 1e-3, so the sensitivity fills accept 2e-3)
# Exit status: 0 done, 2 bad input, 3 a calibration step did not produce a value, 1 error.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=/usr/bin/python3
if [ $# -ne 1 ]; then
    echo "usage: calibration/run_calibration.sh OUT_DIR" >&2
    exit 2
fi
OUT=$1
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)

TARGET_ANGLE=${TARGET_ANGLE:-26}
AOR_PRESET=${AOR_PRESET:-quick}
AOR_SEEDS=${AOR_SEEDS:-2}
AOR_MAX_RUNS=${AOR_MAX_RUNS:-10}
AOR_TOL=${AOR_TOL:-0.05}
AOR_INITIAL=${AOR_INITIAL:-0.25,0.5,1.0}
AOR_SETS=${AOR_SETS:-}
TUNE_PRESET=${TUNE_PRESET:-quick_batch}
TUNE_TARGETS=${TUNE_TARGETS:-calibration/targets_data/quick_beverloo.csv}
TUNE_MAX_IT=${TUNE_MAX_IT:-3}
TUNE_TOL=${TUNE_TOL:-0.05}
TUNE_MAX_STEP=${TUNE_MAX_STEP:-0.45}
TUNE_SETS=${TUNE_SETS:-discharge_time_max=0.25 min_discharge_time=0.12 snapshot_interval=0.0 checkpoint_interval=0.0}
SENS_PRESET=${SENS_PRESET:-tiny}
SENS_PW=${SENS_PW:-0.1,0.5,0.9}
SENS_PP=${SENS_PP:-0.3,0.55,0.8}
SENS_ORIFICES=${SENS_ORIFICES:-0.004,0.005}
SENS_SETS=${SENS_SETS:-snapshot_interval=0.0 settle_time_max=1.0 settle_kinetic_energy=0.002}
SKIP_SENSITIVITY=${SKIP_SENSITIVITY:-0}

log() { echo "[calibration] $*"; }
sets() { local a=(); for kv in $1; do a+=(--set "$kv"); done; echo "${a[@]}"; }
t0=$SECONDS

log "1/4 angle of repose -> friction_pp (target $TARGET_ANGLE deg, $AOR_PRESET heaps) -> $OUT/aor"
rc=0
# shellcheck disable=SC2046
"$PY" calibration/calibrate_friction.py --target-angle "$TARGET_ANGLE" --preset "$AOR_PRESET" $(sets "$AOR_SETS") \
    --seeds "$AOR_SEEDS" --max-runs "$AOR_MAX_RUNS" --tolerance "$AOR_TOL" --initial "$AOR_INITIAL" \
    --out "$OUT/aor" --material-out "$OUT/aor/material.json" || rc=$?
if [ "$rc" != 0 ]; then
    echo "calibration: the angle-of-repose calibration did not produce a friction (exit $rc); see $OUT/aor" >&2
    exit "$rc"
fi
log "    done after $((SECONDS - t0)) s"

log "2/4 wall-friction tuning ($TUNE_PRESET preset, targets $TUNE_TARGETS) -> $OUT/tuning"
# shellcheck disable=SC2046
"$PY" calibration/tune_wall_friction.py --targets "$TUNE_TARGETS" --preset "$TUNE_PRESET" \
    --material "$OUT/aor/material.json" $(sets "$TUNE_SETS") --tolerance "$TUNE_TOL" --max-step "$TUNE_MAX_STEP" \
    --max-iterations "$TUNE_MAX_IT" --out "$OUT/tuning" --material-out "$OUT/material.json" || rc=$?
if [ ! -f "$OUT/material.json" ]; then
    echo "calibration: the wall-friction tuning wrote no material file (exit $rc); see $OUT/tuning" >&2
    exit "$rc"
fi
[ "$rc" = 0 ] || echo "calibration: the wall-friction tuning ended without a tuned value (exit $rc, see" \
    "$OUT/tuning/tuning.json); the material file keeps its best value, flagged" >&2
log "    done after $((SECONDS - t0)) s; calibrated material: $OUT/material.json"

if [ "$SKIP_SENSITIVITY" != 1 ]; then
    log "3/4 Beverloo C vs friction ($SENS_PRESET scale) -> $OUT/sensitivity"
    # shellcheck disable=SC2046
    src=0
    "$PY" calibration/sensitivity.py --out "$OUT/sensitivity" --preset "$SENS_PRESET" --material "$OUT/material.json" \
        --pw "$SENS_PW" --pp "$SENS_PP" --orifices "$SENS_ORIFICES" $(sets "$SENS_SETS") || src=$?
    [ "$src" = 0 ] || echo "calibration: some sensitivity points failed (exit $src); see $OUT/sensitivity" >&2
    [ "$rc" != 0 ] || rc=$src
    log "    done after $((SECONDS - t0)) s"
fi

log "4/4 closing note -> $OUT/calibration_report.md"
"$PY" calibration/report.py "$OUT" > /dev/null
log "finished in $((SECONDS - t0)) s: $OUT/material.json, $OUT/calibration_report.md"
exit "$rc"
