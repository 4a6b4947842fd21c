"""The vpp command: outputs, exit codes, one-line errors, nothing written on bad input."""

import json
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from conftest import EXAMPLES
from vpp.cli import main

POCKET = EXAMPLES / "pocket"


def test_info_json(capsys):
    assert main(["info", str(POCKET / "part.step"), "--edge-length", "4", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert len(info["faces"]) == 29 and info["units"] == "mm"
    assert np.allclose(info["bounding_box_mm"]["size"], [100, 70, 30], atol=1e-6)
    # each face's point lies on it (a roi.json `at` selector picks that face back) and a planar
    # face's normal is its triangles' normal
    from vpp.planning.roi import parse_roi
    from vpp.simulation.part import load_part

    part = load_part(POCKET / "part.step", edge_length=4)
    roi = parse_roi({"specs": [{"name": str(f["id"]), "type": "surface", "at": [f["point_mm"]]}
                               for f in info["faces"]]}, part)
    assert [s.faces for s in roi.specs] == [(f["id"],) for f in info["faces"]]
    planar = [f for f in info["faces"] if f["normal"] is not None]
    assert len(planar) >= 10
    for f in planar:
        assert np.allclose(part.normals[part.face_ids == f["id"]], f["normal"], atol=1e-3)


def test_visible_writes_its_outputs(tmp_path):
    out = tmp_path / "vis"
    rc = main(["visible", str(POCKET / "part.step"), "--config", str(POCKET / "config.json"),
               "--out", str(out), "--edge-length", "3", "-q"])
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == ["mesh.ply", "visible.json", "visible.npy", "visible.png"]
    mask = np.load(out / "visible.npy")
    summary = json.loads((out / "visible.json").read_text())
    assert mask.dtype == bool and summary["visible_triangles"] == int(mask.sum()) > 0
    import trimesh

    mesh = trimesh.load(out / "mesh.ply", process=False)
    assert len(mesh.faces) == len(mask)
    from PIL import Image

    img = np.asarray(Image.open(out / "visible.png"))
    green = (img[..., 1] > img[..., 0] + 40) & (img[..., 1] > img[..., 2] + 40)
    assert green.mean() > 0.05  # the part is drawn, coloured by visibility


def _run(args):
    return subprocess.run([sys.executable, "-m", "vpp.cli", *args], capture_output=True, text=True)


@pytest.mark.parametrize("what", ["empty_step", "bad_config", "bad_scanner", "malformed_json"])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, what):
    part, config, extra = str(POCKET / "part.step"), str(POCKET / "config.json"), []
    if what == "empty_step":
        (tmp_path / "e.step").write_text("")
        part = str(tmp_path / "e.step")
    elif what == "bad_config":
        cfg = json.loads((POCKET / "config.json").read_text())
        cfg["T_part_scanner"][0][0] = 1.5
        (tmp_path / "c.json").write_text(json.dumps(cfg))
        config = str(tmp_path / "c.json")
    elif what == "bad_scanner":
        (tmp_path / "s.json").write_text(json.dumps({"name": "x"}))
        extra = ["--scanner", str(tmp_path / "s.json")]
    else:
        (tmp_path / "c.json").write_text("{")
        config = str(tmp_path / "c.json")
    out = tmp_path / "out"
    r = _run(["visible", part, "--config", config, "--out", str(out), "--edge-length", "4", *extra])
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0], r.stderr
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".out")] == []


