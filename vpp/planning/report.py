"""The plan's report: a self-contained HTML page (pictures embedded) and PNG pictures.

``report.html`` shows the part coloured by predicted coverage (ROI faces covered / not covered,
other faces grey), the poses as frusta (the measurement volume of each pose and the line from the
scanner to the middle of its range), the per-spec table (required and predicted coverage under
each model, with ``--robust`` the worst of its what-if setups, status and reason) and the pose
table (pose, exposure, joints). It needs no network and no script: everything is inline.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from vpp.simulation.config import look_at
from vpp.simulation.part import Part
from vpp.simulation.picture import render_view
from vpp.simulation.scanner import Scanner

COVERED = np.array([0.20, 0.62, 0.85])
MISSED = np.array([0.93, 0.45, 0.20])
OTHER = np.array([0.75, 0.75, 0.77])



def _num(x, fmt: str = ".4g") -> str:
    """A solver figure for people: a few digits (``None``: "—")."""
    return "—" if x is None else format(float(x), fmt)

def frustum_lines(scanner: Scanner, T_part_scanner: np.ndarray) -> list[np.ndarray]:
    """Polylines (part frame) drawing one pose: near and far rectangles, their edges, the axis."""
    c = scanner.measurement_volume.corners(scale=1.0)
    p = c @ T_part_scanner[:3, :3].T + T_part_scanner[:3, 3]
    o = T_part_scanner[:3, 3]
    mid = T_part_scanner[:3, :3] @ np.array([0, 0, scanner.measurement_volume.middle]) + o
    lines = [np.vstack([p[:4], p[:1]]), np.vstack([p[4:], p[4:5]])]
    lines += [np.vstack([p[k], p[k + 4]]) for k in range(4)]
    lines.append(np.vstack([o, mid]))
    return lines


#: The overview's viewpoint, from the part's centre, and its up, in the robot's base frame (z up).
VIEW_DIRECTION = (0.9, -1.3, 1.2)


def view_frame(part_in_base=None, behind: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(direction, up) of the overview in the part's frame: :data:`VIEW_DIRECTION` (``behind``:
    turned half a turn about the vertical, the other side) and the base frame's +z turned by the
    placement's rotation (``solver["part_in_base"]``, 4×4), so a part laid on another face or
    turned is seen as it stands on the table, not as its CAD lies."""
    R = np.eye(3) if part_in_base is None else np.asarray(part_in_base, float)[:3, :3]
    d = np.asarray(VIEW_DIRECTION, float) * ([-1.0, -1.0, 1.0] if behind else 1.0)
    return R.T @ d, R.T @ np.array([0.0, 0.0, 1.0])


