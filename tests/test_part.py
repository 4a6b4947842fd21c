"""Parts: STEP through gmsh with face identity, meshes as given, bad files refused."""

import os
import re

import gmsh
import numpy as np
import pytest
import trimesh

from conftest import EXAMPLES, NIST, assert_close
from vpp.errors import PartError
from vpp.simulation.part import load_part, mesh_edge_length, split_at_sharp_edges
from vpp.simulation.plyio import write_mesh_ply

HOLE = (12.0, 15.0, 6.0)     # axis x, y and radius of the through hole
FILLET = (36.0, 26.0, 4.0)   # axis x, y and radius of the filleted vertical edge


def _quiet_write(path):
    # OpenCASCADE's STEP writer prints statistics on fd 1 whatever gmsh's settings say.
    fd = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            gmsh.write(str(path))
        finally:
            os.dup2(fd, 1)
            os.close(fd)


@pytest.fixture(scope="module")
def block_step(tmp_path_factory):
    """A 40x30x20 block with a through hole and a filleted edge; returns (path, exact face areas)."""
    path = tmp_path_factory.mktemp("step") / "block.step"
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        box = gmsh.model.occ.addBox(0, 0, 0, 40, 30, 20)
        cyl = gmsh.model.occ.addCylinder(HOLE[0], HOLE[1], -1, 0, 0, 22, HOLE[2])
        out, _ = gmsh.model.occ.cut([(3, box)], [(3, cyl)])
        gmsh.model.occ.synchronize()
        edges = gmsh.model.getEntitiesInBoundingBox(39.9, 29.9, -0.1, 40.1, 30.1, 20.1, 1)
        gmsh.model.occ.fillet([out[0][1]], [e[1] for e in edges], [FILLET[2]])
        gmsh.model.occ.synchronize()
        _quiet_write(path)
    finally:
        gmsh.finalize()
    # exact B-rep areas in the order a fresh reader enumerates the faces
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.occ.importShapes(str(path))
        gmsh.model.occ.synchronize()
        areas = [gmsh.model.occ.getMass(2, t) for _, t in gmsh.model.getEntities(2)]
        volume = gmsh.model.occ.getMass(3, gmsh.model.getEntities(3)[0][1])
    finally:
        gmsh.finalize()
    return path, np.array(areas), volume


def test_step_faces_keep_their_identity_and_area(block_step):
    path, areas, volume = block_step
    part = load_part(path, edge_length=1.0)
    assert list(part.faces) == list(range(1, len(areas) + 1))
    got = np.array([part.face_areas[f] for f in part.faces])
    assert_close(got, areas, rtol=5e-3, what="face area vs B-rep area")
    mesh = trimesh.Trimesh(part.vertices, part.triangles, process=False)
    assert mesh.is_watertight
    # outward orientation: the signed volume is the solid's (an inward face would subtract)
    assert_close(mesh.volume, volume, rtol=5e-3, what="enclosed volume")
    again = load_part(path, edge_length=1.0)
    assert np.array_equal(again.face_ids, part.face_ids) and np.array_equal(again.triangles, part.triangles)


def _edge_chord_ratio(part, face, cx, cy, radius):
    t = part.triangles[part.face_ids == face]
    v = part.vertices
    worst = 0.0
    for a, b in ((0, 1), (1, 2), (2, 0)):
        mid = 0.5 * (v[t[:, a]] + v[t[:, b]])
        length = np.linalg.norm(v[t[:, a]] - v[t[:, b]], axis=1)
        sagitta = radius - np.hypot(mid[:, 0] - cx, mid[:, 1] - cy)
        worst = max(worst, float((sagitta / length).max()))
    on_surface = np.hypot(v[t.ravel(), 0] - cx, v[t.ravel(), 1] - cy)
    return worst, float(np.abs(on_surface - radius).max())


def _face_on_cylinder(part, cx, cy, radius):
    for f in part.faces:
        c = part.barycentres[part.face_ids == f]
        if np.all(np.abs(np.hypot(c[:, 0] - cx, c[:, 1] - cy) - radius) < 0.3) and np.ptp(c[:, 2]) > 5:
            return f
    raise AssertionError("face not found")


