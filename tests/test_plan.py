"""The planner on a box on a table: FOV and simulated plans, plan.json, report, errors."""

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from conftest import EXAMPLES
from scenes import faced_box
from vpp.cli import main
from vpp.planning.plan import plan
from vpp.planning.roi import parse_roi
from vpp.simulation.plyio import write_mesh_ply
from vpp.simulation.scanner import Scanner


@pytest.fixture(scope="module")
def box():
    """A 60 x 40 x 25 mm box standing on z = 0, split into its 6 faces (ids 1..6 by normal)."""
    return faced_box()


OPTS = dict(n_cap=12, standoffs=(200.0, 240.0), normals_per_face=1, rolls_deg=(0.0,), exposures_us=(150.0, 400.0))


def test_fov_plan_covers_the_top_and_a_side(box):
    roi = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": ["top"]},
                               {"name": "side", "type": "perpendicularity", "faces": [3], "datums": [1],
                                "required_coverage": 0.9}]}, box)
    p = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS)
    assert p.ok and 1 <= len(p.poses) <= 2
    d = p.to_dict()
    assert set(d) == {"poses", "specs", "coverage_model", "solver", "inputs"}
    assert set(d["solver"]) >= {"status", "objective", "bound", "gap", "seconds"}
    side = d["specs"][1]   # DESIGN's keys, with the spec's type and which of its faces are datums
    assert (side["type"], side["faces"], side["datums"]) == ("perpendicularity", [3, 1], [1])
    for s in d["specs"]:
        assert set(s["predicted"]) == {"learned", "fov", "simulated"} and s["status"] == "ok"
        assert all(v >= s["required_coverage"] for v in s["predicted"]["fov"].values())
    # the union of the chosen poses' visibility really covers the faces (recomputed here)
    from vpp.coverage.visibility import visible
    from vpp.simulation.config import ScanConfig

    cov = np.zeros(box.n_triangles, bool)
    for pose in d["poses"]:
        cov |= visible(box, Scanner.preset(), ScanConfig(np.array(pose["T_part_scanner"]), pose["exposure_us"]))
    top = box.face_ids == 1
    assert box.areas[cov & top].sum() >= 0.95 * box.areas[top].sum()
    # where the simulation of those poses acquires less than required, the plan warns, naming
    # exactly those faces (and says nothing where it acquires enough)
    short = sorted({int(f) for s in d["specs"] for f, v in s["predicted"]["simulated"].items()
                    if v + 1e-9 < s["required_coverage"]})
    warned = [w for w in d["solver"].get("warnings", []) if w.startswith("FOV-only")]
    if short:
        assert len(warned) == 1 and [int(f) for f in re.findall(r"face (\d+) \(", warned[0])] == short, warned
    else:
        assert not warned
    # and marks those specs at risk (their status stays the planning model's)
    risky = [s["name"] for s in d["specs"]
             if any(v + 1e-9 < s["required_coverage"] for v in s["predicted"]["simulated"].values())]
    assert p.at_risk == risky and all(("at_risk" in s) == (s["name"] in risky) for s in d["specs"])
    from vpp.planning.plan import percent_pair

    assert percent_pair(0.046, 0.05) == ("4.6%", "5%") and percent_pair(0.02, 0.05) == ("2%", "5%")
    assert percent_pair(0.0499, 0.05) == ("4.99%", "5%") and percent_pair(0.05, 0.05) == ("5%", "5%")


def test_fov_plan_scans_at_the_scanners_default_exposure(box):
    # visibility knows nothing of exposure: with all exposures offered its tie-break would pick the
    # shortest; an FOV-only plan leaves the scanner at its default instead
    roi = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": ["top"]}]}, box)
    scanner = Scanner.preset()
    opts = {k: v for k, v in OPTS.items() if k != "exposures_us"}
    p = plan(box, roi, scanner, coverage="fov", candidate_options=opts)
    assert p.poses and {q.exposure_us for q in p.poses} == {scanner.sensor.exposure_default_us}
    named = plan(box, roi, scanner, coverage="fov", candidate_options=OPTS)
    assert {q.exposure_us for q in named.poses} <= set(OPTS["exposures_us"])


def test_redundant_fov_plan_sees_every_counted_triangle_twice(box):
    from vpp.coverage.visibility import visible
    from vpp.simulation.config import ScanConfig

    roi = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": ["top"]}]}, box)
    one = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS)
    two = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS, redundancy=2)
    assert two.ok and two.solver["redundancy"] == 2 and len(two.poses) > len(one.poses)
    count = sum(visible(box, Scanner.preset(), ScanConfig(p.T_part_scanner, p.exposure_us)).astype(int)
                for p in two.poses)
    top = box.face_ids == 1
    assert box.areas[(count >= 2) & top].sum() >= 0.95 * box.areas[top].sum()


def test_simulated_plan_with_a_physics_term_switched_on(box, tmp_path):
    """Terms (what vpp diagnose found) enter the simulated coverage model: a robot that misses every
    pose by 3 mm puts every point 3 mm from where the plan expects it, so the same spec becomes
    unreachable (no ICP in the planner's model)."""
    from vpp.simulation.terms import make_term

    roi = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": [1], "required_coverage": 0.5}]}, box)
    assert plan(box, roi, Scanner.preset(), coverage="simulated", candidate_options=OPTS, scale=0.15).ok
    miss = [make_term({"type": "pose_error", "dx_mm": 3.0, "dz_mm": 3.0})]
    p = plan(box, roi, Scanner.preset(), coverage="simulated", candidate_options=OPTS, scale=0.15, terms=miss)
    assert p.specs[0]["status"] == "unreachable" and p.specs[0]["predicted"]["simulated"]["1"] < 0.5
    bad = tmp_path / "terms.json"
    bad.write_text('[{"type": "sunshine"}]')
    mesh = tmp_path / "box.ply"
    write_mesh_ply(mesh, box.vertices, box.triangles, box.face_ids)
    r = tmp_path / "roi.json"
    r.write_text(json.dumps({"specs": [{"name": "t", "type": "flatness", "faces": [1]}]}))
    assert main(["plan", str(mesh), "--roi", str(r), "--terms", str(bad), "--out", str(tmp_path / "o"), "-q"]) == 2
    assert not (tmp_path / "o").exists()


def test_bottom_face_is_reported_unreachable(box):
    roi = parse_roi({"specs": [{"name": "base", "type": "flatness", "faces": ["bottom"]}]}, box)
    p = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS)
    assert not p.ok and p.specs[0]["status"] == "unreachable"
    assert "cannot reach 95%" in p.specs[0]["reason"] and "face 2 at 0%" in p.specs[0]["reason"]


def test_simulated_plan_is_checked_by_the_simulation(box):
    roi = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": [1], "required_coverage": 0.8}]}, box)
    p = plan(box, roi, Scanner.preset(), coverage="simulated", candidate_options=OPTS, scale=0.15)
    assert p.ok
    assert min(p.specs[0]["predicted"]["simulated"].values()) >= 0.8
    # theoretical visibility is at least what the simulation acquires
    assert p.specs[0]["predicted"]["fov"]["1"] >= p.specs[0]["predicted"]["simulated"]["1"]


def test_vpp_plan_command_and_report(tmp_path, box):
    mesh = tmp_path / "box.ply"
    write_mesh_ply(mesh, box.vertices, box.triangles, box.face_ids)
    roi = tmp_path / "roi.json"
    roi.write_text(json.dumps({"specs": [{"name": "top_flat", "type": "flatness", "faces": [1]}]}))
    out = tmp_path / "plan"
    rc = main(["plan", str(mesh), "--roi", str(roi), "--coverage", "fov", "--out", str(out), "-q"])
    assert rc == 0
    d = json.loads((out / "plan.json").read_text())
    assert d["coverage_model"] == "fov" and d["inputs"]["part"].startswith("sha256:")
    assert all(len(p["joints_deg"]) == 6 for p in d["poses"])
    html = (out / "report.html").read_text()
    assert "top_flat" in html and "data:image/png;base64," in html
    # the plan's warnings (FOV-only: what the simulation of its poses acquires) are on the page
    assert all(f"<b>Warning:</b> {w}" in html for w in d["solver"].get("warnings", []))
    # and the solver's status in words (what it says of the pose count)
    from vpp.planning.setcover import STATUS_MEANING, status_meaning

    assert status_meaning(d["solver"]["status"]) and status_meaning(d["solver"]["status"]) in html
    assert status_meaning("core_optimal, optimal by exhaustive search").startswith("proved the fewest")
    assert status_meaning("no such status") == "" and all(STATUS_MEANING.values())
    # the robot at each pose: the arm's lines drawn (dark grey, 2 px) in cell.png, on the page too
    from PIL import Image

    cell = np.asarray(Image.open(out / "cell.png").convert("RGB")).astype(int)
    assert (np.abs(cell - [60, 60, 70]).sum(axis=2) < 10).sum() > 1500 and "id='cell'" in html
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("headless Chromium is not installed (scripts/test.sh installs it as root)")
    shot = tmp_path / "shot.png"
    subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                    "--disable-component-update", "--no-first-run", f"--user-data-dir={tmp_path / 'chrome'}",
                    "--window-size=1000,900", f"--screenshot={shot}", (out / "report.html").as_uri()],
                   check=True, capture_output=True, timeout=120)
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    blue = (img[..., 2] > img[..., 0] + 60) & (img[..., 2] > 120)
    assert blue.sum() > 2000  # the part, coloured by predicted coverage, is drawn on the page


