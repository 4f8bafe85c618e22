"""The HDF5 sample-file schema: the one place where group, column, dtype and unit names live.

Pure Python. The scene's writer (:mod:`tubeflow.core.h5io`) creates files from these tables and
the analysis package (:mod:`postproc`) checks files against them. The human-readable
version is ``docs/hdf5-schema.md``; bump :data:`SCHEMA_VERSION` on any incompatible change.

Layout idea: every time-series is a *table group* — a group of 1-D (or 2-D with a fixed
second axis) datasets that all have the same first-axis length, chunked and appendable
(``maxshape=(None, ...)``). A row is appended to every column of a group at once, so a
killed run leaves equal-length columns up to its last flush.
"""
from __future__ import annotations

SCHEMA_VERSION = 4
# version history
#   1  first layout
#   2  adds /ring_samples (coarse-grained radial profiles from the particles, every sample),
#      /reinsertions (recirculating feed), /geometry ring_* datasets and ring_zone_* attributes;
#      version-1 files stay readable (they simply lack these tables)
#   3  adds /slab_samples down_crossings, up_crossings (cumulative particle crossings of each
#      slab's lower boundary, the local flow rate of the density-wave analysis) and
#      centreline_axial_velocity; version-1/2 files stay readable (the wave analysis then falls
#      back to the volume-flux estimate downward_volume_flow_rate)
#   4  container volumes and wall areas (slab_volume, ring_volume, wall_segment_area) are those of
#      the polygon the walls are built with (/geometry attribute polygon_sides), no longer the
#      circle's (24 sides: volumes -1.14 %, areas -0.29 %); older files keep their circle
#      volumes and are read as written (SampleFile.polygon_sides = 0)
FILE_KIND = "tubeflow.samples"

