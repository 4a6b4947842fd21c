"""vpp check: what recordings acquired of the specs, on a box whose answer is known."""

import json

import numpy as np
import pytest

from scenes import faced_box
from vpp.cli import main
from vpp.errors import RecordingError
from vpp.planning.check import check_recordings
from vpp.planning.roi import parse_roi
from vpp.simulation.config import ScanConfig, look_at
from vpp.simulation.recording import Recording, load_recordings
from vpp.simulation.scanner import Scanner

ROI = {"specs": [{"name": "top_flat", "type": "flatness", "faces": ["top"], "required_coverage": 0.4},
                 {"name": "side", "type": "flatness", "faces": [3], "required_coverage": 0.5}]}


def _top_recording(box, x_range, step=0.2, shift=(0.0, 0.0, 0.0)) -> Recording:
    """Points on a grid of ``step`` over the box's top (z = 25) where x lies in ``x_range``, as a
    scanner 219 mm above it would record them (its frame), the nominal pose moved by ``shift`` (a
    hand–eye error: the points stay where the part is)."""
    lo, hi = x_range
    x, y = np.meshgrid(np.arange(lo + step / 2, hi, step), np.arange(-20 + step / 2, 20, step))
    pts = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 25.0)])
    T = look_at([0.0, 0.0, 244.0], [0.0, 0.0, 25.0], up=(0.0, 1.0, 0.0))
    T_off = T.copy()
    T_off[:3, 3] += shift
    cfg = ScanConfig(T_off, 1000.0)
    inv = np.linalg.inv(T_off)
    return Recording(cfg, pts @ inv[:3, :3].T + inv[:3, 3])


def _top_share_left_of(box, x0: float) -> float:
    """The top's area share of its triangles that reach within ε_d = 0.3 mm of x < ``x0`` (the
    points fill that strip densely): the closed-form label, by the mesh."""
    top = box.face_ids == 1
    reach = box.corners[:, :, 0].min(axis=1) < x0 + 0.3
    return float(box.areas[top & reach].sum() / box.areas[top].sum())


def test_half_the_top_recorded_is_half_acquired_and_a_side_short():
    box = faced_box()
    roi = parse_roi(ROI, box)
    rec = _top_recording(box, (-30.0, 0.0))
    res = check_recordings(box, Scanner.preset(), [rec], roi)
    expect = _top_share_left_of(box, 0.0)
    assert 0.6 < expect < 0.65          # half the top and the column of triangles touching x = 0
    assert res.faces[1]["acquired"] == pytest.approx(expect, abs=1e-9)
    assert res.faces[1]["visible"] == pytest.approx(1.0)
    assert res.faces[3]["acquired"] == 0.0
    assert [s["status"] for s in res.specs] == ["ok", "short"]
    assert res.first_time_right is False and res.short_faces == [3]
    # the other half of the top in a second recording: the union covers the whole top
    both = check_recordings(box, Scanner.preset(), [rec, _top_recording(box, (0.0, 30.0))], roi)
    assert both.faces[1]["acquired"] == pytest.approx(1.0)
    checked = sum(box.face_areas[f] for f in (1, 3))      # a recording's share is of the checked faces' area
    assert both.recordings[0]["acquired"] == pytest.approx(expect * box.face_areas[1] / checked, abs=1e-9)


def test_a_recording_millimetres_off_its_pose_is_registered_before_it_is_labelled():
    """A 2 mm hand–eye error along x, seen by a scan of the top and the +x side: the config's
    pose puts the side's points 2 mm off the side, which registration corrects (unregistered,
    none of them would lie within ε_d of it)."""
    box = faced_box()
    g = np.arange(0.0025, 1.0, 0.005)            # 200 × 200 points a face
    y, z = np.meshgrid(-20 + 40 * g, 25 * g)
    side = np.column_stack([np.full(y.size, 30.0), y.ravel(), z.ravel()])
    x, y = np.meshgrid(-30 + 60 * g, -20 + 40 * g)
    top = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 25.0)])
    T = look_at([150.0, 0.0, 200.0], [0.0, 0.0, 12.0])
    off = T.copy()
    off[:3, 3] += [2.0, 0.0, 0.0]                   # where the robot's calibration says the scanner was
    inv = np.linalg.inv(T)                          # the scanner really was at T
    pts = np.vstack([top, side])
    rec = Recording(ScanConfig(off, 1000.0), pts @ inv[:3, :3].T + inv[:3, 3])
    assert np.abs(rec.points_in_part()[len(top):, 0] - 32.0).max() < 1e-9
    res = check_recordings(box, Scanner.preset(), [rec], parse_roi(ROI, box))
    assert res.faces[3]["acquired"] == pytest.approx(1.0) and res.faces[3]["visible"] == pytest.approx(1.0)
    assert res.recordings[0]["registration"]["translation_mm"] == pytest.approx(2.0, abs=0.05)
    assert res.first_time_right is True