def test_vpp_plan_exposures_option(tmp_path, box, capsys):
    """--exposures sets the candidates' exposures (an FOV-only plan then scans at one of them,
    not at the scanner's default), and one outside the scanner's range is refused by name."""
    mesh = tmp_path / "box.ply"
    write_mesh_ply(mesh, box.vertices, box.triangles, box.face_ids)
    roi = tmp_path / "roi.json"
    roi.write_text(json.dumps({"specs": [{"name": "top_flat", "type": "flatness", "faces": [1]}]}))
    out = tmp_path / "plan"
    assert main(["plan", str(mesh), "--roi", str(roi), "--coverage", "fov", "--exposures", "3000",
                 "--out", str(out), "-q"]) == 0
    d = json.loads((out / "plan.json").read_text())
    assert d["poses"] and {p["exposure_us"] for p in d["poses"]} == {3000.0}
    capsys.readouterr()                      # (its warnings)
    bad = tmp_path / "bad"
    assert main(["plan", str(mesh), "--roi", str(roi), "--exposures", "1000", "90000", "--out", str(bad), "-q"]) == 2
    err = capsys.readouterr().err
    assert "90000" in err and "exposure range" in err and len(err.strip().splitlines()) == 1 and not bad.exists()
    # the library call is refused the same way (the check is the candidates')
    from vpp.errors import ConfigError

    roi_obj = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": [1]}]}, box)
    with pytest.raises(ConfigError, match="90000"):
        plan(box, roi_obj, Scanner.preset(), coverage="fov", candidate_options=dict(OPTS, exposures_us=(90000.0,)))


def test_vpp_plan_cap_views_option(tmp_path, box, capsys):
    """--cap-views sets the candidate views on the sphere cap: each is offered at two standoffs
    and two rolls, so the FOV-only candidates grow by four per view more (none of the box's
    collide), and a count below one is refused by name with nothing written."""
    mesh = tmp_path / "box.ply"
    write_mesh_ply(mesh, box.vertices, box.triangles, box.face_ids)
    roi = tmp_path / "roi.json"
    roi.write_text(json.dumps({"specs": [{"name": "top_flat", "type": "flatness", "faces": [1]}]}))
    counts = {}
    for n in (5, 12):
        out = tmp_path / f"plan{n}"
        assert main(["plan", str(mesh), "--roi", str(roi), "--coverage", "fov", "--cap-views", str(n), "--no-robot",
                     "--out", str(out), "-q"]) == 0
        counts[n] = json.loads((out / "plan.json").read_text())["solver"]["candidates"]
    assert counts[12] - counts[5] == 4 * 7
    capsys.readouterr()                      # (their warnings)
    bad = tmp_path / "bad"
    assert main(["plan", str(mesh), "--roi", str(roi), "--cap-views", "0", "--out", str(bad), "-q"]) == 2
    err = capsys.readouterr().err
    assert "--cap-views" in err and len(err.strip().splitlines()) == 1 and not bad.exists()
    # the flags are checked before the part is read: a missing part is not what is reported
    for flags, words in ((["--scale", "0"], "--scale"), (["--setups", "2", "--no-robot"], "--no-robot"),
                         (["--workers", "0"], "--workers")):
        assert main(["plan", str(tmp_path / "absent.step"), "--roi", str(roi), *flags, "--out", str(bad), "-q"]) == 2
        err = capsys.readouterr().err
        assert words in err and "absent" not in err and len(err.strip().splitlines()) == 1 and not bad.exists()


def test_vpp_plan_bad_roi(tmp_path):
    roi = tmp_path / "roi.json"
    roi.write_text(json.dumps({"specs": [{"name": "x", "type": "flatness", "faces": [999]}]}))
    out = tmp_path / "plan"
    rc = main(["plan", str(EXAMPLES / "stair" / "part.step"), "--roi", str(roi), "--edge-length", "4",
               "--out", str(out), "-q"])
    assert rc == 2 and not out.exists()


def test_the_default_placement_rests_the_part_on_the_table(box, tmp_path, capsys):
    """A part whose CAD origin is at its centre (the box shifted down by half its 25 mm height)
    stands on the table by default, in `vpp plan` and vpp.plan() alike: its origin 12.5 mm above
    the base's z = 0, the joints for that; an explicit placement is taken as given; a part laid
    upside down rests on its top."""
    from dataclasses import replace

    import vpp
    from vpp.cli import main
    from vpp.planning.reach import fk, part_placement, resting_on_table

    centred = replace(box, vertices=box.vertices - [0.0, 0.0, 12.5])
    roi = {"specs": [{"name": "top", "type": "flatness", "faces": [1]}]}
    p = vpp.plan(centred, roi, coverage="fov", candidate_options=OPTS, seed=3)
    T = np.array(p.solver["part_in_base"])
    assert p.ok and np.allclose(T[:3, 3], [500.0, 0.0, 12.5])
    low = (centred.vertices @ T[:3, :3].T + T[:3, 3])[:, 2].min()
    assert abs(low) < 1e-9
    mount = np.array(p.solver["flange_to_scanner"])
    for q in p.to_dict()["poses"]:       # the joints reach the pose over the part where it stands
        reached = fk(np.radians(q["joints_deg"])) @ mount
        assert np.allclose(reached[:3, 3], (T @ np.array(q["T_part_scanner"]))[:3, 3], atol=0.01)
    down = resting_on_table(centred.vertices, part_placement((500.0, 0.0, 0.0), "-z"))
    assert np.isclose(down[2, 3], 12.5) and np.isclose((centred.vertices @ down[:3, :3].T)[:, 2].min() + 12.5, 0)
    # the command: the same placement, said in its progress; --part-in-base as given
    mesh = tmp_path / "centred.ply"
    write_mesh_ply(mesh, centred.vertices, centred.triangles, face_id=centred.face_ids)
    (tmp_path / "roi.json").write_text(json.dumps(roi))
    for flags, z in [([], 12.5), (["--part-in-base", "500", "0", "30"], 30.0)]:
        out = tmp_path / f"plan{len(flags)}"
        rc = main(["plan", str(mesh), "--roi", str(tmp_path / "roi.json"), "--coverage", "fov", "--cap-views", "8",
                   "--out", str(out), *flags])
        placed = np.array(json.loads((out / "plan.json").read_text())["solver"]["part_in_base"])
        said = capsys.readouterr().err
        assert rc == 0 and np.isclose(placed[2, 3], z), flags
        assert ("rests on the table: its origin 12.5 mm above it" in said) == (not flags), said


