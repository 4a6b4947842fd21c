"""Generate the example parts shipped in ``vpp/data/examples/``.

Four parts in the spirit of the paper's workpieces (60-120 mm overall, machined features) are
built with gmsh's OpenCASCADE kernel (``gmsh.model.occ``):

- ``pocket``:   a 100 x 70 x 30 mm block with a filleted rectangular pocket, a blind bore in the
                pocket floor and four through holes;
- ``stair``:    a 100 x 60 x 34 mm block with four steps of different heights, a fillet in one
                step's inner corner, a chamfer on the top step and a through hole on the second step;
- ``cylinder``: a 90 x 90 x 12 mm base plate carrying a 50 mm boss (fillet at its root, chamfer at
                its top), a coaxial 24 mm bore and four bolt holes;
- ``car``:      a free-form, car-like body of about 110 x 50 x 36 mm lofted through six closed
                B-spline sections, with a flat bottom and four wheel arches.

Each part is one solid whose bottom face lies on z = 0, centred at x = y = 0. For each part the
script writes, into ``vpp/data/examples/<name>/``:

- ``part.step``:   the solid;
- ``roi.json``:    3-5 GPS specifications (DESIGN.md, "ROI") whose face ids are the 1-based
                   positions of the faces in ``gmsh.model.getEntities(2)`` after re-importing
                   ``part.step`` in a fresh gmsh session. The ids are found by re-importing the STEP
                   and selecting faces geometrically (type, centre of mass, bounding box, normal),
                   never from construction tags, so they are the ids the STEP reader gives. No spec
                   names the bottom face: the part sits on it;
- ``config.json``: a scan configuration with the scanner 219 mm (the middle of the Gocator
                   3210's range) above the part's top, looking straight down, above the part's
                   centre, at the default exposure of 500 us.

Run it as ``.venv/bin/python scripts/make_examples.py``; it is deterministic (apart from the
timestamp that the STEP header carries) and prints what it wrote.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import gmsh
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT_DIR = ROOT / "vpp" / "data" / "examples"

#: Distance from the scanner (projector centre) to the part's top, along scanner +z: the middle of
#: the Gocator 3210-like preset's 164-274 mm measurement range.
STANDOFF_MM = 219.0
EXPOSURE_US = 500
REQUIRED_COVERAGE = 0.95
#: Each spec's required coverage: 80 % of what the reality twin acquires at all of the spec's
#: weakest face (its faces and datums) with 96 scans from the 24 reachable candidate poses that see
#: those faces best, rounded down to 5 % (1 % below 5 %), at most 95 %: `python
#: benchmarks/twin_reach.py PART` (rule: `required_from_reach`; measured values in
#: benchmarks/results/twin_reach_PART.json). Glossy milled aluminium is acquired almost only where
#: a pose sees it near its specular direction: the top faces fully, vertical faces, bores and the
#: car's arches only in part (2.5-48 %), so 95 % of them is what no plan can acquire
#: (the top-level default, 0.95, stays for specs added by hand).
REQUIRED = {
    "pocket": {"top_flatness": 0.8, "pocket_floor_parallelism": 0.8, "pocket_profile": 0.05,
               "hole_position": 0.05, "side_perpendicularity": 0.05},
    "stair": {"top_step_flatness": 0.8, "step_parallelism": 0.8, "riser_perpendicularity": 0.1,
              "hole_position": 0.05, "edge_profile": 0.05},
    "cylinder": {"boss_cylindricity": 0.05, "boss_perpendicularity": 0.05, "bore_concentricity": 0.05,
                 "bolt_hole_position": 0.05, "boss_top_parallelism": 0.8},
    "car": {"upper_body_profile": 0.3, "flank_profile": 0.3, "wheel_arch_position": 0.02,
            "nose_parallelism": 0.15, "tail_flatness": 0.3},
}
TOL = 1e-3  # geometric tolerance (mm) when selecting faces

occ = gmsh.model.occ


# --------------------------------------------------------------------------------------------
# Construction helpers
# --------------------------------------------------------------------------------------------


def _curves_in_box(vol: int, xmin, ymin, zmin, xmax, ymax, zmax) -> list[int]:
    """Curves of volume ``vol`` whose bounding box lies inside the given box (tolerance TOL)."""
    occ.synchronize()
    faces = gmsh.model.getBoundary([(3, vol)], combined=False, oriented=False)
    curves = sorted({t for _, t in gmsh.model.getBoundary(faces, combined=False, oriented=False)})
    out = []
    for c in curves:
        bx = occ.getBoundingBox(1, c)
        if (bx[0] >= xmin - TOL and bx[1] >= ymin - TOL and bx[2] >= zmin - TOL
                and bx[3] <= xmax + TOL and bx[4] <= ymax + TOL and bx[5] <= zmax + TOL):
            out.append(c)
    return out


@contextlib.contextmanager
def _quiet_stdout():
    """Silence file descriptor 1 (C++ libraries write to it directly) for the block."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _single_volume(dimtags) -> int:
    vols = [t for d, t in dimtags if d == 3]
    if len(vols) != 1:
        raise RuntimeError(f"expected one volume, got {dimtags}")
    return vols[0]


