"""``roi.json`` from the semantic PMI of a STEP AP242 file (``vpp roi PART``).

AP242 carries geometric tolerances as entities the software can read, not only as pictures. This
module reads them with a small parser of the file's ``#id = ENTITY(...);`` records (ISO 10303-21)
and follows, for each tolerance,

- its **type**: the entity type (``FLATNESS_TOLERANCE``, …) or, for a complex entity such as
  ``(GEOMETRIC_TOLERANCE(...) GEOMETRIC_TOLERANCE_WITH_DATUM_REFERENCE(...) POSITION_TOLERANCE())``,
  the subtype among its partial entities, mapped to DESIGN.md's ISO 1101 names (:data:`TYPE_NAMES`);
- its **magnitude**: a ``LENGTH_MEASURE_WITH_UNIT`` converted to mm through its unit
  (``SI_UNIT`` with prefix, or ``CONVERSION_BASED_UNIT`` such as the inch);
- its **toleranced shape aspect** down to faces: ``GEOMETRIC_ITEM_SPECIFIC_USAGE`` records tie a
  shape aspect to ``ADVANCED_FACE`` entities; a ``COMPOSITE_SHAPE_ASPECT`` (``ALL_AROUND_…``,
  derived aspects) has none of its own and is expanded through the ``SHAPE_ASPECT_RELATIONSHIP``
  records where it is the relating aspect;
- its **datum system**: ``DATUM_SYSTEM`` → ``DATUM_REFERENCE_COMPARTMENT`` (→
  ``DATUM_REFERENCE_ELEMENT`` for common datums) → ``DATUM``. A datum has faces of its own or is
  defined by the aspects related to it: its ``DATUM_FEATURE``, or datum targets whose
  ``FEATURE_FOR_DATUM_TARGET_RELATIONSHIP`` names the feature they sit on.

**STEP faces to vpp face ids.** A vpp face id is the 1-based index of the face in the order gmsh's
OpenCASCADE reader enumerates them (:mod:`vpp.simulation.part`). That order is, in the files tried
(the NIST CTC/FTC test cases, vpp's examples), the order of the ``ADVANCED_FACE`` references in the
solid's ``CLOSED_SHELL``, but nothing promises it. :func:`map_faces` therefore checks it: it reads
the shape with gmsh exactly as :func:`vpp.simulation.part.load_part` does (without meshing, a
fraction of a second) and compares, face by face, the B-rep vertices of each STEP face
(``VERTEX_POINT`` coordinates through its edge loops, in mm), the midpoints of its straight and
circular edges (which tell apart the two halves of a split cylinder, whose vertices are the same)
and its surface type with those of the gmsh face. When the order holds for every face the mapping
is the order (``order_verified``: so in all six files above, every point within 1 µm); otherwise
faces are matched on that same cost by an optimal assignment (tests/test_pmi.py shuffles the 187
faces of FTC-06 and gets the same mapping back).

The result follows DESIGN.md's ``roi.json`` exactly; what could not be resolved (a tolerance with
no faces, a datum with no faces, a face gmsh does not have) is returned in :class:`PmiResult` and
printed on stderr by :func:`main_roi`, never written into the file.
"""

from __future__ import annotations

import json
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vpp.errors import PartError, RoiError

# ---------------------------------------------------------------------------------------------
# ISO 10303-21 records


class Ref(int):
    """A reference ``#id`` to another record."""

    def __repr__(self) -> str:
        return f"#{int(self)}"


class Enum(str):
    """An enumeration value ``.NAME.`` (stored without the dots)."""


@dataclass(frozen=True)
class Typed:
    """A typed parameter such as ``LENGTH_MEASURE(0.5)``."""

    type: str
    value: Any


UNSET = None  # ``$``


class _Derived:
    """``*``: an attribute re-declared as derived in a subtype."""

    def __repr__(self) -> str:
        return "*"


DERIVED = _Derived()


@dataclass(frozen=True)
class Record:
    """One ``#id = ...;`` record.

    ``parts`` maps each entity type of the record to its attribute values: one type for a simple
    entity (all attributes, inherited ones first), several for a complex entity, each partial
    entity with its own attributes (ISO 10303-21 §12.2.5).
    """

    id: int
    parts: dict[str, tuple]

    @property
    def types(self) -> tuple[str, ...]:
        return tuple(self.parts)

    @property
    def type(self) -> str:
        """The entity type of a simple record; the types joined by ``+`` for a complex one."""
        return "+".join(self.parts)

    def has(self, *types: str) -> bool:
        return any(t in self.parts for t in types)

    @property
    def simple(self) -> bool:
        return len(self.parts) == 1

    def args(self, type: str | None = None) -> tuple:
        """Attributes of partial entity ``type`` (of the only one when None)."""
        if type is None:
            if len(self.parts) != 1:
                raise KeyError(f"#{self.id} is a complex entity ({self.type})")
            return next(iter(self.parts.values()))
        return self.parts[type]


_TOKEN = re.compile(r"""
    (?P<ws>\s+|/\*.*?\*/)
  | (?P<ref>\#\d+)
  | (?P<str>'(?:[^']|'')*')
  | (?P<bin>"[0-9A-Fa-f]*")
  | (?P<enum>\.[A-Za-z_][A-Za-z0-9_]*\.)
  | (?P<num>[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<kw>!?[A-Za-z_][A-Za-z0-9_]*)
  | (?P<sym>[(),=;$*])
  | (?P<bad>.)
""", re.VERBOSE | re.DOTALL)


