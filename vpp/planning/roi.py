"""Regions of interest: GPS specifications and the faces they need scanned (``roi.json``).

A ROI is a list of specifications (DESIGN.md, "ROI"), each an ISO 1101 characteristic on some faces
of the part, measured against datums that are faces too. The planner must cover, for every spec,
``required_coverage`` of each face's area; the ROI as a whole is the union of all specs' faces and
datums.

Format::

    {
      "required_coverage": 0.95,            # optional, default 0.95, in (0, 1]
      "specs": [
        {
          "name": "top_flatness",           # unique
          "type": "flatness",               # one of TYPES
          "faces": [3, "top"],              # face ids or face names …
          "at": [[10.0, 5.0, 20.0]],        # … and/or points in the part frame (mm)
          "datums": [5, "base", {"at": [0, 0, -1]}],   # optional, same selectors
          "tolerance_mm": 0.05,             # optional, > 0
          "required_coverage": 0.9          # optional, in (0, 1]
        }
      ]
    }

**Selectors.** A face id is an integer the part has (``vpp info PART`` lists them). A name selects
every face the STEP file gives that name. A point selects the face nearest to it, by distance from
the point to the part's triangles; it must lie within :data:`AT_MAX_MM` of the part, and not on an
edge, where two faces are equally near. ``at`` takes a list of points or a single point
``[x, y, z]``. In ``datums`` each entry is a face id, a face name or an object ``{"at": [x, y, z]}``
(one point), so that one list can mix the three. Datums keep their order (primary, secondary,
tertiary); faces are sorted. Repeated faces are kept once.

Every problem raises :class:`~vpp.errors.RoiError` with one line naming the file, the spec and what
was wrong: ``roi.json: spec 'top_flatness': faces: the part has no face 999; its faces are 1–29``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from vpp.errors import RoiError
from vpp.simulation.jsonio import Reader, _kind, load_json

#: ISO 1101 characteristics DESIGN.md names, and ``surface`` for plain scanning.
TYPES = ("flatness", "straightness", "circularity", "cylindricity", "profile_of_surface",
         "parallelism", "perpendicularity", "angularity", "position", "concentricity", "symmetry",
         "runout", "surface")
REQUIRED_COVERAGE = 0.95
SPEC_KEYS = frozenset({"name", "type", "faces", "at", "datums", "tolerance_mm", "required_coverage"})
#: The farthest a point of ``at`` may be from the part, mm.
AT_MAX_MM = 5.0
# Two faces closer to a point than this are equally near: the point is on their common edge.
_TIE_MM = 1e-6


@dataclass(frozen=True)
class Spec:
    """One GPS specification, its selectors resolved to face ids of a part.

    Attributes:
        name: unique within the ROI.
        type: one of :data:`TYPES`.
        faces: sorted face ids of the toleranced feature (never empty).
        datums: face ids of the datums, in precedence order.
        tolerance_mm: the tolerance value, mm, or None.
        required_coverage: fraction of each face's area to cover, in (0, 1].
    """

    name: str
    type: str
    faces: tuple[int, ...]
    datums: tuple[int, ...] = ()
    tolerance_mm: float | None = None
    required_coverage: float = REQUIRED_COVERAGE


@dataclass(frozen=True)
class Roi:
    """The specifications of one part.

    Attributes:
        specs: in file order.
        required_coverage: the default of specs that do not set their own.
        source: the file it was read from.
    """

    specs: tuple[Spec, ...]
    required_coverage: float = REQUIRED_COVERAGE
    source: str = "<memory>"

    @cached_property
    def faces(self) -> tuple[int, ...]:
        """Sorted union of every spec's faces and datums."""
        return tuple(sorted({f for s in self.specs for f in s.faces + s.datums}))

    def mask(self, part) -> np.ndarray:
        """(T,) bool: the part's triangles that belong to the ROI."""
        return part.face_mask(self.faces)

    def spec(self, name: str) -> Spec:
        for s in self.specs:
            if s.name == name:
                return s
        raise KeyError(name)

    def to_dict(self) -> dict:
        """The ``roi.json`` content (selectors written as face ids)."""
        specs = []
        for s in self.specs:
            d: dict[str, Any] = {"name": s.name, "type": s.type, "faces": list(s.faces)}
            if s.datums:
                d["datums"] = list(s.datums)
            if s.tolerance_mm is not None:
                d["tolerance_mm"] = s.tolerance_mm
            if s.required_coverage != self.required_coverage:
                d["required_coverage"] = s.required_coverage
            specs.append(d)
        return {"required_coverage": self.required_coverage, "specs": specs}