@pytest.mark.parametrize("edge_length", [0.5, 3.0])
@pytest.mark.parametrize("surface", ["hole", "fillet"])
def test_chord_error_bound(block_step, edge_length, surface):
    """Every edge's sagitta is at most ε_c times its length, vertices lie on the surface."""
    cx, cy, r = HOLE if surface == "hole" else FILLET
    part = load_part(block_step[0], edge_length=edge_length, chord_error=0.05)
    ratio, off = _edge_chord_ratio(part, _face_on_cylinder(part, cx, cy, r), cx, cy, r)
    assert ratio <= 0.05
    assert off < 1e-6
    # the bound is not met by accident: a coarse mesher with no curvature sizing breaks it
    assert ratio > 0.005


def test_edge_length_is_coarsened_to_a_triangle_budget(block_step):
    """A part that would exceed the budget at 0.5 mm is meshed coarser, to about the budget; the
    estimate behind it (area / (√3/4 ε_l²)) matches what gmsh gives at 0.5 mm."""
    path, areas, _ = block_step
    area = float(areas.sum())
    assert mesh_edge_length(1e6, None, 10**6) == pytest.approx((4 / 3 ** 0.5) ** 0.5)
    assert mesh_edge_length(1e6, 2.0, 10**6) == 2.0  # already coarse enough
    assert mesh_edge_length(1e6, 0.5, None) == 0.5
    fine = load_part(path, edge_length=None)  # ~52 000 triangles: under the default budget
    assert fine.n_triangles == pytest.approx(area / (3 ** 0.5 / 4 * 0.25), rel=0.05)
    said = []
    coarse = load_part(path, edge_length=None, max_triangles=8000, progress=said.append)
    assert coarse.n_triangles == pytest.approx(8000, rel=0.2)
    assert any("meshing at 1.28 mm" in m for m in said)
    assert_close(coarse.face_areas[1], fine.face_areas[1], rtol=5e-3, what="face area after coarsening")
    # a given edge length is kept unless a budget is given with it
    assert load_part(path, edge_length=3.0).n_triangles < 8000 / 2
    assert load_part(path, edge_length=0.5, max_triangles=8000).n_triangles == coarse.n_triangles


def test_step_units_are_converted_to_mm(tmp_path, block_step):
    text = block_step[0].read_text(encoding="latin-1")
    m = re.search(r"#(\d+) = \( LENGTH_UNIT\(\) NAMED_UNIT\(\*\) SI_UNIT\(\.MILLI\.,\.METRE\.\) \)", text)
    inch = (f"#{m.group(1)} = ( CONVERSION_BASED_UNIT('INCH',#9001) LENGTH_UNIT() NAMED_UNIT(#9002) );\n"
            "#9001 = LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE(25.4),#9003);\n"
            "#9002 = DIMENSIONAL_EXPONENTS(1.,0.,0.,0.,0.,0.,0.);\n"
            "#9003 = ( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) )")
    path = tmp_path / "inch.step"
    path.write_text(text.replace(m.group(0), inch), encoding="latin-1")
    part = load_part(path, edge_length=20.0)
    assert part.units == "inch"
    assert_close(part.bounds[1] - part.bounds[0], 25.4 * np.array([40, 30, 20]), rtol=1e-6)


@pytest.mark.parametrize("name", ["pocket", "stair", "cylinder", "car"])
def test_examples_mesh_watertight_and_outward(name):
    part = load_part(EXAMPLES / name / "part.step", edge_length=3.0)
    mesh = trimesh.Trimesh(part.vertices, part.triangles, process=False)
    assert mesh.is_watertight and mesh.volume > 0
    assert part.name == name


@pytest.mark.skipif(not NIST.is_dir(), reason="../shared/data/parts/nist is absent")
@pytest.mark.parametrize("file, faces, product", [
    ("nist_ctc_01_asme1_ap242-e1.stp", 117, "NIST Test Case 1"),
    ("nist_ftc_06_asme1_ap242-e2.stp", 187, "NIST PMI FTC 06 ASME1"),
])
def test_nist_parts_load_and_mesh(file, faces, product):
    part = load_part(NIST / file, edge_length=8.0)
    assert len(part.faces) == faces and part.name == product and part.units == "mm"
    mesh = trimesh.Trimesh(part.vertices, part.triangles, process=False)
    assert mesh.is_watertight and mesh.volume > 0