def _tokens(text: str, source: str):
    for m in _TOKEN.finditer(text):
        kind = m.lastgroup
        if kind == "ws":
            continue
        if kind == "bad":
            line = text.count("\n", 0, m.start()) + 1
            raise PartError(f"{source}: STEP syntax error near line {line} of the DATA section: "
                            f"unexpected {m.group()!r}")
        yield kind, m.group()


class StepFile:
    """The DATA section of a STEP file as :class:`Record` objects, with a few look-ups.

    ``StepFile.read("part.stp").of_type("ADVANCED_FACE")`` lists the faces' record ids;
    ``step[id]`` is a :class:`Record`.
    """

    def __init__(self, records: dict[int, Record], source: str = "<memory>"):
        self.records = records
        self.source = source
        self._by_type: dict[str, list[int]] = {}
        for rid, rec in records.items():
            for t in rec.parts:
                self._by_type.setdefault(t, []).append(rid)

    @classmethod
    def read(cls, path: str | Path) -> "StepFile":
        path = Path(path)
        if not path.is_file():
            raise PartError(f"{path}: file not found")
        text = path.read_bytes().decode("latin-1", "replace")
        return cls.parse(text, str(path))

    @classmethod
    def parse(cls, text: str, source: str = "<memory>") -> "StepFile":
        if "ISO-10303-21" not in text[:4096]:
            raise PartError(f"{source}: not a STEP file (no ISO-10303-21 header)")
        m = re.search(r"^\s*DATA\s*(?:\([^;]*\))?\s*;", text, re.M)
        end = text.rfind("ENDSEC")
        if not m or end < m.end():
            raise PartError(f"{source}: the STEP file has no complete DATA section")
        return cls(_parse_records(text[m.end():end], source), source)

    def __getitem__(self, rid: int) -> Record:
        return self.records[int(rid)]

    def get(self, rid) -> Record | None:
        return self.records.get(int(rid)) if isinstance(rid, Ref) else None

    def of_type(self, type: str) -> list[int]:
        """Ids of records that are (or contain the partial entity) ``type``, in file order."""
        return list(self._by_type.get(type, ()))

    def is_a(self, rid, *types: str) -> bool:
        rec = self.get(rid)
        return rec is not None and rec.has(*types)


def _parse_records(data: str, source: str) -> dict[int, Record]:
    toks = list(_tokens(data, source))
    records: dict[int, Record] = {}
    i, n = 0, len(toks)

    def fail(at: int, what: str):
        near = " ".join(v for _, v in toks[max(0, at - 3):at + 3])
        raise PartError(f"{source}: STEP syntax error: {what} near {near[:80]!r}")

    def value(j: int):
        kind, text = toks[j]
        if kind == "ref":
            return Ref(int(text[1:])), j + 1
        if kind == "str":
            return text[1:-1].replace("''", "'"), j + 1
        if kind == "num":
            return (float(text) if any(c in text for c in ".eE") else int(text)), j + 1
        if kind == "enum":
            return Enum(text[1:-1]), j + 1
        if kind == "bin":
            return text, j + 1
        if text == "$":
            return UNSET, j + 1
        if text == "*":
            return DERIVED, j + 1
        if text == "(":
            return values(j + 1)
        if kind == "kw":  # typed parameter
            if j + 1 >= n or toks[j + 1][1] != "(":
                fail(j, f"expected '(' after {text}")
            inner, k = values(j + 2)
            return Typed(text, inner[0] if len(inner) == 1 else inner), k
        fail(j, f"unexpected {text!r}")

    def values(j: int):
        """Comma-separated values up to the matching ')'; returns (tuple, index after ')')."""
        out = []
        if j < n and toks[j][1] == ")":
            return (), j + 1
        while j < n:
            v, j = value(j)
            out.append(v)
            if j >= n:
                break
            sym = toks[j][1]
            j += 1
            if sym == ")":
                return tuple(out), j
            if sym != ",":
                fail(j - 1, f"expected ',' or ')', got {sym!r}")
        fail(n - 1, "unbalanced parentheses")

    while i < n:
        kind, text = toks[i]
        if kind != "ref" or i + 2 >= n or toks[i + 1][1] != "=":
            fail(i, "expected '#id ='")
        rid = int(text[1:])
        i += 2
        parts: dict[str, tuple] = {}
        if toks[i][0] == "kw":
            if toks[i + 1][1] != "(":
                fail(i, "expected '('")
            name = toks[i][1]
            args, i = values(i + 2)
            parts[name] = args
        elif toks[i][1] == "(":
            i += 1
            while i < n and toks[i][1] != ")":
                if toks[i][0] != "kw" or toks[i + 1][1] != "(":
                    fail(i, "expected a partial entity")
                name = toks[i][1]
                args, i = values(i + 2)
                parts[name] = args
            i += 1
        else:
            fail(i, "expected an entity")
        if i >= n or toks[i][1] != ";":
            fail(i, "expected ';'")
        i += 1
        records[rid] = Record(rid, parts)
    return records