def load_roi(path: str | Path, part) -> Roi:
    """Read ``roi.json`` and resolve its selectors against ``part``.

    Raises:
        RoiError: the file is missing or malformed, does not follow the format, or names a face,
            name or point the part does not have.
    """
    return parse_roi(load_json(path, RoiError), part, str(path))


def parse_roi(obj: Any, part, source: str = "<memory>") -> Roi:
    """A :class:`Roi` from parsed JSON (see :func:`load_roi`)."""
    top = Reader(obj, source, RoiError)
    default = top.number("required_coverage", REQUIRED_COVERAGE, lo=0.0, lo_open=True, hi=1.0)
    raw_specs = top.raw("specs")
    top.finish()
    if not isinstance(raw_specs, list) or not raw_specs:
        what = "an empty list" if isinstance(raw_specs, list) else _kind(raw_specs)
        raise RoiError(f"{source}: key 'specs': expected a list of one or more specs, got {what}")
    faces = _Faces(part)
    specs, names = [], set()
    for i, raw in enumerate(raw_specs):
        spec = _parse_spec(raw, i, source, faces, default)
        if spec.name in names:
            raise RoiError(f"{source}: spec {spec.name!r} (specs[{i}]): the name is used by an "
                           "earlier spec (names must be unique)")
        names.add(spec.name)
        specs.append(spec)
    return Roi(tuple(specs), default, source)


def _parse_spec(raw: Any, index: int, source: str, faces: "_Faces", default: float) -> Spec:
    r = Reader(raw, f"{source}: specs[{index}]", RoiError)
    name = r.raw("name")
    if not isinstance(name, str) or not name.strip():
        r.fail("name", f"expected a non-empty string, got {_kind(name)}")
    r = Reader(raw, f"{source}: spec {name!r}", RoiError)
    r.raw("name")
    unknown = sorted(set(raw) - SPEC_KEYS)
    if unknown:
        r.fail(unknown[0], f"unknown key (a spec takes {', '.join(sorted(SPEC_KEYS))})")

    def fail(key: str, what: str):
        r.fail(key, what)

    kind = r.string("type", choices=TYPES)
    if not r.has("faces") and not r.has("at"):
        fail("", "needs 'faces' (face ids or names) and/or 'at' (points on the part)")
    selected: list[int] = []
    if r.has("faces"):
        items = r.raw("faces")
        if not isinstance(items, list):
            fail("faces", f"expected a list of face ids or names, got {_kind(items)}")
        for k, item in enumerate(items):
            selected += faces.select(item, lambda what, k=k: fail(f"faces[{k}]", what))
    if r.has("at"):
        points = _points(r.raw("at"), lambda what: fail("at", what))
        for k, p in enumerate(points):
            selected.append(faces.nearest(p, lambda what, k=k: fail(f"at[{k}]", what)))
    if not selected:
        fail("faces", "selects no faces (an empty list)")
    datums: list[int] = []
    if r.has("datums"):
        items = r.raw("datums")
        if not isinstance(items, list):
            fail("datums", f"expected a list of face ids, names or {{'at': [x, y, z]}} objects, "
                           f"got {_kind(items)}")
        for k, item in enumerate(items):
            where = f"datums[{k}]"
            if isinstance(item, dict):
                d = Reader(item, f"{source}: spec {name!r}", RoiError, where)
                point = d.array("at", (3,))
                d.finish()
                found = [faces.nearest(point, lambda what: fail(f"{where}.at", what))]
            elif isinstance(item, list):
                fail(where, f"expected a face id, a face name or {{'at': [x, y, z]}} (a datum picked by a point), "
                            f"got {_kind(item)}")
            else:
                found = faces.select(item, lambda what: fail(where, what))
            own = [f for f in found if f in selected]
            if own:
                # a datum is another feature than the toleranced one (ISO 5459)
                fail(where, f"face {own[0]} is one of the spec's own faces: a datum must be another face")
            datums += [f for f in found if f not in datums]
    tolerance = r.number("tolerance_mm", None, lo=0.0, lo_open=True)
    coverage = r.number("required_coverage", default, lo=0.0, lo_open=True, hi=1.0)
    r.finish()
    return Spec(name, kind, tuple(sorted(set(selected))), tuple(datums), tolerance, coverage)