def overview_picture(part: Part, scanner: Scanner, colors: np.ndarray, poses: list[np.ndarray],
                     size=(900, 640), direction=VIEW_DIRECTION, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(H, W, 3) uint8: the part seen from an oblique viewpoint with every pose's frustum
    (``direction`` from the part's centre and ``up``, part frame)."""
    # Frame the part (the frusta run out of the picture where they must): the part fills about
    # half of it, so that its colours stay readable under the poses' lines.
    centre = 0.5 * (part.bounds[0] + part.bounds[1])
    radius = 1.3 * float(np.linalg.norm(part.vertices - centre, axis=1).max())
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    dist = 2.6 * radius
    view = look_at(centre + d * dist, centre, up)
    focal = 0.5 * min(size) / np.tan(np.arcsin(min(0.95, radius / dist)))
    lines = [line for T in poses for line in frustum_lines(scanner, T)]
    return render_view(part, view, colors, focal, size, lines, pose_labels(scanner, poses))


def pose_labels(scanner: Scanner, poses: list[np.ndarray]) -> list[tuple[np.ndarray, str]]:
    """Each pose numbered as in the report's table (its scanning order) at the centre of its
    frustum's near rectangle; the scans of one robot pose at several exposures share a label
    ("1-3": the picture font has no en dash)."""
    labels: list[tuple[np.ndarray, str]] = []
    spots: list[tuple[np.ndarray, list[int]]] = []
    for k, T in enumerate(poses, 1):
        T = np.asarray(T, float)
        same = next((s for s in spots if np.allclose(s[0], T, atol=1e-6)), None)
        if same is None:
            spots.append((T, [k]))
        else:
            same[1].append(k)
    for T, ks in spots:
        near = T[:3, :3] @ np.array([0.0, 0.0, scanner.measurement_volume.near]) + T[:3, 3]
        labels.append((near, str(ks[0]) if len(ks) == 1 else f"{ks[0]}-{ks[-1]}" if ks == list(range(ks[0], ks[-1] + 1))
                       else ",".join(map(str, ks))))
    return labels


def arm_lines(joints_rad: np.ndarray, T_base_part: np.ndarray, T_flange_scanner: np.ndarray) -> list[np.ndarray]:
    """Polylines (part frame) drawing the UR5e at joints (6,) rad: the base axis, the capsules'
    axes in order (:func:`vpp.planning.reach.link_segments`), wrist 3 to the flange, and the
    scanner's body box (:data:`vpp.planning.candidates.BODY_MIN` … ``BODY_MAX``)."""
    from vpp.planning.candidates import BODY_CORNERS
    from vpp.planning.reach import UR5E_D_MM, fk, link_segments

    q = np.asarray(joints_rad, float)
    seg = link_segments(q)
    flange = fk(q)
    chain = [np.zeros(3), np.array([0.0, 0.0, UR5E_D_MM[0]])] + [p for s in seg for p in s] + [flange[:3, 3]]
    T_bs = flange @ np.asarray(T_flange_scanner, float)
    c = BODY_CORNERS @ T_bs[:3, :3].T + T_bs[:3, 3]
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    T_pb = np.linalg.inv(np.asarray(T_base_part, float))
    to_part = lambda pts: np.asarray(pts, float) @ T_pb[:3, :3].T + T_pb[:3, 3]  # noqa: E731
    return [to_part(np.array(chain))] + [to_part(c[[a, b]]) for a, b in edges]


#: The cell picture's viewpoint direction in the robot's base frame (from the cell's middle).
CELL_DIRECTION = (0.25, -1.0, 0.55)


def cell_picture(part: Part, colors: np.ndarray, joints_deg: list, T_base_part: np.ndarray,
                 T_flange_scanner: np.ndarray, size=(900, 640)) -> np.ndarray:
    """(H, W, 3) uint8: the robot cell from the side: the part (coloured as in the overview), the
    robot at each distinct pose (:func:`arm_lines`, numbered in scanning order at the flange) and
    the table's outline around the base and the part."""
    T_base_part = np.asarray(T_base_part, float)
    T_pb = np.linalg.inv(T_base_part)
    distinct: list[tuple[np.ndarray, list[int]]] = []
    for k, q in enumerate(joints_deg, 1):
        same = next((d for d in distinct if np.allclose(d[0], q, atol=1e-6)), None)
        if same is None:
            distinct.append((np.asarray(q, float), [k]))
        else:
            same[1].append(k)
    lines, labels = [], []
    from vpp.planning.reach import fk

    for q, ks in distinct:
        lines += arm_lines(np.radians(q), T_base_part, T_flange_scanner)
        flange = fk(np.radians(q))[:3, 3]
        labels.append((flange @ T_pb[:3, :3].T + T_pb[:3, 3], str(ks[0]) if len(ks) == 1 else f"{ks[0]}-{ks[-1]}"))
    part_base = part.vertices @ T_base_part[:3, :3].T + T_base_part[:3, 3]
    arm_base = np.vstack([ln for ln in lines]) @ T_base_part[:3, :3].T + T_base_part[:3, 3]
    pts = np.vstack([part_base, arm_base])
    lo, hi = pts.min(axis=0) - 100.0, pts.max(axis=0) + 100.0
    table = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0], [lo[0], lo[1], 0]])
    lines.append(table @ T_pb[:3, :3].T + T_pb[:3, 3])
    pts = np.vstack([pts, table])
    d = np.asarray(CELL_DIRECTION, float)
    d /= np.linalg.norm(d)
    to_part = lambda x: T_pb[:3, :3] @ x  # noqa: E731
    centre_base = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    centre = centre_base @ T_pb[:3, :3].T + T_pb[:3, 3]
    dist = 2.5 * 0.5 * float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    view = look_at(centre + to_part(d) * dist, centre, to_part(np.array([0.0, 0.0, 1.0])))
    # the focal length that fits everything drawn, 20 px inside the edges
    inv = np.linalg.inv(view)
    q = (pts @ T_pb[:3, :3].T + T_pb[:3, 3]) @ inv[:3, :3].T + inv[:3, 3]
    q = q[q[:, 2] > 1e-6]
    w, h = size
    focal = min((w / 2 - 20) / np.abs(q[:, 0] / q[:, 2]).max(), (h / 2 - 20) / np.abs(q[:, 1] / q[:, 2]).max())
    return render_view(part, view, colors, focal, size, lines, labels, line_width=2)