# -- meshes --------------------------------------------------------------------------------


def test_ply_face_id_and_triangle_order_are_kept(tmp_path, rng):
    m = trimesh.creation.icosphere(subdivisions=2)
    fid = rng.integers(1, 5, len(m.faces))
    path = tmp_path / "m.ply"
    write_mesh_ply(path, m.vertices, m.faces, fid)
    part = load_part(path)
    assert np.array_equal(part.face_ids, fid)
    assert_close(part.corners, m.vertices[m.faces], atol=1e-5)


def test_mesh_without_face_id_is_split_at_sharp_edges(tmp_path):
    box = trimesh.creation.box(extents=(10, 20, 30)).subdivide()
    path = tmp_path / "box.stl"
    box.export(path)
    part = load_part(path)
    assert len(part.faces) == 6
    # `vpp info` counts the box's distinct corners, not the STL's three per triangle
    assert part.summary()["vertices"] == len(box.vertices) < 3 * len(box.faces)
    for f in part.faces:  # every face is planar: one normal
        n = part.normals[part.face_ids == f]
        assert np.abs(n - n[0]).max() < 1e-6
    sphere = trimesh.creation.icosphere(subdivisions=3)
    assert len(np.unique(split_at_sharp_edges(sphere.vertices, sphere.faces))) == 1
    # a wedge whose slope meets the top at 25°: one face at the default 30°, two below 25°
    # (`vpp info --sharp-angle 20`)
    from vpp.cli import main

    a = np.radians(25.0)
    profile = [(0, 0), (60, 0), (60, 10), (30, 10), (0, 10 + 30 * np.tan(a))]
    wedge = trimesh.creation.extrude_triangulation(np.array(profile), np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4]]), 20.0)
    wedge.export(tmp_path / "wedge.stl")
    assert len(load_part(tmp_path / "wedge.stl").faces) == 6
    assert len(load_part(tmp_path / "wedge.stl", sharp_angle_deg=20.0).faces) == 7
    assert main(["info", str(tmp_path / "wedge.stl"), "--sharp-angle", "20", "-q"]) == 0
    assert main(["info", str(tmp_path / "wedge.stl"), "--sharp-angle", "0", "-q"]) == 2


def test_bad_parts_give_one_clear_error(tmp_path, block_step):
    cases = {}
    (tmp_path / "empty.step").write_bytes(b"")
    cases["empty.step"] = "empty"
    text = block_step[0].read_bytes()
    (tmp_path / "cut.step").write_bytes(text[: len(text) // 2])
    cases["cut.step"] = "truncated"
    (tmp_path / "junk.step").write_text("hello")
    cases["junk.step"] = "not a STEP file"
    # lines cut out of the middle (OpenCASCADE would read what is left: faces missing), and a
    # mangled entity
    lines = text.decode("latin-1").splitlines(keepends=True)
    at = next(i for i, ln in enumerate(lines) if "ADVANCED_FACE" in ln)
    (tmp_path / "holed.step").write_text("".join(lines[:at] + lines[at + 1:]), encoding="latin-1")
    cases["holed.step"] = "which the file does not define"
    mangled = text.decode("latin-1").replace("CARTESIAN_POINT('',(", "CARTESIAN_POINT(((('',(", 1)
    (tmp_path / "mangled.step").write_text(mangled, encoding="latin-1")
    cases["mangled.step"] = "unbalanced '('"
    (tmp_path / "nan.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                                      "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                                      "end_header\n0 0 0\n1 0 nan\n0 1 0\n3 0 1 2\n")
    cases["nan.ply"] = "NaN"
    (tmp_path / "nofaces.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                                          "property float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    cases["nofaces.ply"] = "no faces"
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    write_mesh_ply(tmp_path / "fin.ply", v, np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4]]))
    cases["fin.ply"] = "not manifold"
    cases["missing.stl"] = "file not found"
    (tmp_path / "parts.step").mkdir()
    cases["parts.step"] = "a folder, not a part file"
    for name, words in cases.items():
        with pytest.raises(PartError) as err:
            load_part(tmp_path / name)
        msg = str(err.value)
        assert msg.startswith(str(tmp_path / name)) and words in msg and "\n" not in msg, msg


