"""The tube scene's walls as one object: facets, the orifice, volumes, areas, what is outside.

Runs inside YADE.

:class:`TubeGeometry` wraps the pure :class:`tubeflow.core.domain.Domain` (heights, radii, segment
areas, slab volumes) and builds from it: the measuring tube as stacked ``facetCylinder`` bands
(one per wall segment, so per-segment wall forces are ``O.forces.f(id)`` summed over the band),
the straight head above it (recirculating feed) or the conical funnel (batch feed), and the
plug that closes the orifice during the fill. All facets are fixed and use the wall material;
ids are returned grouped by role (``tube_segments``, ``head``, ``funnel``, ``plug``, ``plate``)
so the samplers can read each group.

Polygon resolution: the tube and funnel are inscribed polygons with ``facets_per_circle``
sides (vertices on the nominal radius). The orifice hole's vertices sit on the radius that
gives the polygon the *area* of the nominal circle, R_o / sqrt(n sin(2 pi / n) / (2 pi)), so
the open area, which sets the flow rate, is exact.

A new scene geometry (a hopper, an inclined tube) is another small class with the same
methods: ``build``, ``insertion_points``, ``count_outside``, ``geometry_attrs``/``arrays``.
"""
from __future__ import annotations

import math
from typing import Dict, List, Optional

import numpy as np
from yade import O, geom
from yade.minieigenHP import Vector3

from tubeflow.core.domain import Domain
from tubeflow.core.insertion import lattice_points, wall_clearance_radius

WALL_COLOR = (0.6, 0.6, 0.7)
PLUG_COLOR = (0.9, 0.2, 0.2)
MIN_HOLE_SEGMENTS = 24


def area_preserving_radius(radius: float, n: int) -> float:
    """Vertex radius of a regular n-gon with the area of a circle of ``radius``."""
    return radius / math.sqrt(n * math.sin(2.0 * math.pi / n) / (2.0 * math.pi))


def orifice_hole(orifice_diameter: float, facets_per_circle: int):
    """(number of hole vertices, their radius) of the orifice polygon (area-preserving)."""
    n_hole = max(facets_per_circle, MIN_HOLE_SEGMENTS)
    return n_hole, area_preserving_radius(0.5 * orifice_diameter, n_hole)


def _add(facets) -> List[int]:
    return list(O.bodies.append(facets))


def all_wall_ids(walls: Dict[str, object]) -> List[int]:
    out = [i for seg in walls["tube_segments"] for i in seg]
    return out + list(walls.get("head", [])) + list(walls["funnel"]) + list(walls["plug"]) + list(walls["plate"])


class TubeGeometry:
    """Tube (+ head or funnel) + orifice plate of one parameter set."""

    def __init__(self, p, derived: Dict):
        self.domain = Domain.from_params(p, derived)
        self.n = int(p["facets_per_circle"])
        self.funnel_wall_angle = float(p["funnel_wall_angle"])
        self.particle_diameter = float(p["particle_diameter"])
        self.leak_tolerance = float(p["leak_tolerance"])

    # -- building -------------------------------------------------------------------------
    def build(self, wall_material: int) -> Dict[str, object]:
        """Tube segments + head or funnel + closed bottom disk. Returns the id groups."""
        dom, n = self.domain, self.n
        kw = dict(material=wall_material, color=WALL_COLOR, fixed=True, wire=True)
        segments = []
        lo, hi = dom.segment_edges()
        for z0, z1 in zip(lo, hi):
            segments.append(_add(geom.facetCylinder(center=Vector3(0, 0, 0.5 * (z0 + z1)), radius=dom.tube_radius,
                                                    height=z1 - z0, segmentsNumber=n, wallMask=4, **kw)))
        head: List[int] = []
        if dom.head_height > 0:
            head = _add(geom.facetCylinder(center=Vector3(0, 0, dom.tube_length + 0.5 * dom.head_height),
                                           radius=dom.tube_radius, height=dom.head_height, segmentsNumber=n,
                                           wallMask=4, **kw))
        funnel: List[int] = []
        if dom.funnel_height > 0:
            funnel = _add(geom.facetCone(center=Vector3(0, 0, dom.straight_top + 0.5 * dom.funnel_height),
                                         radiusTop=dom.funnel_radius, radiusBottom=dom.tube_radius,
                                         height=dom.funnel_height, segmentsNumber=n, wallMask=4, **kw))
        plug = _add(geom.facetPolygon(Vector3(0, 0, 0), dom.tube_radius, segmentsNumber=n,
                                      angleRange=(0, 2 * math.pi), radiusInner=0,
                                      material=wall_material, color=PLUG_COLOR, fixed=True, wire=False))
        walls = dict(tube_segments=segments, funnel=funnel, plug=plug, plate=[])
        if head:
            walls["head"] = head
        return walls

    def open_orifice(self, walls: Dict[str, object], orifice_diameter: float, wall_material: int) -> None:
        """Replace the plug by an annular plate with a central hole of ``orifice_diameter``."""
        for i in walls["plug"]:
            O.bodies.erase(i)
        walls["plug"] = []
        # the plate's outer edge matches the tube polygon only if both use n vertices; with more
        # hole vertices than tube vertices the plate reaches slightly beyond the tube wall instead.
        n_hole, r_in = orifice_hole(orifice_diameter, self.n)
        r_out = self.domain.tube_radius * (1.0 if n_hole == self.n else 1.02)
        walls["plate"] = _add(geom.facetPolygon(Vector3(0, 0, 0), r_out, segmentsNumber=n_hole,
                                                angleRange=(0, 2 * math.pi), radiusInner=r_in,
                                                material=wall_material, color=WALL_COLOR, fixed=True, wire=True))

    # -- particles and walls --------------------------------------------------------------
    def insertion_points(self, z_top: float, spacing_factor: float, jitter: float, rng: np.random.RandomState,
                         existing: Optional[np.ndarray] = None, gap: float = 0.02) -> np.ndarray:
        """Free lattice points (n, 3) between the plate and ``z_top`` (the thesis' lattice fill)."""
        return lattice_points(self.domain, self.particle_diameter, z_top, spacing_factor, jitter, self.n,
                              self.funnel_wall_angle, rng, existing, gap)

    def clearance_radius(self, z, radius: float, gap: float) -> np.ndarray:
        """Largest axis distance of a sphere centre at height z that clears the polygon walls."""
        return wall_clearance_radius(self.domain, np.asarray(z, float), radius, self.n, self.funnel_wall_angle, gap)

    def count_outside(self, pos: np.ndarray, radii: np.ndarray) -> int:
        """Particle centres beyond a wall by more than leak_tolerance * r, or far above the top."""
        dom = self.domain
        r = np.hypot(pos[:, 0], pos[:, 1])
        z = pos[:, 2]
        inside_z = (z >= 0.0) & (z <= dom.top)
        beyond = inside_z & (r > dom.wall_radius(np.clip(z, 0.0, dom.top)) + self.leak_tolerance * radii)
        above = z > dom.top + 10 * self.particle_diameter
        return int(np.count_nonzero(beyond | above))

    # -- description for the sample file --------------------------------------------------
    def arrays(self) -> Dict[str, np.ndarray]:
        dom = self.domain
        lo, hi = dom.segment_edges()
        e = dom.slab_edges()
        return dict(wall_segment_z_lower=lo, wall_segment_z_upper=hi, wall_segment_area=dom.segment_areas(),
                    slab_z_lower=e[:-1], slab_z_upper=e[1:], slab_volume=dom.slab_volumes())