def _points(value: Any, fail) -> np.ndarray:
    """(k, 3) points from ``[x, y, z]`` or ``[[x, y, z], …]``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        fail(f"expected a point [x, y, z] or a list of points, got {_kind(value)}")
    if arr.shape == (3,):
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0 or isinstance(value, str):
        got = _kind(value) if isinstance(value, str) else f"shape {'x'.join(map(str, arr.shape))}"
        fail(f"expected a point [x, y, z] or a list of points (k x 3), got {got}")
    if not np.all(np.isfinite(arr)):
        fail("expected finite coordinates, got NaN or infinity")
    return arr


class _Faces:
    """Resolves selectors against one part."""

    def __init__(self, part):
        self.part = part
        self.ids = {int(f) for f in part.faces}
        self.by_name: dict[str, list[int]] = {}
        for fid, fname in sorted(part.face_names.items()):
            self.by_name.setdefault(fname, []).append(int(fid))

    def select(self, item: Any, fail) -> list[int]:
        if isinstance(item, bool) or not isinstance(item, (int, str)):
            fail(f"expected a face id (integer) or a face name (string), got {_kind(item)}")
        if isinstance(item, int):
            if item not in self.ids:
                fail(f"the part has no face {item}; its faces are {_ranges(sorted(self.ids))}")
            return [item]
        if item not in self.by_name:
            if not self.by_name:
                fail(f"the part has no face named {item!r}; it names none of its faces "
                     "(select faces by id or by 'at' points)")
            known = sorted(self.by_name)
            shown = ", ".join(repr(n) for n in known[:8]) + (", …" if len(known) > 8 else "")
            fail(f"the part has no face named {item!r}; its names are {shown}")
        return list(self.by_name[item])

    def nearest(self, point: np.ndarray, fail) -> int:
        d = point_triangle_distance(point, self.part.corners)
        fids = self.part.face_ids
        order = np.argsort(d)
        best = int(order[0])
        if d[best] > AT_MAX_MM:
            fail(f"the point {_fmt(point)} is {d[best]:.3g} mm from the part (nearest: face "
                 f"{int(fids[best])}); a point must lie within {AT_MAX_MM:g} mm of a face")
        near = np.unique(fids[d <= d[best] + _TIE_MM])
        if len(near) > 1:
            fail(f"the point {_fmt(point)} is equally near faces "
                 f"{', '.join(str(int(f)) for f in near)} (on their common edge); move it onto "
                 "the face you mean")
        return int(fids[best])


def point_triangle_distance(point, corners: np.ndarray) -> np.ndarray:
    """(T,) distance from one point to each triangle, mm.

    Args:
        point: (3,) the point.
        corners: (T, 3, 3) triangle corners.

    The closest point on each triangle is found by the Voronoi-region tests of Ericson,
    *Real-Time Collision Detection*, §5.1.5, vectorised over triangles.
    """
    p = np.asarray(point, float)
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - b
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - c
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        q = a + ab * v[:, None] + ac * w[:, None]  # inside the face
        t_ab = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        t_ac = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        t_bc = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
    # later assignments take precedence over earlier ones:
    # Ericson's tests in reverse: vertex A, B, edge AB, vertex C, edge AC, edge BC, inside
    regions = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + (c - b) * t_bc[:, None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * t_ac[:, None]),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * t_ab[:, None]),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d1 <= 0) & (d2 <= 0), a),
    ]
    for mask, target in regions:
        q = np.where(mask[:, None], target, q)
    return np.linalg.norm(q - p, axis=1)


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", x, y)


def _fmt(point) -> str:
    return "[" + ", ".join(f"{x:g}" for x in np.asarray(point, float)) + "]"


def _ranges(ids: list[int]) -> str:
    """``1–5, 7, 9–12`` for sorted ids."""
    out, start = [], None
    for i, f in enumerate(ids):
        if start is None:
            start = f
        if i + 1 == len(ids) or ids[i + 1] != f + 1:
            out.append(f"{start}" if start == f else f"{start}–{f}")
            start = None
    return ", ".join(out) if out else "none"
