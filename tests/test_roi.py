"""roi.json: the examples load, every bad file is refused naming file and spec, `at` finds faces."""

import json

import numpy as np
import pytest

from conftest import EXAMPLES
from vpp.errors import RoiError
from vpp.planning.roi import AT_MAX_MM, Roi, Spec, load_roi, parse_roi, point_triangle_distance
from vpp.simulation.part import Part, load_part

# a 10 mm cube [0, 10]³; face ids by side, two of them sharing a name
SIDES = {1: (0, 0), 2: (0, 1), 3: (1, 0), 4: (1, 1), 5: (2, 0), 6: (2, 1)}  # id → (axis, high?)
NAMES = {1: "left", 2: "right", 3: "side", 4: "side", 5: "bottom", 6: "top"}


def cube_part() -> Part:
    verts, tris, fids = [], [], []
    for fid, (axis, high) in SIDES.items():
        u, v = [a for a in range(3) if a != axis]
        quad = []
        for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
            p = np.zeros(3)
            p[axis], p[u], p[v] = 10.0 * high, 10.0 * du, 10.0 * dv
            quad.append(p)
        base = len(verts)
        verts += quad
        tris += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
        fids += [fid, fid]
    return Part(np.array(verts), np.array(tris, np.int64), np.array(fids, np.int64), dict(NAMES))


@pytest.fixture(scope="module")
def cube():
    return cube_part()


def write(tmp_path, obj, name="roi.json"):
    path = tmp_path / name
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return path


def one(spec, **top):
    return {"specs": [{"name": "s", "type": "flatness", "faces": [6], **spec}], **top}


@pytest.mark.parametrize("example", sorted(p.name for p in EXAMPLES.iterdir() if (p / "roi.json").is_file()))
def test_every_example_roi_loads(example):
    part = load_part(EXAMPLES / example / "part.step", edge_length=8.0)
    roi = load_roi(EXAMPLES / example / "roi.json", part)
    raw = json.loads((EXAMPLES / example / "roi.json").read_text())
    assert [s.name for s in roi.specs] == [s["name"] for s in raw["specs"]]
    union = {f for s in raw["specs"] for f in s["faces"] + s.get("datums", [])}
    assert roi.faces == tuple(sorted(union))
    assert np.array_equal(roi.mask(part), np.isin(part.face_ids, sorted(union)))
    default = raw.get("required_coverage", 0.95)
    assert [s.required_coverage for s in roi.specs] == [r.get("required_coverage", default) for r in raw["specs"]]
    assert parse_roi(roi.to_dict(), part, "again") == Roi(roi.specs, roi.required_coverage, "again")


def test_defaults_and_fields(tmp_path, cube):
    roi = load_roi(write(tmp_path, {"specs": [
        {"name": "top", "type": "flatness", "faces": [6], "tolerance_mm": 0.05},
        {"name": "walls", "type": "perpendicularity", "faces": ["side", 1], "datums": [6, "bottom", 6],
         "required_coverage": 0.8},
        {"name": "scan", "type": "surface", "faces": [2]}]}), cube)
    assert roi.required_coverage == 0.95
    assert roi.specs[0] == Spec("top", "flatness", (6,), (), 0.05, 0.95)
    assert roi.specs[1] == Spec("walls", "perpendicularity", (1, 3, 4), (6, 5), None, 0.8)
    assert roi.faces == (1, 2, 3, 4, 5, 6)
    assert roi.to_dict()["specs"][1] == {"name": "walls", "type": "perpendicularity", "faces": [1, 3, 4],
                                         "datums": [6, 5], "required_coverage": 0.8}
    assert load_roi(write(tmp_path, one({}, required_coverage=0.5)), cube).specs[0].required_coverage == 0.5


@pytest.mark.parametrize("point, face", [
    ([5, 5, 10.5], 6), ([5, 5, 9.0], 6), ([5, 5, -3.0], 5), ([-0.2, 4, 6], 1), ([12, 3, 3], 2),
    ([4, -4.9, 6], 3), ([7, 10.01, 2], 4), ([0.5, 5, 5], 1),
])
def test_at_selects_the_nearest_face(tmp_path, cube, point, face):
    roi = load_roi(write(tmp_path, one({"faces": [], "at": [point]})), cube)
    assert roi.specs[0].faces == (face,)
    other = 5 if face == 6 else 6          # (a datum is another face than the spec's own)
    roi = load_roi(write(tmp_path, one({"faces": [other], "datums": [{"at": point}]})), cube)
    assert roi.specs[0].datums == (face,)
    single = load_roi(write(tmp_path, one({"at": point})), cube)  # one point without the outer list
    assert single.specs[0].faces == tuple(sorted({6, face}))