def _cylinder_along_y(xc: float, y0: float, zc: float, length: float, r: float) -> int:
    """A cylinder of radius ``r`` with axis along -y from (xc, y0, zc), seam at its bottom (-z).

    ``addCylinder`` puts the seam of its lateral face at +x; turning the z-axis cylinder so that the
    seam points down keeps the seam out of the part, so that a cut leaves one cylindrical face.
    """
    c = occ.addCylinder(0, 0, 0, 0, 0, length, r)
    occ.rotate([(3, c)], 0, 0, 0, 0, 0, 1, -math.pi / 2)  # seam +x -> -y
    occ.rotate([(3, c)], 0, 0, 0, 1, 0, 0, math.pi / 2)  # axis +z -> -y, seam -y -> -z
    occ.translate([(3, c)], xc, y0, zc)
    return c


# --------------------------------------------------------------------------------------------
# The parts
# --------------------------------------------------------------------------------------------


def build_pocket() -> int:
    """Block with a filleted rectangular pocket and holes.

    - block 100 x 70 x 30 mm (x in [-50, 50], y in [-35, 35], z in [0, 30]);
    - pocket 50 x 34 mm, 12 mm deep (floor at z = 18), vertical corner fillets R5, floor fillet R2;
    - blind bore Ø10, 8 mm deep, in the middle of the pocket floor (flat bottom at z = 10);
    - four through holes Ø8 at (±40, ±25).
    """
    block = occ.addBox(-50, -35, 0, 100, 70, 30)
    tool = occ.addBox(-25, -17, 18, 50, 34, 20)  # pocket tool, sticks out above the top
    occ.synchronize()
    vertical = [c for c in _curves_in_box(tool, -25, -17, 18, 25, 17, 38)
                if abs(occ.getBoundingBox(1, c)[5] - occ.getBoundingBox(1, c)[2]) > 1.0]
    tool = _single_volume(occ.fillet([tool], vertical, [5.0]))
    floor_edges = _curves_in_box(tool, -25, -17, 18, 25, 17, 18)
    tool = _single_volume(occ.fillet([tool], floor_edges, [2.0]))
    bore = occ.addCylinder(0, 0, 10, 0, 0, 9, 5.0)
    holes = [occ.addCylinder(x, y, -1, 0, 0, 32, 4.0) for x in (-40, 40) for y in (-25, 25)]
    out, _ = occ.cut([(3, block)], [(3, tool), (3, bore)] + [(3, h) for h in holes])
    return _single_volume(out)