def test_library_call(box, tmp_path):
    import vpp

    roi = tmp_path / "roi.json"
    roi.write_text(json.dumps({"specs": [{"name": "top", "type": "flatness", "faces": [1]}]}))
    p = vpp.plan(box, roi, coverage="fov", candidate_options=OPTS, seed=3)
    again = vpp.plan(box, roi, coverage="fov", candidate_options=OPTS, seed=3)
    assert p.ok and p.to_dict()["poses"] == again.to_dict()["poses"]  # same inputs, same plan
    # as `vpp plan`: the UR5e cell by default (joint angles, the part's place), the roi's hash
    d = p.to_dict()
    assert all(len(q["joints_deg"]) == 6 for q in d["poses"]) and "part_in_base" in d["solver"]
    assert d["inputs"]["roi"].startswith("sha256:")
    # the scanner mount the joints are for, and the mesh and code the plan was made with
    from vpp.planning.reach import DEFAULT_T_FLANGE_SCANNER

    assert d["solver"]["flange_to_scanner"] == DEFAULT_T_FLANGE_SCANNER.tolist()
    assert d["inputs"]["mesh"]["triangles"] == box.n_triangles and d["inputs"]["vpp"] == vpp.__version__
    edges = np.linalg.norm(box.corners - np.roll(box.corners, 1, axis=1), axis=2)     # (by hand)
    assert d["inputs"]["mesh"]["mean_edge_mm"] == pytest.approx(edges.mean(), abs=1e-4)
    # and writes what the command writes: plan.json (the plan's own dict), report.html, pictures
    p.write(tmp_path / "out")
    assert sorted(f.name for f in (tmp_path / "out").iterdir()) == ["cell.png", "coverage.png", "coverage_back.png",
                                                                  "plan.json", "report.html"]
    assert json.loads((tmp_path / "out" / "plan.json").read_text()) == json.loads(json.dumps(d))
    assert "top" in (tmp_path / "out" / "report.html").read_text()
    from vpp.planning.plan import plan as plain_plan

    with pytest.raises(ValueError, match="Plan.write needs the part"):
        plain_plan(box, parse_roi(json.loads(roi.read_text()), box), Scanner.preset(), coverage="fov",
                   candidate_options=OPTS).write(tmp_path / "none")
    assert not (tmp_path / "none").exists()
    # no robot when asked (None or False), and the roi.json content as a dict
    free = vpp.plan(box, json.loads(roi.read_text()), coverage="fov", candidate_options=OPTS, seed=3, robot=False)
    assert free.ok and all("joints_deg" not in q for q in free.to_dict()["poses"])
    # the inputs carry the command's keys (null where not given), a dict ROI its content's hash
    assert set(free.inputs) >= {"part", "roi", "scanner", "model", "terms", "seed"}
    assert free.inputs["roi"].startswith("sha256:") and free.inputs["scanner"] is None
    assert repr(free).startswith(f"Plan({free.robot_poses} robot poses") and "1 ok" in repr(free) and len(repr(free)) < 200
    with pytest.raises(TypeError, match="robot"):
        vpp.plan(box, roi, coverage="fov", candidate_options=OPTS, robot="ur5e")
    with pytest.raises(TypeError, match="part: expected a vpp Part or the path"):
        vpp.plan(None, roi, coverage="fov")
    # the command's --exposures and --cap-views as keywords
    few = vpp.plan(box, roi, coverage="fov", candidate_options=OPTS, seed=3, exposures=[2000, 700], cap_views=6)
    assert few.ok and {q.exposure_us for q in few.poses} <= {700.0, 2000.0}
    # options checked as the command checks its flags, each named, before any work
    for bad, error, words in [({"max_poses": 0}, ValueError, "max_poses must be ≥ 1"),
                              ({"setups": 2, "robot": None}, ValueError, "setups > 1 needs the robot"),
                              ({"workers": 0}, ValueError, "workers"), ({"redundancy": 0}, ValueError, "redundancy"),
                              ({"exposures_per_pose": 0}, ValueError, "exposures_per_pose"),
                              ({"scale": 0.0}, ValueError, "scale"), ({"seed": "a"}, TypeError, "seed"),
                              ({"terms": "interreflection"}, TypeError, "name of a term"),
                              ({"terms": [1]}, TypeError, "terms")]:
        with pytest.raises(error, match=words):
            vpp.plan(box, roi, coverage="fov", candidate_options=OPTS, **bad)


def test_robot_visits_group_consecutive_scans_of_one_pose():
    from vpp.planning.plan import robot_visits

    a, b = np.eye(4), np.eye(4)
    b[0, 3] = 5.0
    assert robot_visits([a, a, b, a]) == [[0, 1], [2], [3]]
    assert robot_visits([]) == []


def test_simulated_plan_with_several_exposures_per_pose(box):
    """Multiple-exposure mode: never more robot poses than single-exposure plans; the scans of one
    pose are consecutive at ascending exposure, and the plan still meets what it predicts."""
    roi = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": [1], "required_coverage": 0.8},
                               {"name": "side", "type": "surface", "faces": [3], "required_coverage": 0.5}]}, box)
    one = plan(box, roi, Scanner.preset(), coverage="simulated", candidate_options=OPTS, scale=0.15)
    two = plan(box, roi, Scanner.preset(), coverage="simulated", candidate_options=OPTS, scale=0.15,
               exposures_per_pose=2)
    assert one.ok and two.ok
    assert two.robot_poses <= one.robot_poses == len(one.poses)
    assert two.solver["robot_poses"] == two.robot_poses and two.solver["exposures_per_pose"] == 2
    from vpp.planning.plan import robot_visits

    for visit in robot_visits([p.T_part_scanner for p in two.poses]):
        e = [two.poses[k].exposure_us for k in visit]
        assert e == sorted(e) and len(set(e)) == len(e) <= 2


def test_a_face_short_of_its_requirement_still_gets_what_the_candidates_can_give(box):
    """Side face 5 asks for all of its area, and the cap's candidates alone (no pose along its
    normal) acquire a tenth of it under the simulated model: its spec is unreachable, yet the plan
    covers at least BEST_EFFORT of what all candidates together give it instead of leaving it
    out (an empty plan)."""
    from vpp.planning.candidates import generate_candidates
    from vpp.planning.matrix import coverage_matrix
    from vpp.planning.plan import BEST_EFFORT

    opts = dict(OPTS, normals_per_face=0)
    roi = parse_roi({"specs": [{"name": "side", "type": "surface", "faces": [5], "required_coverage": 1.0}]}, box)
    scanner = Scanner.preset()
    p = plan(box, roi, scanner, coverage="simulated", candidate_options=opts, scale=0.15)
    assert p.specs[0]["status"] == "unreachable" and not p.ok
    cands = generate_candidates(box, scanner, roi.mask(box), seed=0, **opts)
    A = coverage_matrix(box, scanner, cands, roi.mask(box), "simulated", scale=0.15)
    areas = box.areas[roi.mask(box)]
    best = areas[np.asarray(A.sum(axis=0)).ravel() > 0].sum() / areas.sum()
    assert 0.05 < best < 0.5
    got = p.specs[0]["predicted"]["simulated"]["5"]
    assert BEST_EFFORT * best - 1e-9 <= got <= best + 1e-9
    assert len(p.poses) >= 1
    assert p.specs[0]["predicted"]["simulated"]["5"] >= BEST_EFFORT * best - 1e-9


def test_a_plate_larger_than_the_field_of_view_is_tiled_by_face_normal_views():
    """A 400 x 250 mm plate's top (100 000 mm², 14 near fields of view) gets enough face-normal
    views to tile it, spread over it; the FOV-only plan covers its top where one view per face
    (the cap around the plate's centre and one normal) cannot."""
    from scenes import box_mesh
    from vpp.planning.candidates import generate_candidates, normals_for_face
    from vpp.simulation.part import Part

    v, t = box_mesh([-200, -125, 0], [200, 125, 10], subdivisions=5)
    n = Part(v.astype(float), t.astype(np.int64), np.ones(len(t), np.int64)).normals
    plate = Part(v.astype(float), t.astype(np.int64), np.where(n[:, 2] > 0.9, 1, 2).astype(np.int64), name="plate")
    scanner = Scanner.preset()
    k = normals_for_face(400 * 250, scanner)
    w, h = scanner.measurement_volume.fov_near
    assert k == int(np.ceil(400 * 250 / (0.5 * w * h)))
    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1], "required_coverage": 0.95}]}, plate)
    opts = dict(n_cap=8, rolls_deg=(0.0,))
    cands = generate_candidates(plate, scanner, roi.mask(plate), **opts)
    normal = np.array([c.T_part_scanner[:3, 3] for c in {c.view: c for c in cands if c.kind == "normal"}.values()])
    assert len(normal) == k
    # spread: no two views closer than a third of the near field of view's width
    d = np.linalg.norm(normal[:, None, :2] - normal[None, :, :2], axis=-1) + 1e9 * np.eye(k)
    assert d.min() > w / 3
    tiled = plan(plate, roi, scanner, coverage="fov", candidate_options=opts)
    single = plan(plate, roi, scanner, coverage="fov", candidate_options=dict(opts, normals_per_face=1))
    assert tiled.ok and tiled.specs[0]["predicted"]["fov"]["1"] >= 0.95
    assert not single.ok and single.specs[0]["status"] == "unreachable"


def test_a_part_out_of_the_robots_reach_is_reported_with_the_remedy(box):
    """The box 1.5 m from the UR5e's base (reach 850 mm): no candidate is reachable, the top's
    spec is unreachable, and the reason says that poses out of reach would see it, and what to do."""
    from vpp.planning.reach import DEFAULT_T_BASE_PART, Robot

    T = np.array(DEFAULT_T_BASE_PART, float)
    T[:3, 3] = [1500.0, 0.0, 0.0]
    roi = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": [1]}]}, box)
    p = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS, robot=Robot(part_in_base=T))
    assert p.specs[0]["status"] == "unreachable" and not p.poses
    assert "1 (up to 100% visible)" in p.specs[0]["reason"] and "--part-in-base" in p.specs[0]["reason"]
    # within reach the reason has no such remedy (the bottom is unseen from anywhere)
    roi = parse_roi({"specs": [{"name": "bottom", "type": "flatness", "faces": [2]}]}, box)
    p = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS, robot=Robot())
    assert p.specs[0]["status"] == "unreachable" and "--part-in-base" not in p.specs[0]["reason"]