def test_point_triangle_distance_matches_dense_sampling(rng):
    corners = rng.normal(size=(40, 3, 3)) * [3.0, 2.0, 1.0]
    grid = np.linspace(0, 1, 121)
    u, v = np.meshgrid(grid, grid)
    keep = (u + v) <= 1
    u, v = u[keep], v[keep]
    for p in rng.normal(size=(10, 3)) * 3:
        d = point_triangle_distance(p, corners)
        samples = (corners[:, None, 0] + u[None, :, None] * (corners[:, None, 1] - corners[:, None, 0])
                   + v[None, :, None] * (corners[:, None, 2] - corners[:, None, 0]))
        brute = np.linalg.norm(samples - p, axis=2).min(axis=1)
        assert np.all(d <= brute + 1e-12)            # never farther than a point on the triangle
        edge = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
        assert np.all(brute - d <= edge / 120 + 1e-9)  # and no nearer than the sampling allows


BAD = [
    ("face id", one({"faces": [999]}), "spec 's': key 'faces[0]': the part has no face 999; its faces are 1–6"),
    ("face name", one({"faces": ["lid"]}), "spec 's': key 'faces[0]': the part has no face named 'lid'"),
    ("datum id", one({"datums": [7]}), "spec 's': key 'datums[0]': the part has no face 7"),
    ("datum point", one({"datums": [[5, 5, 10]]}), "spec 's': key 'datums[0]': expected a face id, a face name or "
     "{'at': [x, y, z]} (a datum picked by a point), got a list of 3"),
    ("datum object", one({"datums": [{"at": [5, 5, 10], "id": 3}]}), "spec 's': key 'datums[0].id': unknown"),
    ("unknown key", one({"colour": "red"}), "spec 's': key 'colour': unknown key"),
    ("unknown top key", {"specs": [], "spec": []}, "key 'spec': unknown key"),
    ("bad type", one({"type": "flat"}), "spec 's': key 'type': expected one of"),
    ("duplicate name", {"specs": [{"name": "s", "type": "flatness", "faces": [6]},
                                  {"name": "s", "type": "surface", "faces": [5]}]},
     "spec 's' (specs[1]): the name is used by an earlier spec"),
    ("far point", one({"at": [[5, 5, 10 + AT_MAX_MM + 1]]}), "spec 's': key 'at[0]': the point [5, 5, 16] is 6 mm"),
    ("edge point", one({"at": [[10, 10, 5]]}), "spec 's': key 'at[0]': the point [10, 10, 5] is equally near faces 2, 4"),
    ("bad point", one({"at": [[1, 2]]}), "spec 's': key 'at': expected a point [x, y, z] or a list of points (k x 3), got shape 1x2"),
    ("coverage", one({"required_coverage": 1.5}), "spec 's': key 'required_coverage': expected a value <= 1.0, got 1.5"),
    ("zero coverage", one({"required_coverage": 0}), "spec 's': key 'required_coverage': expected a value > 0.0"),
    ("top coverage", one({}, required_coverage=1.5), "key 'required_coverage': expected a value <= 1.0"),
    ("tolerance", one({"tolerance_mm": -0.1}), "spec 's': key 'tolerance_mm': expected a value > 0.0"),
    ("no faces", one({"faces": []}), "spec 's': key 'faces': selects no faces"),
    ("no selector", {"specs": [{"name": "s", "type": "flatness"}]}, "spec 's': needs 'faces'"),
    ("faces not a list", one({"faces": 6}), "spec 's': key 'faces': expected a list"),
    ("bool face", one({"faces": [True]}), "spec 's': key 'faces[0]': expected a face id"),
    ("no name", {"specs": [{"type": "flatness", "faces": [6]}]}, "specs[0]: key 'name': missing"),
    ("empty specs", {"specs": []}, "key 'specs': expected a list of one or more specs"),
    ("no specs", {}, "key 'specs': missing"),
    ("misspelt specs", {"spec": [{"name": "s", "type": "flatness", "faces": [6]}]},
     "key 'specs': missing (required); the file has 'spec': a misspelling of it?"),
    ("misspelt name", {"specs": [{"nmae": "s", "type": "flatness", "faces": [6]}]},
     "specs[0]: key 'name': missing (required); the file has 'nmae'"),
    ("malformed", '{"specs": [', "malformed JSON at line 1"),
    ("self datum", one({"datums": [6]}), "spec 's': key 'datums[0]': face 6 is one of the spec's own faces"),
    ("duplicate key", '{"required_coverage": 0.8, "required_coverage": 0.1, "specs": []}',
     "the key 'required_coverage' appears twice in one object"),
]


@pytest.mark.parametrize("case, content, message", BAD, ids=[b[0] for b in BAD])
def test_bad_roi_is_refused_naming_file_and_spec(tmp_path, cube, case, content, message):
    path = write(tmp_path, content)
    with pytest.raises(RoiError) as err:
        load_roi(path, cube)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text, text


def test_missing_file(tmp_path, cube):
    with pytest.raises(RoiError, match="file not found"):
        load_roi(tmp_path / "nope.json", cube)


def test_a_part_without_names_says_so(tmp_path):
    part = cube_part()
    bare = Part(part.vertices, part.triangles, part.face_ids)
    with pytest.raises(RoiError, match="it names none of its faces"):
        load_roi(write(tmp_path, one({"faces": ["top"]})), bare)
