"""Reading sample files and run/sweep folders (layout: ``docs/hdf5-schema.md``).

* :class:`SampleFile` — one ``samples.h5``: checks ``file_kind`` / ``schema_version``, holds the
  root, ``/geometry`` and ``/provenance`` attributes, and reads table groups. Files are opened
  in SWMR mode (falling back to a plain read-only open), one open per read, and every table is
  cut to the *shortest* column length, so a file that is still being written or was cut off by
  a killed run reads consistently. :meth:`SampleFile.completeness` says how much is there.
* :func:`discover` — finds the run folders under a run folder, a sweep folder or a folder of
  sweeps, and pairs each discharge run with its sweep's ``fill/`` run.

Every problem raises :class:`SampleFileError` naming the file and the group.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import h5py
import numpy as np

from tubeflow.core import runfiles, schema
from tubeflow.core.params import GRAVITY


class SampleFileError(ValueError):
    """A file is not a tubeflow sample file, or lacks a group/column an analysis needs."""


class MissingDataError(SampleFileError):
    """A group exists but holds too few rows for an analysis (e.g. a run cut off early)."""


def open_h5(path: str) -> h5py.File:
    """Open read-only in SWMR mode, falling back to a plain read-only open."""
    try:
        return h5py.File(path, "r", swmr=True)
    except (OSError, ValueError):
        try:
            return h5py.File(path, "r")
        except OSError as exc:
            raise SampleFileError(f"{path}: cannot open as HDF5 ({exc})") from None


def _attr(v):
    """h5py attribute -> plain Python value."""
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


class SampleFile:
    """One ``samples.h5`` (read-only). Raises :class:`SampleFileError` if it is not one."""

    def __init__(self, path: str):
        self.path = os.path.abspath(path)
        if not os.path.isfile(self.path):
            raise SampleFileError(f"{self.path}: no such file")
        with open_h5(self.path) as f:
            kind = _attr(f.attrs.get("file_kind", None))
            if kind != schema.FILE_KIND:
                raise SampleFileError(f"{self.path}: not a tubeflow sample file (root attribute "
                                      f"file_kind = {kind!r}, expected {schema.FILE_KIND!r})")
            version = _attr(f.attrs.get("schema_version", None))
            if not isinstance(version, int) or version > schema.SCHEMA_VERSION or version < 1:
                raise SampleFileError(f"{self.path}: schema_version = {version!r}, this postproc "
                                      f"reads versions 1..{schema.SCHEMA_VERSION}")
            self.schema_version = version
            self.stage = str(_attr(f.attrs.get("stage", "")))
            if "geometry" not in f:
                raise SampleFileError(f"{self.path}: group /geometry is missing")
            g = f["geometry"]
            self.geometry = {k: _attr(v) for k, v in g.attrs.items()}
            self.geometry_arrays = {k: np.asarray(g[k][()], dtype=float) for k in g.keys()
                                    if isinstance(g[k], h5py.Dataset)}
            self.provenance = {k: _attr(v) for k, v in f["provenance"].attrs.items()} if "provenance" in f else {}
            self.tables = [t for t in schema.TABLES if t in f and isinstance(f[t], h5py.Group)]
            self._lengths = {t: self._group_length(f[t]) for t in self.tables}
        missing = [k for k in ("tube_diameter", "tube_length", "particle_diameter", "density")
                   if k not in self.geometry]
        if missing:
            raise SampleFileError(f"{self.path}: group /geometry lacks attributes {missing}")

    # -- basic facts ---------------------------------------------------------------------
    @staticmethod
    def _group_length(grp: h5py.Group) -> int:
        lengths = [grp[c].shape[0] for c in grp.keys() if isinstance(grp[c], h5py.Dataset)]
        return int(min(lengths)) if lengths else 0

    @property
    def status(self) -> str:
        return str(self.provenance.get("status", "unknown"))

    @property
    def parameters(self) -> Dict[str, object]:
        try:
            return json.loads(self.provenance.get("parameters_json", "{}"))
        except (TypeError, json.JSONDecodeError):
            return {}

    def geo(self, name: str) -> float:
        """A scalar /geometry attribute as float (raises naming the file if absent)."""
        if name not in self.geometry:
            raise SampleFileError(f"{self.path}: /geometry has no attribute {name!r}")
        return float(self.geometry[name])

    def geo_array(self, name: str) -> np.ndarray:
        if name not in self.geometry_arrays:
            raise SampleFileError(f"{self.path}: /geometry has no dataset {name!r}")
        return self.geometry_arrays[name]

    @property
    def tube_diameter(self) -> float:
        return self.geo("tube_diameter")

    @property
    def tube_radius(self) -> float:
        return 0.5 * self.geo("tube_diameter")

    @property
    def tube_length(self) -> float:
        return self.geo("tube_length")

    @property
    def polygon_sides(self) -> int:
        """Sides of the polygon the walls were built with (schema >= 4: the file's volumes and
        areas are that polygon's); 0 for older files, whose volumes and areas are the circle's."""
        return int(self.geometry["polygon_sides"]) if "polygon_sides" in self.geometry else 0

    @property
    def particle_diameter(self) -> float:
        return self.geo("particle_diameter")

    @property
    def density(self) -> float:
        return self.geo("density")

    @property
    def orifice_diameter(self) -> float:
        v = self.geometry.get("orifice_diameter", float("nan"))
        try:
            return float(v)
        except (TypeError, ValueError):
            return float("nan")

    @property
    def gravity(self) -> np.ndarray:
        return np.array([float(self.geometry.get(k, 0.0)) for k in ("gravity_x", "gravity_y", "gravity_z")])

    @property
    def g(self) -> float:
        """|gravity| (m/s²); GRAVITY (9.81) if /geometry has no gravity attributes."""
        n = float(np.linalg.norm(self.gravity))
        return n if n > 0 else GRAVITY

    @property
    def g_axial(self) -> float:
        """Gravity component along the tube axis, |g_z| (m/s²)."""
        gz = abs(float(self.geometry.get("gravity_z", 0.0)))
        return gz if gz > 0 else self.g

    # -- tables ---------------------------------------------------------------------------
    def has(self, table: str, min_rows: int = 1) -> bool:
        """True if the file holds ``table`` with at least ``min_rows`` rows. Optional tables
        (``ring_samples``, ``reinsertions``: schema version 2; a version-1 file, or a run without
        rings or recirculation, lacks them) simply answer False."""
        return table in self._lengths and self._lengths[table] >= min_rows

    def length(self, table: str) -> int:
        return self._lengths.get(table, 0)

    def require(self, table: str, columns: Optional[Sequence[str]] = None, min_rows: int = 1,
                analysis: str = "") -> None:
        """Raise :class:`SampleFileError` unless ``table`` exists with ``columns`` and at
        least ``min_rows`` rows (re-checks the file, which may have grown)."""
        what = f" (needed by the {analysis} analysis)" if analysis else ""
        with open_h5(self.path) as f:
            if table not in f:
                raise SampleFileError(f"{self.path}: group /{table} is missing{what}")
            grp = f[table]
            for c in columns or ():
                if c not in grp:
                    raise SampleFileError(f"{self.path}: group /{table} has no column {c!r}{what}")
            n = self._group_length(grp)
        self._lengths[table] = n
        if n < min_rows:
            raise MissingDataError(f"{self.path}: group /{table} has {n} rows, {analysis or 'the analysis'} "
                                   f"needs at least {min_rows}")

    def read(self, table: str, columns: Optional[Sequence[str]] = None,
             rows: Optional[slice] = None, analysis: str = "") -> Dict[str, np.ndarray]:
        """Columns of a table group cut to the shortest column length (a file being written
        may have some columns one flush ahead). ``rows`` selects a slice of that range."""
        cols = list(columns) if columns is not None else list(schema.TABLES.get(table, {}).get("columns", {}))
        self.require(table, cols, min_rows=0, analysis=analysis)
        with open_h5(self.path) as f:
            grp = f[table]
            n = self._group_length(grp)
            sl = slice(0, n) if rows is None else slice(*slice(rows.start, rows.stop).indices(n))
            out = {}
            for c in cols:
                ds = grp[c]
                arr = ds[sl]
                if ds.dtype.kind == "O":
                    arr = np.array([_attr(v) for v in arr], dtype=object)
                out[c] = arr
        self._lengths[table] = n
        return out

    # -- snapshots ------------------------------------------------------------------------
    def snapshot_index(self) -> Dict[str, np.ndarray]:
        idx = self.read("snapshot_index", analysis="snapshot")
        self.require("snapshots", min_rows=0, analysis="snapshot")
        n_rows = self.length("snapshots")
        complete = (idx["start"] + idx["count"]) <= n_rows
        return {k: v[complete] for k, v in idx.items()}

    def snapshot(self, start: int, count: int, columns=("x", "y", "z", "vx", "vy", "vz", "radius")) -> Dict[str, np.ndarray]:
        return self.read("snapshots", columns, rows=slice(int(start), int(start + count)), analysis="snapshot")

    # -- what is there --------------------------------------------------------------------
    def time_span(self, table: str):
        if not self.has(table) or "time" not in schema.TABLES.get(table, {}).get("columns", {}):
            return None
        t = self.read(table, ["time"])["time"]
        return [float(t.min()), float(t.max())] if t.size else None

    def completeness(self) -> Dict[str, object]:
        """Status, rows per table and time spans: how much of the run the file holds."""
        for t in self.tables:
            self.require(t, min_rows=0)
        spans = {t: self.time_span(t) for t in ("orifice_crossings", "wall_samples", "slab_samples",
                                                 "system_samples", "plane_crossings", "ring_samples", "reinsertions")
                 if t in self.tables}
        last = max((s[1] for s in spans.values() if s), default=None)
        status = self.status
        note = None
        if status == "running":
            note = (f"status 'running': the file is still being written or the run was killed; "
                    f"analysed what was flushed, up to t = {last:.4g} s" if last is not None else
                    "status 'running' and no samples yet")
        return dict(file=self.path, stage=self.stage, status=status,
                    rows={t: self.length(t) for t in self.tables}, time_spans=spans,
                    last_time=last, note=note)


# ------------------------------------------------------------------------------------------
# run and sweep folders
# ------------------------------------------------------------------------------------------
def read_json(path: str) -> Optional[dict]:
    """A JSON file as dict; None if absent (:func:`tubeflow.core.runfiles.read_json`, the one
    reader). Raises SampleFileError with that reader's one-line message if it is corrupt."""
    if not os.path.isfile(path):
        return None
    try:
        return runfiles.read_json(path)
    except (OSError, runfiles.StateError) as exc:
        raise SampleFileError(str(exc)) from None


@dataclass
class Run:
    """One run folder: its sample file (or why it could not be read) and its summary."""
    folder: str
    name: str
    summary: Dict[str, object] = field(default_factory=dict)
    samples: Optional[SampleFile] = None
    error: Optional[str] = None
    sweep: str = ""

    @property
    def stage(self) -> str:
        if self.samples is not None:
            return self.samples.stage
        return str(self.summary.get("stage", "discharge" if self.name.startswith("orifice_") else ""))

    @property
    def status(self) -> str:
        s = self.summary.get("status")
        if s:
            return str(s)
        if self.samples is not None:
            return self.samples.status
        return "missing"

    @property
    def orifice_diameter(self) -> float:
        v = self.summary.get("orifice_diameter")
        if v is None and self.samples is not None:
            return self.samples.orifice_diameter
        try:
            return float(v)
        except (TypeError, ValueError):
            return float("nan")

    @property
    def ok(self) -> bool:
        return self.status == "ok" and self.samples is not None


@dataclass
class Collection:
    """Every run found under the input paths, grouped by sweep folder."""
    discharge: List[Run] = field(default_factory=list)
    fill: Dict[str, Run] = field(default_factory=dict)        # sweep folder -> fill run
    sweep_summaries: Dict[str, dict] = field(default_factory=dict)
    missing: List[Dict[str, object]] = field(default_factory=list)  # sweep entries without data

    def fill_for(self, run: Run) -> Optional[Run]:
        return self.fill.get(run.sweep)


def load_run(folder: str, sweep: str = "") -> Run:
    """A run folder (``samples.h5`` + ``summary.json``); a bad sample file is recorded in
    ``Run.error`` rather than raised, so a sweep with one broken run still reports."""
    folder = os.path.abspath(folder)
    run = Run(folder=folder, name=os.path.basename(folder), sweep=sweep or os.path.dirname(folder))
    try:
        run.summary = read_json(os.path.join(folder, "summary.json")) or {}
    except SampleFileError as exc:
        run.error = str(exc)
    h5 = os.path.join(folder, "samples.h5")
    if os.path.isfile(h5):
        try:
            run.samples = SampleFile(h5)
        except SampleFileError as exc:
            run.error = str(exc)
    else:
        run.error = run.error or f"{h5}: no such file"
    return run


def _is_run_folder(path: str) -> bool:
    return os.path.isfile(os.path.join(path, "samples.h5"))


def discover(paths: Sequence[str], max_depth: int = 3) -> Collection:
    """Find run folders under each path (a ``samples.h5``, a run folder, a sweep folder or a
    folder of sweeps). Raises SampleFileError if a path does not exist or holds no runs."""
    coll = Collection()
    seen = set()
    for p in paths:
        p = os.path.abspath(p)
        if os.path.isfile(p):
            SampleFile(p)  # a file named explicitly must be a sample file: raise if not
            p = os.path.dirname(p)
        if not os.path.isdir(p):
            raise SampleFileError(f"{p}: no such file or folder")
        folders = []
        for root, dirs, files in os.walk(p):
            depth = os.path.relpath(root, p).count(os.sep) + (0 if root == p else 1)
            dirs.sort()
            if depth >= max_depth:
                dirs[:] = []
            if "samples.h5" in files or (root != p and os.path.basename(root).startswith(("orifice_", "fill"))
                                         and "summary.json" in files):
                folders.append(root)
            if "summary.json" in files:
                summ = read_json(os.path.join(root, "summary.json"))
                if isinstance(summ, dict) and isinstance(summ.get("runs"), list):
                    coll.sweep_summaries[os.path.abspath(root)] = summ
        for folder in folders:
            if folder in seen:
                continue
            seen.add(folder)
            run = load_run(folder)
            if run.stage == "fill" or run.name == "fill":
                coll.fill[run.sweep] = run
            else:
                coll.discharge.append(run)
    if not coll.discharge and not coll.fill:
        raise SampleFileError(f"{', '.join(paths)}: no run folders (no samples.h5) found")
    readable = [r for r in coll.discharge + list(coll.fill.values()) if r.samples is not None]
    if not readable:
        first = (coll.discharge + list(coll.fill.values()))[0]
        raise SampleFileError(f"no readable sample file: {first.error}")
    # sweep entries whose folder has no data (e.g. a run that failed before writing)
    have = {(r.sweep, round(r.orifice_diameter, 9)) for r in coll.discharge if math.isfinite(r.orifice_diameter)}
    for sweep, summ in coll.sweep_summaries.items():
        for entry in summ.get("runs", []):
            if not isinstance(entry, dict):
                continue
            try:
                od = round(float(entry.get("orifice_diameter")), 9)
            except (TypeError, ValueError):
                continue
            if (sweep, od) not in have:
                coll.missing.append(dict(sweep=sweep, orifice_diameter=od, status=entry.get("status", "missing")))
    coll.discharge.sort(key=lambda r: (r.sweep, r.orifice_diameter if math.isfinite(r.orifice_diameter) else 1e9))
    return coll
