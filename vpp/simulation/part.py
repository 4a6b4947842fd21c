"""Parts: a triangle mesh whose triangles remember the CAD face they came from.

A :class:`Part` is built from

- a **STEP** file, read by gmsh's OpenCASCADE importer and meshed with gmsh to edge length ε_l
  and chord error ε_c (DESIGN.md defaults 0.5 mm and 5 %). Face id = the 1-based index of the
  B-rep face in the order gmsh's STEP reader enumerates surfaces; names and colours come along
  where the STEP carries them. STEP units are converted to mm by OpenCASCADE (the unit found in
  the file is reported as ``Part.units``).
- a **mesh** (PLY/OBJ/STL) read by trimesh and used as given: no remeshing, triangle order kept, so
  that per-triangle outputs line up with the caller's mesh. A PLY ``face_id`` face property is
  used when present; otherwise faces are split at sharp edges (dihedral angle above
  ``sharp_angle_deg``).

**Chord error.** ε_c is the largest distance between a triangle edge and the true surface as a
fraction of that edge's length (5 % of a 0.5 mm edge is 25 µm). For an edge of length l on a
curve of radius R the sagitta is s ≈ l² / (8 R), so s ≤ ε_c l holds when l ≤ 8 ε_c R. The mesher
therefore asks for size min(ε_l, 8 ε_c R_min / 1.3) on each face (1.3: gmsh's edges overshoot the
size asked for), where R_min is the smallest principal
radius of curvature found on a grid over the face (and on each curve, the smallest over the
curve and the faces it bounds). gmsh's own ``MeshSizeFromCurvature`` fails on periodic surfaces of
the NIST parts ("Impossible to mesh periodic surface"), a per-entity size callback does not.

**Orientation.** gmsh orients each face's triangles after the surface's parametrisation, not after
the solid. Every face is therefore checked by ray parity: rays leaving a few of its triangles along
their normals cross the closed mesh an even number of times when the normal points out. Faces
voted inward are flipped as a whole.

Derived geometry (barycentres, normals, areas, the Embree scene, face areas) is computed on first
use, cached and read-only.
"""

from __future__ import annotations

import math
import re
import threading
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path
from typing import Callable

import numpy as np

from vpp.errors import PartError
from vpp.simulation.jsonio import readonly

EDGE_LENGTH_MM = 0.5
CHORD_ERROR = 0.05
#: triangles a STEP part is meshed into at most, unless the caller asks for an edge length: the
#: planner's matrices and the reality twin scale with it, and a part of 800 × 450 mm at 0.5 mm is
#: 7.5 M triangles and 8 min of gmsh (NIST CTC 01) for no gain in what a scan can resolve
MAX_TRIANGLES = 1_000_000
#: mm² per triangle of edge ε_l is this × ε_l²: √3/4 for equilateral triangles; gmsh's
#: frontal-Delaunay triangles at size ε_l come out close to it (CTC 01: 477 494 triangles at
#: 2 mm and 1 014 914 at 1.37 mm on 0.81 m² of surface, 0.42 ε_l² each)
_TRIANGLE_AREA = 3 ** 0.5 / 4
MESH_SUFFIXES = (".ply", ".obj", ".stl")
#: a mesh smaller than this across (mm) is refused: likely exported in metres (a mesh carries no
#: unit), and far below what a structured-light scanner resolves either way
MIN_MESH_SIZE_MM = 1.0
#: a mesh smaller than this across (but over :data:`MIN_MESH_SIZE_MM`) is read, with a note that it
#: may be in inches: a robot-mounted scanner's parts are rarely under a centimetre
SMALL_MESH_NOTE_MM = 10.0


