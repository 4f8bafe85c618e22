"""Target flow rates for the wall-friction tuning: a targets CSV, or the thesis' curve.

Target flow rates for the wall-friction tuning: read a targets CSV, or make one from the
thesis' Beverloo curve. Pure Python.

A targets CSV has ``#`` comment lines (free text: where the numbers come from) and a header
with at least ``orifice_diameter`` (m) and ``mass_flow_rate`` (kg/s); optional columns
``mass_flow_rate_ci95`` (kg/s, 0 = exact), ``particle_diameter`` (m) and ``tube_diameter``
(m), which the tuning loop checks against the scene it runs.

    /usr/bin/python3 -m calibration.targets --particle-diameter 0.001 --orifices 0.0045,0.0055 \\
        [--tube-diameter 0.010] [--C 0.75] [--k 1.5] [--phi 0.6] [--density 3934.06] --out FILE.csv

writes eq. 1 with the thesis' C = 0.75, k = 1.5 and rho_b = phi rho_p, phi = 0.6 (Ch. 5: one
Beverloo curve fitted the measured flow rates of every tube).
"""
from __future__ import annotations

import argparse
import csv
import os
import sys
from typing import Dict, List, Optional, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from tubeflow.core import cli  # noqa: E402
from tubeflow.core.params import ParameterError  # noqa: E402

from calibration.beverloo_fit import G, THESIS_C, THESIS_K, THESIS_PHI, beverloo_mass_flow_rate  # noqa: E402

REQUIRED = ("orifice_diameter", "mass_flow_rate")
OPTIONAL = ("mass_flow_rate_ci95", "particle_diameter", "tube_diameter")


def read_targets(path: str) -> Dict[str, object]:
    """Rows of a targets CSV (sorted by orifice) and its comment lines. Raises ParameterError."""
    if not os.path.exists(path):
        raise ParameterError(f"targets file {path!r} does not exist")
    comments: List[str] = []
    lines: List[str] = []
    with open(path) as fh:
        for line in fh:
            if line.lstrip().startswith("#"):
                comments.append(line.strip().lstrip("#").strip())
            elif line.strip():
                lines.append(line)
    reader = csv.DictReader(lines)
    cols = [c.strip() for c in (reader.fieldnames or [])]
    for c in REQUIRED:
        if c not in cols:
            raise ParameterError(f"targets file {path!r}: column {c!r} is missing (have {cols}; need "
                                 f"{', '.join(REQUIRED)}, optional {', '.join(OPTIONAL)})")
    rows = []
    for i, raw in enumerate(reader):
        row = {k.strip(): v for k, v in raw.items() if k is not None}
        out = {}
        for c in REQUIRED + OPTIONAL:
            if c in row and row[c] not in (None, ""):
                try:
                    out[c] = float(row[c])
                except ValueError:
                    raise ParameterError(f"targets file {path!r} row {i + 1}: {c} = {row[c]!r} is not a number")
        if out["orifice_diameter"] <= 0 or out["mass_flow_rate"] <= 0:
            raise ParameterError(f"targets file {path!r} row {i + 1}: orifice_diameter and mass_flow_rate must be "
                                 f"> 0 (allowed range (0, +inf)), got {out['orifice_diameter']!r}, "
                                 f"{out['mass_flow_rate']!r}")
        out.setdefault("mass_flow_rate_ci95", 0.0)
        rows.append(out)
    if not rows:
        raise ParameterError(f"targets file {path!r} has no data rows")
    rows.sort(key=lambda r: r["orifice_diameter"])
    return dict(rows=rows, comments=comments, path=os.path.abspath(path))


def check_against_scene(targets: Dict[str, object], p: Dict) -> None:
    """The targets must describe the scene's particles and tube (when the CSV says which)."""
    for r in targets["rows"]:
        d = r.get("particle_diameter")
        if d is not None and abs(d - p["particle_diameter"]) > 1e-9:
            raise ParameterError(f"targets file {targets['path']!r}: particle_diameter {d!r} m differs from the "
                                 f"scene's particle_diameter={p['particle_diameter']!r} m; make targets for this "
                                 f"scale (python3 -m calibration.targets)")
        D = r.get("tube_diameter")
        if D is not None and abs(D - p["tube_diameter"]) > 1e-9:
            raise ParameterError(f"targets file {targets['path']!r}: tube_diameter {D!r} m differs from the "
                                 f"scene's tube_diameter={p['tube_diameter']!r} m")


def beverloo_rows(orifices: Sequence[float], particle_diameter: float, tube_diameter: Optional[float] = None,
                  C: float = THESIS_C, k: float = THESIS_K, phi: float = THESIS_PHI, density: float = 3934.06,
                  g: float = G) -> List[Dict[str, float]]:
    rho_b = phi * density
    rows = []
    for do in sorted(orifices):
        if do <= k * particle_diameter:
            raise ParameterError(f"orifice {do!r} m is not wider than k d = {k * particle_diameter!r} m: eq. 1 gives "
                                 f"no flow (allowed range ({k * particle_diameter!r}, +inf) m)")
        row = dict(orifice_diameter=do, mass_flow_rate=float(beverloo_mass_flow_rate(do, C, k, rho_b,
                                                                                       particle_diameter, g)),
                   mass_flow_rate_ci95=0.0, particle_diameter=particle_diameter)
        if tube_diameter:
            row["tube_diameter"] = tube_diameter
        rows.append(row)
    return rows


def write_targets(path: str, rows: Sequence[Dict[str, float]], comments: Sequence[str]) -> None:
    cols = [c for c in REQUIRED + OPTIONAL if any(c in r for r in rows)]
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        fh.write(",".join(cols) + "\n")
        for r in rows:
            fh.write(",".join(repr(float(r[c])) if c in r else "" for c in cols) + "\n")
    os.replace(tmp, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m calibration.targets", description=__doc__.splitlines()[0])
    ap.add_argument("--particle-diameter", type=float, required=True)
    ap.add_argument("--orifices", required=True, help="comma-separated orifice diameters (m)")
    ap.add_argument("--tube-diameter", type=float, default=None)
    ap.add_argument("--C", type=float, default=THESIS_C)
    ap.add_argument("--k", type=float, default=THESIS_K)
    ap.add_argument("--phi", type=float, default=THESIS_PHI)
    ap.add_argument("--density", type=float, default=3934.06)
    ap.add_argument("--note", default="", help="an extra comment line")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    try:
        orifices = cli.number_list(a.orifices, "--orifices", positive=True)
        rows = beverloo_rows(orifices, a.particle_diameter, a.tube_diameter, a.C, a.k, a.phi, a.density)
    except (ValueError, ParameterError) as exc:
        print(f"calibration.targets: error: {exc}", file=sys.stderr)
        return 2
    comments = [
        f"Target mass flow rates from the thesis' Beverloo curve (eq. 1), not from new measurements:",
        f"W = C rho_b sqrt(g) (D_o - k d)^2.5 with C = {a.C}, k = {a.k}, rho_b = phi rho_p = {a.phi} * {a.density} "
        f"kg/m^3, g = {G} m/s^2, d = {a.particle_diameter} m.",
        "The thesis found this one curve through the measured flow rates of all its tubes (Ch. 5);",
        "phi = 0.6 is its mean packing fraction. Written by: python3 -m calibration.targets",
    ] + ([a.note] if a.note else [])
    write_targets(a.out, rows, comments)
    print(f"wrote {len(rows)} targets to {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