# ---------------------------------------------------------------------------------------------
# units and measures

_SI_PREFIX_MM = {None: 1e3, "EXA": 1e21, "PETA": 1e18, "TERA": 1e15, "GIGA": 1e12, "MEGA": 1e9,
                 "KILO": 1e6, "HECTO": 1e5, "DECA": 1e4, "DECI": 1e2, "CENTI": 10.0, "MILLI": 1.0,
                 "MICRO": 1e-3, "NANO": 1e-6, "PICO": 1e-9, "FEMTO": 1e-12, "ATTO": 1e-15}


def unit_mm(step: StepFile, ref) -> float | None:
    """Millimetres per unit of the length unit ``ref`` (None when it is not a length unit)."""
    rec = step.get(ref)
    if rec is None:
        return None
    if "SI_UNIT" in rec.parts:
        args = rec.args("SI_UNIT")
        prefix, name = (args[-2], args[-1]) if len(args) >= 2 else (None, args[-1])
        if str(name).upper() != "METRE":
            return None
        return _SI_PREFIX_MM.get(prefix.upper() if isinstance(prefix, str) else None)
    if "CONVERSION_BASED_UNIT" in rec.parts:
        _name, factor = rec.args("CONVERSION_BASED_UNIT")[:2]
        return measure_mm(step, factor)
    return None


def _measure_parts(rec: Record):
    """(value, unit ref) of a MEASURE_WITH_UNIT record, simple or complex."""
    for t in ("MEASURE_WITH_UNIT", "LENGTH_MEASURE_WITH_UNIT", "UNCERTAINTY_MEASURE_WITH_UNIT"):
        if t in rec.parts and len(rec.args(t)) >= 2:
            return rec.args(t)[0], rec.args(t)[1]
    if rec.simple and len(rec.args()) >= 2 and isinstance(rec.args()[0], Typed):
        return rec.args()[0], rec.args()[1]
    return None, None


def measure_mm(step: StepFile, ref) -> float | None:
    """A length measure record (``LENGTH_MEASURE_WITH_UNIT`` …) in mm, or None."""
    rec = step.get(ref)
    if rec is None:
        return None
    value, unit = _measure_parts(rec)
    if isinstance(value, Typed):
        value = value.value
    if not isinstance(value, (int, float)):
        return None
    scale = unit_mm(step, unit)
    return None if scale is None else float(value) * scale


def geometry_unit_mm(step: StepFile, representation: int) -> float:
    """Millimetres per unit of a shape representation's coordinates (1 when the file says none)."""
    rec = step[representation]
    args = next(iter(rec.parts.values()))
    context = step.get(args[2]) if len(args) >= 3 else None
    if context is not None and "GLOBAL_UNIT_ASSIGNED_CONTEXT" in context.parts:
        for unit in context.args("GLOBAL_UNIT_ASSIGNED_CONTEXT")[0]:
            if step.is_a(unit, "LENGTH_UNIT"):
                scale = unit_mm(step, unit)
                if scale is not None:
                    return scale
    return 1.0


# ---------------------------------------------------------------------------------------------
# B-rep faces of the STEP file

#: STEP surface entity → the surface type gmsh reports for the face OpenCASCADE makes of it
#: (gmsh's ``GEntity::getTypeString``). Surfaces not listed are not compared.
SURFACE_TYPES = {
    "PLANE": "Plane", "CYLINDRICAL_SURFACE": "Cylinder", "CONICAL_SURFACE": "Cone",
    "SPHERICAL_SURFACE": "Sphere", "TOROIDAL_SURFACE": "Torus",
    "B_SPLINE_SURFACE": "BSpline surface", "B_SPLINE_SURFACE_WITH_KNOTS": "BSpline surface",
    "RATIONAL_B_SPLINE_SURFACE": "BSpline surface", "BEZIER_SURFACE": "Bezier surface",
    "SURFACE_OF_REVOLUTION": "Surface of Revolution",
}


@dataclass(frozen=True)
class StepFace:
    """One ``ADVANCED_FACE`` (or ``FACE_SURFACE``) of the solid.

    Attributes:
        entity: its record id in the STEP file.
        surface: the STEP type of its underlying surface (``PLANE``, ``CYLINDRICAL_SURFACE`` …).
        surface_entity: the record id of that surface.
        vertices: (k, 3) float64, mm: its B-rep vertices (each once), from its loops.
        midpoints: (e, 3) float64, mm: the midpoints of its straight and circular edges (the two
            halves of a split cylinder share their vertices but not these).
    """

    entity: int
    surface: str
    surface_entity: int
    vertices: np.ndarray
    midpoints: np.ndarray

    @property
    def points(self) -> np.ndarray:
        """(k + e, 3) vertices and edge midpoints: what :func:`map_faces` compares."""
        return np.concatenate([self.vertices, self.midpoints])