def _png(img: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def _placed_as(setup: dict) -> str:
    """How a setup of ``solver["setups"]`` lays the part: "+x axis up[, turned 180°]"."""
    turn = float(setup.get("turn_deg") or 0.0)
    return f"{setup['part_up']} axis up" + (f", turned {turn:g}°" if turn else "")


def write_plan(out: str | Path, part: Part, scanner: Scanner, plan, roi_mask: np.ndarray) -> None:
    """What ``vpp plan`` writes into ``out``: plan.json, report.html and its pictures, and with
    several setups each setup's own in ``setup-K/``; written whole or not at all (a staging
    folder), an earlier run's ``setup-K/`` that this plan lacks removed."""
    from vpp.outdir import staged_output

    # named as the argument it is: vpp plan checked its --out before planning
    with staged_output(out, replaces=("setup-*",), label="output folder") as stage:
        plan.save(stage / "plan.json")
        write_report(stage, part, scanner, plan, roi_mask)
        for k, sub in enumerate(plan.setup_plans, 1):   # each setup's own plan, for the robot cell
            (stage / f"setup-{k}").mkdir()
            sub.save(stage / f"setup-{k}" / "plan.json")
            write_report(stage / f"setup-{k}", part, scanner, sub, roi_mask)


def write_report(out_dir: str | Path, part: Part, scanner: Scanner, plan, roi_mask: np.ndarray) -> list[str]:
    """Write report.html, coverage.png and coverage_back.png (the part from the other side) into
    ``out_dir``; returns the files written."""
    out_dir = Path(out_dir)
    covered = plan.covered.get(plan.coverage_model)
    if covered is None:
        covered = plan.covered.get("simulated", np.zeros(part.n_triangles, bool))
    colors = np.tile(OTHER, (part.n_triangles, 1))
    # bool covered, or the expected covered share (learned expected coverage): blended
    w = np.asarray(covered, float)[roi_mask, None]
    colors[roi_mask] = w * COVERED + (1 - w) * MISSED
    graded = np.asarray(covered).dtype != bool
    direction, up = view_frame(plan.solver.get("part_in_base"))
    img = overview_picture(part, scanner, colors, [p.T_part_scanner for p in plan.poses], direction=direction, up=up)
    png = _png(img)
    (out_dir / "coverage.png").write_bytes(png)
    b64 = base64.b64encode(png).decode("ascii")
    # and from the other side (half a turn about the vertical): the faces the first view hides
    back_dir, _ = view_frame(plan.solver.get("part_in_base"), behind=True)
    back_png = _png(overview_picture(part, scanner, colors, [p.T_part_scanner for p in plan.poses],
                                     direction=back_dir, up=up))
    (out_dir / "coverage_back.png").write_bytes(back_png)
    back_b64 = base64.b64encode(back_png).decode("ascii")
    cell_html = ""
    written = ["report.html", "coverage.png", "coverage_back.png"]
    if (plan.solver.get("part_in_base") is not None and plan.poses
            and all(p.joints_deg is not None for p in plan.poses) and not getattr(plan, "setup_plans", None)):
        cell_png = _png(cell_picture(part, colors, [p.joints_deg for p in plan.poses], plan.solver["part_in_base"],
                                     plan.solver.get("flange_to_scanner", np.eye(4))))
        (out_dir / "cell.png").write_bytes(cell_png)
        written.append("cell.png")
        cell_html = ("<h2>The robot at each pose</h2><p>The UR5e's links (capsule axes), wrist 3 and the scanner's "
                     "body at each robot pose, numbered at the flange in scanning order; the table's outline.</p>"
                     f"<img id='cell' alt='the robot at each pose' src='data:image/png;base64,"
                     f"{base64.b64encode(cell_png).decode('ascii')}'>")
    e = html.escape
    setup_imgs = []                # a plan over setups: the part as it lies in each, with that setup's poses
    for k, sub in enumerate(getattr(plan, "setup_plans", None) or [], 1):
        d, u = view_frame(sub.solver.get("part_in_base"))
        shot = overview_picture(part, scanner, colors, [p.T_part_scanner for p in sub.poses], direction=d, up=u)
        setup_imgs.append(f"<h3>Setup {k}: {e(_placed_as(plan.solver['setups'][k - 1]))}, "
                          f"{sub.robot_poses} robot poses</h3><img alt='setup {k}' src='data:image/png;base64,"
                          f"{base64.b64encode(_png(shot)).decode('ascii')}'>")
    rows = []
    robust = plan.solver.get("robust")
    for s in plan.specs:
        cells = []
        for m in ("learned", "simulated", "fov"):
            pred = s["predicted"].get(m)
            cells.append("—" if not pred else ", ".join(f"{f}: {v:.0%}" for f, v in pred.items()))
        if robust:
            worst = {str(f): robust["faces"].get(str(f), {}).get("worst") for f in s["faces"]}
            cells.append(", ".join(f"{f}: {'—' if v is None else f'{v:.0%}'}" for f, v in worst.items()))
        badge = {"ok": "ok", "unmet": "unmet", "unreachable": "unreachable"}.get(s["status"], s["status"])
        note = s.get("reason", "")
        if robust:
            # the status is the coverage model's; say where the worst what-if setup falls short
            low = [f for f, v in worst.items() if v is not None and v + 1e-9 < s["required_coverage"]]
            if low and badge == "ok":
                badge = "at-risk"
                note = f"faces {', '.join(low)} below {s['required_coverage']:.0%} in the worst what-if setup"
        if s.get("at_risk") and badge == "ok":
            badge, note = "at-risk", f"at risk: {s['at_risk']}"
        if "setup" in s:
            note = f"setup {s['setup']}" + (f"; {note}" if note else "")
        rows.append(f"<tr class='{badge}'><td>{e(s['name'])}</td><td>{e(', '.join(map(str, s['faces'])))}</td>"
                    f"<td>{s['required_coverage']:.0%}</td>" + "".join(f"<td>{e(c)}</td>" for c in cells)
                    + f"<td>{e(s['status'])}{'<br><small>' + e(note) + '</small>' if note else ''}</td></tr>")
    setups = plan.solver.get("setups") or []
    setup_of = {i: st["setup"] for st in setups for i in st["poses"]}
    pose_rows = []
    for i, p in enumerate(plan.poses, 1):
        t = p.T_part_scanner[:3, 3]
        axis = p.T_part_scanner[:3, 2]
        joints = ", ".join(f"{q:.1f}" for q in p.joints_deg) if p.joints_deg is not None else "—"
        pose_rows.append(f"<tr><td>{i}</td>" + (f"<td>{setup_of.get(i - 1, '')}</td>" if setups else "")
                         + f"<td>{t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}</td>"
                         f"<td>{axis[0]:.3f}, {axis[1]:.3f}, {axis[2]:.3f}</td><td>{p.exposure_us:.0f}</td>"
                         f"<td>{joints}</td></tr>")
    solver = plan.solver
    robust_th = f"<th>worst of {robust['setups']} what-if setups</th>" if robust else ""
    robust_line = (f" Every requirement is met in {robust['setups_met']} of {robust['setups']} what-if setups "
                   f"of the part, room and optics ({robust['views']} views simulated)."
                   if robust and "setups_met" in robust else "")
    loo = robust.get("leave_one_out") if robust else None
    if loo:
        robust_line += (f" Estimated first-time-right rate: {loo['share']:.0%} (a plan made without one setup "
                        f"meets that setup in {loo['met']} of {loo['setups']} cases).")
    held = robust.get("holdout") if robust else None
    if held:
        robust_line += (f" On {held['setups']} what-if setup{'s' if held['setups'] != 1 else ''} it was not made with, the plan meets every "
                        f"requirement in {held['met']} ({held['share']:.0%}).")
    sampled = solver.get("learned_setups") or {}
    if sampled.get("holdout"):
        robust_line += (f" Under the learned model's setup spread the plan meets every face in {sampled['met']} of "
                        f"{sampled['setups']} sampled setups, and in {sampled['holdout']['met']:.0%} of "
                        f"{sampled['holdout']['setups']} setups it was not made with: its first-time-right estimate.")
    tradeoff_html = ""
    if sampled.get("tradeoff"):
        # the price of each pose: the best plans with fewer, on the same hold-out setups
        rows_t = [(t["poses"], t["scans"], f"{t['setups_met']} of {sampled['setups']}", t["holdout"])
                  for t in sampled["tradeoff"]]
        rows_t.append((plan.robot_poses, len(plan.poses), f"{sampled['met']} of {sampled['setups']} (this plan)",
                       sampled["holdout"]["met"]))
        tradeoff_html = ("<h2>Fewer poses: first time right estimated under the model</h2>"
                         "<p>For each pose count, the plan that meets every face in the most sampled setups "
                         "(<code>--max-poses N</code> plans it, or one that meets as many), checked on the same setups "
                         "as this plan; each pose at all its exposures.</p>"
                         "<table><tr><th>robot poses</th><th>scans</th><th>sampled setups met</th>"
                         "<th>estimated first time right</th></tr>" + "".join(
                             f"<tr><td>{n}</td><td>{m}</td><td>{e(met)}</td><td><span style='display:inline-block;"
                             f"width:{160 * h:.0f}px;height:10px;background:#3a7'></span> {h:.0%}</td></tr>"
                             for n, m, met, h in rows_t) + "</table>")
    setups_line = ""
    if setups:
        setups_line = (f" The part is fixtured {len(setups)} times: " + "; ".join(
            f"setup {st['setup']} with its {_placed_as(st)}, poses "
            f"{st['poses'][0] + 1}–{st['poses'][-1] + 1}" if st["poses"] else f"setup {st['setup']} ({_placed_as(st)}), no pose"
            for st in setups) + " (each setup's own plan and report in setup-N/; positions in the part's frame).")
    cut = solver.get("max_poses")
    from vpp.planning.setcover import status_meaning

    cut_line = (f" (of the set cover's {cut['optimum_robot_poses']}-pose plan, cut to the {cut['max_poses']} "
                "poses that meet the most requirements by --max-poses)" if cut else "")
    warn_line = "".join(f"<p><b>Warning:</b> {e(w)}</p>\n" for w in solver.get("warnings", []))
    room = solver.get("headroom") or {}
    if room.get("weakest_face") is not None:
        warn_line = (f"<p>Headroom: the weakest face, {room['weakest_face']}, has {_num(room['share'], '.0%')} of "
                     "the coverage it could have above its requirement (what the planned poses see, over what "
                     "every candidate sees); thin headroom is where a scan that falls short of the model "
                     "fails the spec.</p>\n") + warn_line
    if solver.get("moves"):
        from vpp.planning.moves import moves_summary

        blocked = any(not m["clear"] and not m.get("via") for m in solver["moves"])
        warn_line += (f"<p>{'<b>Moves:</b>' if blocked else 'Moves:'} {e(moves_summary(solver['moves']))} "
                      "(joint moves checked against the table, the part and the arm itself; plan.json "
                      "solver.moves).</p>\n")
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>vpp scan plan: {e(part.name)}</title>
<style>
body {{ font-family: sans-serif; margin: 24px; color: #222; }}
table {{ border-collapse: collapse; margin: 12px 0; font-size: 14px; }}
td, th {{ border: 1px solid #ccc; padding: 4px 8px; text-align: left; vertical-align: top; }}
tr.ok td:last-child {{ background: #d8f0dc; }} tr.at-risk td:last-child {{ background: #fbe8b8; }} tr.unmet td:last-child, tr.unreachable td:last-child {{ background: #f8d7d0; }}
.legend span {{ display: inline-block; width: 14px; height: 14px; margin: 0 4px 0 14px; vertical-align: middle; }}
</style></head><body>
<h1>Scan plan for {e(part.name)}</h1>
<p>{plan.robot_poses} robot poses{f' ({len(plan.poses)} scans: several exposures at a pose)' if plan.robot_poses != len(plan.poses) else ''}, coverage model <b>{e(plan.coverage_model)}</b>; {plan.candidates} candidates;
solver {e(str(solver.get('status')))}{f" (<small>{e(status_meaning(solver.get('status')))}</small>)" if status_meaning(solver.get('status')) else ''}, objective {_num(solver.get('objective'))}, bound {_num(solver.get('bound'))},
gap {_num(solver.get('gap'), '.0%')}{cut_line}, {solver.get('seconds_total', 0):.1f} s in all.
Status: <b>{'every spec met' if plan.ok else 'some specs not met'}</b>{f" ({len(plan.at_risk)} at risk: the simulation of these poses leaves them short)" if plan.ok and plan.at_risk else ''}.{robust_line}{setups_line}</p>
{warn_line}<p class="legend"><span style="background:rgb{tuple(int(255 * c) for c in COVERED)}"></span>ROI covered
<span style="background:rgb{tuple(int(255 * c) for c in MISSED)}"></span>ROI not covered{' (blends: the expected covered share)' if graded else ''}
<span style="background:rgb{tuple(int(255 * c) for c in OTHER)}"></span>other faces; lines: each pose's measurement volume</p>
<img id="coverage" alt="part coloured by predicted coverage with the poses as frusta" src="data:image/png;base64,{b64}">
<img id="coverage-back" alt="the same from the other side" src="data:image/png;base64,{back_b64}">
{''.join(setup_imgs)}
<h2>Specifications</h2>
<table><tr><th>spec</th><th>faces</th><th>required</th><th>learned</th><th>simulated</th><th>FOV</th>{robust_th}<th>status</th></tr>
{''.join(rows)}</table>
{tradeoff_html}
{cell_html}
<h2>Poses (scanning order)</h2>
<table><tr><th>#</th>{'<th>setup</th>' if setups else ''}<th>position (mm)</th><th>viewing axis</th><th>exposure (µs)</th><th>joints (°)</th></tr>
{''.join(pose_rows)}</table>
</body></html>
"""
    (out_dir / "report.html").write_text(page, encoding="utf-8")
    return written
