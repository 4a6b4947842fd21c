"""Plans over several setups: a face on the table planned with the part laid on another face."""

import json

import numpy as np
import pytest

from scenes import faced_box
from vpp.cli import main
from vpp.coverage.visibility import visible
from vpp.planning.plan import plan
from vpp.planning.reach import DEFAULT_T_BASE_PART, Robot, fk
from vpp.planning.roi import parse_roi
from vpp.planning.setups import plan_setups, resting_placement
from vpp.simulation.config import ScanConfig
from vpp.simulation.plyio import write_mesh_ply
from vpp.simulation.scanner import Scanner

OPTS = dict(n_cap=12, standoffs=(200.0, 240.0), normals_per_face=1, rolls_deg=(0.0,), exposures_us=(150.0, 400.0))
SPECS = {"specs": [{"name": "top", "type": "flatness", "faces": [1]},
                   {"name": "base", "type": "flatness", "faces": [2]},
                   {"name": "side", "type": "perpendicularity", "faces": [3], "datums": [2], "required_coverage": 0.9}]}


@pytest.fixture(scope="module")
def box():
    return faced_box()


@pytest.fixture(scope="module")
def two_setups(box):
    roi = parse_roi(SPECS, box)
    return roi, plan_setups(box, roi, Scanner.preset(), max_setups=3, coverage="fov", candidate_options=OPTS)


@pytest.mark.parametrize("up", ["-z", "+x", "-y"])
def test_a_resting_placement_lies_on_the_table_where_the_first_did(box, up):
    T = resting_placement(box, DEFAULT_T_BASE_PART, up)
    axis = {"-z": [0, 0, -1], "+x": [1, 0, 0], "-y": [0, -1, 0]}[up]
    assert np.allclose(T[:3, :3] @ axis, [0, 0, 1])                     # that axis points up
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3)) and np.isclose(np.linalg.det(T[:3, :3]), 1)
    v = box.vertices @ T[:3, :3].T + T[:3, 3]
    assert np.isclose(v[:, 2].min(), 0.0, atol=1e-9)                     # on the table, as the box stood
    assert np.allclose((v.min(0) + v.max(0))[:2] / 2, [500.0, 0.0])       # the footprint where it was
    half = {"-z": 12.5, "+x": 30.0, "-y": 20.0}[up]                      # half the box's extent along that axis
    assert np.isclose(v[:, 2].max(), 2 * half)


def test_a_face_on_the_table_is_planned_in_a_second_setup(box, two_setups):
    """The box's bottom (face 2) lies on the table: no pose of setup 1 sees it. The second
    setup lays the box on another face; every spec is then met, the bottom's specs (its own
    flatness and the side referenced to it) in that setup, and the poses of each setup are
    reached by its own joints, see the faces in the part's frame, and stay above its table."""
    roi, p = two_setups
    single = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS, robot=Robot())
    assert {s["name"]: s["status"] for s in single.specs} == {"top": "ok", "base": "unreachable", "side": "unreachable"}
    assert p.ok and len(p.setup_plans) == 2
    assert {s["name"]: s["setup"] for s in p.specs} == {"top": 1, "base": 2, "side": 2}
    setups = p.solver["setups"]
    assert [i for st in setups for i in st["poses"]] == list(range(len(p.poses)))
    assert setups[0]["part_up"] == "+z" and setups[1]["part_up"] != "+z"
    assert p.robot_poses == sum(q.robot_poses for q in p.setup_plans)
    robot = Robot()
    for st in setups:
        T_base_part = np.array(st["part_in_base"])
        table = (box.vertices @ T_base_part[:3, :3].T + T_base_part[:3, 3])[:, 2].min()
        assert np.isclose(table, 0.0, atol=1e-9)
        seen = np.zeros(box.n_triangles, bool)
        for i in st["poses"]:
            q = p.poses[i]
            T_base_scanner = T_base_part @ q.T_part_scanner
            got = fk(np.radians(q.joints_deg)) @ robot.T_flange_scanner
            assert np.linalg.norm(got[:3, 3] - T_base_scanner[:3, 3]) < 0.01
            assert T_base_scanner[2, 3] > table + 50.0
            seen |= visible(box, Scanner.preset(), ScanConfig(q.T_part_scanner, q.exposure_us))
        assert st["specs"] == [s["name"] for s in p.specs if s["setup"] == st["setup"]]   # its own specs
        assert set(st["specs"]) <= set(st["planned_for"])
        for name in st["specs"]:
            spec = roi.spec(name)
            for f in spec.faces + spec.datums:   # recomputed from the poses, in the part's frame
                m = box.face_ids == f
                assert box.areas[seen & m].sum() >= spec.required_coverage * box.areas[m].sum() - 1e-6