def step_faces(step: StepFile) -> list[StepFace]:
    """The solid's faces in the order its shells list them (solids, then shells, in file order).

    Faces are taken from every ``MANIFOLD_SOLID_BREP`` (outer shell, then the voids of a
    ``BREP_WITH_VOIDS``), then from shells of ``SHELL_BASED_SURFACE_MODEL`` records, each face once.
    Coordinates are converted to mm with the unit of the representation holding the solid.
    """
    scale = {}
    for rep in step.of_type("ADVANCED_BREP_SHAPE_REPRESENTATION") + step.of_type(
            "MANIFOLD_SURFACE_SHAPE_REPRESENTATION") + step.of_type("SHAPE_REPRESENTATION"):
        rec = step[rep]
        args = next(iter(rec.parts.values()))
        if len(args) >= 2 and isinstance(args[1], tuple):
            for item in args[1]:
                scale.setdefault(int(item), geometry_unit_mm(step, rep))
    shells: list[tuple[int, float]] = []
    for sid in step.of_type("MANIFOLD_SOLID_BREP"):
        rec = step[sid]
        s = scale.get(sid, 1.0)
        args = rec.args("MANIFOLD_SOLID_BREP") if "MANIFOLD_SOLID_BREP" in rec.parts else rec.args()
        shells.append((int(args[1]), s))
        if "BREP_WITH_VOIDS" in rec.parts:
            shells += [(int(v), s) for v in rec.args("BREP_WITH_VOIDS")[0]]
        elif rec.simple and len(args) > 2 and isinstance(args[2], tuple):
            shells += [(int(v), s) for v in args[2]]
    for mid in step.of_type("SHELL_BASED_SURFACE_MODEL"):
        s = scale.get(mid, 1.0)
        shells += [(int(v), s) for v in step[mid].args()[1]]
    faces, seen = [], set()
    for shell, s in shells:
        rec = step.get(Ref(shell))
        if rec is None:
            continue
        items = next(iter(rec.parts.values()))
        for fid in items[1] if len(items) > 1 and isinstance(items[1], tuple) else ():
            face = step.get(fid)
            if face is None or int(fid) in seen:
                continue
            seen.add(int(fid))
            faces.append(_step_face(step, face, s))
    return faces


def _step_face(step: StepFile, face: Record, scale: float) -> StepFace:
    args = next(iter(face.parts.values()))
    bounds, surface = args[1], args[2]
    surface_rec = step.get(surface)
    surface_type = next(iter(surface_rec.parts)) if surface_rec is not None else "?"
    if surface_rec is not None and not surface_rec.simple:  # complex B-spline surfaces
        surface_type = next((t for t in surface_rec.parts if t in SURFACE_TYPES), surface_type)
    vertices: dict[int, np.ndarray] = {}
    midpoints: dict[int, np.ndarray] = {}
    for bound in bounds:
        loop = step.get(step[bound].args()[1]) if step.get(bound) is not None else None
        if loop is None:
            continue
        if "VERTEX_LOOP" in loop.parts:
            v = int(loop.args("VERTEX_LOOP")[1])
            vertices.setdefault(v, _point(step, step[v].args()[1]))
            continue
        for edge in _loop_edges(step, loop):
            start, end = (int(v) for v in edge.args("EDGE_CURVE")[1:3])
            for v in (start, end):
                vertices.setdefault(v, _point(step, step[v].args()[1]))
            mid = _edge_midpoint(step, edge, vertices[start], vertices[end])
            if mid is not None:
                midpoints.setdefault(edge.id, mid)
    verts = np.array([p for p in vertices.values() if p is not None], float).reshape(-1, 3)
    mids = np.array(list(midpoints.values()), float).reshape(-1, 3)
    return StepFace(face.id, surface_type, int(surface) if isinstance(surface, Ref) else -1,
                    verts * scale, mids * scale)


def _point(step: StepFile, ref) -> np.ndarray | None:
    rec = step.get(ref)
    if rec is None or "CARTESIAN_POINT" not in rec.parts:
        return None
    return np.array(rec.args("CARTESIAN_POINT")[1], float)


def _direction(step: StepFile, ref) -> np.ndarray | None:
    rec = step.get(ref)
    if rec is None or "DIRECTION" not in rec.parts:
        return None
    d = np.array(rec.args("DIRECTION")[1], float)
    return d / np.linalg.norm(d)


def _loop_edges(step: StepFile, loop: Record) -> list[Record]:
    """The EDGE_CURVE records of an EDGE_LOOP (through its ORIENTED_EDGEs)."""
    if "EDGE_LOOP" not in loop.parts:
        return []
    out = []
    for oe in loop.args("EDGE_LOOP")[1]:
        rec = step.get(oe)
        while rec is not None and "ORIENTED_EDGE" in rec.parts:
            rec = step.get(rec.args("ORIENTED_EDGE")[3])
        if rec is not None and "EDGE_CURVE" in rec.parts:
            out.append(rec)
    return out