def test_a_plan_with_a_mount_inside_the_wrist_warns(box):
    """A robot whose scanner mount (0 0 80, session 29's default) puts the housing's back 50 mm
    behind the flange face: the plan says so among its warnings, naming the option; the default
    mount does not warn."""
    from vpp.planning.reach import Robot, _translation

    roi = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": [1]}]}, box)
    p = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS,
             robot=Robot(flange_to_scanner=_translation(0.0, 0.0, 80.0)))
    assert any("45 mm into the robot's wrist" in w and "--scanner-mount" in w for w in p.solver["warnings"])
    p = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS, robot=Robot())
    assert not any("wrist" in w for w in p.solver.get("warnings", []))


@pytest.mark.parametrize("up, yaw", [("-z", 0.0), ("+x", 30.0)])
def test_a_part_laid_on_another_face_is_planned_where_it_lies(box, up, yaw):
    """The box's bottom (face 2) rests on the table as modelled: no pose sees it. Laid upside
    down (or on its -x side, face 4 then down), the face that now points up is planned and
    met; the poses come back in the part's own frame: the robot's joints reach
    T_base_part · T_part_scanner within 0.01 mm, every scanner stays above the table the part
    now lies on, and each pose looks at the face from outside it."""
    from vpp.planning.reach import Robot, fk, part_placement

    face = {"-z": 2, "+x": 3}[up]
    roi = parse_roi({"specs": [{"name": "flat", "type": "flatness", "faces": [face]}]}, box)
    upright = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS, robot=Robot())
    T_base_part = part_placement((450.0, 50.0, 0.0), up, yaw)
    robot = Robot(part_in_base=T_base_part)
    p = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS, robot=robot)
    assert np.allclose(upright.solver["part_in_base"], Robot().T_base_part)
    if up == "-z":
        assert upright.specs[0]["status"] == "unreachable"
    assert p.ok and p.poses and p.specs[0]["predicted"]["fov"][str(face)] >= 0.95
    assert np.allclose(p.solver["part_in_base"], T_base_part)
    table = (box.vertices @ T_base_part[:3, :3].T + T_base_part[:3, 3])[:, 2].min()
    centre = box.barycentres[box.face_ids == face].mean(axis=0)
    normal = box.normals[box.face_ids == face][0]
    for q in p.poses:
        T_base_scanner = T_base_part @ q.T_part_scanner
        got = fk(np.radians(q.joints_deg)) @ robot.T_flange_scanner
        assert np.linalg.norm(got[:3, 3] - T_base_scanner[:3, 3]) < 0.01
        assert T_base_scanner[2, 3] > table + 50.0
        assert (q.T_part_scanner[:3, 3] - centre) @ normal > 100.0  # in front of the face, in the part frame


def test_plan_json_loads_back(box, tmp_path):
    roi = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": [1]}]}, box)
    p = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS)
    p.save(tmp_path / "plan.json")
    from vpp.planning.plan import Plan

    q = Plan.load(tmp_path / "plan.json")
    assert q.to_dict() == json.loads((tmp_path / "plan.json").read_text())
    assert q.robot_poses == p.robot_poses and q.ok == p.ok


@pytest.mark.parametrize("model", ["simulated", "learned", "probabilities"])
def test_coverage_matrix_in_worker_processes_equals_one_process(model):
    """The views' nominal scans (or the learned model's predictions, or its probability levels,
    the model loaded again in each process from its file) in two processes give the matrix of
    one, bit for bit."""
    from vpp.coverage.predict import load_predictor
    from vpp.planning.candidates import generate_candidates
    from vpp.planning.matrix import coverage_matrix
    from vpp.simulation.part import load_part

    part = load_part(EXAMPLES / "stair" / "part.step", edge_length=3.0)
    scanner = Scanner.preset()
    mask = np.ones(part.n_triangles, bool)
    cands = generate_candidates(part, scanner, mask, seed=0, **{**OPTS, "exposures_us": (1000.0, 4000.0)})[:6]
    pred = load_predictor(seed=2) if model != "simulated" else None
    kw = dict(scale=0.15, seed=2, predictor=pred, probabilities=model == "probabilities")
    name = "learned" if model == "probabilities" else model
    one = coverage_matrix(part, scanner, cands, mask, name, **kw)
    two = coverage_matrix(part, scanner, cands, mask, name, workers=2, **kw)
    assert len({c.view for c in cands}) >= 2 and one.nnz > 0
    assert (one != two).nnz == 0
    if model == "probabilities":     # uint8 units of 1/250 where the model sees a chance, none unseen
        fov = coverage_matrix(part, scanner, cands, mask, "fov")
        assert one.dtype == np.uint8 and one.data.min() >= 1 and len(np.unique(one.data)) > 20
        assert (one.astype(bool) > fov).nnz == 0


def test_coverage_progress_says_the_time_left_at_the_rate_so_far():
    from vpp.planning.matrix import eta_text

    assert eta_text(10.0, 25, 100) == ", about 30 s left"
    assert eta_text(100.0, 25, 147) == ", about 8 min left"       # 4 s a view, 122 views: 488 s
    assert eta_text(100.0, 147, 147) == "" and eta_text(0.0, 0, 147) == ""


def test_the_overview_numbers_the_poses_and_outlines_the_faces(box):
    """The report's pictures: each robot pose numbered at its frustum (the scans of one pose
    share a number range), and each CAD face outlined, so that faces of one colour and
    orientation stay apart (the same box with one face id shows none of those lines)."""
    from dataclasses import replace as dc_replace

    from vpp.planning.report import overview_picture, pose_labels

    scanner = Scanner.preset()
    T1, T2 = np.eye(4), np.eye(4)
    T1[:3, 3], T2[:3, 3] = [0, 0, -250], [40, 0, -250]
    labels = pose_labels(scanner, [T1, T1.copy(), T2, T1])
    assert [t for _, t in labels] == ["1,2,4", "3"]
    assert [t for _, t in pose_labels(scanner, [T1, T1, T1, T2])] == ["1-3", "4"]
    np.testing.assert_allclose(labels[1][0], [40, 0, -250 + scanner.measurement_volume.near])
    grey = np.full((box.n_triangles, 3), 0.6)
    faced = overview_picture(box, scanner, grey, [], size=(300, 200)).astype(int)
    one = overview_picture(dc_replace(box, face_ids=np.ones(box.n_triangles, np.int64)), scanner, grey, [],
                           size=(300, 200)).astype(int)
    darker = (faced.sum(axis=2) < one.sum(axis=2) - 60).sum()
    assert darker > 100, darker                      # the edges between the box's visible faces


def test_the_overview_sees_a_placed_part_as_it_stands_on_the_table():
    """Laid on the face whose normal is -y (base +z = part +y), the overview's up is the part's +y
    and its viewpoint the base-frame one turned into the part's frame."""
    from vpp.planning.report import VIEW_DIRECTION, view_frame

    d, up = view_frame(None)
    np.testing.assert_allclose(up, [0, 0, 1]) and np.testing.assert_allclose(d, VIEW_DIRECTION)
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]          # part +y → base +z, part +z → base -y
    T[:3, 3] = [450, 0, 0]
    d, up = view_frame(T.tolist())
    np.testing.assert_allclose(up, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ d, VIEW_DIRECTION, atol=1e-12)


def test_a_face_out_of_one_specs_reach_is_planned_for_the_others_it_can_reach():
    """A face named by a 50 % spec that the candidates cannot give (they give 32 %) and by a
    30 % spec: planned for the 30 %, not for BEST_EFFORT × 32 % = 28.8 %, which would fail both."""
    from vpp.planning.plan import BEST_EFFORT, best_effort

    assert best_effort(0.32, [0.5, 0.3]) == pytest.approx(0.3)
    assert best_effort(0.32, [0.5]) == pytest.approx(BEST_EFFORT * 0.32)
    assert best_effort(0.32, [0.5, 0.1]) == pytest.approx(BEST_EFFORT * 0.32)   # 0.1 is met on the way
    assert best_effort(0.32, [0.5, 0.32]) == pytest.approx(0.32)


