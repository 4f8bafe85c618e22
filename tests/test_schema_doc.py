"""docs/hdf5-schema.md is enough to write a sample file: the document's tables and lists are
parsed (no tubeflow.core.schema, no SampleWriter), a discharge file with planted physics is written
with plain h5py from them, and postproc reads it back and recovers the planted numbers (ring
profiles through the ring kernel, the tube packing fraction, the flow rate). The document's
lists are also checked against tubeflow.core.schema (every attribute, status and axis it defines)."""
import math
import os
import re
import sys

import h5py
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.flowrate import analyse_flow_rate  # noqa: E402
from postproc.io import SampleFile  # noqa: E402
from postproc.packing import tube_packing_fraction  # noqa: E402
from postproc.profiles import analyse_ring_profiles  # noqa: E402
from postproc.velocity import ring_edges  # noqa: E402
from tubeflow.core import schema  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = open(os.path.join(ROOT, "docs", "hdf5-schema.md"), encoding="utf-8").read()


def _section(title: str) -> str:
    i = DOC.index(title)
    j = DOC.find("\n## ", i + len(title))
    return DOC[i: j if j > 0 else None]


def _names(cell: str):
    return re.findall(r"`([^`]+)`", cell)


def _table_rows(text: str, header: str):
    """Rows (lists of cells) of the markdown table whose header line starts with ``header``."""
    lines = text.splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith(header))
    rows = []
    for ln in lines[i + 2:]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip().strip("|").split("|")])
    return rows


def doc_layout():
    """Everything a writer needs, from the document alone."""
    root = [_names(r[0])[0] for r in _table_rows(_section("## Root attributes"), "| attr |")]
    version = int(re.search(r"currently (\d+)", _section("## Root attributes")).group(1))
    kind = re.search(r'`"([^"]+)"` — a reader rejects', DOC).group(1)
    geo = _section("## `/geometry`")
    geo_attrs = [n for r in _table_rows(geo, "| attribute |") for n in _names(r[0])]
    geo_sets = {n: r[1] for r in _table_rows(geo, "| dataset |") for n in _names(r[0])}
    prov = _section("## `/provenance`")
    prov_attrs = [n for n in _names(prov[prov.index("Attributes:"): prov.index("\n\n", prov.index("Attributes:"))])
                  if re.fullmatch(r"[a-z_0-9]+", n)]
    conv = _section("## Conventions")
    statuses = _names(conv[conv.index("Final statuses:"): conv.index("(docs/calibration.md)")])
    axes = re.findall(r"`(n_\w+)` = len\(`/geometry/(\w+)`\)", conv)
    body = DOC[DOC.index(schema.BEGIN): DOC.index(schema.END)]
    tables = {}
    for m in re.finditer(r"### `/(\w+)`\n\n(.*?)\n\n(\| column .*?)(?=\n\n|\Z)", body, re.S):
        cols = {}
        for r in _table_rows(m.group(3), "| column |"):
            cols[_names(r[0])[0]] = dict(dtype=r[1], unit=r[2], shape=r[3])
        tables[m.group(1)] = dict(doc=m.group(2).strip(), columns=cols)
    return dict(root=root, version=version, kind=kind, geo_attrs=geo_attrs, geo_sets=geo_sets, prov=prov_attrs,
                statuses=statuses, axes=dict(axes), tables=tables)


def test_document_lists_everything_the_schema_defines():
    lay = doc_layout()
    assert lay["root"] == list(schema.ROOT_ATTRS) and lay["version"] == schema.SCHEMA_VERSION
    assert lay["kind"] == schema.FILE_KIND
    assert set(lay["geo_attrs"]) == set(schema.GEOMETRY_ATTRS)
    assert set(lay["geo_sets"]) == set(schema.GEOMETRY_DATASETS)
    assert set(lay["prov"]) == set(schema.PROVENANCE_ATTRS)
    assert set(schema.STATUSES) - {"running"} <= set(lay["statuses"])
    assert lay["axes"] == dict(n_segments="wall_segment_z_lower", n_slabs="slab_z_lower", n_rings="ring_r_inner")
    assert set(lay["tables"]) == set(schema.TABLES)
    for t, spec in schema.TABLES.items():
        assert list(lay["tables"][t]["columns"]) == list(spec["columns"]), t
    # the facts a writer cannot guess
    flat = " ".join(DOC.split())
    for phrase in ("selected **by its centre** axially", "vertex k of every wall polygon", "missing attribute as 0",
                   "`feed_saturated`", "n_pending = n_present + n_discharged − n_reinserted − n_inserted",
                   "`down_crossings` / `up_crossings` are 0 in every row", "`estimate_start_time` (s since the orifice"):
        assert phrase in flat, phrase


DTYPES = dict(float64="f8", int64="i8", int32="i4", int8="i1")