def _edge_midpoint(step: StepFile, edge: Record, start, end) -> np.ndarray | None:
    """The midpoint of a LINE or CIRCLE edge between its vertices (None for other curves)."""
    if start is None or end is None:
        return None
    _name, _v1, _v2, curve, same_sense = edge.args("EDGE_CURVE")[:5]
    rec = step.get(curve)
    while rec is not None and rec.has("SURFACE_CURVE", "SEAM_CURVE", "INTERSECTION_CURVE"):
        rec = step.get(next(iter(rec.parts.values()))[1])  # the 3D curve
    if rec is None:
        return None
    if "LINE" in rec.parts:
        return (start + end) / 2
    if "CIRCLE" not in rec.parts:
        return None
    _name, place, radius = rec.args("CIRCLE")[:3]
    prec = step.get(place)
    if prec is None or "AXIS2_PLACEMENT_3D" not in prec.parts:
        return None
    _pname, loc, axis, ref_dir = prec.args("AXIS2_PLACEMENT_3D")[:4]
    centre, z = _point(step, loc), _direction(step, axis)
    x = _direction(step, ref_dir) if isinstance(ref_dir, Ref) else None
    if centre is None or z is None:
        return None
    if x is None:
        x = np.cross(z, [1.0, 0, 0] if abs(z[0]) < 0.9 else [0, 1.0, 0])
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)

    def angle(p):
        v = p - centre
        return float(np.arctan2(v @ y, v @ x))

    a, b = angle(start), angle(end)
    if str(same_sense).upper() == "F":  # the edge runs against the circle's direction
        a, b = b, a
    sweep = (b - a) % (2 * np.pi)
    if sweep < 1e-9:  # a closed circle
        sweep = 2 * np.pi
    t = a + sweep / 2
    return centre + float(radius) * (np.cos(t) * x + np.sin(t) * y)


# ---------------------------------------------------------------------------------------------
# STEP faces → vpp face ids


@dataclass(frozen=True)
class FaceMap:
    """``ADVANCED_FACE`` record id → vpp face id, and the evidence for it.

    Attributes:
        ids: STEP face entity → vpp face id (1-based), for the faces that could be matched.
        order_verified: every STEP face in shell order matched the gmsh face of the same index
            (same B-rep vertices and edge midpoints within ``tol_mm``, same surface type), so
            ``ids`` is the shell order.
        n_step, n_part: faces in the STEP shells and faces gmsh enumerates.
        unmatched: STEP face entities no gmsh face matches.
        tol_mm: the distance under which two points are the same.
    """

    ids: dict[int, int]
    order_verified: bool
    n_step: int
    n_part: int
    unmatched: tuple[int, ...] = ()
    tol_mm: float = 1e-3


@dataclass(frozen=True)
class GmshFace:
    """What :func:`map_faces` compares of one face as gmsh reads it (coordinates in mm).

    Attributes:
        surface: gmsh's surface type ("Plane", "Cylinder", …).
        points: (k, 3) its B-rep vertices, then the parametric midpoints of its "Line" and
            "Circle" edges.
    """

    surface: str
    points: np.ndarray


def gmsh_faces(step_path: str | Path) -> list[GmshFace]:
    """Each face of the shape as gmsh reads it, in vpp face-id order.

    The shape is read as :func:`vpp.simulation.part.load_part` reads it (gmsh's OpenCASCADE
    importer, target unit mm) but not meshed: a fraction of a second.
    """
    import gmsh

    from vpp.simulation.part import _GMSH_LOCK  # one gmsh model per process

    out = []
    with _GMSH_LOCK:
        gmsh.initialize(readConfigFiles=False)
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            gmsh.option.setString("Geometry.OCCTargetUnit", "MM")
            gmsh.model.add("pmi")
            try:
                gmsh.model.occ.importShapes(str(step_path))
                gmsh.model.occ.synchronize()
            except Exception as exc:  # gmsh raises plain Exception with OCC's message
                raise PartError(f"{step_path}: the STEP file cannot be read ({exc})") from None
            midpoint = {}
            for _, tag in gmsh.model.getEntities(1):
                if gmsh.model.getType(1, tag) in ("Line", "Circle"):
                    lo, hi = gmsh.model.getParametrizationBounds(1, tag)
                    midpoint[tag] = np.asarray(gmsh.model.getValue(1, tag, [(lo[0] + hi[0]) / 2]))
            for _, tag in gmsh.model.getEntities(2):
                curves = gmsh.model.getBoundary([(2, tag)], combined=False, oriented=False)
                points = gmsh.model.getBoundary([(2, tag)], combined=False, oriented=False,
                                                recursive=True)
                xyz = [gmsh.model.getValue(0, p, []) for p in sorted({abs(p) for _, p in points})]
                xyz += [midpoint[c] for c in sorted({abs(c) for _, c in curves}) if c in midpoint]
                out.append(GmshFace(gmsh.model.getType(2, tag), np.array(xyz, float).reshape(-1, 3)))
        finally:
            gmsh.finalize()
    return out


def _cost(a: np.ndarray, b: np.ndarray, tol: float) -> tuple[int, int]:
    """(points of ``a`` not in ``b``, points of ``b`` not in ``a``)."""
    if len(a) == 0 or len(b) == 0:
        return len(a), len(b)
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return int(np.count_nonzero(d.min(axis=1) > tol)), int(np.count_nonzero(d.min(axis=0) > tol))