def mesh_notes(part: "Part") -> list[str]:
    """Notes on a part read from a mesh: under :data:`SMALL_MESH_NOTE_MM` across (a mesh carries
    no unit: inches?), and open (edges of one triangle only: a surface export, or holes, through
    which visibility and the simulation see inside)."""
    if part.source.lower().endswith((".step", ".stp")) or not part.n_triangles:
        return []
    notes = []
    size = float(np.ptp(part.vertices, axis=0).max())
    if size < SMALL_MESH_NOTE_MM:
        notes.append(f"{part.source}: the mesh is {size:.3g} mm across; a mesh carries no unit and is read in mm: "
                     f"if it is in inches it is {size * 25.4:.4g} mm, so export it in mm")
    topology = _merge_coincident(part.vertices, part.triangles)
    edges = np.sort(topology[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    open_edges = int(np.count_nonzero(counts == 1))
    if open_edges:
        notes.append(f"{part.source}: the mesh is open ({open_edges} edges belong to one triangle only): "
                     "the scanner is simulated seeing through its holes; export a closed solid where it is one")
    return notes
STEP_SUFFIXES = (".step", ".stp")

# gmsh's frontal mesher makes edges up to ~25 % longer than the size asked for; asking for less
# keeps the chord-error bound on every edge (measured on a cylinder and a fillet, tests/test_part.py).
_SIZE_SAFETY = 1.3
_GMSH_LOCK = threading.Lock()  # gmsh is one global model per process


@dataclass(frozen=True, eq=False)
class Part:
    """A meshed part.

    Attributes:
        vertices: (V, 3) float64, mm, part frame.
        triangles: (T, 3) int64 vertex indices, counter-clockwise seen from outside.
        face_ids: (T,) int64, 1-based CAD face id of each triangle.
        face_names: face id → name, for faces the file names.
        face_colors: face id → (r, g, b) in 0–1, for faces the file colours.
        name: product name or file stem.
        source: the file it was read from.
        units: length unit found in the file ("mm", "inch", …; "mm" for meshes, which carry none).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    face_ids: np.ndarray
    face_names: dict[int, str] = field(default_factory=dict)
    face_colors: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    name: str = "part"
    source: str = "<memory>"
    units: str = "mm"

    def __post_init__(self):
        for arr in (self.vertices, self.triangles, self.face_ids):
            readonly(arr)

    def __getstate__(self) -> dict:
        """Pickled as its fields only: the cached Embree scene cannot travel to another process,
        and every cached property is rebuilt there on first use."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        for arr in (self.vertices, self.triangles, self.face_ids):
            readonly(arr)

    # -- per triangle --------------------------------------------------------------------------
    @property
    def n_triangles(self) -> int:
        return len(self.triangles)

    @cached_property
    def corners(self) -> np.ndarray:
        """(T, 3, 3) triangle corner coordinates, mm."""
        return readonly(self.vertices[self.triangles])

    @cached_property
    def barycentres(self) -> np.ndarray:
        """(T, 3) triangle barycentres, mm."""
        return readonly(self.corners.mean(axis=1))

    @cached_property
    def _cross(self) -> np.ndarray:
        c = self.corners
        return np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])

    @cached_property
    def edge_lengths(self) -> np.ndarray:
        """(T, 3) the lengths of each triangle's edges, mm."""
        c = self.corners
        return readonly(np.linalg.norm(c[:, [1, 2, 0]] - c, axis=2))

    @cached_property
    def areas(self) -> np.ndarray:
        """(T,) triangle areas, mm²."""
        return readonly(0.5 * np.linalg.norm(self._cross, axis=1))

    @cached_property
    def normals(self) -> np.ndarray:
        """(T, 3) unit outward normals (zero for degenerate triangles)."""
        n = self._cross
        length = np.linalg.norm(n, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(length > 0, n / length, 0.0)
        return readonly(out)

    @cached_property
    def barycentre_blocks(self):
        """The barycentres by grid cell (:class:`vpp.simulation.geometry.PointBlocks`): the
        triangles that can be in a scanner's measurement volume, found without moving all of them
        into its frame."""
        from vpp.simulation.geometry import PointBlocks

        return PointBlocks(self.barycentres)

    @cached_property
    def vertex_blocks(self):
        """The vertices by grid cell (:class:`vpp.simulation.geometry.PointBlocks`)."""
        from vpp.simulation.geometry import PointBlocks

        return PointBlocks(self.vertices)

    @cached_property
    def tracer(self):
        """The cached Embree scene of this mesh (:class:`vpp.simulation.raytrace.Tracer`)."""
        from vpp.simulation.raytrace import Tracer

        return Tracer(self.vertices, self.triangles)

    # -- per face ------------------------------------------------------------------------------
    @cached_property
    def faces(self) -> np.ndarray:
        """Sorted unique face ids."""
        return readonly(np.unique(self.face_ids))

    @cached_property
    def face_areas(self) -> dict[int, float]:
        """Face id → area, mm²."""
        sums = np.bincount(self.face_ids, weights=self.areas)
        return {int(f): float(sums[f]) for f in self.faces}

    def face_mask(self, face_ids) -> np.ndarray:
        """(T,) bool: triangles belonging to any of ``face_ids``."""
        return np.isin(self.face_ids, np.asarray(list(face_ids), dtype=np.int64))

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounding box [min, max], mm."""
        return readonly(np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)]))

    def summary(self) -> dict:
        """What ``vpp info`` prints: faces, areas, bounding box, units."""
        return {
            "name": self.name,
            "source": self.source,
            "units": self.units,
            "triangles": int(self.n_triangles),
            # distinct positions the triangles use: an STL repeats each corner per triangle
            "vertices": int(len(np.unique(np.round(self.vertices[np.unique(self.triangles)], 9), axis=0))),
            "area_mm2": float(self.areas.sum()),
            "bounding_box_mm": {"min": self.bounds[0].tolist(), "max": self.bounds[1].tolist(),
                                "size": (self.bounds[1] - self.bounds[0]).tolist()},
            "faces": [{"id": int(f), "name": self.face_names.get(int(f)),
                       "area_mm2": self.face_areas[int(f)],
                       "triangles": int(np.count_nonzero(self.face_ids == f)),
                       **self._face_pointers()[int(f)]} for f in self.faces],
        }

    def _face_pointers(self) -> dict[int, dict]:
        """Face id → ``point_mm``, a point on the face (the barycentre of its triangle nearest
        its area centroid: usable as a roi.json ``at`` selector), and ``normal``, its area-weighted
        mean normal (unit; None where the face is curved, its normals over 1° from the mean)."""
        order = np.argsort(self.face_ids, kind="stable")
        ids, starts = np.unique(self.face_ids[order], return_index=True)
        out = {}
        for f, idx in zip(ids, np.split(order, starts[1:])):
            w = self.areas[idx]
            centroid = (self.barycentres[idx] * w[:, None]).sum(0) / max(w.sum(), 1e-300)
            point = self.barycentres[idx[np.argmin(np.linalg.norm(self.barycentres[idx] - centroid, axis=1))]]
            n = (self.normals[idx] * w[:, None]).sum(0)
            n = n / max(np.linalg.norm(n), 1e-300)
            flat = bool(np.all(self.normals[idx] @ n >= math.cos(math.radians(1.0))))
            out[int(f)] = {"point_mm": [round(float(x), 3) for x in point],
                           "normal": [round(float(x), 4) + 0.0 for x in n] if flat else None}
        return out

    def save_ply(self, path: str | Path) -> None:
        """Write ``mesh.ply`` with the per-face ``face_id`` property, in triangle order."""
        from vpp.simulation.plyio import write_mesh_ply

        write_mesh_ply(path, self.vertices, self.triangles, self.face_ids)


# ---------------------------------------------------------------------------------------------
# loading


def load_part(path: str | Path, edge_length: float | None = EDGE_LENGTH_MM, chord_error: float = CHORD_ERROR,
              sharp_angle_deg: float = 30.0, progress: Callable[[str], None] | None = None,
              max_triangles: int | None = None, subdivide_to: float | None = None) -> Part:
    """Read a part from STEP (meshed) or PLY/OBJ/STL (used as given, unless ``subdivide_to``).

    ``subdivide_to``: a mesh's triangles are split until no edge is longer than this (mm;
    :func:`subdivide`), for a mesh exported coarser than coverage can be counted on (the
    simulation and the learned model count it per triangle, and the shipped model was trained on
    parts meshed at 1 mm); None: the mesh is used as given, triangle order kept. STEP parts
    ignore it (``edge_length`` meshes them).

    ``edge_length=None`` meshes a STEP part at ε_l = 0.5 mm, or coarser where that would give more
    than ``max_triangles`` (default :data:`MAX_TRIANGLES`): ε_l = sqrt(area / (max · √3/4)) from
    the B-rep's surface area, said in the progress messages (curved faces still get the finer
    size their chord error needs, so the count can exceed the budget on small curved parts). A given ``edge_length`` is used as
    it is, unless ``max_triangles`` is also given.

    Raises:
        PartError: the file is missing, empty, truncated, not a solid model, or a mesh with no
            faces, non-finite coordinates or non-manifold edges.
    """
    path = Path(path)
    if path.is_dir():
        raise PartError(f"{path}: a folder, not a part file (STEP, PLY, OBJ or STL)")
    if not path.is_file():
        raise PartError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise PartError(f"{path}: the file is empty")
    suffix = path.suffix.lower()
    if suffix in STEP_SUFFIXES:
        if edge_length is None and max_triangles is None:
            max_triangles = MAX_TRIANGLES
        if not (edge_length is None or edge_length > 0) or not chord_error > 0:
            raise PartError(f"{path}: edge length and chord error must be positive "
                            f"(got {edge_length} mm, {chord_error})")
        if max_triangles is not None and not max_triangles > 0:
            raise PartError(f"{path}: the triangle budget must be positive (got {max_triangles})")
        return _load_step(path, edge_length, chord_error, progress, max_triangles)
    if suffix in MESH_SUFFIXES:
        part = _load_mesh(path, sharp_angle_deg)
        if subdivide_to is not None:
            if not subdivide_to > 0:
                raise PartError(f"{path}: the edge length to subdivide the mesh to must be positive "
                                f"(got {subdivide_to} mm)")
            longest = float(part.edge_lengths.max())
            budget = MAX_TRIANGLES if max_triangles is None else int(max_triangles)
            # midpoint subdivision leaves edges between half and all of that length: 3–6 times
            # the equilateral triangles of that edge (a box, an annulus of slivers); 3 is a floor
            estimate = 3.0 * float(part.areas.sum()) / (_TRIANGLE_AREA * subdivide_to ** 2)
            if estimate > budget:
                raise PartError(f"{path}: subdividing the mesh to edges ≤ {subdivide_to:g} mm would give about "
                                f"{estimate:,.0f} triangles, over the budget of {budget:,} (--max-triangles): give a "
                                "longer --edge-length")
            part = subdivide(part, subdivide_to)
            if progress and part.n_triangles:
                progress(f"mesh subdivided to edges ≤ {subdivide_to:g} mm (longest was {longest:.1f} mm): "
                         f"{part.n_triangles} triangles")
        return part
    raise PartError(f"{path}: unknown part format {suffix!r}; expected one of "
                    f"{', '.join(STEP_SUFFIXES + MESH_SUFFIXES)}")


def subdivide(part: Part, max_edge: float) -> Part:
    """``part`` with its triangles split at their edges' midpoints until no edge is longer than
    ``max_edge`` (mm): the same surface, every new triangle inside one old one and keeping its
    face id (pymeshlab's midpoint subdivision, which splits an edge for both its triangles, so
    the mesh stays closed: no T-junctions). A part already that fine comes back unchanged."""
    if float(part.edge_lengths.max()) <= max_edge:
        return part
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(part.vertices, np.float64),
                               face_matrix=np.asarray(part.triangles, np.int32),
                               f_scalar_array=np.asarray(part.face_ids, np.float64)))
    # each pass halves the edges still too long
    passes = int(math.ceil(math.log2(float(part.edge_lengths.max()) / max_edge))) + 2
    ms.meshing_surface_subdivision_midpoint(iterations=passes, threshold=pymeshlab.PureValue(float(max_edge)))
    m = ms.current_mesh()
    face_ids = np.rint(m.face_scalar_array()).astype(np.int64)
    return Part(np.asarray(m.vertex_matrix(), np.float64), np.asarray(m.face_matrix(), np.int64), face_ids,
                dict(part.face_names), dict(part.face_colors), part.name, part.source, part.units)


def step_units(text: str) -> str:
    """The length unit a STEP file declares ("mm", "m", "inch", …), from its LENGTH_UNIT entity."""
    prefixes = {"MILLI": "mm", "CENTI": "cm", "MICRO": "um", "KILO": "km", "DECI": "dm", "": "m"}
    for entity in text.split(";"):
        if not re.search(r"(?<![A-Z_])LENGTH_UNIT\s*\(\s*\)", entity, re.IGNORECASE):
            continue
        m = re.search(r"CONVERSION_BASED_UNIT\s*\(\s*'([^']+)'", entity, re.IGNORECASE)
        if m:
            return m.group(1).lower()
        m = re.search(r"SI_UNIT\s*\(\s*(?:\.(\w+)\.|\$)\s*,\s*\.METRE\.", entity, re.IGNORECASE)
        if m:
            return prefixes.get((m.group(1) or "").upper(), (m.group(1) or "").lower() + "m")
    return "mm"


def step_product_name(text: str) -> str | None:
    """The first PRODUCT's name in a STEP file, unless it is a translator's placeholder."""
    m = re.search(r"\bPRODUCT\s*\(\s*'([^']*)'", text)
    if m and m.group(1).strip() and not m.group(1).startswith("Open CASCADE"):
        return m.group(1).strip()
    return None


def _check_step_text(path: Path) -> str:
    raw = path.read_bytes()
    head = raw[:4096].decode("latin-1", "replace")
    if "ISO-10303-21" not in head:
        raise PartError(f"{path}: not a STEP file (no ISO-10303-21 header)")
    text = raw.decode("latin-1", "replace")
    if "END-ISO-10303-21" not in text[-4096:]:
        raise PartError(f"{path}: the STEP file is truncated (no END-ISO-10303-21 at its end)")
    return text


def step_syntax_error(text: str) -> str | None:
    """What is wrong with a STEP file's DATA section, in words, or None: a statement that is not
    ``#N = …(…);`` with its parentheses balanced, a string not closed, or an entity referred to
    and not defined (a file with lines cut out of it). OpenCASCADE skips what it cannot parse and
    reports only that nothing was read, or reads a part with faces missing. Regular expressions
    and string counts only (no loop over characters): a 100 MB file in about a second."""
    start, end = text.find("DATA;"), text.rfind("ENDSEC;")
    if start < 0 or end < start:
        return "it has no DATA section"
    body = re.sub(r"/\*.*?\*/", " ", text[start + len("DATA;"):end], flags=re.DOTALL)   # comments
    body = re.sub(r"'(?:[^']|'')*'", "''", body)            # strings emptied ('' is a quote inside one)
    if "'" in body.replace("''", ""):
        return "a string is not closed"
    statements = body.split(";")
    if statements[-1].strip():
        return f"the last entity has no ';': {statements[-1].strip()[:40]!r}"
    defined = set()
    for st in statements[:-1]:
        st = st.strip()
        m = re.match(r"#(\d+)\s*=\s*[A-Za-z_(]", st)
        if not m:
            return f"{st[:40]!r} is not an entity (#N = TYPE(...))"
        if st.count("(") != st.count(")"):
            return f"entity #{m.group(1)}: unbalanced '(' and ')' in {st[:40]!r}"
        defined.add(m.group(1))
    for st in statements[:-1]:
        head, _, rest = st.partition("=")
        missing = [r for r in re.findall(r"#(\d+)", rest) if r not in defined]
        if missing:
            return f"entity {head.strip()} refers to #{missing[0]}, which the file does not define"
    return None


def mesh_edge_length(area_mm2: float, edge_length: float | None, max_triangles: int | None) -> float:
    """The ε_l a STEP part of this surface area is meshed at: ``edge_length`` (0.5 mm when None),
    made coarser where it would give more than ``max_triangles`` (none: no limit)."""
    e = EDGE_LENGTH_MM if edge_length is None else float(edge_length)
    if max_triangles is not None and area_mm2 / (_TRIANGLE_AREA * e * e) > max_triangles:
        e = float(np.sqrt(area_mm2 / (_TRIANGLE_AREA * max_triangles)))
    return e


def _load_step(path: Path, edge_length: float | None, chord_error: float, progress,
               max_triangles: int | None = None) -> Part:
    text = _check_step_text(path)
    bad = step_syntax_error(text)
    if bad:          # OpenCASCADE would read what it can of it: a part with faces missing
        raise PartError(f"{path}: the STEP file cannot be read: {bad}")
    units = step_units(text)
    say = progress or (lambda msg: None)
    import gmsh

    with _GMSH_LOCK:
        gmsh.initialize(readConfigFiles=False)
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            gmsh.option.setString("Geometry.OCCTargetUnit", "MM")
            gmsh.model.add("part")
            say(f"reading {path.name}")
            try:
                gmsh.model.occ.importShapes(str(path))
                gmsh.model.occ.synchronize()
            except Exception as exc:  # gmsh raises plain Exception with OCC's message
                raise PartError(f"{path}: the STEP file cannot be read ({exc})") from None
            surfaces = [tag for _, tag in gmsh.model.getEntities(2)]
            if not surfaces:
                raise PartError(f"{path}: the STEP file contains no surfaces (no solid or surface model)")
            names, colors = _face_labels(gmsh, surfaces)
            if max_triangles is not None:
                given = edge_length is not None
                asked = EDGE_LENGTH_MM if edge_length is None else edge_length
                area = float(sum(gmsh.model.occ.getMass(2, t) for t in surfaces))
                edge_length = mesh_edge_length(area, edge_length, max_triangles)
                if edge_length > asked:
                    say(f"{area:,.0f} mm² of surface: {asked:g} mm would give "
                        f"~{area / (_TRIANGLE_AREA * asked * asked):,.0f} triangles; meshing at "
                        f"{edge_length:.2f} mm for about {max_triangles:,} (curved faces get more "
                        + ("for the chord error; the triangle cap, --max-triangles, overrides the edge length "
                           "asked: raise the cap to keep it)" if given else
                           "for the chord error; --edge-length sets it)"))
            product = step_product_name(text) or (path.parent.name if path.stem == "part" else path.stem)
            sizes = _curvature_sizes(gmsh, edge_length, chord_error)
            gmsh.model.mesh.setSizeCallback(lambda dim, tag, x, y, z, lc: sizes.get((dim, tag), edge_length))
            gmsh.option.setNumber("Mesh.MeshSizeMax", edge_length)
            gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
            gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
            say(f"meshing {len(surfaces)} faces at {edge_length:.3g} mm, chord error {chord_error:.0%}")
            _generate(gmsh, path)
            vertices, triangles, face_ids = _collect_mesh(gmsh, surfaces)
        finally:
            gmsh.finalize()
    if len(triangles) == 0:
        raise PartError(f"{path}: meshing produced no triangles")
    triangles = _orient_faces(vertices, triangles, face_ids)
    say(f"{len(triangles)} triangles")
    return Part(vertices, triangles, face_ids, names, colors, product, str(path), units)


def _generate(gmsh, path: Path) -> None:
    errors = []
    for algorithm in (6, 5, 1):  # Frontal-Delaunay, then Delaunay, then MeshAdapt
        gmsh.option.setNumber("Mesh.Algorithm", algorithm)
        try:
            gmsh.model.mesh.clear()
            gmsh.model.mesh.generate(2)
            return
        except Exception as exc:
            errors.append(f"algorithm {algorithm}: {exc}")
    raise PartError(f"{path}: gmsh cannot mesh the part ({'; '.join(errors)})")


def _face_labels(gmsh, surfaces):
    names, colors = {}, {}
    generic = re.compile(r"(^|/)(SOLID|SHELL|FACE|Shapes)(\b|$)", re.IGNORECASE)
    for i, tag in enumerate(surfaces, start=1):
        name = gmsh.model.getEntityName(2, tag)
        leaf = name.split("/")[-1] if name else ""
        if leaf and not generic.fullmatch(leaf) and not re.fullmatch(r"=>\[[\d:]+\]", leaf):
            names[i] = leaf
        try:
            r, g, b, _a = gmsh.model.getColor(2, tag)
            if (r, g, b) != (0, 0, 255):  # gmsh's "no colour" default is (0, 0, 255, 0)
                colors[i] = (r / 255.0, g / 255.0, b / 255.0)
        except Exception:
            pass
    return names, colors


def _curvature_sizes(gmsh, edge_length: float, chord_error: float, grid: int = 9) -> dict:
    """Per-entity mesh size min(ε_l, 8 ε_c R_min) from principal curvatures sampled on a grid."""
    factor = 8.0 * chord_error / _SIZE_SAFETY
    sizes = {}
    for _, tag in gmsh.model.getEntities(2):
        try:
            lo, hi = gmsh.model.getParametrizationBounds(2, tag)
            us = np.linspace(lo[0], hi[0], grid)
            vs = np.linspace(lo[1], hi[1], grid)
            uv = np.stack(np.meshgrid(us, vs), axis=-1).reshape(-1, 2).ravel()
            kmax, kmin, _, _ = gmsh.model.getPrincipalCurvatures(tag, uv)
            k = float(np.nanmax(np.maximum(np.abs(kmax), np.abs(kmin)))) if len(kmax) else 0.0
        except Exception:
            k = 0.0
        sizes[(2, tag)] = min(edge_length, factor / k) if k > 1e-12 else edge_length
    for _, tag in gmsh.model.getEntities(1):
        size = edge_length
        try:
            lo, hi = gmsh.model.getParametrizationBounds(1, tag)
            ts = np.linspace(lo[0], hi[0], grid * 2)
            k = np.abs(np.asarray(gmsh.model.getCurvature(1, tag, ts)))
            kk = float(np.nanmax(k)) if len(k) else 0.0
            if kk > 1e-12:
                size = min(size, factor / kk)
        except Exception:
            pass
        up, _down = gmsh.model.getAdjacencies(1, tag)
        for s in up:
            size = min(size, sizes.get((2, int(s)), edge_length))
        sizes[(1, tag)] = size
    for _, tag in gmsh.model.getEntities(0):
        up, _ = gmsh.model.getAdjacencies(0, tag)
        sizes[(0, tag)] = min([sizes.get((1, int(c)), edge_length) for c in up] or [edge_length])
    return sizes


def _collect_mesh(gmsh, surfaces):
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = coords.reshape(-1, 3)
    lookup = np.full(int(node_tags.max()) + 1 if len(node_tags) else 1, -1, np.int64)
    lookup[node_tags.astype(np.int64)] = np.arange(len(node_tags))
    tris, fids = [], []
    for i, tag in enumerate(surfaces, start=1):
        types, _elems, nodes = gmsh.model.mesh.getElements(2, tag)
        for etype, enodes in zip(types, nodes):
            if etype != 2:  # 3-node triangles only (order 1)
                continue
            t = lookup[np.asarray(enodes, np.int64).reshape(-1, 3)]
            tris.append(t)
            fids.append(np.full(len(t), i, np.int64))
    if not tris:
        return coords, np.empty((0, 3), np.int64), np.empty(0, np.int64)
    triangles = np.concatenate(tris)
    used, inverse = np.unique(triangles, return_inverse=True)
    return coords[used].astype(np.float64), inverse.reshape(-1, 3).astype(np.int64), np.concatenate(fids)


def _orient_faces(vertices, triangles, face_ids, samples: int = 7, seed: int = 0) -> np.ndarray:
    """Flip whole faces whose triangles point into the solid (ray parity vote, see module doc)."""
    from vpp.simulation.raytrace import Tracer

    tracer = Tracer(vertices, triangles)
    c = vertices[triangles]
    cross = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    area = np.linalg.norm(cross, axis=1)
    normal = cross / np.maximum(area, 1e-300)[:, None]
    centre = c.mean(axis=1)
    size = float(np.linalg.norm(vertices.max(0) - vertices.min(0)))
    eps = 1e-4 * max(size, 1.0)
    rng = np.random.default_rng(seed)
    picks, owners = [], []
    for f in np.unique(face_ids):
        idx = np.flatnonzero((face_ids == f) & (area > 0))
        if len(idx) == 0:
            continue
        chosen = idx[np.argsort(-area[idx])[: samples * 4]]
        chosen = rng.choice(chosen, size=min(samples, len(chosen)), replace=False)
        picks.append(chosen)
        owners.append(np.full(len(chosen), f))
    if not picks:
        return triangles
    picks = np.concatenate(picks)
    owners = np.concatenate(owners)
    # Jitter the direction a little so that rays do not run along edges of axis-aligned parts.
    d = normal[picks] + rng.normal(scale=0.05, size=(len(picks), 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = centre[picks] + eps * normal[picks]
    crossings = np.zeros(len(picks), np.int64)
    alive = np.ones(len(picks), bool)
    for _ in range(64):
        if not alive.any():
            break
        ids = np.flatnonzero(alive)
        hits = tracer.intersect(o[ids], d[ids])
        hit = hits.hit
        crossings[ids[hit]] += 1
        o[ids[hit]] = o[ids[hit]] + (hits.t[hit] + eps)[:, None] * d[ids[hit]]
        alive[ids[~hit]] = False
    inward = crossings % 2 == 1
    flip_faces = [f for f in np.unique(owners) if inward[owners == f].mean() > 0.5]
    if not flip_faces:
        return triangles
    out = triangles.copy()
    m = np.isin(face_ids, flip_faces)
    out[m] = out[m][:, [0, 2, 1]]
    return out


def _load_mesh(path: Path, sharp_angle_deg: float) -> Part:
    import trimesh

    try:
        mesh = trimesh.load(str(path), process=False, force="mesh")
    except Exception as exc:
        raise PartError(f"{path}: cannot read the mesh ({type(exc).__name__}: {exc})") from None
    vertices = np.asarray(getattr(mesh, "vertices", np.empty((0, 3))), dtype=np.float64)
    triangles = np.asarray(getattr(mesh, "faces", np.empty((0, 3))), dtype=np.int64)
    if len(triangles) == 0:
        raise PartError(f"{path}: the mesh has no faces")
    if not np.all(np.isfinite(vertices)):
        bad = int(np.count_nonzero(~np.isfinite(vertices).all(axis=1)))
        raise PartError(f"{path}: the mesh has {bad} vertices with NaN or infinite coordinates")
    if triangles.min() < 0 or triangles.max() >= len(vertices):
        raise PartError(f"{path}: the mesh has faces that refer to vertices it does not have")
    topology = _merge_coincident(vertices, triangles)
    _check_manifold(path, topology)
    face_ids = _ply_face_ids(mesh)
    if face_ids is not None:
        if len(face_ids) != len(triangles):
            raise PartError(f"{path}: face_id has {len(face_ids)} values for {len(triangles)} faces")
        if face_ids.min() < 1:
            raise PartError(f"{path}: face_id must be 1-based (found {int(face_ids.min())})")
    size = float(np.ptp(vertices[np.unique(triangles)], axis=0).max())
    if size < MIN_MESH_SIZE_MM:
        # a mesh carries no unit: vpp reads it in mm, and one exported in metres is 1000× too small
        raise PartError(f"{path}: the mesh is {size:.3g} mm across; a mesh carries no unit and is read in mm, "
                        f"so this one is likely in metres ({size * 1000:.4g} mm): export it in mm")
    if face_ids is None:
        face_ids = split_at_sharp_edges(vertices, triangles, sharp_angle_deg, topology)
    return Part(vertices, triangles, face_ids, {}, {}, path.stem, str(path), "mm")


def _ply_face_ids(mesh) -> np.ndarray | None:
    """The PLY ``face_id`` face property as (T,) int64, or None (trimesh keeps it in its raw data,
    as a dict of arrays for ASCII files and as a structured array for binary ones)."""
    raw = mesh.metadata.get("_ply_raw") if isinstance(getattr(mesh, "metadata", None), dict) else None
    data = (raw or {}).get("face", {}).get("data")
    if data is None:
        return None
    names = data.dtype.names if hasattr(data, "dtype") else tuple(data)
    if not names or "face_id" not in names:
        return None
    return np.asarray(data["face_id"]).ravel().astype(np.int64)


def _merge_coincident(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Triangles re-indexed so that vertices at the same position share one index.

    STL (and many OBJ/PLY exports) repeat each vertex per triangle; adjacency and manifoldness are
    properties of positions, not of the file's indices. The part itself keeps the file's indices.
    """
    _, inverse = np.unique(np.round(vertices, 9), axis=0, return_inverse=True)
    return inverse.ravel()[triangles]