# column: (dtype, unit, meaning). "per_segment" / "per_slab" / "per_wall" mark 2-D columns
# whose second axis has the length given by the static geometry.
TABLES = {
    "orifice_crossings": {
        "doc": "every particle centre crossing the orifice plane z = 0 downward; the particle is "
               "removed once it is drop_depth below the plate (counted as discharged)",
        "columns": {
            "step": ("int64", "1", "time step at which the crossing was detected"),
            "time": ("float64", "s", "crossing time since the orifice opened, interpolated linearly between checks"),
            "id": ("int64", "1", "YADE body id"),
            "x": ("float64", "m", "position at the crossing (tube frame)"),
            "y": ("float64", "m", ""),
            "z": ("float64", "m", "0 by construction (interpolated)"),
            "vx": ("float64", "m/s", "velocity at detection"),
            "vy": ("float64", "m/s", ""),
            "vz": ("float64", "m/s", ""),
            "mass": ("float64", "kg", "particle mass"),
        },
    },
    "plane_crossings": {
        "doc": "particle centres crossing a measuring plane z = measuring_plane_heights[plane], "
               "either direction (direction = -1 downward, +1 upward)",
        "columns": {
            "step": ("int64", "1", ""),
            "time": ("float64", "s", "interpolated crossing time"),
            "plane": ("int32", "1", "index into /geometry/measuring_plane_heights"),
            "id": ("int64", "1", ""),
            "x": ("float64", "m", "position at the crossing"),
            "y": ("float64", "m", ""),
            "r": ("float64", "m", "radial distance from the tube axis"),
            "vx": ("float64", "m/s", ""),
            "vy": ("float64", "m/s", ""),
            "vz": ("float64", "m/s", ""),
            "direction": ("int8", "1", "-1 downward, +1 upward"),
            "radius": ("float64", "m", "particle radius"),
        },
    },
    "wall_samples": {
        "doc": "per axial tube-wall segment (see /geometry/wall_segment_*) and sample time",
        "columns": {
            "step": ("int64", "1", ""),
            "time": ("float64", "s", ""),
            "normal_force": ("float64", "N", "per_segment: total outward radial force of particles on the segment"),
            "shear_force": ("float64", "N", "per_segment: total axial force of particles on the segment, positive downward (-z)"),
            "contact_count": ("int32", "1", "per_segment: particles touching the segment (one per particle)"),
            "contact_area": ("float64", "m^2", "per_segment: sum of Hertz contact areas pi a^2, a = sqrt(R delta)"),
            "plate_force": ("float64", "N", "downward force of particles on the orifice plate (plus plug)"),
            "funnel_normal_force": ("float64", "N", "total force of particles on the funnel, magnitude"),
        },
    },
    "slab_samples": {
        "doc": "per axial slab (see /geometry/slab_*) and sample time; volumes are exact "
               "sphere-slab intersections",
        "columns": {
            "step": ("int64", "1", ""),
            "time": ("float64", "s", ""),
            "count": ("int32", "1", "per_slab: particle centres in the slab"),
            "solid_volume": ("float64", "m^3", "per_slab: particle volume inside the slab"),
            "downward_volume_flow_rate": ("float64", "m^3/s", "per_slab: sum(V_i,slab * (-vz_i)) / slab height"),
            "down_crossings": ("int64", "1", "per_slab: particle centres that crossed the slab's lower boundary "
                                             "downward since the orifice opened (cumulative; checked every "
                                             "crossing check, re-insertions excluded; version >= 3)"),
            "up_crossings": ("int64", "1", "per_slab: the same, upward (version >= 3)"),
            "centreline_axial_velocity": ("float64", "m/s", "per_slab: mean vz of the centres within one particle "
                                                            "diameter of the axis; NaN if none (version >= 3)"),
        },
    },
    "ring_samples": {
        "doc": "coarse-grained radial profiles inside the axial measuring zone (see /geometry ring_* and "
               "ring_zone_*), from every particle at every sample: per radial ring the exact solid volume "
               "of the spheres inside the ring-zone annulus and its axial momentum density; the ring's "
               "packing fraction is solid_volume / ring_volume, its volume-weighted axial velocity "
               "axial_volume_velocity / solid_volume",
        "columns": {
            "step": ("int64", "1", ""),
            "time": ("float64", "s", ""),
            "count": ("int32", "1", "per_ring: particle centres in the ring inside the zone"),
            "solid_volume": ("float64", "m^3", "per_ring: sum over particles of V_i,ring (exact sphere-annulus-zone volume)"),
            "axial_volume_velocity": ("float64", "m^4/s", "per_ring: sum over particles of V_i,ring * vz_i"),
        },
    },
    "reinsertions": {
        "doc": "recirculating feed: every particle removed below the orifice and put back at the top of the "
               "reservoir (same body id, new position and velocity)",
        "columns": {
            "step": ("int64", "1", ""),
            "time": ("float64", "s", "since the orifice opened"),
            "id": ("int64", "1", "YADE body id (kept)"),
            "x": ("float64", "m", "new position (tube frame)"),
            "y": ("float64", "m", ""),
            "z": ("float64", "m", ""),
            "vx": ("float64", "m/s", "new velocity"),
            "vy": ("float64", "m/s", ""),
            "vz": ("float64", "m/s", ""),
            "clearance": ("float64", "m", "smallest gap to any other particle or wall at insertion (> 0)"),
        },
    },
    "system_samples": {
        "doc": "whole-system state and invariants at each sample time",
        "columns": {
            "step": ("int64", "1", ""),
            "time": ("float64", "s", ""),
            "n_present": ("int64", "1", "particles in the domain"),
            "n_discharged": ("int64", "1", "particles removed below the orifice"),
            "kinetic_energy": ("float64", "J", "translational + rotational"),
            "max_overlap_pp": ("float64", "1", "largest particle-particle overlap / d"),
            "max_overlap_pw": ("float64", "1", "largest particle-wall overlap / d"),
            "n_outside": ("int64", "1", "particle centres beyond a wall by more than leak_tolerance * r"),
        },
    },
    "snapshot_index": {
        "doc": "one row per full particle snapshot; rows [start, start+count) of /snapshots",
        "columns": {
            "step": ("int64", "1", ""),
            "time": ("float64", "s", ""),
            "start": ("int64", "1", "first row in /snapshots"),
            "count": ("int64", "1", "number of particles in the snapshot"),
        },
    },
    "snapshots": {
        "doc": "particle positions, velocities, radii of every snapshot, concatenated",
        "columns": {
            "id": ("int64", "1", ""),
            "x": ("float64", "m", ""),
            "y": ("float64", "m", ""),
            "z": ("float64", "m", ""),
            "vx": ("float64", "m/s", ""),
            "vy": ("float64", "m/s", ""),
            "vz": ("float64", "m/s", ""),
            "radius": ("float64", "m", ""),
        },
    },
    "checkpoints": {
        "doc": "restart points: the saved state plus every table's length at that moment; a "
               "resume truncates the tables to these lengths and appends from there",
        "columns": {
            "step": ("int64", "1", ""),
            "time": ("float64", "s", ""),
            "state_file": ("str", "-", "path of the saved YADE state, relative to the run folder"),
            "table_lengths": ("str", "-", "JSON object: table name -> row count"),
        },
    },
    # ---- calibration (calibration/, docs/calibration.md) ----
    "heap_samples": {
        "doc": "angle-of-repose heap scene: invariants and the rest criterion at each check, through "
               "the stages fill, settle, lift, rest",
        "columns": {
            "step": ("int64", "1", ""),
            "time": ("float64", "s", "since the start of the fill"),
            "stage": ("str", "-", "fill | settle | lift | rest"),
            "n_present": ("int64", "1", "particles in the scene"),
            "n_escaped": ("int64", "1", "particles removed so far because they left the base plate"),
            "kinetic_energy": ("float64", "J", "translational + rotational"),
            "kinetic_energy_ratio": ("float64", "1", "kinetic energy per particle / (m g d): the stage criterion (rest: translational, fastest rest_ignore_fraction left out)"),
            "max_overlap_pp": ("float64", "1", "largest particle-particle overlap / d"),
            "max_overlap_pw": ("float64", "1", "largest particle-wall (plate, container) overlap / d"),
            "wall_lift": ("float64", "m", "how far the container has been lifted (NaN once removed)"),
            "heap_top": ("float64", "m", "highest particle centre"),
        },
    },
    "heap_surface": {
        "doc": "surface particles of the final heap (highest centre per square cell of the plate grid) "
               "and whether each lies in the fitted window",
        "columns": {
            "id": ("int64", "1", "YADE body id"),
            "sector": ("int32", "1", "azimuthal sector (see /heap_sectors)"),
            "azimuth": ("float64", "rad", "azimuth about the heap axis"),
            "r": ("float64", "m", "distance from the heap axis"),
            "z": ("float64", "m", "height of the centre above the plate"),
            "used": ("int8", "1", "1 if inside the fitted window (toe and apex excluded)"),
        },
    },
    "heap_sectors": {
        "doc": "one straight-line flank fit z = intercept + slope r per azimuthal sector of the final heap",
        "columns": {
            "sector": ("int32", "1", ""),
            "azimuth_deg": ("float64", "deg", "centre of the sector"),
            "n_points": ("int32", "1", "surface points fitted"),
            "angle_deg": ("float64", "deg", "atan(-slope); NaN if the sector had too few points"),
            "slope": ("float64", "1", "dz/dr"),
            "intercept": ("float64", "m", ""),
            "slope_stderr": ("float64", "1", "standard error of the slope"),
            "r_min": ("float64", "m", "radial extent of the fitted points"),
            "r_max": ("float64", "m", ""),
        },
    },
    "calibration_runs": {
        "doc": "every evaluation of a calibration search (one heap run per friction value and seed)",
        "columns": {
            "parameter": ("str", "-", "the searched parameter, e.g. friction_pp"),
            "value": ("float64", "1", "its value in this run"),
            "seed": ("int64", "1", ""),
            "response": ("float64", "deg", "the measured response (angle of repose); NaN if the run failed"),
            "response_ci95": ("float64", "deg", "95 % half-width of the response within the run (over azimuth)"),
            "response_alt": ("float64", "deg", "the centre-of-mass estimate of the angle, for comparison"),
            "status": ("str", "-", "the run's status (settled, not_settled, ...)"),
            "run_dir": ("str", "-", "run folder relative to the calibration folder"),
            "wall_seconds": ("float64", "s", "what the run cost when it ran (also when reused later)"),
            "used": ("int8", "1", "1 if the run entered the final fit"),
        },
    },
    "calibration_estimates": {
        "doc": "the root estimate after each round of a calibration search",
        "columns": {
            "round": ("int32", "1", ""),
            "n_evaluations": ("int32", "1", "successful evaluations so far"),
            "estimate": ("float64", "1", "parameter value giving the target response"),
            "estimate_ci95": ("float64", "1", "95 % half-width of the estimate"),
            "window_lo": ("float64", "1", "parameter range of the local fit"),
            "window_hi": ("float64", "1", ""),
            "intercept": ("float64", "deg", "local fit response = intercept + slope * ln(value)"),
            "slope": ("float64", "deg", ""),
            "residual_sd": ("float64", "deg", "scatter of the evaluations about the local fit"),
            "status": ("str", "-", "searching | converged | budget | not_bracketed"),
        },
    },
    "tuning_history": {
        "doc": "wall-friction tuning loop: one row per iteration (one friction_pw value, one filled state)",
        "columns": {
            "iteration": ("int32", "1", ""),
            "friction_pw": ("float64", "1", "particle-wall friction of this iteration"),
            "misfit": ("float64", "1", "mean over the target orifices of (W_sim - W_target) / W_target"),
            "misfit_ci95": ("float64", "1", "95 % half-width of the misfit from the flow-rate intervals"),
            "cost": ("float64", "1", "mean squared relative residual"),
            "wall_seconds": ("float64", "s", "what the iteration's fill and discharges cost when they ran"),
            "wall_seconds_total": ("float64", "s", "cumulative"),
            "n_orifices_ok": ("int32", "1", "orifices with a flow rate (not clogged or failed)"),
            "status": ("str", "-", "ok | failed | unsound (the physics guards stopped a run at this friction)"),
            "next_friction_pw": ("float64", "1", "the root-finding step's next value (NaN at the end)"),
        },
    },
    "tuning_runs": {
        "doc": "wall-friction tuning loop: one row per iteration and target orifice",
        "columns": {
            "iteration": ("int32", "1", ""),
            "friction_pw": ("float64", "1", ""),
            "orifice_diameter": ("float64", "m", ""),
            "mass_flow_rate": ("float64", "kg/s", "simulated (NaN if clogged/failed)"),
            "mass_flow_rate_ci95": ("float64", "kg/s", ""),
            "target_mass_flow_rate": ("float64", "kg/s", "from the targets CSV"),
            "target_ci95": ("float64", "kg/s", "from the targets CSV (0 if not given)"),
            "relative_residual": ("float64", "1", "(W_sim - W_target) / W_target"),
            "status": ("str", "-", "the discharge run's status"),
            "run_dir": ("str", "-", "relative to the tuning folder"),
        },
    },
    "sensitivity_runs": {
        "doc": "Beverloo-C sensitivity sweeps: one row per friction pair and orifice",
        "columns": {
            "sweep": ("str", "-", "friction_pw or friction_pp (the swept parameter)"),
            "friction_pp": ("float64", "1", ""),
            "friction_pw": ("float64", "1", ""),
            "orifice_diameter": ("float64", "m", ""),
            "mass_flow_rate": ("float64", "kg/s", "NaN if clogged/failed"),
            "mass_flow_rate_ci95": ("float64", "kg/s", ""),
            "status": ("str", "-", ""),
            "run_dir": ("str", "-", "relative to the sensitivity folder"),
        },
    },
    "sensitivity_fits": {
        "doc": "Beverloo eq. 1 fitted per friction pair: C with k held, and C, k both fitted",
        "columns": {
            "sweep": ("str", "-", ""),
            "friction_pp": ("float64", "1", ""),
            "friction_pw": ("float64", "1", ""),
            "C_k_held": ("float64", "1", "C with k held at k_held"),
            "C_k_held_ci95": ("float64", "1", ""),
            "k_held": ("float64", "1", ""),
            "C_k_fitted": ("float64", "1", "joint fit (NaN with fewer than 3 orifices)"),
            "C_k_fitted_ci95": ("float64", "1", ""),
            "k_fitted": ("float64", "1", ""),
            "k_fitted_ci95": ("float64", "1", ""),
            "n_orifices": ("int32", "1", "orifices with a flow rate"),
            "bulk_density": ("float64", "kg/m^3", "rho_b = phi rho_p used in eq. 1"),
            "extra_scatter_rel": ("float64", "1", "the points' scatter about eq. 1 beyond their intervals, "
                                  "relative to W, in the k-held fit's weights (0: none)"),
        },
    },
}