def build_stair() -> int:
    """Stair-like block with four steps of different heights.

    - footprint 100 x 60 mm (x in [-50, 50], y in [-30, 30]), extruded from an x-z profile;
    - steps rising towards +x: tops at z = 8, 18, 26, 34 over x in [-50,-25], [-25,0], [0,25],
      [25,50]; risers at x = -25, 0, 25 face -x;
    - fillet R3 in the inner corner between the second step's top and the riser at x = 0;
    - 45° chamfer of 2 mm on the top step's outer edge (x = 50, z = 34);
    - through hole Ø10 in the second step at (-12.5, 0).
    """
    profile = [(-50, 0), (50, 0), (50, 34), (25, 34), (25, 26), (0, 26), (0, 18), (-25, 18),
               (-25, 8), (-50, 8)]
    pts = [occ.addPoint(x, -30, z) for x, z in profile]
    lines = [occ.addLine(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))]
    surf = occ.addPlaneSurface([occ.addCurveLoop(lines)])
    vol = _single_volume(occ.extrude([(2, surf)], 0, 60, 0))
    inner = _curves_in_box(vol, 0, -30, 18, 0, 30, 18)  # concave edge x = 0, z = 18
    vol = _single_volume(occ.fillet([vol], inner, [3.0]))
    outer = _curves_in_box(vol, 50, -30, 34, 50, 30, 34)  # convex edge x = 50, z = 34
    occ.synchronize()
    top = [t for _, t in occ.getEntitiesInBoundingBox(25 - TOL, -30 - TOL, 34 - TOL,
                                                       50 + TOL, 30 + TOL, 34 + TOL, 2)]
    vol = _single_volume(occ.chamfer([vol], outer, top, [2.0]))
    hole = occ.addCylinder(-12.5, 0, -1, 0, 0, 20, 5.0)
    out, _ = occ.cut([(3, vol)], [(3, hole)])
    return _single_volume(out)


def build_cylinder() -> int:
    """Square base plate with a cylindrical boss, a coaxial bore and bolt holes.

    - base plate 90 x 90 x 12 mm (x, y in [-45, 45], z in [0, 12]);
    - boss Ø50 from z = 12 to z = 50, fillet R3 at its root, 1.5 mm chamfer at its top;
    - coaxial through bore Ø24;
    - four through bolt holes Ø9 in the plate at (±33, ±33).
    """
    base = occ.addBox(-45, -45, 0, 90, 90, 12)
    boss = occ.addCylinder(0, 0, 12, 0, 0, 38, 25.0)
    vol = _single_volume(occ.fuse([(3, base)], [(3, boss)])[0])
    root = _curves_in_box(vol, -25, -25, 12, 25, 25, 12)  # circle where the boss meets the plate
    vol = _single_volume(occ.fillet([vol], root, [3.0]))
    rim = _curves_in_box(vol, -25, -25, 50, 25, 25, 50)
    occ.synchronize()
    top = [t for _, t in occ.getEntitiesInBoundingBox(-25 - TOL, -25 - TOL, 50 - TOL,
                                                       25 + TOL, 25 + TOL, 50 + TOL, 2)]
    vol = _single_volume(occ.chamfer([vol], rim, top, [1.5]))
    bore = occ.addCylinder(0, 0, -1, 0, 0, 52, 12.0)
    holes = [occ.addCylinder(x, y, -1, 0, 0, 14, 4.5) for x in (-33, 33) for y in (-33, 33)]
    out, _ = occ.cut([(3, vol)], [(3, bore)] + [(3, h) for h in holes])
    return _single_volume(out)


#: Car sections: (x, half width a, height h, roof half-width fraction r). Front at +x.
CAR_SECTIONS = [
    (-55.0, 20.0, 17.0, 0.55),  # tail
    (-40.0, 24.0, 26.0, 0.55),  # boot / rear window
    (-16.0, 25.0, 35.0, 0.50),  # roof
    (6.0, 25.0, 34.0, 0.52),    # windscreen top
    (26.0, 24.5, 22.0, 0.72),   # bonnet
    (55.0, 20.0, 14.0, 0.80),   # nose
]