def _write_from_document(path, lay, geo, arrays, prov, rows):
    """A sample file written from the parsed document only (plain h5py)."""
    widths = {ax: len(arrays[ds]) for ax, ds in lay["axes"].items()}
    with h5py.File(path, "w", libver="latest") as f:
        f.attrs.update(dict(schema_version=lay["version"], file_kind=lay["kind"], stage="discharge"))
        g = f.create_group("geometry")
        for k in lay["geo_attrs"]:
            g.attrs[k] = geo[k]
        for k, unit in lay["geo_sets"].items():
            g.create_dataset(k, data=np.asarray(arrays[k], dtype="f8")).attrs["unit"] = unit
        p = f.create_group("provenance")
        for k in lay["prov"]:
            p.attrs[k] = prov.get(k, "null")
        for t, spec in lay["tables"].items():
            grp = f.create_group(t)
            grp.attrs["doc"], grp.attrs["columns"] = spec["doc"], list(spec["columns"])
            data = rows.get(t, {})
            n = len(next(iter(data.values()))) if data else 0
            for c, col in spec["columns"].items():
                ax = re.fullmatch(r"\(n,\s*(n_\w+)?\)", col["shape"]).group(1)
                shape = (n,) if ax is None else (n, widths[ax])
                dt = h5py.string_dtype() if col["dtype"] == "str" else DTYPES[col["dtype"]]
                v = data.get(c)
                if v is None:
                    v = np.array([""] * n, dtype=object) if col["dtype"] == "str" else np.zeros(shape, dtype=dt)
                ds = grp.create_dataset(c, data=v, dtype=dt, maxshape=(None,) + shape[1:], chunks=True)
                ds.attrs["unit"] = col["unit"]
    return path


def test_a_file_written_from_the_document_is_read_by_postproc(tmp_path):
    lay = doc_layout()
    rng = np.random.default_rng(8)
    D, L, d, Do = 0.010, 0.030, 0.001, 0.005
    R = D / 2
    geo = S.geometry(tube_diameter=D, tube_length=L, orifice_diameter=Do, particle_diameter=d)
    edges = ring_edges(R, d)
    ra, attrs = S.ring_geometry(geo, edges, L / 3, 2 * L / 3)
    geo.update(attrs, polygon_sides=0)
    arrays = S.geometry_arrays(geo)
    arrays.update(ra)
    A, B, Y, Z = 0.05, 0.0, 0.004, 0.01
    phi_r = np.full(edges.size - 1, 0.6)
    v_r = S.ring_volume_average(lambda s: S.gaussian(s, A, B, Y, Z), edges[:-1], edges[1:], d / 2)
    ts = np.arange(400) * 0.005
    cols = S.ring_sample_arrays(ts.size, ra["ring_volume"], phi_r, v_r, rng, ar=0.6)
    m = S.particle_mass(d)
    W = 0.01
    tc = S.crossing_times(lambda t: W + 0 * t, 0.0, 2.0, m, rng, regular=0.5)
    oc = S.orifice_crossings(tc, m, Do, rng)
    slabs = S.slab_samples(ts, arrays, lambda z, t: 0.6 + 0 * z, lambda z, t: 0 * z, d)
    slabs.update(down_crossings=np.zeros_like(slabs["count"], dtype=np.int64),
                 up_crossings=np.zeros_like(slabs["count"], dtype=np.int64),
                 centreline_axial_velocity=np.zeros(slabs["count"].shape))
    dis = np.searchsorted(tc, ts)
    system = S.system_samples(ts, n_inserted=100000, discharged=dis)
    system["n_outside"] = np.zeros(ts.size, dtype=np.int64)
    rows = dict(ring_samples=S.ring_samples_table(ts, cols), orifice_crossings=oc, slab_samples=slabs,
                system_samples=system)
    prov = dict(parameters_json="{}", seed=1, dt=1e-5, stage="discharge", status="ok", stop_reason="synthetic",
                n_inserted=100000, estimate_start_time=0.0)
    path = _write_from_document(str(tmp_path / "samples.h5"), lay, geo, arrays, prov, rows)
    s = SampleFile(path)
    assert s.schema_version == schema.SCHEMA_VERSION and s.status == "ok" and s.polygon_sides == 0
    ring = analyse_ring_profiles(s)
    g = ring["gaussian"]
    for name, true in zip("ABYZ", (A, B, Y, Z)):
        assert abs(g[name] - true) <= 3 * g["ci95"][name] + 1e-9, (name, g[name], true, g["ci95"][name])
    assert ring["packing"]["area_averaged"] == pytest.approx(0.6, abs=3 * ring["packing"]["area_averaged_ci95"])
    assert tube_packing_fraction(s)["packing_fraction"] == pytest.approx(0.6, abs=1e-6)
    fr = analyse_flow_rate(s)
    assert abs(fr["mass_flow_rate"] - W) <= 3 * fr["mass_flow_rate_ci95"]
    assert math.isfinite(ring["characteristics"]["shear_band_thickness_d"])