def test_the_plan_s_promise_is_named_where_the_scan_fell_short():
    box = faced_box()
    roi = parse_roi(ROI, box)
    T = look_at([0.0, 0.0, 244.0], [0.0, 0.0, 25.0], up=(0.0, 1.0, 0.0))
    plan = {"coverage_model": "fov", "poses": [{"T_part_scanner": T.tolist(), "exposure_us": 1000.0}],
            "specs": [{"name": "top_flat", "predicted": {"fov": {"1": 1.0}}},
                      {"name": "side", "predicted": {"fov": {"3": 0.9}}}]}
    res = check_recordings(box, Scanner.preset(), [_top_recording(box, (-30.0, 0.0))], roi, plan)
    assert res.specs[1]["promised"] == [3] and res.specs[0]["promised"] == []
    assert res.notes == []                       # the recording is at the plan's pose
    far = _top_recording(box, (-30.0, 0.0), shift=(0.0, 0.0, 5.0))
    res = check_recordings(box, Scanner.preset(), [far], roi, plan)
    assert any("poses the plan does not have" in n for n in res.notes)


def test_check_command_writes_its_files_and_exits_2_when_a_spec_is_short(tmp_path, capsys):
    box = faced_box()
    box.save_ply(tmp_path / "box.ply")                  # (a mesh file keeps face ids, not names)
    roi = {"specs": [dict(ROI["specs"][0], faces=[1]), ROI["specs"][1]]}
    (tmp_path / "roi.json").write_text(json.dumps(roi))
    _top_recording(box, (-30.0, 0.0)).save(tmp_path / "recs" / "a", images=False)
    _top_recording(box, (0.0, 30.0)).save(tmp_path / "recs" / "b", images=False)
    out = tmp_path / "out"
    rc = main(["check", str(tmp_path / "box.ply"), "--roi", str(tmp_path / "roi.json"),
               "--recordings", str(tmp_path / "recs"), "--out", str(out), "-q"])
    text = capsys.readouterr().out
    assert rc == 2 and "side: short (face 3 0%; 50% required)" in text and "scan again face 3;" in text
    d = json.loads((out / "check.json").read_text())
    assert d["first_time_right"] is False and d["short_faces"] == [3]
    assert d["faces"]["1"]["acquired"] == pytest.approx(1.0) and len(d["recordings"]) == 2
    assert {p.name for p in out.iterdir()} >= {"check.json", "covered.npy", "visible.npy", "mesh.ply",
                                              "acquired.png", "acquired_back.png"}
    covered = np.load(out / "covered.npy")
    assert covered[box.face_ids == 1].all() and not covered[box.face_ids == 3].any()
    # the library call CAM software makes gives check.json's content
    import vpp

    lib = vpp.check(tmp_path / "box.ply", tmp_path / "recs", roi=tmp_path / "roi.json")
    assert lib.to_dict()["faces"] == d["faces"] and lib.short_faces == [3]
    # the top alone required: first time right, exit 0
    (tmp_path / "top.json").write_text(json.dumps({"specs": roi["specs"][:1]}))
    assert main(["check", str(tmp_path / "box.ply"), "--roi", str(tmp_path / "top.json"),
                 "--recordings", str(tmp_path / "recs"), "--out", str(tmp_path / "out2"), "-q"]) == 0
    assert "first time right" in capsys.readouterr().out


def test_check_refuses_a_recording_of_another_part_and_writes_nothing(tmp_path, capsys):
    box = faced_box()
    box.save_ply(tmp_path / "box.ply")
    rec = _top_recording(box, (-30.0, 30.0))
    moved = Recording(rec.config, rec.points + [0.0, 0.0, 60.0])       # 60 mm behind the part: not it
    moved.save(tmp_path / "recs" / "far", images=False)
    out = tmp_path / "out"
    rc = main(["check", str(tmp_path / "box.ply"), "--recordings", str(tmp_path / "recs"), "--out", str(out), "-q"])
    err = capsys.readouterr().err
    assert rc == 2 and "far" in err and "do not overlap the part" in err and not out.exists()
    with pytest.raises(RecordingError, match="do not overlap"):
        check_recordings(box, Scanner.preset(), load_recordings(tmp_path / "recs"))
    (tmp_path / "plan.json").write_text("{not json")
    rc = main(["check", str(tmp_path / "box.ply"), "--recordings", str(tmp_path / "recs"), "--plan",
               str(tmp_path / "plan.json"), "--out", str(out), "-q"])
    assert rc == 2 and "plan.json" in capsys.readouterr().err and not out.exists()