def map_faces(faces: list[StepFace], part_faces: list[GmshFace], tol_mm: float = 1e-3) -> FaceMap:
    """Match STEP faces to vpp faces (see the module docstring).

    The cost of pairing STEP face i with vpp face j is 1000 per point of i (vertex or edge
    midpoint) missing from j, 1 per extra point of j (OpenCASCADE adds vertices at degenerate
    poles of cones and spheres) and 500 for a different surface type. The shell order is taken
    when no face misses a point or changes type and none has more than two extra points;
    otherwise an optimal assignment on that cost, plus 1e-6 |i - j|, decides.
    """
    def cost(i: int, j: int) -> float:
        missing, extra = _cost(faces[i].points, part_faces[j].points, tol_mm)
        kind = SURFACE_TYPES.get(faces[i].surface)
        wrong = 500 if kind is not None and kind != part_faces[j].surface else 0
        return 1000.0 * missing + extra + wrong

    n, m = len(faces), len(part_faces)
    if n == m and all(cost(i, i) < 3 for i in range(n)):
        return FaceMap({f.entity: i + 1 for i, f in enumerate(faces)}, True, n, m, (), tol_mm)
    from scipy.optimize import linear_sum_assignment

    c = np.array([[cost(i, j) + 1e-6 * abs(i - j) for j in range(m)] for i in range(n)])
    rows, cols = linear_sum_assignment(c) if n and m else ((), ())
    ids = {faces[i].entity: int(j) + 1 for i, j in zip(rows, cols) if c[i, j] < 1000}
    unmatched = tuple(f.entity for f in faces if f.entity not in ids)
    return FaceMap(ids, False, n, m, unmatched, tol_mm)


# ---------------------------------------------------------------------------------------------
# geometric tolerances

#: STEP geometric tolerance entity → DESIGN.md's ISO 1101 type. Coaxiality is concentricity's
#: axis form; line profile has no name of its own in DESIGN.md and is scanned as a surface profile.
TYPE_NAMES = {
    "ANGULARITY_TOLERANCE": "angularity",
    "CIRCULAR_RUNOUT_TOLERANCE": "runout",
    "COAXIALITY_TOLERANCE": "concentricity",
    "CONCENTRICITY_TOLERANCE": "concentricity",
    "CYLINDRICITY_TOLERANCE": "cylindricity",
    "FLATNESS_TOLERANCE": "flatness",
    "LINE_PROFILE_TOLERANCE": "profile_of_surface",
    "PARALLELISM_TOLERANCE": "parallelism",
    "PERPENDICULARITY_TOLERANCE": "perpendicularity",
    "POSITION_TOLERANCE": "position",
    "ROUNDNESS_TOLERANCE": "circularity",
    "STRAIGHTNESS_TOLERANCE": "straightness",
    "SURFACE_PROFILE_TOLERANCE": "profile_of_surface",
    "SYMMETRY_TOLERANCE": "symmetry",
    "TOTAL_RUNOUT_TOLERANCE": "runout",
}
_RELATIONSHIPS = ("SHAPE_ASPECT_RELATIONSHIP", "SHAPE_ASPECT_DERIVING_RELATIONSHIP",
                  "FEATURE_FOR_DATUM_TARGET_RELATIONSHIP", "SHAPE_ASPECT_ASSOCIATIVITY",
                  "SHAPE_ASPECT_TRANSITION")
# aspects defined by the aspects related *to* them (their feature, their targets)
_DEFINED_BY_RELATING = ("DATUM", "DATUM_TARGET", "PLACED_DATUM_TARGET_FEATURE")


@dataclass(frozen=True)
class Tolerance:
    """One geometric tolerance as the STEP file states it.

    Attributes:
        entity: its record id.
        name: its name attribute ('' when the file gives none).
        step_type: the STEP subtype (``FLATNESS_TOLERANCE`` …; ``GEOMETRIC_TOLERANCE`` when none).
        type: the DESIGN.md type.
        tolerance_mm: magnitude in mm (None when the file gives none).
        faces: STEP face entities of the toleranced feature.
        datums: per datum reference, in the datum system's order, the STEP face entities.
        datum_labels: the datums' identification letters ('A', …), same order.
    """

    entity: int
    name: str
    step_type: str
    type: str
    tolerance_mm: float | None
    faces: tuple[int, ...]
    datums: tuple[tuple[int, ...], ...]
    datum_labels: tuple[str, ...]


