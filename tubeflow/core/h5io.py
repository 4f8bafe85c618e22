"""Appendable, crash-tolerant writer for sample files (layout: :mod:`tubeflow.core.schema`).

Plain h5py, no YADE. Files are written in HDF5's single-writer/multiple-reader (SWMR) mode:
every table is created up front, rows are buffered in memory and appended + flushed at each
sample, so a reader (``postproc``) can open a file that is still being written, and a killed
run leaves a consistent file holding everything up to its last flush.

Resuming: :meth:`SampleWriter.open_for_resume` truncates every table to the lengths stored
in a checkpoint row and appends from there, so the resumed file has no gaps or duplicates.
"""
from __future__ import annotations

import json
import os
from typing import Dict, Iterable, Optional

import h5py
import numpy as np

from tubeflow.core import schema
from tubeflow.core.runfiles import CorruptFileError, raise_if_unwritable

_STR = h5py.string_dtype(encoding="utf-8")


def _dtype(name: str):
    return _STR if name == "str" else np.dtype(name)


class SampleWriter:
    """Write one run's sample file.

    Parameters
    ----------
    path : output file (``samples.h5``)
    stage : ``"fill"`` or ``"discharge"`` (or a calibration stage name)
    n_segments, n_slabs, n_rings : second-axis lengths of the per-segment / per-slab / per-ring columns
    tables : the table names to create (default: all of :data:`schema.TABLES`)
    """

    def __init__(self, path: str, stage: str, n_segments: int, n_slabs: int,
                 geometry: Dict[str, object], geometry_arrays: Dict[str, np.ndarray],
                 provenance: Dict[str, object], tables: Optional[Iterable[str]] = None,
                 _resume_file: Optional[h5py.File] = None, n_rings: int = 0):
        self.path = path
        self.n_segments, self.n_slabs, self.n_rings = int(n_segments), int(n_slabs), int(n_rings)
        self.tables = list(tables or schema.SCENE_TABLES)
        if not self.n_rings:          # no radial rings configured: no (zero-width) ring table
            self.tables = [t for t in self.tables if t != "ring_samples"]
        self._buffers: Dict[str, Dict[str, list]] = {t: {c: [] for c in schema.TABLES[t]["columns"]}
                                                     for t in self.tables}
        self._committed: Dict[str, int] = {}
        self._numeric = {t: {c for c, spec in schema.TABLES[t]["columns"].items() if spec[0] != "str"} for t in self.tables}
        if _resume_file is not None:
            self.f = _resume_file
            return
        tmp = path + ".creating"
        f = h5py.File(tmp, "w", libver="latest")
        f.attrs["schema_version"] = schema.SCHEMA_VERSION
        f.attrs["file_kind"] = schema.FILE_KIND
        f.attrs["stage"] = stage
        g = f.create_group("geometry")
        for k, v in geometry.items():
            g.attrs[k] = v
        for k, arr in geometry_arrays.items():
            ds = g.create_dataset(k, data=np.asarray(arr, dtype=float))
            ds.attrs["unit"] = schema.GEOMETRY_DATASETS.get(k, "")
        p = f.create_group("provenance")
        for k, v in provenance.items():
            p.attrs[k] = v if v is not None else "null"
        p.attrs["status"] = "running"
        for t in self.tables:
            spec = schema.TABLES[t]
            grp = f.create_group(t)
            grp.attrs["doc"] = spec["doc"]
            grp.attrs["columns"] = list(spec["columns"])
            for c, (dt, unit, doc) in spec["columns"].items():
                width = self._width(t, c)
                shape, maxshape = ((0,), (None,)) if width is None else ((0, width), (None, width))
                chunks = (1024,) if width is None else (max(1, min(1024, 65536 // max(width, 1))), width)
                ds = grp.create_dataset(c, shape=shape, maxshape=maxshape, dtype=_dtype(dt),
                                        chunks=chunks)
                ds.attrs["unit"] = unit
                if doc:
                    ds.attrs["doc"] = doc
        f.close()
        os.replace(tmp, path)
        self.f = h5py.File(path, "r+", libver="latest")
        self.f.swmr_mode = True

    # -- construction ---------------------------------------------------------------
    def _width(self, table: str, column: str) -> Optional[int]:
        if (table, column) in schema.PER_SEGMENT:
            return self.n_segments
        if (table, column) in schema.PER_SLAB:
            return self.n_slabs
        if (table, column) in schema.PER_RING:
            return self.n_rings
        return None

    @classmethod
    def open_for_resume(cls, path: str, table_lengths: Dict[str, int], fix: str = "") -> "SampleWriter":
        """Reopen ``path``, cut every table back to ``table_lengths`` (from a checkpoint row).

        The file is checked read-only first (:func:`check_for_resume`): one that HDF5 cannot
        open (truncated) or whose tables are shorter than the checkpoint's lengths raises
        :class:`tubeflow.core.runfiles.CorruptFileError` (``fix``: what to do) before anything is
        changed; a read-only folder or a full disk raises :class:`tubeflow.core.runfiles.StateError`."""
        check_for_resume(path, table_lengths, fix)
        try:
            f = h5py.File(path, "r+", libver="latest")
        except OSError as exc:
            raise_if_unwritable(exc, path)
            # a writer killed in SWMR mode leaves the "open for write" flag set: copy the file
            # (readable in SWMR read mode) into a clean one, then reopen
            try:
                _rewrite_after_crash(path)
                f = h5py.File(path, "r+", libver="latest")
            except OSError as exc2:
                raise_if_unwritable(exc2, path)
                raise
        tables = [t for t in schema.TABLES if t in f]
        nseg = f["wall_samples/normal_force"].shape[1] if "wall_samples" in f else 0
        nslab = f["slab_samples/count"].shape[1] if "slab_samples" in f else 0
        nring = f["ring_samples/count"].shape[1] if "ring_samples" in f else 0
        for t in tables:
            n = int(table_lengths.get(t, 0))
            for c in schema.TABLES[t]["columns"]:
                ds = f[t][c]
                if ds.shape[0] < n:
                    f.close()
                    raise ValueError(f"{path}: table {t}/{c} has {ds.shape[0]} rows, checkpoint says {n}")
                ds.resize((n,) + ds.shape[1:])
        f["provenance"].attrs["status"] = "running"
        f.flush()
        f.swmr_mode = True
        return cls(path, stage=str(f.attrs["stage"]), n_segments=nseg, n_slabs=nslab, geometry={},
                   geometry_arrays={}, provenance={}, tables=tables, _resume_file=f, n_rings=nring)

    # -- appending --------------------------------------------------------------------------
    def add_row(self, table: str, **values) -> None:
        """Buffer one row; every value is checked against its column's type before any is kept."""
        buf = self._buffers[table]
        if set(values) != set(buf):
            missing = set(buf) - set(values)
            extra = set(values) - set(buf)
            raise KeyError(f"table {table}: missing columns {sorted(missing)}, unknown {sorted(extra)}")
        numeric = self._numeric[table]
        for c, v in values.items():
            if not (c in numeric and type(v) in _PLAIN_NUMBERS):     # the per-crossing rows: plain floats/ints
                _check_value(table, c, v)
        for c, v in values.items():
            buf[c].append(v)

    def add_rows(self, table: str, **columns) -> None:
        """Append several rows at once: each value is a sequence of equal length."""
        buf = self._buffers[table]
        if set(columns) != set(buf):
            raise KeyError(f"table {table}: columns {sorted(columns)} != {sorted(buf)}")
        lengths = {len(v) for v in columns.values()}
        if len(lengths) > 1:
            raise ValueError(f"table {table}: columns of unequal length {lengths}")
        for c, v in columns.items():
            buf[c].extend(list(v))

    def pending(self, table: str) -> int:
        return len(next(iter(self._buffers[table].values())))

    def table_lengths(self) -> Dict[str, int]:
        """Rows on disk per table (call after :meth:`flush`)."""
        return {t: int(self.f[t][next(iter(schema.TABLES[t]["columns"]))].shape[0]) for t in self.tables}

    def flush(self) -> None:
        """Append every table's buffered rows to disk, one table at a time, all-or-nothing.

        Each table's columns are written to the rows ``[n_disk, n_disk + n_new)`` where
        ``n_disk`` is the table's committed length; the buffers are cleared only after every
        column of the table is written. A flush that fails part-way (an HDF5 error, a bad value)
        therefore leaves the buffers intact, and the next flush rewrites the same rows: the
        columns of a table never end up with different lengths.
        """
        for t, buf in self._buffers.items():
            lengths = {c: len(rows) for c, rows in buf.items()}
            n_new = max(lengths.values()) if lengths else 0
            if n_new == 0:
                continue
            if len(set(lengths.values())) > 1:
                raise RuntimeError(f"table {t}: buffered columns of unequal length {lengths}")
            n_disk = self._committed_rows(t)
            for c, rows in buf.items():
                ds = self.f[t][c]
                ds.resize((n_disk + n_new,) + ds.shape[1:])
                if ds.dtype.kind == "O":
                    ds[n_disk:n_disk + n_new] = np.array(rows, dtype=object)
                else:
                    ds[n_disk:n_disk + n_new] = np.asarray(rows, dtype=ds.dtype)
            for rows in buf.values():
                rows.clear()
            self._committed[t] = n_disk + n_new
        self.f.flush()

    def _committed_rows(self, table: str) -> int:
        """Rows of ``table`` fully written (every column); the shortest column on first use."""
        if table not in self._committed:
            self._committed[table] = min(int(self.f[table][c].shape[0]) for c in schema.TABLES[table]["columns"])
        return self._committed[table]

    def close(self, final_provenance: Optional[Dict[str, object]] = None) -> None:
        """Flush, leave SWMR mode, write the final status attributes, close."""
        if self.f is None:
            return
        self.flush()
        self.f.close()
        self.f = None
        if final_provenance:
            with h5py.File(self.path, "r+") as f:
                for k, v in final_provenance.items():
                    f["provenance"].attrs[k] = v if v is not None else "null"


#: value types that fit every numeric column without a check (bool is an int subclass, excluded by type())
_PLAIN_NUMBERS = (int, float, np.float64, np.int64)


def _check_value(table: str, column: str, value) -> None:
    """Raise a clear error if ``value`` cannot be stored in ``table/column``."""
    dt = schema.TABLES[table]["columns"][column][0]
    if dt == "str":
        if not isinstance(value, (str, bytes)):
            raise TypeError(f"table {table}, column {column}: expected a string, got {type(value).__name__} {value!r}")
        return
    try:
        np.asarray(value, dtype=np.dtype(dt))
    except (TypeError, ValueError) as exc:
        raise TypeError(f"table {table}, column {column}: value {value!r} is not {dt}: {exc}") from None


def check_for_resume(path: str, table_lengths: Dict[str, int], fix: str = "") -> None:
    """Refuse, before anything is written, a sample file a resume cannot append to: missing,
    not openable by HDF5 (truncated, as by a kill or a full disk during a flush), of another
    schema version, or with a table shorter than the checkpoint's ``table_lengths``. Raises
    :class:`tubeflow.core.runfiles.CorruptFileError` naming the file and what is wrong."""
    fix = fix or "move or delete the run folder to run this case again"
    if not os.path.isfile(path):
        raise CorruptFileError(f"{path} is missing (the checkpoint needs it to resume); {fix}")
    try:
        f = h5py.File(path, "r", swmr=True)
    except (OSError, ValueError):
        try:
            f = h5py.File(path, "r")
        except OSError as exc:
            raise CorruptFileError(f"{path} is corrupt: HDF5 cannot open it ({_first_line(exc)}); {fix}") from None
    with f:
        version = f.attrs.get("schema_version", -1)
        if int(version) != schema.SCHEMA_VERSION:
            raise CorruptFileError(f"{path}: schema_version {version} != {schema.SCHEMA_VERSION}: this version cannot "
                                   f"resume it; {fix}")
        for t in schema.TABLES:
            n = int(table_lengths.get(t, 0))
            if n and t not in f:
                raise CorruptFileError(f"{path} is corrupt: table {t} is missing, the checkpoint has {n} rows; {fix}")
            for c in (schema.TABLES[t]["columns"] if t in f else ()):
                try:
                    have = f[t][c].shape[0]
                    if 0 < n <= have:
                        f[t][c][n - 1]          # the last row the resume keeps: its chunk must read
                except (KeyError, OSError) as exc:
                    raise CorruptFileError(f"{path} is corrupt: {t}/{c} unreadable ({_first_line(exc)}); {fix}") from None
                if have < n:
                    raise CorruptFileError(f"{path} is corrupt: table {t}/{c} has {have} rows, the checkpoint "
                                           f"says {n}; {fix}")


def _first_line(exc: BaseException) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


def _rewrite_after_crash(path: str) -> None:
    """Copy a file whose SWMR writer was killed into a fresh file of the same content (to a
    temporary name, renamed over the original only once the copy is complete)."""
    tmp = path + ".repair"
    try:
        with h5py.File(path, "r", swmr=True) as src, h5py.File(tmp, "w", libver="latest") as dst:
            for k, v in src.attrs.items():
                dst.attrs[k] = v
            _copy_group(src, dst)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    os.replace(tmp, path)


def _copy_group(src: h5py.Group, dst: h5py.Group, table_lengths: Optional[Dict[str, int]] = None,
                compress: bool = False, table: Optional[str] = None) -> None:
    """Element-wise copy (HDF5's object copy crashes on files left open by a SWMR writer); with
    ``table_lengths`` every table of :data:`schema.TABLES` is cut to its length there (ValueError
    if it is shorter), with ``compress`` chunked datasets are gzipped."""
    for name, obj in src.items():
        if isinstance(obj, h5py.Group):
            g = dst.create_group(name)
            for k, v in obj.attrs.items():
                g.attrs[k] = v
            _copy_group(obj, g, table_lengths, compress, name if (table is None and name in schema.TABLES) else table)
            continue
        if table_lengths is not None and table is not None:
            n = int(table_lengths.get(table, 0))
            if obj.shape[0] < n:
                raise ValueError(f"{obj.file.filename}: table {table}/{name} has {obj.shape[0]} rows, "
                                 f"the checkpoint says {n}")
            data = obj[:n]
        else:
            data = obj[()]
        ds = dst.create_dataset(name, data=data, maxshape=obj.maxshape, chunks=obj.chunks, dtype=obj.dtype,
                                compression="gzip" if compress and obj.chunks is not None else None)
        for k, v in obj.attrs.items():
            ds.attrs[k] = v


def copy_for_resume(src_path: str, dst_path: str, table_lengths: Dict[str, int]) -> None:
    """A compact copy of a sample file as its checkpoint left it: every table of
    :data:`schema.TABLES` cut to ``table_lengths`` (rows written after the checkpoint are
    dropped, as :meth:`SampleWriter.open_for_resume` would drop them), everything else whole,
    gzip-compressed, still resizable. The source is read in SWMR mode, so a file a scene is
    writing yields a consistent copy. Written to ``dst_path + '.tmp'`` then renamed. Raises
    ValueError if a table is shorter than the checkpoint says."""
    tmp = dst_path + ".tmp"
    with h5py.File(src_path, "r", swmr=True) as src, h5py.File(tmp, "w", libver="latest") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        try:
            _copy_group(src, dst, table_lengths, compress=True)
        except BaseException:
            dst.close()
            os.remove(tmp)
            raise
    os.replace(tmp, dst_path)


def checkpoint_row(writer: SampleWriter, step: int, time: float, state_file: str) -> None:
    """Record a restart point (flushes first, so the stored lengths are on disk)."""
    writer.flush()
    lengths = writer.table_lengths()
    lengths["checkpoints"] = lengths.get("checkpoints", 0) + 1
    writer.add_row("checkpoints", step=step, time=time, state_file=state_file,
                   table_lengths=json.dumps(lengths))
    writer.flush()