def test_an_unreachable_face_says_whether_the_poses_see_it(box):
    """At 50 µs the nominal simulation acquires under a third of the top that every pose above
    sees in full; the bottom on the table no pose sees. Both specs are unreachable, but only
    the bottom is hidden from the poses (a second setup's job): solver["unreachable_faces"]
    tells them apart, and the top's reason says how much of it the poses see."""
    from vpp.planning.reach import Robot

    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1], "required_coverage": 0.9},
                               {"name": "base", "type": "flatness", "faces": [2], "required_coverage": 0.5}]}, box)
    opts = dict(OPTS, exposures_us=(50.0,))
    p = plan(box, roi, Scanner.preset(), coverage="simulated", candidate_options=opts, scale=0.15, robot=Robot())
    u = p.solver["unreachable_faces"]
    assert [s["status"] for s in p.specs] == ["unreachable", "unreachable"]
    assert u["1"]["achievable"] < 0.9 <= u["1"]["visible"] and u["2"]["visible"] == 0.0
    assert "those poses see 100% of face 1" in p.specs[0]["reason"]


def test_a_face_the_learned_model_gives_little_points_to_its_probabilities():
    """A learned plan whose model (here one that calls covered only the top and a strip of a side)
    leaves a side short that its poses see: the reason says that physics, not the placement, is
    short, and names --learned-objective expected."""
    from vpp.coverage.visibility import visible
    from vpp.simulation.part import subdivide

    fine = subdivide(faced_box(), 1.4)
    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1], "required_coverage": 0.3},
                               {"name": "side", "type": "flatness", "faces": [3], "required_coverage": 0.2}]}, fine)
    side = fine.face_ids == 3
    strip = side & (fine.barycentres[:, 1] - fine.barycentres[side, 1].min() < 1.5)

    def pred(part, scanner, config):
        return visible(part, scanner, config) & ((part.face_ids == 1) | strip)

    p = plan(fine, roi, Scanner.preset(), coverage="learned", predictor=pred,
             candidate_options=dict(OPTS, exposures_us=(1000.0,)))
    side_spec = p.specs[1]
    assert p.specs[0]["status"] == "ok" and side_spec["status"] == "unreachable"
    assert "which another placement would not change" in side_spec["reason"]
    assert "--learned-objective expected counts the model's probabilities" in side_spec["reason"]


def test_learned_plan_counts_each_face_at_its_expected_coverage(box):
    """The learned plan under the expected objective: each face's reported learned coverage is
    the expected coverage of the chosen poses over the scenarios, recomputed here from the
    predictor's calibrated probabilities (union_share of the poses' candidates), close to
    1 − Π(1 − p) of independent scans, and the spec's status follows it; the thresholded union
    is reported under the default ``learned_objective="threshold"``."""
    from vpp.coverage.predict import load_predictor
    from vpp.planning.expected import sampled_mask, union_share
    from vpp.simulation.config import ScanConfig

    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1], "required_coverage": 0.3},
                               {"name": "side", "type": "flatness", "faces": [3], "required_coverage": 0.05}]}, box)
    pred = load_predictor()
    opts = dict(OPTS, exposures_us=(1000.0, 4000.0))
    p = plan(box, roi, Scanner.preset(), coverage="learned", predictor=pred, candidate_options=opts,
             learned_objective="expected")
    assert p.solver["learned_objective"] == "expected" and p.solver["learned_union"] == "independent" and p.poses
    probs = [pred.expected(box, Scanner.preset(), ScanConfig(np.asarray(q.T_part_scanner), q.exposure_us),
                           [q.exposure_us])[0] for q in p.poses]
    best = union_share(probs, [q.candidate for q in p.poses], seed=0)
    assert np.array_equal(p.covered["learned"], best)
    exact = 1 - np.prod(1 - np.array(probs), axis=0)
    top = box.face_ids == 1
    # the 8 scenarios' sampling error, a few % of the face on a mesh of large triangles
    assert (box.areas * best)[top].sum() == pytest.approx((box.areas * exact)[top].sum(), abs=0.03 * box.areas[top].sum())
    sample = sampled_mask(box.face_ids, np.isin(box.face_ids, [1, 3]), seed=0)
    for s in p.specs:
        f = s["faces"][0]
        m = (box.face_ids == f) & sample          # the triangles that stand for the face
        want = float((box.areas[m] * best[m]).sum() / box.areas[m].sum())
        assert s["predicted"]["learned"][str(f)] == pytest.approx(want, abs=1e-12)
        assert (s["status"] == "ok") == (want + 1e-9 >= s["required_coverage"])
    assert np.array_equal(best * 8, np.round(best * 8)) and best.max() > 0    # shares of 8 scenarios
    t = plan(box, roi, Scanner.preset(), coverage="learned", predictor=pred, candidate_options=opts)
    assert t.solver["learned_objective"] == "threshold" and t.covered["learned"].dtype == bool
    with pytest.raises(ValueError, match="learned_objective"):
        plan(box, roi, Scanner.preset(), coverage="learned", predictor=pred, candidate_options=opts,
             learned_objective="mean")


def test_learned_setups_plan_meets_each_face_in_every_sampled_setup(box, monkeypatch, tmp_path):
    """learned_objective="setups": the plan's reported learned coverage of each face is its
    coverage in the sampled setup where it gets least (setup_covered of the poses, recomputed
    here), below its expected share; every spec the plan calls ok is met in every setup; the
    plan counts the setups it meets in full; a model without a setup spread is refused with a
    message naming the fix."""
    from types import SimpleNamespace

    from vpp.coverage.predict import load_predictor
    from vpp.planning.expected import sampled_mask, setup_covered, union_share  # noqa: F401
    from vpp.simulation.config import ScanConfig

    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1], "required_coverage": 0.3},
                               {"name": "side", "type": "flatness", "faces": [3], "required_coverage": 0.05}]}, box)
    pred = load_predictor()
    monkeypatch.setattr(pred, "checkpoint", SimpleNamespace(meta={"setup_spread": {"rho": 0.8, "kappa": 0.5}}))
    opts = dict(OPTS, exposures_us=(1000.0, 4000.0))
    p = plan(box, roi, Scanner.preset(), coverage="learned", predictor=pred, candidate_options=opts,
             learned_objective="setups", learned_setups=6)
    info = p.solver["learned_setups"]
    assert (info["setups"], info["rho"], info["kappa"]) == (6, 0.8, 0.5) and p.poses
    probs = [pred.expected(box, Scanner.preset(), ScanConfig(np.asarray(q.T_part_scanner), q.exposure_us),
                           [q.exposure_us])[0] for q in p.poses]
    cands = [q.candidate for q in p.poses]
    cov = setup_covered(probs, cands, [int(round(q.exposure_us)) for q in p.poses], box.face_ids, seed=0,
                        setups=6, rho=0.8, kappa=0.5)
    sample = sampled_mask(box.face_ids, np.isin(box.face_ids, [1, 3]), seed=0, per_face=100)
    mean = union_share(probs, cands, seed=0)
    all_met = True
    for s in p.specs:
        f = s["faces"][0]
        m = (box.face_ids == f) & sample
        per_setup = cov[:, m] @ box.areas[m] / box.areas[m].sum()
        assert s["predicted"]["learned"][str(f)] == pytest.approx(per_setup.min(), abs=1e-12)
        assert per_setup.min() <= float(box.areas[m] @ mean[m] / box.areas[m].sum()) + 0.15
        assert (s["status"] == "ok") == (per_setup.min() + 1e-9 >= s["required_coverage"])
        all_met &= s["status"] == "ok"
    assert info["met"] == (6 if all_met else info["met"]) and 0 <= info["met"] <= 6
    # the check on 200 setups of other draws, recomputed
    from vpp.planning.expected import holdout_setups

    again = holdout_setups(probs, cands, [int(round(q.exposure_us)) for q in p.poses], box.face_ids, box.areas,
                       {1: 0.3, 3: 0.05}, sample, 1_000_003, 200, 0.8, 0.5)
    assert info["holdout"] == again and 0.0 <= again["met"] <= min(again["faces"].values())
    # the price of each pose: for 1..n−1 scans the plan that meets every face in the most sampled
    # setups, never fewer setups with more poses; --max-poses 1 keeps a plan meeting at least as many
    trade = info["tradeoff"]
    assert len(p.poses) > 1 and [t["scans"] for t in trade] == list(range(1, len(trade) + 1))
    mets = [t["setups_met"] for t in trade]
    assert mets == sorted(mets) and mets[-1] <= 6 and all(0.0 <= t["holdout"] <= 1.0 for t in trade)
    one = plan(box, roi, Scanner.preset(), coverage="learned", predictor=pred, candidate_options=opts,
               learned_objective="setups", learned_setups=6, max_poses=1)
    assert len(one.poses) == 1 and one.solver["learned_setups"]["met"] >= trade[0]["setups_met"]
    # the solver's figures are of the plan before the cut, and the plan says so
    assert one.solver["max_poses"] == {"max_poses": 1, "optimum_robot_poses": p.robot_poses}
    # the report says the plan's estimate and shows the trade-off, one row per pose count
    from vpp.planning.report import write_report

    write_report(tmp_path, box, Scanner.preset(), p, np.isin(box.face_ids, [1, 3]))
    page = (tmp_path / "report.html").read_text()
    assert f"in {info['holdout']['met']:.0%} of 200 setups it was not made with" in page
    table = page.split("Fewer poses")[1].split("</table>")[0]
    assert table.count("<tr>") == len(trade) + 2 and f"{trade[-1]['holdout']:.0%}</td>" in table
    monkeypatch.setattr(pred, "checkpoint", SimpleNamespace(meta={"setup_spread": {"rho": 0.8}}))
    with pytest.raises(ValueError, match="vpp calibrate"):
        plan(box, roi, Scanner.preset(), coverage="learned", predictor=pred, candidate_options=opts,
             learned_objective="setups")