class _Pmi:
    """Look-ups over one file's shape aspects."""

    def __init__(self, step: StepFile):
        self.step = step
        self.face_types = {"ADVANCED_FACE", "FACE_SURFACE"}
        # shape aspect → faces, from GEOMETRIC_ITEM_SPECIFIC_USAGE and its supertype
        # ITEM_IDENTIFIED_REPRESENTATION_USAGE (whose item may be a SET_REPRESENTATION_ITEM)
        self.gisu: dict[int, list[int]] = {}
        for t in ("GEOMETRIC_ITEM_SPECIFIC_USAGE", "ITEM_IDENTIFIED_REPRESENTATION_USAGE"):
            for rid in step.of_type(t):
                args = step[rid].args(t)
                if len(args) < 5 or not isinstance(args[2], Ref):
                    continue
                for it in _flatten(args[4]):
                    if step.is_a(it, *self.face_types):
                        self.gisu.setdefault(int(args[2]), []).append(int(it))
        self.down: dict[int, list[int]] = {}
        self.up: dict[int, list[int]] = {}
        for t in _RELATIONSHIPS:
            for rid in step.of_type(t):
                args = step[rid].args(t) if t in step[rid].parts else step[rid].args()
                if len(args) < 4:
                    continue
                relating, related = args[2], args[3]
                if isinstance(relating, Ref) and isinstance(related, Ref):
                    self.down.setdefault(int(relating), []).append(int(related))
                    self.up.setdefault(int(related), []).append(int(relating))

    def aspect_faces(self, ref, seen: set[int] | None = None) -> list[int]:
        """STEP face entities of a shape aspect (or of a dimension's aspects), in file order."""
        seen = set() if seen is None else seen
        rec = self.step.get(ref)
        if rec is None or rec.id in seen:
            return []
        seen.add(rec.id)
        if rec.has(*self.face_types):
            return [rec.id]
        if rec.has("DIMENSIONAL_SIZE"):
            return self.aspect_faces(rec.args("DIMENSIONAL_SIZE")[0], seen)
        if rec.has("DIMENSIONAL_LOCATION", "ANGULAR_LOCATION", "DIRECTED_DIMENSIONAL_LOCATION"):
            args = next(iter(rec.parts.values()))
            return self.aspect_faces(args[2], seen) + self.aspect_faces(args[3], seen)
        if rec.has("PRODUCT_DEFINITION_SHAPE"):
            return list(self.all_faces)
        if rec.id in self.gisu:
            return list(dict.fromkeys(self.gisu[rec.id]))
        first, second = (self.up, self.down) if rec.has(*_DEFINED_BY_RELATING) else (self.down, {})
        for links in (first, second):
            out: list[int] = []
            for other in links.get(rec.id, ()):
                out += self.aspect_faces(Ref(other), seen)
            if out:
                return list(dict.fromkeys(out))
        return []

    @property
    def all_faces(self) -> list[int]:
        return [f.entity for f in step_faces(self.step)]

    def datums(self, ref) -> list[tuple[str, int]]:
        """(label, DATUM record id) of a datum system or reference, in precedence order."""
        rec = self.step.get(ref)
        if rec is None:
            return []
        if rec.has("DATUM"):
            args = rec.args("DATUM")
            label = args[4] if len(args) > 4 and isinstance(args[4], str) else ""
            return [(label, rec.id)]
        if rec.has("DATUM_SYSTEM"):
            return [d for c in rec.args("DATUM_SYSTEM")[4] for d in self.datums(c)]
        for t in ("DATUM_REFERENCE_COMPARTMENT", "DATUM_REFERENCE_ELEMENT"):
            if rec.has(t):
                base = rec.args(t)[4]
                bases = base if isinstance(base, tuple) else (base,)
                return [d for b in bases for d in self.datums(b)]
        if rec.has("DATUM_REFERENCE"):  # AP242 edition 1 / AP214
            return self.datums(rec.args("DATUM_REFERENCE")[1])
        return []


def _flatten(value) -> list:
    """The references inside a value: a reference, a list, or a typed value such as
    ``SET_REPRESENTATION_ITEM((#1, #2))``."""
    if isinstance(value, Ref):
        return [value]
    if isinstance(value, Typed):
        return _flatten(value.value)
    if isinstance(value, tuple):
        return [r for v in value for r in _flatten(v)]
    return []


def _gt_fields(rec: Record):
    """(step type, name, magnitude ref, target ref, datum refs) of a geometric tolerance record."""
    subtype = next((t for t in rec.parts if t in TYPE_NAMES), "GEOMETRIC_TOLERANCE")
    base = rec.args("GEOMETRIC_TOLERANCE") if "GEOMETRIC_TOLERANCE" in rec.parts else rec.args(subtype)
    datums: tuple = ()
    if "GEOMETRIC_TOLERANCE_WITH_DATUM_REFERENCE" in rec.parts:
        datums = rec.args("GEOMETRIC_TOLERANCE_WITH_DATUM_REFERENCE")[0]
    elif rec.simple:
        datums = next((a for a in base[4:] if isinstance(a, tuple) and a
                       and all(isinstance(x, Ref) for x in a)), ())
    return subtype, base[0], base[2], base[3], datums


def is_geometric_tolerance(rec: Record) -> bool:
    return rec.has(*TYPE_NAMES) or "GEOMETRIC_TOLERANCE" in rec.parts


def tolerances(step: StepFile) -> list[Tolerance]:
    """Every geometric tolerance of the file, in file order."""
    pmi = _Pmi(step)
    out = []
    for rid in sorted(step.records):
        rec = step[rid]
        if not is_geometric_tolerance(rec):
            continue
        subtype, name, magnitude, target, datum_refs = _gt_fields(rec)
        labelled = [d for ref in datum_refs for d in pmi.datums(ref)]
        out.append(Tolerance(
            entity=rid, name=name if isinstance(name, str) else "", step_type=subtype,
            type=TYPE_NAMES.get(subtype, "surface"), tolerance_mm=measure_mm(step, magnitude),
            faces=tuple(pmi.aspect_faces(target)),
            datums=tuple(tuple(pmi.aspect_faces(Ref(d))) for _, d in labelled),
            datum_labels=tuple(label for label, _ in labelled)))
    return out


# ---------------------------------------------------------------------------------------------
# roi.json