def _check_manifold(path: Path, triangles: np.ndarray) -> None:
    edges = np.sort(triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    bad = int(np.count_nonzero(counts > 2))
    if bad:
        raise PartError(f"{path}: the mesh is not manifold: {bad} edges are shared by more than two "
                        "triangles")


def split_at_sharp_edges(vertices: np.ndarray, triangles: np.ndarray, sharp_angle_deg: float = 30.0,
                         topology: np.ndarray | None = None) -> np.ndarray:
    """(T,) 1-based face ids: connected regions of triangles not separated by a sharp edge.

    Two triangles sharing an edge are in the same face when the angle between their normals is at
    most ``sharp_angle_deg``. Ids are numbered in the order of each region's first triangle.
    ``topology``: triangles indexing merged vertices (default: ``triangles`` as given).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    t = len(triangles)
    c = vertices[triangles]
    n = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    topo = triangles if topology is None else topology
    edges = np.sort(topo[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(t), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    e, o = edges[order], owner[order]
    same = np.all(e[1:] == e[:-1], axis=1)
    a, b = o[:-1][same], o[1:][same]
    smooth = np.einsum("ij,ij->i", n[a], n[b]) >= np.cos(np.radians(sharp_angle_deg))
    a, b = a[smooth], b[smooth]
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(t, t))
    _, labels = connected_components(graph, directed=False)
    # renumber by first appearance so that ids follow triangle order
    _, first = np.unique(labels, return_index=True)
    rank = np.empty(len(first), np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    return rank[labels] + 1
