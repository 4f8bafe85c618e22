"""Facet geometry of the domain: funnel, tube (stacked wall segments), orifice plate, plug.

Runs inside YADE. All facets are fixed, use the wall material, and their ids are returned
grouped by role so the scene can read per-segment wall forces (``O.forces.f(id)``) and
contacts (``O.interactions.withBody(id)``).

Polygon resolution: the tube and funnel are inscribed polygons with ``facets_per_circle``
sides (vertices on the nominal radius). The orifice hole's vertices sit on the radius that
gives the polygon the *area* of the nominal circle, R_o / sqrt(n sin(2 pi / n) / (2 pi)), so
the open area, which sets the flow rate, is exact.
"""
from __future__ import annotations

import math
from typing import Dict, List

from yade import O, geom
from yade.minieigenHP import Vector3

from .domain import Domain

WALL_COLOR = (0.6, 0.6, 0.7)
PLUG_COLOR = (0.9, 0.2, 0.2)


def area_preserving_radius(radius: float, n: int) -> float:
    """Vertex radius of a regular n-gon with the area of a circle of ``radius``."""
    return radius / math.sqrt(n * math.sin(2.0 * math.pi / n) / (2.0 * math.pi))


MIN_HOLE_SEGMENTS = 24


def orifice_hole(orifice_diameter: float, facets_per_circle: int):
    """(number of hole vertices, their radius) of the orifice polygon (area-preserving)."""
    n_hole = max(facets_per_circle, MIN_HOLE_SEGMENTS)
    return n_hole, area_preserving_radius(0.5 * orifice_diameter, n_hole)


def _add(facets) -> List[int]:
    return list(O.bodies.append(facets))


def build_walls(domain: Domain, facets_per_circle: int, wall_material: int) -> Dict[str, object]:
    """Tube segments + funnel + closed bottom disk. Returns the id groups."""
    n = facets_per_circle
    kw = dict(material=wall_material, color=WALL_COLOR, fixed=True, wire=True)
    segments = []
    lo, hi = domain.segment_edges()
    for z0, z1 in zip(lo, hi):
        segments.append(_add(geom.facetCylinder(center=Vector3(0, 0, 0.5 * (z0 + z1)),
                                                radius=domain.tube_radius, height=z1 - z0,
                                                segmentsNumber=n, wallMask=4, **kw)))
    funnel = _add(geom.facetCone(center=Vector3(0, 0, domain.tube_length + 0.5 * domain.funnel_height),
                                 radiusTop=domain.funnel_radius, radiusBottom=domain.tube_radius,
                                 height=domain.funnel_height, segmentsNumber=n, wallMask=4, **kw))
    plug = add_plug(domain, n, wall_material)
    return dict(tube_segments=segments, funnel=funnel, plug=plug, plate=[])


def add_plug(domain: Domain, n: int, wall_material: int) -> List[int]:
    """A closed disk over the whole tube cross-section at z = 0 (the orifice is plugged)."""
    return _add(geom.facetPolygon(Vector3(0, 0, 0), domain.tube_radius, segmentsNumber=n,
                                  angleRange=(0, 2 * math.pi), radiusInner=0,
                                  material=wall_material, color=PLUG_COLOR, fixed=True, wire=False))


def open_orifice(walls: Dict[str, object], domain: Domain, orifice_diameter: float, n: int,
                 wall_material: int) -> None:
    """Replace the plug by an annular plate with a central hole of ``orifice_diameter``."""
    for i in walls["plug"]:
        O.bodies.erase(i)
    walls["plug"] = []
    # the plate's outer edge matches the tube polygon only if both use n vertices; with more
    # hole vertices than tube vertices the plate reaches slightly beyond the tube wall instead.
    n_hole, r_in = orifice_hole(orifice_diameter, n)
    if n_hole == n:
        ids = _add(geom.facetPolygon(Vector3(0, 0, 0), domain.tube_radius, segmentsNumber=n,
                                     angleRange=(0, 2 * math.pi), radiusInner=r_in,
                                     material=wall_material, color=WALL_COLOR, fixed=True, wire=True))
    else:
        ids = _add(geom.facetPolygon(Vector3(0, 0, 0), domain.tube_radius * 1.02, segmentsNumber=n_hole,
                                     angleRange=(0, 2 * math.pi), radiusInner=r_in,
                                     material=wall_material, color=WALL_COLOR, fixed=True, wire=True))
    walls["plate"] = ids


def all_wall_ids(walls: Dict[str, object]) -> List[int]:
    out = [i for seg in walls["tube_segments"] for i in seg]
    return out + list(walls["funnel"]) + list(walls["plug"]) + list(walls["plate"])