def build_car() -> int:
    """Free-form car-like body.

    A loft (``occ.addThruSections``, cubic in x) through six closed sections in planes x = const.
    Each section is a wire of four curves: a straight bottom line on z = 0 (so the lofted bottom is
    flat), the right flank (cubic B-spline up to the belt line at 0.62 h), the upper body (B-spline
    over the roof/bonnet) and the left flank. The loft gives one face per section curve (bottom,
    right flank, upper body, left flank) plus two flat end faces (tail at x = -55, nose at x = 55).
    Four wheel arches (R8, axes along y at x = ±33, z = 1) are cut 8 mm deep into the flanks, each
    leaving a cylindrical arch and a flat inner wall (y = ±17).
    """
    wires = []
    for x, a, h, r in CAR_SECTIONS:
        zb = 0.62 * h  # belt line

        def p(y, z, x=x):
            return occ.addPoint(x, y, z)

        p_left, p_right = p(-a, 0), p(a, 0)
        belt_right, belt_left = p(0.98 * a, zb), p(-0.98 * a, zb)
        bottom = occ.addLine(p_left, p_right)
        right = occ.addBSpline([p_right, p(1.02 * a, 0.3 * zb), p(1.01 * a, 0.7 * zb), belt_right])
        upper = occ.addBSpline([belt_right, p(0.95 * a, zb + 0.5 * (h - zb)), p(r * a, h), p(0, h),
                                p(-r * a, h), p(-0.95 * a, zb + 0.5 * (h - zb)), belt_left])
        left = occ.addBSpline([belt_left, p(-1.01 * a, 0.7 * zb), p(-1.02 * a, 0.3 * zb), p_left])
        wires.append(occ.addWire([bottom, right, upper, left]))
    body = _single_volume(occ.addThruSections(wires, makeSolid=True, makeRuled=False, maxDegree=3))
    arches = []
    for xc in (-33.0, 33.0):
        arches.append(_cylinder_along_y(xc, 31.0, 1.0, 14.0, 8.0))   # y from 31 to 17
        arches.append(_cylinder_along_y(xc, -17.0, 1.0, 14.0, 8.0))  # y from -17 to -31
    out, _ = occ.cut([(3, body)], [(3, c) for c in arches])
    return _single_volume(out)


# --------------------------------------------------------------------------------------------
# Faces of the re-imported STEP
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Face:
    """One face of the re-imported STEP: ``id`` is its 1-based position in getEntities(2)."""

    id: int
    tag: int
    kind: str            # gmsh.model.getType(2, tag): "Plane", "Cylinder", "BSpline surface", ...
    com: np.ndarray      # centre of mass
    lo: np.ndarray       # bounding box min
    hi: np.ndarray       # bounding box max
    area: float
    normal: np.ndarray   # outward normal at the point nearest to the centre of mass

    def is_plane(self, n=None) -> bool:
        if self.kind != "Plane":
            return False
        return n is None or float(np.dot(self.normal, n)) > 1 - 1e-6

    def inside(self, lo, hi) -> bool:
        return bool(np.all(self.lo >= np.asarray(lo) - TOL) and np.all(self.hi <= np.asarray(hi) + TOL))

    def at_z(self, z) -> bool:
        return abs(self.lo[2] - z) < TOL and abs(self.hi[2] - z) < TOL


class Faces:
    """The faces of a STEP as the reader enumerates them, with geometric selectors."""

    def __init__(self, faces: list[Face], bbox: np.ndarray):
        self.faces = faces
        self.bbox = bbox  # xmin ymin zmin xmax ymax zmax, from the triangulation (tight)

    def pick(self, what: str, pred: Callable[[Face], bool], n: int) -> list[int]:
        ids = [f.id for f in self.faces if pred(f)]
        if len(ids) != n:
            raise RuntimeError(f"{what}: expected {n} face(s), found {ids}")
        return ids

    def one(self, what: str, pred: Callable[[Face], bool]) -> int:
        return self.pick(what, pred, 1)[0]