def test_simulate_writes_a_recording(tmp_path, capsys):
    from vpp.simulation.recording import Recording

    out = tmp_path / "rec"
    rc = main(["simulate", str(POCKET / "part.step"), "--config", str(POCKET / "config.json"), "--out", str(out),
               "--edge-length", "3", "--scale", "0.1", "--images", "-q"])
    assert rc == 0
    rec = Recording.load(out, with_images=True)
    assert len(rec.points) > 100 and rec.images["left"].shape == (14, 120, 192)
    meta = json.loads((out / "simulation.json").read_text())
    assert meta["points"] == len(rec.points)
    assert (out / "coverage.png").is_file() and (out / "mesh.ply").is_file()
    assert "saturate" not in capsys.readouterr().err
    # the same pose at the longest exposure: the aluminium saturates, and the note says so
    cfg = json.loads((POCKET / "config.json").read_text())
    cfg["exposure_us"] = 16000.0
    (tmp_path / "long.json").write_text(json.dumps(cfg))
    assert main(["simulate", str(POCKET / "part.step"), "--config", str(tmp_path / "long.json"), "--out",
                 str(tmp_path / "long"), "--edge-length", "3", "--scale", "0.1", "-q"]) == 0
    assert "saturate at 16000 µs: a shorter exposure" in capsys.readouterr().err     # (9 in 10 pixels; 500 µs: 4)
    assert len(Recording.load(tmp_path / "long").points) < len(rec.points)


@pytest.mark.parametrize("what, words", [
    ("exposure", "outside the scanner's exposure range"),
    ("outside", "outside the measurement volume"),
    ("term", "unknown term 'glare'"),
    ("param", "unknown parameter 'bounce'"),
])
def test_simulate_bad_input(tmp_path, what, words):
    cfg = json.loads((POCKET / "config.json").read_text())
    terms = []
    if what == "exposure":
        cfg["exposure_us"] = 30000
    elif what == "outside":
        cfg["T_part_scanner"][2][3] += 500
    elif what == "term":
        terms = [{"type": "glare"}]
    else:
        terms = [{"type": "interreflection", "bounce": 2}]
    (tmp_path / "c.json").write_text(json.dumps(cfg))
    (tmp_path / "t.json").write_text(json.dumps(terms))
    out = tmp_path / "out"
    r = _run(["simulate", str(POCKET / "part.step"), "--config", str(tmp_path / "c.json"), "--terms",
              str(tmp_path / "t.json"), "--out", str(out), "--edge-length", "4", "--scale", "0.1", "-q"])
    assert r.returncode == 2, r.stderr
    assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists()


@pytest.mark.skipif(not (EXAMPLES.parents[2].parent / "shared" / "data" / "parts" / "nist").is_dir(),
                    reason="../shared/data/parts/nist is absent")
def test_roi_command_reads_step_pmi(tmp_path):
    nist = EXAMPLES.parents[2].parent / "shared" / "data" / "parts" / "nist" / "nist_ctc_01_asme1_ap242-e1.stp"
    out = tmp_path / "roi.json"
    r = _run(["roi", str(nist), "--out", str(out)])
    assert r.returncode == 0, r.stderr
    roi = json.loads(out.read_text())
    assert len(roi["specs"]) == 6 and all(s["faces"] for s in roi["specs"])
    assert "6 specs" in r.stderr and "every spec asks 95% of each of its faces, datums included" in r.stderr