def test_setups_tradeoff_checks_plans_from_the_matrix_as_a_plan_is_checked(box):
    """The trade-off's plans (fewer poses than the optimum) are checked on the hold-out setups
    from the coverage matrix's probabilities: the same figure as the plan's own check, which
    predicts its poses afresh (pose_probabilities)."""
    from vpp.coverage.predict import load_predictor
    from vpp.planning.candidates import generate_candidates
    from vpp.planning.expected import holdout_setups, sampled_mask
    from vpp.planning.matrix import coverage_matrix
    from vpp.planning.plan import _setups_tradeoff
    from vpp.simulation.config import ScanConfig

    scanner, pred = Scanner.preset(), load_predictor()
    roi_mask = np.isin(box.face_ids, [1, 3])
    cands = generate_candidates(box, scanner, roi_mask, **dict(OPTS, exposures_us=(1000.0, 4000.0)))
    P = coverage_matrix(box, scanner, cands, roi_mask, "learned", predictor=pred, probabilities=True)
    sample = sampled_mask(box.face_ids, roi_mask, seed=0, per_face=100)
    req = {1: 0.3, 3: 0.05}
    plans = [([0], 2), ([1, len(cands) - 1], 3), ([2, 3, 5], 6)]
    spread = {"rho": 0.8, "kappa": 0.5, "setups": 6}
    got = _setups_tradeoff(box, cands, P, np.flatnonzero(roi_mask), plans, req, sample, 7, spread)
    for (scans, met), t in zip(plans, got):
        probs = [pred.expected(box, scanner, ScanConfig(cands[c].T_part_scanner, cands[c].exposure_us),
                               [cands[c].exposure_us])[0] for c in scans]
        ref = holdout_setups(probs, scans, [int(round(cands[c].exposure_us)) for c in scans], box.face_ids,
                             box.areas, req, sample, 7, 200, 0.8, 0.5)
        assert (t["holdout"], t["scans"], t["setups_met"]) == (ref["met"], len(scans), met)
        assert t["poses"] == len({cands[c].view for c in scans})
    assert any(0.0 < t["holdout"] < 1.0 for t in got)       # a figure that could be wrong


def test_learned_setups_plan_keeps_every_exposure_of_its_poses(box, monkeypatch):
    """Under sampled setups with several exposures per pose, each robot pose of the plan is
    scanned at every exposure it offers (up to N): no tie-break trims a pose to fewer (what the
    other objectives do, and this objective did before, on this very instance), since each
    exposure is another chance in the setups the plan was not made with. The count of robot poses
    is the set cover's."""
    from types import SimpleNamespace

    from vpp.coverage.predict import load_predictor

    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1], "required_coverage": 0.3},
                               {"name": "side", "type": "flatness", "faces": [3], "required_coverage": 0.05}]}, box)
    pred = load_predictor()
    monkeypatch.setattr(pred, "checkpoint", SimpleNamespace(meta={"setup_spread": {"rho": 0.8, "kappa": 0.5}}))
    opts = dict(OPTS, exposures_us=(250.0, 1000.0, 4000.0))
    p = plan(box, roi, Scanner.preset(), coverage="learned", predictor=pred, candidate_options=opts,
             exposures_per_pose=3, learned_objective="setups", learned_setups=4)
    per_pose = {}
    for q in p.poses:
        per_pose.setdefault(tuple(np.round(np.asarray(q.T_part_scanner)[:3, 3], 6)), []).append(q.exposure_us)
    assert p.poses and len(per_pose) == p.robot_poses == p.solver["robot_poses"]
    assert all(sorted(e) == [250.0, 1000.0, 4000.0] for e in per_pose.values())



def test_learned_setups_plan_with_exposures_correlated(box, monkeypatch):
    """A model whose setup spread carries the measured correlation between exposures: the plan
    reports it, each face's reported coverage is its least over the sampled setups as the set
    cover drew them (recomputed here with each pose's robot-pose key), and its hold-out check is
    the same function's on other draws."""
    from types import SimpleNamespace

    from vpp.coverage.predict import load_predictor
    from vpp.planning.expected import holdout_setups, pose_key, sampled_mask, setup_covered
    from vpp.simulation.config import ScanConfig

    corr = {"stops": {"1": 0.7, "2": 0.2, "3": -0.4}, "grid_us": [250.0, 500.0, 1000.0, 2000.0, 4000.0]}
    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1], "required_coverage": 0.3},
                               {"name": "side", "type": "flatness", "faces": [3], "required_coverage": 0.05}]}, box)
    pred = load_predictor()
    monkeypatch.setattr(pred, "checkpoint", SimpleNamespace(
        meta={"setup_spread": {"rho": 0.8, "kappa": 0.5, "exposure_correlation": corr}}))
    opts = dict(OPTS, exposures_us=(250.0, 500.0, 1000.0))
    p = plan(box, roi, Scanner.preset(), coverage="learned", predictor=pred, candidate_options=opts,
             exposures_per_pose=3, learned_objective="setups", learned_setups=5)
    info = p.solver["learned_setups"]
    assert info["exposure_correlation"] == corr and p.poses
    probs = [pred.expected(box, Scanner.preset(), ScanConfig(np.asarray(q.T_part_scanner), q.exposure_us),
                           [q.exposure_us])[0] for q in p.poses]
    cands, levels = [q.candidate for q in p.poses], [int(round(q.exposure_us)) for q in p.poses]
    views = [pose_key(q.T_part_scanner) for q in p.poses]
    assert len(set(views)) == p.robot_poses < len(p.poses)
    cov = setup_covered(probs, cands, levels, box.face_ids, seed=0, setups=5, rho=0.8, kappa=0.5, views=views,
                        exposure_correlation=corr)
    sample = sampled_mask(box.face_ids, np.isin(box.face_ids, [1, 3]), seed=0, per_face=100)
    for s in p.specs:
        f = s["faces"][0]
        m = (box.face_ids == f) & sample
        least = (cov[:, m] @ box.areas[m] / box.areas[m].sum()).min()
        assert s["predicted"]["learned"][str(f)] == pytest.approx(least, abs=1e-12)
        assert (s["status"] == "ok") == (least + 1e-9 >= s["required_coverage"])
    again = holdout_setups(probs, cands, levels, box.face_ids, box.areas, {1: 0.3, 3: 0.05}, sample, 1_000_003, 200,
                           0.8, 0.5, views, corr)
    assert info["holdout"] == again
    indep = holdout_setups(probs, cands, levels, box.face_ids, box.areas, {1: 0.3, 3: 0.05}, sample, 1_000_003, 200,
                           0.8, 0.5)
    assert indep["faces"] != again["faces"]          # the correlation changes the draws


def _setups_box(box, monkeypatch, side: float):
    """The box's top at 20 % and its side at ``side``, planned by the shipped model under six
    sampled setups of a fixed spread (rho 0.8, kappa 0.5) at two exposures: (roi, plan keywords)."""
    from types import SimpleNamespace

    from vpp.coverage.predict import load_predictor

    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1], "required_coverage": 0.2},
                               {"name": "side", "type": "flatness", "faces": [3], "required_coverage": side}]}, box)
    pred = load_predictor()
    monkeypatch.setattr(pred, "checkpoint", SimpleNamespace(meta={"setup_spread": {"rho": 0.8, "kappa": 0.5}}))
    return roi, dict(coverage="learned", predictor=pred, candidate_options=dict(OPTS, exposures_us=(1000.0, 4000.0)),
                     learned_objective="setups", learned_setups=6)