def read_faces(step: Path) -> Faces:
    """Re-import ``step`` in a fresh gmsh session and describe its faces in reader order."""
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        occ.importShapes(str(step))
        occ.synchronize()
        vols = gmsh.model.getEntities(3)
        if len(vols) != 1:
            raise RuntimeError(f"{step}: expected one volume, found {len(vols)}")
        faces = []
        for i, (_, tag) in enumerate(gmsh.model.getEntities(2), start=1):
            com = np.array(occ.getCenterOfMass(2, tag))
            box = np.array(occ.getBoundingBox(2, tag))
            uv = gmsh.model.getClosestPoint(2, tag, com.tolist())[1]
            n = np.array(gmsh.model.getNormal(tag, uv))
            faces.append(Face(i, tag, gmsh.model.getType(2, tag), com, box[:3], box[3:],
                              occ.getMass(2, tag), n / np.linalg.norm(n)))
        gmsh.option.setNumber("Geometry.OCCBoundsUseStl", 1)
        bbox = np.array(occ.getBoundingBox(*vols[0]))
        return Faces(faces, bbox)
    finally:
        gmsh.finalize()


def spec(name: str, type_: str, faces: list[int], datums: list[int] | None = None,
         tol: float | None = None) -> dict:
    s = {"name": name, "type": type_, "faces": sorted(faces)}
    if datums:
        s["datums"] = list(datums)
    if tol is not None:
        s["tolerance_mm"] = tol
    return s


# --------------------------------------------------------------------------------------------
# The ROIs, from the re-imported faces
# --------------------------------------------------------------------------------------------

UP, DOWN = np.array([0, 0, 1.0]), np.array([0, 0, -1.0])
XM, XP, YM = np.array([-1.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0, -1.0, 0])


def roi_pocket(F: Faces) -> list[dict]:
    top = F.one("top", lambda f: f.is_plane(UP) and f.at_z(30))
    side_x = F.one("side x=-50", lambda f: f.is_plane(XM) and abs(f.com[0] + 50) < TOL)
    side_y = F.one("side y=-35", lambda f: f.is_plane(YM) and abs(f.com[1] + 35) < TOL)
    side_xp = F.one("side x=+50", lambda f: f.is_plane(XP) and abs(f.com[0] - 50) < TOL)
    floor = F.one("pocket floor", lambda f: f.is_plane(UP) and f.at_z(18))
    bore = F.pick("blind bore", lambda f: f.inside((-5, -5, 10), (5, 5, 18)), 2)  # wall + bottom
    pocket = F.pick("pocket walls and fillets",
                    lambda f: f.inside((-25.5, -17.5, 18), (25.5, 17.5, 30))  # torus boxes are loose
                    and f.id not in (floor, top) and f.id not in bore,
                    4 + 4 + 8)  # 4 walls, 4 corner fillets, 4 + 4 floor fillets (cyl. + torus)
    holes = F.pick("through holes", lambda f: f.kind == "Cylinder" and abs(f.lo[2]) < TOL
                   and abs(f.hi[2] - 30) < TOL and abs(abs(f.com[0]) - 40) < 4.5, 4)
    # The x = ±50 sides are hardly acquired from the poses the default UR5e cell reaches, so the
    # y = -35 side carries the perpendicularity and serves as the second datum.
    del side_x, side_xp
    return [
        spec("top_flatness", "flatness", [top], tol=0.05),
        spec("pocket_floor_parallelism", "parallelism", [floor], [top], 0.05),
        spec("pocket_profile", "profile_of_surface", pocket, [top, side_y], 0.1),
        spec("hole_position", "position", holes + [b for b in bore if F.faces[b - 1].kind == "Cylinder"],
             [top, side_y], 0.1),
        spec("side_perpendicularity", "perpendicularity", [side_y], [top], 0.05),
    ]


