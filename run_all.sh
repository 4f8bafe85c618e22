#!/usr/bin/env bash
# tubeflow batch driver.
#
#   ./run_all.sh            the quick sweep: fill once, 6 orifices in 2 parallel jobs, report (23 min 31 s on an idle 2-core x86-64 machine)
#   ./run_all.sh sweep PRESET [OUT]   the same for another preset (e.g. thesis: days of CPU)
#   ./run_all.sh study      the speed/accuracy study (docs/study.csv, docs/study_pareto.png)
#   ./run_all.sh bench      the performance benchmark (runs/bench/bench.json)
#   ./run_all.sh reservoir  the head the recirculating feed needs (docs/reservoir_study.*)
#   ./run_all.sh check      only check (and, as root, install) the dependencies
#   ./run_all.sh campaign TABLE [--jobs N] [--force] [--slurm]
#                           one parameter table (yade-batch format, e.g. campaigns/tiny.table):
#                           validate every line, fill once per 'out', discharges via yade-batch,
#                           resume killed cases; --slurm writes an array job instead
#   ./run_all.sh scaling    thread / MPI / campaign-jobs scaling (idle machine!) -> runs/scaling/scaling.json
#   ./run_all.sh verify     contact-law verification against theory -> docs/verification.md
#   ./run_all.sh waves      density waves: the long-tube campaign (campaigns/long_tube.table, 4 flow
#                           rates, resumable, ~55 min on 2 cores) + wave table and figures -> docs/waves/
#
#   ./run_all.sh thesis [FIGURE ...]
#                           the thesis' run cases at scaled cost (drivers/thesis/driver.py): resumable groups of
#                           <= ~1 CPU-h cases (2-4 for d < 600 um), records + figure map in docs/thesis/ (all: ~55 CPU-h;
#                           FIGURE: stiffness friction_pp friction_pw beverloo_tube_diameter profiles
#                           beverloo_particle_size contacts janssen thesis_setup_friction setup_factors); it resumes
#                           from state another machine packed (outside git) with
#                           /usr/bin/python3 -m drivers.thesis.carry pack --fresh --out runs/thesis --carry DIR
#
#   ./run_all.sh calibrate  angle of repose -> p-p friction, p-w friction tuning, sensitivity;
#                           writes runs/calibration/material.json, which later sweeps then use
#
# One run per output folder: a second ./run_all.sh (or a driver: campaign, thesis, study) on a folder
# another run holds refuses at once, naming the holder (exit 4; docs/exit-status.md).
#
# Environment: JOBS (parallel jobs, default 2), OUT (output folder, default runs/<preset>),
# MATERIAL (material file for the sweep; default runs/calibration/material.json if present).
set -euo pipefail
cd "$(dirname "$0")"
ROOT=$(pwd)
PY=/usr/bin/python3
JOBS=${JOBS:-2}
DEB_PACKAGES="yade python3-numpy python3-scipy python3-matplotlib python3-h5py python3-pytest python3-pytest-xdist"

log() { echo "[run_all] $*"; }

# One run per output folder (tubeflow/core/runlock.py): this script runs again, the same command, as the
# holder of FOLDER's lock (its jobs inherit it); a second run on that folder refuses at once,
# naming the holder, with exit status 4 (docs/exit-status.md).
hold_folder() {
    local folder=$1; shift
    "$PY" -m tubeflow.core.runlock held "$folder" && return 0
    exec "$PY" -m tubeflow.core.runlock hold "$folder" "./run_all.sh $*" -- "$ROOT/run_all.sh" "$@"
}

check_deps() {
    local missing=""
    command -v yade >/dev/null 2>&1 || missing="$missing yade"
    command -v yade-batch >/dev/null 2>&1 || missing="$missing yade"
    if [ -x "$PY" ]; then
        # module:Debian package
        for pair in numpy:python3-numpy scipy:python3-scipy matplotlib:python3-matplotlib h5py:python3-h5py \
                    pytest:python3-pytest xdist:python3-pytest-xdist; do
            "$PY" -c "import ${pair%%:*}" >/dev/null 2>&1 || missing="$missing ${pair#*:}"
        done
    else
        missing="$missing python3"
    fi
    if [ -n "$missing" ]; then
        if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
            log "installing missing Debian packages:$missing"
            apt-get update
            DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $DEB_PACKAGES
        else
            echo "tubeflow needs these Debian packages:$missing" >&2
            echo "install them with:  sudo apt-get update && sudo apt-get install -y $DEB_PACKAGES" >&2
            exit 1
        fi
    fi
}

# A yade-batch table with one line per orifice, all discharging the one filled state.
write_table() {
    local preset=$1 out=$2 table=$3 material=$4
    local diameters
    diameters=$("$PY" -c "import sys; sys.path.insert(0, '$ROOT'); from tubeflow import params; print(' '.join(repr(x) for x in params.resolve('$preset')['orifice_diameters']))")
    {
        echo "description preset out stage material orifice_diameters"
        for d in $diameters; do
            echo "orifice_$d '$preset' '$out' 'discharge' '$material' [$d]"
        done
    } > "$table"
}