def _padded(real, status: str):
    """A set cover that answers one candidate more than ``real`` does, with ``status`` and bound 1
    (as HiGHS stopping at its time limit, or at greedy, with a weak bound)."""
    from dataclasses import replace

    def solve(A, areas, groups, **k):
        r = real(A, areas, groups, **k)
        extra = next(j for j in range(A.shape[0]) if j not in r.chosen)
        return replace(r, chosen=list(r.chosen) + [extra], status=status, objective=r.objective + 1,
                       bound=1.0, gap=1 - 1 / (r.objective + 1))
    return solve


def test_setups_plan_exhaustive_search_recovers_and_proves_the_optimum(box, monkeypatch):
    """Under sampled setups every plan of up to three poses is searched (setcover.most_blocks):
    when the set cover stops with a plan one pose too large (as HiGHS does at its time limit, or
    with nothing better than greedy), the plan of the optimum's size that meets every setup is
    taken instead; when the set cover's plan is the optimum but unproved, the search proves it
    (no plan one pose smaller meets every setup) and the gap in poses closes."""
    from dataclasses import replace

    import vpp.planning.setcover as setcover

    roi, kw = _setups_box(box, monkeypatch, 0.02)
    ref = plan(box, roi, Scanner.preset(), **kw)
    n = len(ref.poses)
    assert ref.solver["status"] == "optimal" and 2 <= n <= 3 and ref.solver["learned_setups"]["met"] == 6
    real = setcover.solve

    monkeypatch.setattr(setcover, "solve", _padded(real, "time_limit"))   # one pose more than the optimum
    got = plan(box, roi, Scanner.preset(), **kw)
    assert got.solver["status"] == "exhaustive" and got.solver["gap"] == 0.0
    assert len(got.poses) == n and got.solver["learned_setups"]["met"] == 6

    def unproved(A, areas, groups, **k):                    # the optimum, its bound too weak
        return replace(real(A, areas, groups, **k), status="greedy", bound=1.0, gap=0.5)

    monkeypatch.setattr(setcover, "solve", unproved)
    got = plan(box, roi, Scanner.preset(), **kw)
    assert got.solver["status"] == "greedy, optimal by exhaustive search"
    # what is left of the gap is the exposures' tie-break, worth less than a pose in all
    assert 0.0 <= got.solver["gap"] < 0.01 and got.solver["bound"] == n
    assert [q.candidate for q in got.poses] == [q.candidate for q in ref.poses]


def test_setups_plan_bound_counts_the_sizes_the_exhaustive_search_ruled_out(box, monkeypatch):
    """When the optimum is past the sizes searched exhaustively (here four poses, where sizes up to
    three are), their failure still bounds the set cover: no plan of three poses meets every
    setup, so no smaller plan does, and the optimum has four poses at least. A set cover that stops
    one pose too large with a weak bound then leaves the beam's plan of four, proved the fewest,
    and one that stops at the optimum itself is proved optimal."""
    from dataclasses import replace

    import vpp.planning.setcover as setcover

    roi, kw = _setups_box(box, monkeypatch, 0.05)
    ref = plan(box, roi, Scanner.preset(), **kw)
    assert ref.solver["status"] == "optimal" and ref.solver["robot_poses"] == 4
    assert ref.solver["learned_setups"]["met"] == 6
    real = setcover.solve

    monkeypatch.setattr(setcover, "solve", _padded(real, "greedy"))       # one pose more than the optimum
    got = plan(box, roi, Scanner.preset(), **kw)
    assert got.solver["status"] == "beam, optimal by exhaustive search", got.solver["status"]
    # (the bound is the plan's objective: four poses and the exposures' tie-break, worth less than a pose)
    assert got.solver["gap"] == 0.0 and 4.0 <= got.solver["bound"] < 4.01 and got.solver["robot_poses"] == 4
    assert got.solver["learned_setups"]["met"] == 6

    def unproved(A, areas, groups, **k):                    # the optimum, its bound too weak
        return replace(real(A, areas, groups, **k), status="greedy", bound=1.0, gap=0.75)

    monkeypatch.setattr(setcover, "solve", unproved)
    got = plan(box, roi, Scanner.preset(), **kw)
    assert got.solver["status"] == "greedy, optimal by exhaustive search" and got.solver["bound"] == 4.0


def test_learned_setups_margin_raises_each_setups_requirement(box, monkeypatch):
    """robust_margin under sampled setups: each face must get its requirement plus the margin in
    every sampled setup (here reachable: recomputed from the plan's poses), which takes more
    scans than the plain plan; the setups met are still counted at the requirement itself."""
    from vpp.planning.expected import sampled_mask, setup_covered
    from vpp.simulation.config import ScanConfig

    roi, kw = _setups_box(box, monkeypatch, 0.05)
    pred = kw["predictor"]
    plain = plan(box, roi, Scanner.preset(), **kw)
    wide = plan(box, roi, Scanner.preset(), robust_margin=0.1, **kw)
    assert wide.solver["learned_setups"]["margin"] == 0.1 and len(wide.poses) > len(plain.poses)
    sample = sampled_mask(box.face_ids, np.isin(box.face_ids, [1, 3]), seed=0, per_face=100)

    def least(p):
        probs = [pred.expected(box, Scanner.preset(), ScanConfig(np.asarray(q.T_part_scanner), q.exposure_us),
                               [q.exposure_us])[0] for q in p.poses]
        cov = setup_covered(probs, [q.candidate for q in p.poses], [int(round(q.exposure_us)) for q in p.poses],
                            box.face_ids, seed=0, setups=6, rho=0.8, kappa=0.5)
        out = {}
        for f in (1, 3):
            m = (box.face_ids == f) & sample
            out[f] = float((cov[:, m] @ box.areas[m] / box.areas[m].sum()).min())
        return out

    got, base = least(wide), least(plain)
    assert got[1] >= 0.3 - 1e-6 and got[3] >= 0.15 - 1e-6            # requirement + margin in every setup
    assert base[1] < 0.3 or base[3] < 0.15                           # which the plain plan does not give
    assert wide.solver["learned_setups"]["met"] == 6 and all(s["status"] == "ok" for s in wide.specs)


def test_a_plan_on_a_coarse_mesh_warns_once(tmp_path, capsys):
    """A 12-triangle box planned with the simulated coverage: the warning that its triangles are
    too coarse is in plan.json's solver warnings and said once on stderr, not on every spec."""
    import trimesh

    m = trimesh.creation.box((60, 40, 25))
    fid = 1 + np.argmax(np.concatenate([m.face_normals, -m.face_normals], axis=1), axis=1)
    mesh = tmp_path / "box.ply"
    write_mesh_ply(mesh, m.vertices + [0, 0, 12.5], m.faces, fid)
    roi = tmp_path / "roi.json"
    roi.write_text(json.dumps({"specs": [{"name": "top", "type": "flatness", "faces": [3]},
                                         {"name": "side", "type": "flatness", "faces": [1]},
                                         {"name": "bottom", "type": "flatness", "faces": [6]}]}))
    out = tmp_path / "plan"
    rc = main(["plan", str(mesh), "--roi", str(roi), "--coverage", "simulated", "--scale", "0.1", "--no-robot",
               "--cap-views", "4", "--exposures", "1000", "--out", str(out), "-q"])
    printed = capsys.readouterr()
    d = json.loads((out / "plan.json").read_text())
    assert rc == 2 and any(s["status"] != "ok" for s in d["specs"])       # the bottom is on the table
    assert len(d["solver"]["warnings"]) == 1 and "coarse" in d["solver"]["warnings"][0]
    assert printed.err.count("triangles are coarse") == 1 and "triangles are coarse" not in printed.out


def test_poses_that_only_add_to_faces_that_cannot_be_met_are_counted():
    """A box on a 260 mm plate: the plate (100 % required, its part under the box hidden) cannot
    be met and is planned for the most it can get, which takes poses the box's top does not
    need. The plan counts them, and the plan of the top alone is no larger than what is left."""
    from scenes import grid_plane
    from vpp.simulation.part import Part

    box = faced_box(2)
    v, t = grid_plane(260.0, 10.0)
    part = Part(np.vstack([box.vertices, v]), np.vstack([box.triangles, t + len(box.vertices)]),
                np.concatenate([box.face_ids, np.full(len(t), 7)]), {1: "top"}, name="box on plate")
    specs = [{"name": "top", "type": "flatness", "faces": [1]},
             {"name": "plate", "type": "flatness", "faces": [7], "required_coverage": 1.0}]
    said = []
    p = plan(part, parse_roi({"specs": specs}, part), Scanner.preset(), coverage="fov", candidate_options=OPTS,
             progress=said.append)
    assert [s["status"] for s in p.specs] == ["ok", "unreachable"]
    extra = p.solver["best_effort_poses"]
    assert 1 <= extra < p.robot_poses and any("add only to faces that cannot be met" in m for m in said)
    alone = plan(part, parse_roi({"specs": specs[:1]}, part), Scanner.preset(), coverage="fov", candidate_options=OPTS)
    assert alone.ok and alone.robot_poses <= p.robot_poses - extra and "best_effort_poses" not in alone.solver