def test_library_call_with_setups(box, two_setups):
    import vpp

    roi, p = two_setups
    again = vpp.plan(box, roi, coverage="fov", candidate_options=OPTS, setups=3)
    # same inputs, same plan (the library's inputs add the command's keys, null where not given)
    assert again.to_dict() == p.to_dict() | {"solver": again.solver, "inputs": again.inputs}
    assert again.inputs == dict.fromkeys(("part", "roi", "scanner", "model", "terms")) | p.inputs
    assert [st["poses"] for st in again.solver["setups"]] == [st["poses"] for st in p.solver["setups"]]


def test_setups_screened_in_worker_processes_equal_one_process(box, two_setups):
    roi, p = two_setups
    q = plan_setups(box, roi, Scanner.preset(), max_setups=3, coverage="fov", candidate_options=OPTS, workers=2)
    assert q.to_dict()["poses"] == p.to_dict()["poses"] and q.specs == p.specs


def test_one_setup_is_the_plan_as_placed(box):
    roi = parse_roi(SPECS, box)
    one = plan_setups(box, roi, Scanner.preset(), max_setups=1, coverage="fov", candidate_options=OPTS)
    single = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS, robot=Robot())
    assert [q.to_dict() for q in one.poses] == [q.to_dict() for q in single.poses]
    assert not one.ok and [s["status"] for s in one.specs] == [s["status"] for s in single.specs]


def test_auto_placement_lays_the_part_where_its_specs_are_seen(box):
    """Only the bottom is specified: as placed (z up) it lies on the table and cannot be seen;
    `choose_first` (``--part-up auto``) screens the placements and plans the one that sees it,
    in one setup: a plain plan whose placement no longer has the bottom down."""
    roi = parse_roi({"specs": [{"name": "base", "type": "flatness", "faces": [2]}]}, box)
    p = plan_setups(box, roi, Scanner.preset(), max_setups=1, choose_first=True, coverage="fov",
                    candidate_options=OPTS)
    assert p.ok and not p.setup_plans and p.specs[0]["predicted"]["fov"]["2"] >= 0.95
    R = np.array(p.solver["part_in_base"])[:3, :3]
    assert (R @ [0, 0, -1])[2] > -0.5                                    # the bottom no longer faces the table
    # as given it would have stayed: the screening keeps the given placement on a tie
    top = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1]}]}, box)
    q = plan_setups(box, top, Scanner.preset(), max_setups=1, choose_first=True, coverage="fov",
                    candidate_options=OPTS)
    assert q.ok and np.allclose(q.solver["part_in_base"], DEFAULT_T_BASE_PART)


def test_a_part_no_setup_can_reach_says_so(box):
    """1.5 m from the robot no placement has a reachable pose: setup 1 fails, the screening
    finds no other placement, and each spec's reason says so."""
    T = np.array(DEFAULT_T_BASE_PART, float)
    T[:3, 3] = [1500.0, 0.0, 0.0]
    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1]}]}, box)
    p = plan_setups(box, roi, Scanner.preset(), robot=Robot(part_in_base=T), max_setups=2, coverage="fov",
                    candidate_options=OPTS)
    assert not p.ok and len(p.setup_plans) == 1 and not p.poses
    assert "nor can any other setup of the part" in p.specs[0]["reason"] and "-z" in p.specs[0]["reason"]