#: the tables of a discharge/fill sample file (the calibration scenes add their own below)
SCENE_TABLES = ("orifice_crossings", "plane_crossings", "wall_samples", "slab_samples", "ring_samples",
                "reinsertions", "system_samples", "snapshot_index", "snapshots", "checkpoints")

PER_SEGMENT = {("wall_samples", c) for c in ("normal_force", "shear_force", "contact_count", "contact_area")}
PER_SLAB = {("slab_samples", c) for c in ("count", "solid_volume", "downward_volume_flow_rate", "down_crossings",
                                          "up_crossings", "centreline_axial_velocity")}
PER_RING = {("ring_samples", c) for c in ("count", "solid_volume", "axial_volume_velocity")}

# static datasets in /geometry (1-D arrays) and the scalar attributes of /geometry
GEOMETRY_DATASETS = {
    "wall_segment_z_lower": "m", "wall_segment_z_upper": "m", "wall_segment_area": "m^2",
    "slab_z_lower": "m", "slab_z_upper": "m", "slab_volume": "m^3",
    "measuring_plane_heights": "m",
    "ring_r_inner": "m", "ring_r_outer": "m", "ring_volume": "m^3",
}
GEOMETRY_ATTRS = {
    "tube_diameter": "m", "tube_length": "m", "orifice_diameter": "m (NaN while plugged)",
    "funnel_diameter": "m", "funnel_height": "m", "funnel_wall_angle": "deg",
    "tube_inclination": "deg", "particle_diameter": "m", "density": "kg/m^3",
    "gravity_x": "m/s^2", "gravity_y": "m/s^2", "gravity_z": "m/s^2",
    "ring_zone_z_lower": "m (axial measuring zone of /ring_samples)", "ring_zone_z_upper": "m",
    "feed": "- (batch | recirculate)",
    "polygon_sides": "1 (sides of the wall polygons; volumes and areas are the polygon's; version >= 4)",
}
# attributes of /provenance
PROVENANCE_ATTRS = (
    "parameters_json", "yade_version", "python_version", "git_commit", "tubeflow_version",
    "seed", "dt", "dt_rayleigh", "dt_hertz", "dt_travel", "dt_safety", "dt_limiting",
    "stage", "status", "stop_reason", "wall_seconds", "n_inserted", "fill_hash", "estimate_start_time",
    "created_utc", "hostname", "threads",
)
# root attributes
ROOT_ATTRS = ("schema_version", "file_kind", "stage")