def test_a_face_on_the_table_does_not_move_the_cap(box):
    """The bottom, which no pose above the table sees, in the ROI beside the top: the cap views
    stay those of the top alone (centred on it, not pulled 12.5 mm down towards the table)."""
    from vpp.planning.candidates import generate_candidates

    scanner = Scanner.preset()
    top, bottom = box.face_ids == 1, box.face_ids == 2
    cap = lambda mask: [c.T_part_scanner for c in generate_candidates(box, scanner, mask, seed=0, **OPTS)  # noqa: E731
                        if c.kind == "cap"]
    alone, both = cap(top), cap(top | bottom)
    assert len(alone) == len(both) > 0
    assert all(np.allclose(a, b) for a, b in zip(alone, both))


def test_the_benchmark_finishes_a_short_execution_with_poses_that_face_what_it_missed(box):
    """first_time_right.py's finishing plan: for a plan of two exposures a pose, the poses of a
    simulated plan of the missed face alone, each a robot visit at both exposures, the first facing
    that face; for one exposure a pose, the whole ROI's plan, a scan a visit."""
    import importlib.util

    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("first_time_right", root / "benchmarks" / "first_time_right.py")
    ftr = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ftr)
    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1], "required_coverage": 0.5},
                               {"name": "side", "type": "flatness", "faces": [3], "required_coverage": 0.3}]}, box)
    req = {1: 0.5, 3: 0.3}
    opts = {k: v for k, v in OPTS.items() if k != "exposures_us"}
    T = np.eye(4)
    assert ftr.finishing_key([(T, 150.0), (T, 400.0)], [3]) == ((150.0, 400.0), 2, (3,))
    assert ftr.finishing_key([(T, 150.0)], [3]) == ((150.0,), 1, ())
    visits = ftr.finishing_visits(box, roi, req, Scanner.preset(), None, (150.0, 400.0), 2, (3,), candidate_options=opts)
    assert visits and all(len(v) <= 2 and all(np.array_equal(v[0][0], w[0]) for w in v) for v in visits)
    assert any(len(v) == 2 for v in visits)
    n3 = box.normals[box.face_ids == 3].mean(axis=0)
    axis = np.asarray(visits[0][0][0])[:3, 2]          # the scanner looks along its +z
    assert axis @ n3 < -0.5, (axis, n3)
    whole = ftr.finishing_visits(box, roi, req, Scanner.preset(), None, (150.0,), 1, (), candidate_options=opts)
    assert whole and all(len(v) == 1 for v in whole)


@pytest.fixture(scope="module")
def plate():
    """A 300 x 200 x 20 mm plate on z = 0, larger than the field of view (ids as faced_box's)."""
    from scenes import box_mesh, make_part
    from vpp.simulation.part import Part

    v, t = box_mesh([-150, -100, 0], [150, 100, 20], subdivisions=5)
    part = make_part([(v, t)])
    n = part.normals
    fid = 1 + np.argmax(np.stack([n[:, 2], -n[:, 2], n[:, 0], -n[:, 0], n[:, 1], -n[:, 1]], 1), axis=1)
    return Part(part.vertices, part.triangles, fid.astype(np.int64), {1: "top", 2: "bottom"}, name="plate")


def test_the_margin_tie_break_and_a_headroom_floor(plate):
    """The plate's top at 30 %, each triangle twice (FOV): of the 4-pose plans, the set cover's
    own leaves the top 0.13 of its headroom (what the poses see at all above 30 %, over what
    every candidate sees above it), the margin tie-break's 0.74 with as many poses;
    ``min_headroom=0.9`` takes more poses and leaves at least 0.9, recomputed here from the
    poses' own visibility and every candidate's."""
    from vpp.coverage.visibility import visible
    from vpp.planning.candidates import generate_candidates
    from vpp.simulation.config import ScanConfig

    roi = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": ["top"],
                                "required_coverage": 0.3}]}, plate)
    kw = dict(coverage="fov", candidate_options=OPTS, redundancy=2)
    own = plan(plate, roi, Scanner.preset(), margin=False, **kw)
    tied = plan(plate, roi, Scanner.preset(), **kw)
    floor = plan(plate, roi, Scanner.preset(), min_headroom=0.9, **kw)
    assert len(tied.poses) == len(own.poses) and tied.ok and own.ok
    assert own.solver["headroom"]["share"] < 0.3 < 0.6 < tied.solver["headroom"]["share"]
    h = floor.solver["headroom"]
    assert h["min_headroom"] == 0.9 and h["share"] >= 0.9 - 1e-6 and floor.ok
    assert len(floor.poses) > len(tied.poses)
    top = plate.face_ids == 1

    def seen_share(poses):
        seen = np.zeros(plate.n_triangles, bool)
        for p in poses:
            seen |= visible(plate, Scanner.preset(), ScanConfig(p.T_part_scanner, p.exposure_us))
        return plate.areas[seen & top].sum() / plate.areas[top].sum()

    # share = (seen − 0.3) / (reach − 0.3): both plans imply the same reach, what every candidate sees
    reach = [0.3 + (seen_share(p.poses) - 0.3) / p.solver["headroom"]["share"] for p in (own, floor)]
    assert abs(reach[0] - reach[1]) < 1e-6 and 0.5 < reach[0] <= 1 + 1e-9, reach


def test_the_unreachable_reason_names_the_arm_through_the_part_and_folded_into_itself():
    from vpp.planning.plan import unreachable_text

    both = unreachable_text({"reach": 97, "table": 0, "self": 2, "part": 48})
    assert "through the part: 48 poses" in both and "into itself or its scanner: 2 poses" in both
    assert unreachable_text({"reach": 3, "self": 0, "part": 0}) == ""
    assert "part" not in unreachable_text({"self": 1})


def test_a_plan_says_how_the_robot_moves_between_its_poses(box):
    """A multi-pose plan of the box's four sides: plan.json's solver.moves has one row per move
    between consecutive robot poses, each clear (as a joint move, with another joint turn or
    branch, or through via postures) or said blocked; the joints written still reproduce every
    pose."""
    from vpp.planning.moves import check_move
    from vpp.planning.reach import Robot, fk

    roi = parse_roi({"specs": [{"name": "sides", "type": "flatness", "faces": [3, 4, 5, 6]}]}, box)
    robot = Robot()
    p = plan(box, roi, Scanner.preset(), coverage="fov", candidate_options=OPTS, robot=robot)
    assert p.robot_poses >= 2
    moves = p.solver["moves"]
    assert len(moves) == p.robot_poses - 1
    assert [m["robot_poses"] for m in moves] == [[k, k + 1] for k in range(1, p.robot_poses)]
    placed = robot.avoiding(box)
    for m in moves:
        q0, q1 = (np.radians(p.poses[m[k]].joints_deg) for k in ("from", "to"))
        assert check_move(placed, box, q0, q1).clear == (m["clear"] and not m.get("via_joints_deg"))
    for q in p.poses:
        T = np.asarray(p.solver["part_in_base"]) @ q.T_part_scanner
        assert np.abs(fk(np.radians(q.joints_deg)) @ robot.T_flange_scanner - T).max() < 0.01


def test_the_arm_is_drawn_where_the_robot_stands():
    """arm_lines: the chain starts at the base's origin and ends at the flange, in the part's
    frame; the scanner's body is its 12 box edges, 200, 70 and 140 mm long (BODY_MIN … BODY_MAX)."""
    from vpp.planning.reach import DEFAULT_T_BASE_PART, DEFAULT_T_FLANGE_SCANNER, Q_HOME, fk
    from vpp.planning.report import arm_lines

    lines = arm_lines(Q_HOME, DEFAULT_T_BASE_PART, DEFAULT_T_FLANGE_SCANNER)
    chain, edges = lines[0], lines[1:]
    T_pb = np.linalg.inv(DEFAULT_T_BASE_PART)
    assert np.allclose(chain[0], T_pb[:3, 3]) and np.allclose(chain[-1], (T_pb @ fk(Q_HOME))[:3, 3])
    lengths = sorted(round(float(np.linalg.norm(e[1] - e[0])), 6) for e in edges)
    assert lengths == [70.0] * 4 + [140.0] * 4 + [200.0] * 4