sweep() {
    local preset=$1 out=$2
    local material=${MATERIAL:-}
    if [ -z "$material" ] && [ -f runs/calibration/material.json ]; then
        material=$ROOT/runs/calibration/material.json
    fi
    [ -n "$material" ] && log "material file: $material"
    mkdir -p "$out"
    out=$(cd "$out" && pwd)
    local t0=$SECONDS
    log "preset $preset -> $out"
    # the sweep is a campaign (drivers/campaign.py): every line validated first, the fill made once
    # (reused when its parameters match), the orifices JOBS at a time with a progress line per
    # running job every 15 s; finished orifices are kept and killed ones resumed (FORCE=1 redoes them)
    write_table "$preset" "$out" "$out/orifices.table" "$material"
    local bad=0
    # the campaign's own exit status is kept (4: corrupt state or a held folder; docs/exit-status.md)
    "$PY" -m drivers.campaign run "$out/orifices.table" --jobs "$JOBS" --state "$out/campaign" ${FORCE:+--force} || bad=$?
    # every orifice's own summary, and the sweep summary the report reads
    "$PY" -m tubeflow.core.cli check-sweep "$out" "$preset" || [ "$bad" -ne 0 ] || bad=1
    # 3. analysis: figures, tables, report.json
    "$PY" -m postproc report "$out" --out "$out/report" || { echo "report failed" >&2; [ "$bad" -ne 0 ] || bad=1; }
    log "sweep finished in $((SECONDS - t0)) s; results in $out, report in $out/report"
    return $bad
}

mode=${1:-quick}
case "$mode" in
    calibrate)
        # both calibrations at the reduced scale (<= 30 min here); docs/calibration.md: full scale
        hold_folder "${OUT:-runs/calibration}" "$@"
        check_deps; calibration/run_calibration.sh "${OUT:-runs/calibration}" ;;
    thesis)
        # the thesis' figures at scaled cost -> docs/thesis/ (README.md: the figure map)
        shift; check_deps; "$PY" -m drivers.thesis run "$@" --jobs "$JOBS" --out "${OUT:-runs/thesis}" ;;
    study)
        # speed against accuracy: one factor at a time, 2 parallel yade-batch jobs; -> docs/study.*
        check_deps; "$PY" -m drivers.study --out "${OUT:-runs/study}" --jobs "$JOBS" --docs docs ;;
    bench)
        # particle-steps/s on 1 and 2 threads, per-engine shares, sampling overhead -> bench.json
        hold_folder "${OUT:-runs/bench}" "$@"
        check_deps
        filled=()
        "$PY" -m tubeflow.core.cli fill-matches runs/quick/fill quick && filled=(--filled "$ROOT/runs/quick/fill")
        "$PY" -m drivers.bench --preset quick --out "${OUT:-runs/bench}" "${filled[@]}" ;;
    reservoir)
        # how tall a head the recirculating feed needs (docs/reservoir_study.*)
        hold_folder "${OUT:-runs/reservoir}" "$@"
        check_deps; "$PY" -m drivers.reservoir_study --out "${OUT:-runs/reservoir}" --jobs "$JOBS" --docs docs ;;
    check)
        check_deps; log "all dependencies present" ;;
    verify) check_deps; shift; "$PY" -m drivers.verification "$@" ;;
    waves)
        # the campaign skips finished cases, so a killed run resumes; then the analysis
        check_deps; shift
        "$PY" -m drivers.waves --campaign campaigns/long_tube.table --jobs "$JOBS" --runs runs/long_tube --docs docs/waves "$@" ;;
    campaign)
        check_deps; shift; [ $# -ge 1 ] || { echo "usage: ./run_all.sh campaign TABLE [--jobs N] [--force] [--slurm]" >&2; exit 2; }
        "$PY" -m drivers.campaign run "$@" ;;
    scaling)
        # measures speed: run it on an otherwise idle machine
        hold_folder "${OUT:-runs/scaling}" "$@"
        check_deps; shift; "$PY" -m drivers.scaling --out "${OUT:-runs/scaling}" "$@" ;;
    quick)
        hold_folder "${OUT:-runs/quick}" "$@"
        check_deps; sweep quick "${OUT:-runs/quick}" ;;
    sweep)
        preset=${2:?usage: ./run_all.sh sweep PRESET [OUT]}
        hold_folder "${3:-runs/$preset}" "$@"
        check_deps; sweep "$preset" "${3:-runs/$preset}" ;;
    *)
        echo "unknown mode '$mode'; use: quick (default), sweep PRESET [OUT], campaign TABLE, calibrate, thesis [FIGURE], study, bench, reservoir, scaling, verify, waves, check" >&2; exit 2 ;;
esac