def roi_stair(F: Faces) -> list[dict]:
    tops = {z: F.one(f"step top z={z}", lambda f, z=z: f.is_plane(UP) and f.at_z(z))
            for z in (8, 18, 26, 34)}
    risers = F.pick("risers", lambda f: f.is_plane(XM) and f.com[0] > -50 + TOL, 3)
    end = F.one("end face x=-50", lambda f: f.is_plane(XM) and abs(f.com[0] + 50) < TOL)
    front = F.one("front face y=-30", lambda f: f.is_plane(YM) and abs(f.com[1] + 30) < TOL)
    fillet = F.one("fillet", lambda f: f.kind == "Cylinder" and f.inside((-3, -30, 18), (0, 30, 21)))
    chamfer = F.one("chamfer", lambda f: f.is_plane(np.array([1.0, 0, 1.0]) / math.sqrt(2)))
    hole = F.one("hole", lambda f: f.kind == "Cylinder" and f.inside((-17.5, -5, 0), (-7.5, 5, 18)))
    return [
        spec("top_step_flatness", "flatness", [tops[34]], tol=0.05),
        spec("step_parallelism", "parallelism", [tops[8], tops[18], tops[26]], [tops[34]], 0.05),
        spec("riser_perpendicularity", "perpendicularity", risers, [tops[34]], 0.05),
        spec("hole_position", "position", [hole], [tops[34], front, end], 0.1),
        spec("edge_profile", "profile_of_surface", [fillet, chamfer], [tops[34], end], 0.1),
    ]


def roi_cylinder(F: Faces) -> list[dict]:
    base_top = F.one("base top", lambda f: f.is_plane(UP) and f.at_z(12))
    boss_top = F.one("boss top", lambda f: f.is_plane(UP) and f.at_z(50))
    boss = F.one("boss", lambda f: f.kind == "Cylinder" and abs(f.hi[0] - 25) < TOL
                 and f.lo[2] > 12 and f.hi[2] < 50)
    bore = F.one("bore", lambda f: f.kind == "Cylinder" and abs(f.hi[0] - 12) < TOL)
    holes = F.pick("bolt holes", lambda f: f.kind == "Cylinder" and abs(abs(f.com[0]) - 33) < TOL
                   and abs(abs(f.com[1]) - 33) < TOL, 4)
    return [
        spec("boss_cylindricity", "cylindricity", [boss], tol=0.03),
        spec("boss_perpendicularity", "perpendicularity", [boss], [base_top], 0.05),
        spec("bore_concentricity", "concentricity", [bore], [boss], 0.05),
        spec("bolt_hole_position", "position", holes, [base_top, boss], 0.1),
        spec("boss_top_parallelism", "parallelism", [boss_top], [base_top], 0.05),
    ]


def roi_car(F: Faces) -> list[dict]:
    tail = F.one("tail", lambda f: f.is_plane(XM) and abs(f.com[0] + 55) < TOL)
    nose = F.one("nose", lambda f: f.is_plane(XP) and abs(f.com[0] - 55) < TOL)
    upper = F.one("upper body", lambda f: f.kind.startswith("BSpline") and f.com[2] > 15)
    flanks = F.pick("flanks", lambda f: f.kind.startswith("BSpline") and abs(f.com[1]) > 15, 2)
    arches = F.pick("wheel arches", lambda f: f.kind == "Cylinder", 4)
    return [
        spec("upper_body_profile", "profile_of_surface", [upper], [tail], 0.2),
        spec("flank_profile", "profile_of_surface", flanks, [tail], 0.2),
        spec("wheel_arch_position", "position", arches, [tail], 0.3),
        spec("nose_parallelism", "parallelism", [nose], [tail], 0.1),
        spec("tail_flatness", "flatness", [tail], tol=0.05),
    ]