def test_a_coarse_mesh_is_subdivided_when_asked_and_keeps_its_faces(tmp_path):
    """A 60 × 40 × 25 mm box of 12 triangles: used as given by default (the triangle order that
    per-triangle outputs line up with); with ``subdivide_to`` every edge at most that long, each
    face's area and normal unchanged, every new triangle inside its old face, the mesh closed."""
    from vpp.planning.plan import coarse_note

    m = trimesh.creation.box((60, 40, 25))
    fid = 1 + np.argmax(np.concatenate([m.face_normals, -m.face_normals], axis=1), axis=1)
    path = tmp_path / "box.ply"
    write_mesh_ply(path, m.vertices, m.faces, fid)
    given = load_part(path)
    assert given.n_triangles == 12 and coarse_note(given, np.ones(12, bool)) is not None
    said = []
    fine = load_part(path, subdivide_to=4.0, progress=said.append)
    assert fine.edge_lengths.max() <= 4.0 and fine.n_triangles > 12 * 16 and "subdivided" in said[-1]
    for f in range(1, 7):
        old, new = given.face_ids == f, fine.face_ids == f
        assert fine.areas[new].sum() == pytest.approx(given.areas[old].sum(), rel=1e-9)
        assert np.allclose(fine.normals[new], given.normals[old][0], atol=1e-9)
        axis = np.argmax(np.abs(given.normals[old][0]))          # the face's plane: x, y or z = const
        assert np.allclose(fine.barycentres[new][:, axis], given.barycentres[old][0, axis])
    edges = np.sort(fine.triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    assert np.all(np.unique(edges, axis=0, return_counts=True)[1] == 2)       # closed: no T-junctions
    assert coarse_note(fine, np.ones(fine.n_triangles, bool)) is None
    # the learned model's limit is 1.5 mm: 4 mm triangles are coarse for it, 1 mm ones are not
    assert "1 mm meshes" in coarse_note(fine, np.ones(fine.n_triangles, bool), 1.5)
    one = load_part(path, subdivide_to=1.4)
    assert coarse_note(one, np.ones(one.n_triangles, bool), 1.5) is None
    with pytest.raises(PartError, match="positive"):
        load_part(path, subdivide_to=0.0)
    with pytest.raises(PartError, match="over the budget of 1,000"):      # refused before subdividing
        load_part(path, subdivide_to=4.0, max_triangles=1000)
    # the same box exported in metres: refused, with the likely cause
    write_mesh_ply(tmp_path / "box_m.ply", m.vertices / 1000.0, m.faces, fid)
    with pytest.raises(PartError, match=r"box_m.ply: the mesh is 0.06 mm across.*metres \(60 mm\)"):
        load_part(tmp_path / "box_m.ply")
    # in inches (2.36 across): read, with a note that says what it would be in mm; none at 60 mm
    from vpp.simulation.part import mesh_notes

    write_mesh_ply(tmp_path / "box_in.ply", m.vertices / 25.4, m.faces, fid)
    (note,) = mesh_notes(load_part(tmp_path / "box_in.ply"))
    assert "box_in.ply: the mesh is 2.36 mm across" in note and "inches it is 60 mm" in note
    assert mesh_notes(load_part(path)) == [] and mesh_notes(fine) == []     # closed, subdivided closed
    # a box missing one triangle: open, its 3 edges of one triangle counted
    write_mesh_ply(tmp_path / "open.ply", m.vertices, m.faces[1:], fid[1:])
    (note,) = mesh_notes(load_part(tmp_path / "open.ply"))
    assert "open.ply: the mesh is open (3 edges belong to one triangle only)" in note


def test_a_triangle_cap_that_overrides_an_edge_length_given_says_so():
    said = []
    part = load_part(EXAMPLES / "pocket" / "part.step", edge_length=1.0, max_triangles=2000, progress=said.append)
    assert part.n_triangles < 20000 and any("overrides the edge length asked" in m for m in said)
    said.clear()
    load_part(EXAMPLES / "pocket" / "part.step", edge_length=None, max_triangles=2000, progress=said.append)
    assert any("--edge-length sets it" in m for m in said)