@dataclass(frozen=True)
class PmiResult:
    """What :func:`extract_pmi` found.

    Attributes:
        roi: the ``roi.json`` content (DESIGN.md's format, nothing else).
        tolerances: every geometric tolerance of the file, in file order.
        face_map: STEP faces → vpp face ids, with its evidence.
        problems: one line per thing that could not be resolved (a tolerance left out because it
            has no faces, a datum without faces, a face the part does not have).
    """

    roi: dict
    tolerances: list[Tolerance]
    face_map: FaceMap
    problems: list[str] = field(default_factory=list)


def extract_pmi(step_path: str | Path, part=None) -> PmiResult:
    """Read a STEP AP242 file's geometric tolerances and turn them into a ROI.

    One spec per geometric tolerance: name from the tolerance's name (``_2``, ``_3`` … appended
    where names repeat, as the segments of a composite tolerance do), type per :data:`TYPE_NAMES`,
    faces and datums as vpp face ids (datums in precedence order), ``tolerance_mm`` in mm.

    Args:
        step_path: the STEP file.
        part: the :class:`~vpp.simulation.part.Part` meshed from that file, if at hand; its face
            count is checked against the file's.

    Raises:
        PartError: the file is missing or not a readable STEP file.
        RoiError: it carries no geometric tolerance whose faces can be found, or ``part`` was not
            meshed from it.
    """
    step_path = Path(step_path)
    step = StepFile.read(step_path)
    faces = step_faces(step)
    face_map = map_faces(faces, gmsh_faces(step_path))
    if part is not None and len(part.faces) != face_map.n_part:
        raise RoiError(f"{step_path}: the part has {len(part.faces)} faces, the STEP file "
                       f"{face_map.n_part}; mesh the part from this file")
    tols = tolerances(step)
    problems = [f"STEP face #{e} matches no face of the part" for e in face_map.unmatched]
    specs, names = [], set()
    for tol in tols:
        label = f"{tol.name or tol.type} (#{tol.entity})"
        ids = sorted({face_map.ids[f] for f in tol.faces if f in face_map.ids})
        if not ids:
            problems.append(f"{label}: left out, no face of the part found for its toleranced "
                            "feature")
            continue
        datums: list[int] = []
        for letter, dfaces in zip(tol.datum_labels, tol.datums):
            mapped = [face_map.ids[f] for f in dfaces if f in face_map.ids]
            if not mapped:
                problems.append(f"{label}: datum {letter or '?'}: no face found (datums set by "
                                "point or curve targets have none)")
            datums += [f for f in mapped if f not in datums]
        name = _unique(tol.name or f"{tol.type}_{tol.entity}", names)
        spec: dict[str, Any] = {"name": name, "type": tol.type, "faces": ids}
        if datums:
            spec["datums"] = datums
        if tol.tolerance_mm is not None and tol.tolerance_mm > 0:
            spec["tolerance_mm"] = round(tol.tolerance_mm, 9)
        specs.append(spec)
    if not specs:
        raise RoiError(f"{step_path}: the STEP file carries no geometric tolerance (semantic PMI) "
                       f"with faces vpp can find ({len(tols)} tolerances read); write roi.json by hand")
    roi = {"required_coverage": 0.95, "specs": specs}
    return PmiResult(roi, tols, face_map, problems)


def roi_from_step(step_path: str | Path, part=None) -> dict:
    """The ``roi.json`` content for a STEP AP242 file (see :func:`extract_pmi`)."""
    return extract_pmi(step_path, part).roi


def main_roi(step_path: str | Path, out_path: str | Path | None = None, err=None) -> PmiResult:
    """``vpp roi PART``: write ``roi.json`` to ``out_path`` (stdout when None).

    A one-line summary and each unresolved item go to ``err`` (stderr by default), never into the
    file. Errors are raised as :class:`PartError` / :class:`RoiError` for the command line.
    """
    err = sys.stderr if err is None else err
    result = extract_pmi(step_path)
    text = dump_roi(result.roi)
    if out_path is None:
        sys.stdout.write(text)
    else:
        Path(out_path).write_text(text, encoding="utf-8")
    fm = result.face_map
    how = "shell order verified" if fm.order_verified else "matched by geometry"
    print(f"{step_path}: {len(result.roi['specs'])} specs from {len(result.tolerances)} geometric "
          f"tolerances; {len(fm.ids)} of {fm.n_step} STEP faces mapped to vpp faces ({how})",
          file=err)
    for line in result.problems:
        print(f"{step_path}: {line}", file=err)
    print(f"{step_path}: every spec asks {result.roi['required_coverage']:.0%} of each of its faces, datums "
          "included (the PMI says nothing of coverage): give a spec its own required_coverage where less "
          "will do (the walls of a bore, a datum seen in part)", file=err)
    return result


def dump_roi(roi: dict) -> str:
    """``roi.json`` text: indented, with each list of face ids on one line."""
    text = json.dumps(roi, indent=2)
    return re.sub(r'(?<=[^\\]": )\[\s*([-\d.eE+,\s]*?)\s*\]',
                  lambda m: "[" + re.sub(r",\s*", ", ", m.group(1).strip()) + "]", text) + "\n"


def _unique(name: str, taken: set[str]) -> str:
    out, k = name, 2
    while out in taken:
        out, k = f"{name}_{k}", k + 1
    taken.add(out)
    return out

