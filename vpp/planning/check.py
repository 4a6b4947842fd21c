"""What executed scans acquired of a part's specifications: a plan's execution checked.

``vpp check PART --roi roi.json --recordings DIR`` is the real-world end of a plan. After the
plan's poses are scanned, DIR holds one recording folder per scan (DESIGN: config.json with the
pose the robot was sent to, points.ply in the scanner frame). Each recording is registered to the
part (ICP from its config's pose, coarse to fine where a hand–eye error leaves it millimetres off;
:func:`vpp.coverage.label.register_points`) and labelled as the paper labels (eq. 2: a
theoretically visible triangle is acquired when a recorded point lies within ε_d = 0.3 mm of it).
The union over the recordings gives each face's acquired share of its area; a spec is met when
each of its faces and datums reaches its required coverage, the rule the planner plans for. The
check is first time right when every spec is met.

With the plan (``plan=``, ``--plan plan.json``), each face's acquired share stands beside what the
plan predicted of it, model by model, and the faces the plan's model promised but the scanner did
not acquire are named: where the prediction was wrong, which the next plan (or ``vpp diagnose`` of
the same recordings) should look at.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from vpp.coverage.label import EPS_D_MM, label_recording
from vpp.simulation.geometry import MeshDistance
from vpp.planning.matrix import face_coverage
from vpp.simulation.part import Part
from vpp.simulation.scanner import Scanner


@dataclass
class Check:
    """The result of :func:`check_recordings`.

    Attributes:
        covered: (T,) bool, the triangles some recording acquired (union).
        visible: (T,) bool, the triangles some recording's pose sees (theoretical visibility).
        recordings: per recording, in order: ``source``, ``points``, ``registration`` (correction
            ``translation_mm``, ``rotation_deg``, ``inliers``; None for a recording with no point)
            and ``acquired`` (its share of the checked faces' area).
        faces: face id → ``{"area_mm2", "acquired", "visible"}`` (shares of the face's area).
        specs: per spec: ``name``, ``faces`` (faces and datums), ``required_coverage``,
            ``acquired`` (face id → share), ``status`` ("ok" or "short"), ``short`` (faces below),
            and with a plan ``predicted`` (model → face id → share, as plan.json has it) and
            ``promised`` (faces the plan's model put at or above the requirement that were short).
        first_time_right: every spec met (None without specs: nothing to meet).
        notes: what the reader should know (recordings that acquired nothing, poses off the plan's).
    """

    covered: np.ndarray
    visible: np.ndarray
    recordings: list[dict]
    faces: dict[int, dict]
    specs: list[dict]
    first_time_right: bool | None
    notes: list[str] = field(default_factory=list)
    coverage_model: str | None = None

    @property
    def short_faces(self) -> list[int]:
        """The faces below some spec's requirement: those to scan again."""
        return sorted({f for s in self.specs for f in s["short"]})

    def to_dict(self) -> dict:
        return {"first_time_right": self.first_time_right, "short_faces": self.short_faces,
                "specs": self.specs, "faces": {str(f): v for f, v in self.faces.items()},
                "recordings": self.recordings, "plan_coverage_model": self.coverage_model,
                "eps_d_mm": EPS_D_MM, "notes": self.notes}


def check_recordings(part: Part, scanner: Scanner, recordings: Sequence, roi=None, plan: dict | None = None,
                     progress: Callable[[str], None] | None = None) -> Check:
    """Register and label each of ``recordings`` (:class:`vpp.simulation.recording.Recording`),
    and compare their union with ``roi``'s specs (a :class:`vpp.planning.roi.Roi`; None: every
    face reported, nothing to meet). ``plan``: the plan.json content the recordings executed.

    Raises :class:`vpp.errors.RecordingError` (naming the folder) for a recording whose points do
    not overlap the part at its config's pose, and ValueError for no recordings."""
    say = progress or (lambda m: None)
    if not recordings:
        raise ValueError("no recordings to check")
    faces = list(roi.faces) if roi is not None else [int(f) for f in part.faces]
    in_faces = part.face_mask(faces)
    area = float(part.areas[in_faces].sum())
    distance = MeshDistance(part.vertices, part.triangles)
    covered = np.zeros(part.n_triangles, bool)
    seen = np.zeros(part.n_triangles, bool)
    rows, notes = [], []
    for k, rec in enumerate(recordings, 1):
        vis, cov, reg = label_recording(part, scanner, rec, strict=True, distance=distance)
        covered |= cov
        seen |= vis
        share = float(part.areas[cov & in_faces].sum() / max(area, 1e-300))
        row = {"source": rec.source, "points": int(len(rec.points)), "acquired": share,
               "registration": None if reg is None else {
                   "translation_mm": round(reg.translation_mm, 4), "rotation_deg": round(reg.rotation_deg, 4),
                   "inliers": round(float(reg.inliers), 4)}}
        rows.append(row)
        if len(rec.points) == 0:
            notes.append(f"{rec.source}: the recording holds no point: it acquired nothing")
        elif reg is None:
            notes.append(f"{rec.source}: only {len(rec.points)} points, too few to register: labelled at its "
                         "config's pose")
        say(f"recording {k}/{len(recordings)}: {rec.source}: {share:.1%} of the checked faces' area acquired"
            + (f", registered {reg.translation_mm:.2f} mm / {reg.rotation_deg:.2f}° from its config's pose"
               if reg is not None else ""))
    acquired = face_coverage(part, covered, faces)
    visible_share = face_coverage(part, seen, faces)
    face_rows = {int(f): {"area_mm2": float(part.face_areas[int(f)]), "acquired": acquired[int(f)],
                          "visible": visible_share[int(f)]} for f in faces}
    model = plan.get("coverage_model") if plan else None
    planned = {s.get("name"): s for s in (plan or {}).get("specs", [])}
    specs = []
    for s in (roi.specs if roi is not None else ()):
        fs = list(dict.fromkeys(tuple(s.faces) + tuple(s.datums)))
        short = [f for f in fs if acquired[f] + 1e-9 < s.required_coverage]
        row = {"name": s.name, "type": s.type, "faces": fs, "required_coverage": s.required_coverage,
               "acquired": {str(f): acquired[f] for f in fs}, "status": "short" if short else "ok", "short": short}
        p = planned.get(s.name)
        if p is not None:
            row["predicted"] = p.get("predicted", {})
            promise = (row["predicted"].get(model) or {}) if model else {}
            row["promised"] = [f for f in short if promise.get(str(f), 0.0) + 1e-9 >= s.required_coverage]
        specs.append(row)
    if plan is not None and roi is not None:
        missing = sorted(set(planned) - {s.name for s in roi.specs})
        if missing:
            notes.append(f"the plan has specs the roi.json does not: {', '.join(missing)} (not checked)")
        _note_poses_off_plan(plan, recordings, notes)
    ftr = all(not s["short"] for s in specs) if specs else None
    return Check(covered, seen, rows, face_rows, specs, ftr, notes, model)


def _note_poses_off_plan(plan: dict, recordings: Sequence, notes: list[str]) -> None:
    """A note where a recording's config pose is none of the plan's (over 1 mm or 1° from each):
    the recordings checked are then not (only) the plan's."""
    poses = [np.asarray(p["T_part_scanner"], float) for p in plan.get("poses", []) if "T_part_scanner" in p]
    if not poses:
        return
    from vpp.planning.reach import pose_error

    off = []
    for rec in recordings:
        T = np.asarray(rec.config.T_part_scanner, float)
        if not any(dp <= 1.0 and dr <= 1.0 for dp, dr in (pose_error(T, P) for P in poses)):
            off.append(rec.source)
    if off:
        notes.append(f"{len(off)} of {len(recordings)} recordings were made at poses the plan does not have "
                     f"(over 1 mm or 1° from each): {', '.join(off[:5])}{' …' if len(off) > 5 else ''}")


def write_check(out_dir, part: Part, scanner: Scanner, result: Check, recordings: Sequence) -> None:
    """check.json, covered.npy, visible.npy, mesh.ply, and acquired.png / acquired_back.png (the
    part from two sides, the checked faces coloured acquired or not, each recording's frustum)."""
    import json
    from pathlib import Path

    from vpp.planning.report import COVERED, MISSED, OTHER, _png, overview_picture, view_frame
    from vpp.simulation.picture import annotated

    out = Path(out_dir)
    (out / "check.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    np.save(out / "covered.npy", result.covered)
    np.save(out / "visible.npy", result.visible)
    part.save_ply(out / "mesh.ply")
    checked = part.face_mask(list(result.faces))
    colors = np.tile(OTHER, (part.n_triangles, 1))
    colors[checked] = np.where(result.covered[checked, None], COVERED, MISSED)
    poses = [np.asarray(r.config.T_part_scanner, float) for r in recordings]
    verdict = ("first time right" if result.first_time_right else
               f"short: faces {', '.join(map(str, result.short_faces))}" if result.first_time_right is False else "")
    title = f"{part.name}: what {len(recordings)} recordings acquired" + (f" ({verdict})" if verdict else "")
    legend = [("acquired", COVERED), ("checked, not acquired", MISSED), ("not checked", OTHER)]
    for name, behind in (("acquired.png", False), ("acquired_back.png", True)):
        d, up = view_frame(behind=behind)
        img = overview_picture(part, scanner, colors, poses, direction=d, up=up)
        (out / name).write_bytes(_png(annotated(img, title, legend)))