def test_diagnose_bad_recordings(tmp_path):
    (tmp_path / "recs").mkdir()
    r = _run(["diagnose", str(EXAMPLES / "stair" / "part.step"), "--recordings", str(tmp_path / "recs"),
              "--edge-length", "4", "--out", str(tmp_path / "out")])
    assert r.returncode == 2 and "no recording folders" in r.stderr and not (tmp_path / "out").exists()
    rec = tmp_path / "recs" / "r0"
    rec.mkdir()
    (rec / "config.json").write_text(json.dumps({"exposure_us": 500}))
    (rec / "points.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                                    "property float y\nproperty float z\nend_header\n")
    r = _run(["diagnose", str(EXAMPLES / "stair" / "part.step"), "--recordings", str(tmp_path / "recs"),
              "--edge-length", "4", "--out", str(tmp_path / "out")])
    assert r.returncode == 2 and "r0" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_plan_command_and_library_share_their_defaults(monkeypatch):
    """`vpp plan` and vpp.plan() give the same plan for the same inputs: no default of the
    command line differs from the library's."""
    import inspect

    from vpp.cli import build_parser
    from vpp.planning.plan import plan

    args = build_parser().parse_args(["plan", "part.step", "--roi", "roi.json", "--out", "o"])
    lib = inspect.signature(plan).parameters
    assert args.scale == lib["scale"].default
    assert args.time_limit == lib["time_limit_s"].default
    assert args.seed == lib["seed"].default and args.redundancy == lib["redundancy"].default
    assert args.coverage == lib["coverage"].default
    # and the part is read the same way: the command's meshing defaults are the library's
    import vpp
    import vpp.simulation.part as part_module

    assert args.edge_length is None and args.max_triangles is None
    seen = {}

    def read(path, **kw):
        seen.update(kw)
        raise part_module.PartError("read")

    monkeypatch.setattr(part_module, "load_part", read)
    with pytest.raises(part_module.PartError):
        vpp.plan("part.step", {"specs": []})
    assert seen["edge_length"] is None and seen["max_triangles"] is None and seen["subdivide_to"] is None


@pytest.mark.parametrize("where", ["file", "under_file"])
def test_out_where_a_file_is_is_refused_before_any_work(tmp_path, where):
    (tmp_path / "afile").write_text("mine")
    out = tmp_path / "afile" if where == "file" else tmp_path / "afile" / "sub"
    r = _run(["visible", str(POCKET / "part.step"), "--config", str(POCKET / "config.json"),
              "--out", str(out), "--edge-length", "4"])
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--out" in lines[0] and "afile" in lines[0], r.stderr
    assert "meshing" not in r.stderr                       # refused before the part was even read
    assert (tmp_path / "afile").read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_out_where_no_folder_can_be_made_is_refused_in_one_line():
    """An --out in a folder that takes no new one (here /proc, as a read-only disk would):
    one line naming it and why, before any work (it was a traceback of the staging folder)."""
    from vpp.errors import VppError
    from vpp.outdir import check_out

    if not Path("/proc/self").is_dir():
        pytest.skip("no /proc on this system")
    with pytest.raises(VppError, match=r"--out /proc/vpp-out: cannot write in /proc \("):
        check_out("/proc/vpp-out")
    r = _run(["visible", str(POCKET / "part.step"), "--config", str(POCKET / "config.json"),
              "--out", "/proc/vpp-out", "--edge-length", "4"])
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "/proc" in r.stderr, r.stderr


def test_a_library_write_names_its_folder_not_a_flag(tmp_path):
    """Plan.write from CAM software has no --out: its message names the output folder."""
    from vpp.errors import VppError
    from vpp.planning.report import write_plan

    (tmp_path / "afile").write_text("mine")
    with pytest.raises(VppError, match=r"^output folder .*afile: a file of that name exists"):
        write_plan(tmp_path / "afile", None, None, None, None)   # refused before the plan is read
    assert (tmp_path / "afile").read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_staged_output_replaces_an_earlier_runs_setups_and_keeps_the_rest(tmp_path):
    from vpp.outdir import staged_output

    out = tmp_path / "plan"
    for name in ("setup-1", "setup-2"):
        (out / name).mkdir(parents=True)
        (out / name / "plan.json").write_text("old")
    (out / "notes.txt").write_text("the user's")
    with staged_output(out, replaces=("setup-*",)) as stage:
        (stage / "plan.json").write_text("new")
        (stage / "setup-1").mkdir()
        (stage / "setup-1" / "plan.json").write_text("new 1")
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "plan.json", "setup-1"]
    assert (out / "setup-1" / "plan.json").read_text() == "new 1" and (out / "notes.txt").read_text() == "the user's"
    assert [p.name for p in tmp_path.iterdir()] == ["plan"]   # no staging folder left


@pytest.mark.parametrize("command", ["visible", "predict"])
def test_a_pose_looking_away_is_refused_as_simulate_refuses_it(tmp_path, command):
    cfg = json.loads((POCKET / "config.json").read_text())
    T = np.array(cfg["T_part_scanner"], float)
    T[:3, 1:3] *= -1                                   # turned half about its x: +z away from the part
    cfg["T_part_scanner"] = T.tolist()
    (tmp_path / "away.json").write_text(json.dumps(cfg))
    out = tmp_path / "out"
    r = _run([command, str(POCKET / "part.step"), "--config", str(tmp_path / "away.json"), "--out", str(out),
              "--edge-length", "4", "-q"])
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "outside the measurement volume" in lines[0] and "away.json" in lines[0], r.stderr
    assert not out.exists()