PARTS = {
    "pocket": (build_pocket, roi_pocket),
    "stair": (build_stair, roi_stair),
    "cylinder": (build_cylinder, roi_cylinder),
    "car": (build_car, roi_car),
}


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def scan_config(bbox: np.ndarray) -> dict:
    """Scanner straight above the part's centre, STANDOFF_MM above its top, looking down.

    Scanner +x = part +x, scanner +z = part -z (so scanner +y = part -y).
    """
    cx = round(0.5 * (bbox[0] + bbox[3]), 3) + 0.0
    cy = round(0.5 * (bbox[1] + bbox[4]), 3) + 0.0
    cz = round(float(bbox[5]) + STANDOFF_MM, 3)
    return {
        "T_part_scanner": [[1.0, 0.0, 0.0, cx], [0.0, -1.0, 0.0, cy], [0.0, 0.0, -1.0, cz],
                           [0.0, 0.0, 0.0, 1.0]],
        "exposure_us": EXPOSURE_US,
    }


def write_json(path: Path, obj) -> None:
    """Indented JSON with each list of numbers on one line (matrix rows, face ids)."""
    text = json.dumps(obj, indent=2)
    text = re.sub(r"\[\s*([-0-9.eE,\s]*?)\s*\]",
                  lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]", text)
    path.write_text(text + "\n")


def make(name: str, out_dir: Path = OUT_DIR) -> dict:
    """Build part ``name``, write its STEP, then re-import it to write roi.json and config.json."""
    build, roi = PARTS[name]
    folder = out_dir / name
    folder.mkdir(parents=True, exist_ok=True)
    step = folder / "part.step"
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add(name)
        vol = build()
        occ.synchronize()
        # keep only the solid: drop stray construction entities, if any
        keep = set(gmsh.model.getBoundary([(3, vol)], combined=False, oriented=False,
                                          recursive=True)) | {(3, vol)}
        stray = [dt for dt in gmsh.model.getEntities() if dt not in keep]
        if stray:
            occ.remove(stray, recursive=True)
            occ.synchronize()
        with tempfile.TemporaryDirectory(dir=folder) as tmp:  # write, then move into place
            tmp_step = Path(tmp) / "part.step"
            with _quiet_stdout():  # OpenCASCADE's STEP writer prints statistics on fd 1
                gmsh.write(str(tmp_step))
            os.replace(tmp_step, step)
    finally:
        gmsh.finalize()

    faces = read_faces(step)
    specs = roi(faces)
    for s in specs:
        s["required_coverage"] = REQUIRED[name][s["name"]]
        for fid in s["faces"] + s.get("datums", []):
            f = faces.faces[fid - 1]
            if f.com[2] < 1e-6 and abs(f.normal[2]) > 0.999:
                raise RuntimeError(f"{name}: spec {s['name']} names the bottom face {fid}")
    write_json(folder / "roi.json", {"required_coverage": REQUIRED_COVERAGE, "specs": specs})
    write_json(folder / "config.json", scan_config(faces.bbox))
    return {"name": name, "folder": folder, "faces": faces, "specs": specs,
            "step_bytes": step.stat().st_size}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT_DIR,
                        help="folder to write the examples into (default: vpp/data/examples)")
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"parts to make (default: all of {', '.join(PARTS)})")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in PARTS]
    if unknown:
        parser.error(f"unknown part(s) {', '.join(unknown)}; choose from {', '.join(PARTS)}")
    t0 = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.names or list(PARTS):
        r = make(name, args.out)
        b = r["faces"].bbox.round(1) + 0.0  # + 0.0: no "-0.0"
        folder = r["folder"]
        if folder.resolve().is_relative_to(Path.cwd()):
            folder = folder.resolve().relative_to(Path.cwd())
        print(f"{folder}/part.step   {len(r['faces'].faces)} faces, {r['step_bytes'] / 1024:.0f} KiB, "
              f"bbox [{b[0]:.1f}, {b[3]:.1f}] x [{b[1]:.1f}, {b[4]:.1f}] x [{b[2]:.1f}, {b[5]:.1f}] mm")
        print(f"{folder}/roi.json    " + ", ".join(
            f"{s['name']} ({s['type']}: {s['faces']}" + (f" | {s['datums']}" if "datums" in s else "")
            + ")" for s in r["specs"]))
        print(f"{folder}/config.json scanner {STANDOFF_MM:g} mm above the top, looking down")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