#: statuses a scene's physics guard sets (the scene then exits 3 and writes no result)
GUARD_STATUSES = ("unstable_energy", "unstable_overlap", "leak", "conservation_violated", "escaped",
                  "feed_saturated")

STATUSES = ("running", "ok", "clogged", "unstable_energy", "unstable_overlap", "leak",
            "conservation_violated", "not_settled", "error", "feed_saturated",
            # heap / calibration scenes
            "settled", "escaped", "container_limited", "measurement_failed")


def tables_markdown() -> str:
    """The table section of docs/hdf5-schema.md, generated from :data:`TABLES`."""
    lines = []
    for t, spec in TABLES.items():
        lines.append(f"### `/{t}`\n\n{spec['doc']}.\n")
        lines.append("| column | dtype | unit | shape | meaning |\n|---|---|---|---|---|")
        for c, (dt, unit, doc) in spec["columns"].items():
            shape = "(n, n_segments)" if (t, c) in PER_SEGMENT else "(n, n_slabs)" if (t, c) in PER_SLAB else \
                "(n, n_rings)" if (t, c) in PER_RING else "(n,)"
            text = doc.replace('per_segment: ', '').replace('per_slab: ', '').replace('per_ring: ', '')
            lines.append(f"| `{c}` | {dt} | {unit} | {shape} | {text} |")
        lines.append("")
    return "\n".join(lines)


BEGIN, END = "<!-- tables:begin (generated by python3 -m tubeflow.core.schema --update DOC) -->", "<!-- tables:end -->"


def update_document(path: str) -> None:
    """Replace the generated table section of the schema document."""
    from tubeflow.core.runfiles import replace_generated_section
    replace_generated_section(path, BEGIN, END, tables_markdown())


if __name__ == "__main__":  # python3 -m tubeflow.core.schema [--update docs/hdf5-schema.md]
    import sys
    if len(sys.argv) == 3 and sys.argv[1] == "--update":
        update_document(sys.argv[2])
    else:
        print(tables_markdown())