@pytest.mark.parametrize("flags", [["--part-yaw", "nan"], ["--part-in-base", "inf", "0", "0"]])
def test_a_placement_that_is_not_a_number_is_refused_before_any_work(tmp_path, capsys, flags):
    from vpp.cli import main

    out = tmp_path / "out"
    rc = main(["plan", str(POCKET / "part.step"), "--roi", str(POCKET / "roi.json"), "--out", str(out), *flags])
    err = capsys.readouterr().err
    assert rc == 2 and "must be finite numbers" in err and len(err.strip().splitlines()) == 1 and not out.exists()
    from vpp.planning.reach import Robot, part_placement

    with pytest.raises(ValueError, match="finite"):
        part_placement((500.0, float("nan"), 0.0))
    T = np.eye(4)
    T[0, 3] = float("inf")
    with pytest.raises(ValueError, match="NaN or infinite"):
        Robot(part_in_base=T)


def test_a_part_beyond_the_robot_s_reach_is_blamed_on_its_placement(tmp_path, capsys):
    from vpp.cli import main

    out = tmp_path / "out"
    rc = main(["plan", str(POCKET / "part.step"), "--roi", str(POCKET / "roi.json"), "--out", str(out), "-q",
               "--coverage", "fov", "--edge-length", "4", "--part-in-base", "3000", "0", "0"])
    err = capsys.readouterr().err
    assert rc == 2 and "no candidate pose is reachable by the robot: the part stands 3000 mm from its base" in err


def test_the_scanner_mount_is_read_three_ways_and_the_joints_are_for_it(tmp_path, capsys):
    """``--scanner-mount``: 3 numbers, 16 numbers or a JSON file give T_flange_scanner; the plan's
    joints put the scanner, on that mount, at every planned pose (forward kinematics)."""
    from vpp.cli import _scanner_mount, main
    from vpp.planning.reach import fk

    assert np.array_equal(_scanner_mount(["0", "0", "120"])[:3, 3], [0, 0, 120])
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, (10.0, -5.0, 95.0)
    assert np.array_equal(_scanner_mount([str(v) for v in T.ravel()]), T)
    (tmp_path / "mount.json").write_text(json.dumps({"T_flange_scanner": T.tolist()}))
    assert np.array_equal(_scanner_mount([str(tmp_path / "mount.json")]), T)
    out = tmp_path / "out"
    rc = main(["plan", str(POCKET / "part.step"), "--roi", str(POCKET / "roi.json"), "--out", str(out), "-q",
               "--coverage", "fov", "--edge-length", "4", "--scanner-mount", str(tmp_path / "mount.json")])
    assert rc in (0, 2), capsys.readouterr().err
    d = json.loads((out / "plan.json").read_text())
    assert np.allclose(d["solver"]["flange_to_scanner"], T)
    # a plan.json is a mount file too: its solver.flange_to_scanner
    assert np.allclose(_scanner_mount([str(out / "plan.json")]), T)
    T_base_part = np.array(d["solver"]["part_in_base"])
    assert d["poses"]
    for p in d["poses"]:
        got = fk(np.radians(p["joints_deg"])) @ T
        assert np.abs(got[:3, 3] - (T_base_part @ np.array(p["T_part_scanner"]))[:3, 3]).max() < 0.01


@pytest.mark.parametrize("flags, message", [
    (["--scanner-mount", "0", "80"], "takes X Y Z"),
    (["--scanner-mount", *map(str, (2 * np.eye(4)).ravel())], "not a rigid transform"),
    (["--scanner-mount", "missing.json"], "missing.json: no such file"),
    (["--scanner-mount", "0", "0", "80", "--no-robot"], "drop --no-robot"),
])
def test_a_bad_scanner_mount_is_refused_before_any_work(tmp_path, capsys, monkeypatch, flags, message):
    from vpp.cli import main

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    rc = main(["plan", str(POCKET / "part.step"), "--roi", str(POCKET / "roi.json"), "--out", str(out), *flags])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1 and not out.exists(), err