def test_vpp_plan_setups_command(box, tmp_path, capsys):
    mesh, roi = tmp_path / "box.ply", tmp_path / "roi.json"
    write_mesh_ply(mesh, box.vertices, box.triangles, box.face_ids)
    roi.write_text(json.dumps(SPECS))
    # one setup: the bottom's specs fail, and the message points at --setups
    assert main(["plan", str(mesh), "--roi", str(roi), "--coverage", "fov", "--out", str(tmp_path / "one"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "--setups 2" in err and "see less of face 2 (0% of it, 95% required)" in err, err
    out = tmp_path / "two"
    assert main(["plan", str(mesh), "--roi", str(roi), "--coverage", "fov", "--setups", "3", "--out", str(out), "-q"]) == 0
    d = json.loads((out / "plan.json").read_text())
    assert set(d) == {"poses", "specs", "coverage_model", "solver", "inputs"}
    assert len(d["solver"]["setups"]) == 2 and all(s["status"] == "ok" for s in d["specs"])
    for k in (1, 2):
        sub = json.loads((out / f"setup-{k}" / "plan.json").read_text())
        assert [q["T_part_scanner"] for q in sub["poses"]] == [d["poses"][i]["T_part_scanner"]
                                                              for i in d["solver"]["setups"][k - 1]["poses"]]
        assert (out / f"setup-{k}" / "report.html").is_file()
    html = (out / "report.html").read_text()
    # the overview from two sides, then each setup's
    assert "fixtured 2 times" in html and html.count("data:image/png;base64,") == 4
    bottom = tmp_path / "bottom.json"
    bottom.write_text(json.dumps({"specs": [SPECS["specs"][1]]}))
    assert main(["plan", str(mesh), "--roi", str(bottom), "--coverage", "fov", "--part-up", "auto",
                 "--out", str(tmp_path / "auto"), "-q"]) == 0
    assert not (tmp_path / "auto" / "setup-1").exists()
    bad = tmp_path / "bad"
    assert main(["plan", str(mesh), "--roi", str(roi), "--coverage", "fov", "--setups", "2", "--no-robot",
                 "--out", str(bad), "-q"]) == 2
    assert not bad.exists()


def test_only_placements_the_part_rests_in_are_screened():
    """The centre of mass against closed forms (a box, two boxes, a cylinder), and the tipping
    angle of each placement: a cylinder rests on its ends only (on its side it touches the table
    along a line); a mushroom whose cap overhangs its stem falls off the stem's foot, at atan of
    the overhang over the height where it stands; a setup plan never lays a part where it falls."""
    import trimesh

    from scenes import box_mesh, make_part
    from vpp.planning.setups import TIP_DEG, centre_of_mass, tipping_angle

    cube = make_part([box_mesh([0, 0, 0], [10, 20, 40])])
    assert np.allclose(centre_of_mass(cube), [5, 10, 20])
    # a box on its 10 × 20 face: tipped over its nearer edge, 5 mm from the centre at 20 mm height
    assert tipping_angle(cube, "+z") == pytest.approx(np.degrees(np.arctan2(5, 20)))
    assert tipping_angle(cube, "+x") == pytest.approx(np.degrees(np.arctan2(10, 5)))
    cyl = trimesh.creation.cylinder(radius=30.0, height=20.0, sections=64)
    cylinder = make_part([(np.asarray(cyl.vertices), np.asarray(cyl.faces))])
    assert np.allclose(centre_of_mass(cylinder), 0.0, atol=1e-9)
    assert tipping_angle(cylinder, "+z") > 45 and tipping_angle(cylinder, "-z") > 45
    assert all(tipping_angle(cylinder, up) < TIP_DEG for up in ("+x", "-x", "+y", "-y"))
    # stem 10 × 10 × 50 under a cap 60 × 60 × 10 centred 25 mm off the stem's axis
    mush = make_part([box_mesh([-5, -5, 0], [5, 5, 50]), box_mesh([-5, -30, 50], [55, 30, 60])])
    x = (5000 * 0.0 + 36000 * 25.0) / 41000
    z = (5000 * 25.0 + 36000 * 55.0) / 41000
    assert np.allclose(centre_of_mass(mush), [x, 0, z])
    assert tipping_angle(mush, "+z") == pytest.approx(np.degrees(np.arctan2(5 - x, z)))      # < 0: it falls
    assert tipping_angle(mush, "-z") == pytest.approx(np.degrees(np.arctan2(min(x + 5, 55 - x, 30), 60 - z)))  # on the cap
    # planned over setups: the stem's foot is never the placement chosen
    roi = parse_roi({"specs": [{"name": "foot", "type": "flatness", "faces": [1]}]}, mush)
    said = []
    p = plan_setups(mush, roi, Scanner.preset(), max_setups=2, coverage="fov", candidate_options=OPTS,
                    progress=said.append)
    assert any("does not rest by itself with" in m and "+z up (its centre of mass is outside" in m for m in said)
    assert len(p.solver["setups"]) == 2
    for s in p.solver["setups"]:
        assert s["part_up"] == "+z" if s["setup"] == 1 else tipping_angle(mush, s["part_up"]) >= TIP_DEG
