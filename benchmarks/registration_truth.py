"""Registration against the reality twin's true pose error: the labels each ICP gives, per visit.

    python benchmarks/registration_truth.py [--part stair] [--plan P.plan.json] [--draws 0 1 2 3]
                                            [--scale 0.25] [--edge-length 1] [--out J]

Executes the plan's robot visits on the twin as ``benchmarks/first_time_right.py`` does (one setup
per draw, the pose error drawn per visit), and reads each scan's true pose error from the twin's
scene (``scene.extra["pose_error"]``, ΔT true → nominal scanner frame), so that the true
correction of the recorded points is T · ΔT · T⁻¹. Labels each scan as ``label_recording`` does
(the theoretically visible triangles with a point within ε_d) at the true correction and after
each registration:

- ``origin``: the fit before session 24 (``register.icp(centred=False)``), what the executions
  and the datasets used;
- ``centred``: the fit of session 24 (rotation about the cloud's centroid in mm, no pair within ε_d
  trimmed);
- ``normals``: the fit now, session 25: ``centred`` and a pair kept only where the cloud's normal
  at the point agrees with its triangle's within ``register.NORMAL_DEG``;
- ``none``: the nominal pose, no registration.

and reports, per visit (the union of its exposures), the share of the truly covered triangles
each registration loses and the share it gains; and per draw (the union of every visit, what an
execution judges) each ROI face's acquired share and the verdict (every face at its
requirement) under the truth and under each registration. Writes
``benchmarks/results/registration_truth.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from first_time_right import met  # noqa: E402

from vpp.coverage.label import covered_triangles  # noqa: E402
from vpp.coverage.visibility import visible  # noqa: E402
from vpp.coverage.register import icp  # noqa: E402
from vpp.planning.plan import face_requirements, robot_visits  # noqa: E402
from vpp.planning.roi import load_roi  # noqa: E402
from vpp.simulation.config import ScanConfig  # noqa: E402
from vpp.simulation.geometry import MeshDistance  # noqa: E402
from vpp.simulation.linalg import transform  # noqa: E402
from vpp.simulation.part import load_part  # noqa: E402
from vpp.simulation.scanner import Scanner  # noqa: E402
from vpp.simulation.twin import RealityTwin  # noqa: E402

DEFAULT_PLAN = ROOT / "benchmarks/results/plan_s18_stair_r12x7_max3_scale025.plan.json"
#: a scan of fewer points is labelled at its config pose (``label.FEW_POINTS``), not registered
FEW = 100


def visit_scans(part, scanner, poses, visit, draw, args):
    """The visit's scans on the twin (one setup per draw, as the executions): each exposure's points
    in the part frame at the nominal pose, the true correction T · ΔT · T⁻¹, and the theoretically
    visible triangles; read from ``args.cache`` where a former run kept them."""
    k = visit[0]
    T = poses[k][0]
    path = None
    if args.cache:
        key = f"{args.part}_{Path(args.plan).stem}_s{args.scale:g}_e{args.edge_length:g}_d{draw}_v{k}.npz"
        path = Path(args.cache) / key
        if path.exists():
            with np.load(path) as z:
                return [z[f"points_{i}"] for i in range(int(z["n"]))], z["C"], z["visible"]
    twin = RealityTwin(scanner, seed=10_000 * draw + k, scale=args.scale, setup_seed=10_000 * draw)
    scans = twin.scan_exposures(part, ScanConfig(T, poses[k][1]), [poses[i][1] for i in visit])
    C = T @ scans[0].scene.extra["pose_error"] @ np.linalg.inv(T)     # the true correction
    vis = visible(part, scanner, ScanConfig(T, poses[k][1]))
    clouds = [s.config.to_part(s.points) for s in scans]
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, n=len(clouds), C=C, visible=vis, **{f"points_{i}": c for i, c in enumerate(clouds)})
        tmp.replace(path)
    return clouds, C, vis


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="stair")
    ap.add_argument("--plan", default=str(DEFAULT_PLAN))
    ap.add_argument("--draws", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--scale", type=float, default=0.25)
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/registration_truth.json"))
    ap.add_argument("--cache", default=None, metavar="DIR",
                    help="keep each visit's scans (points, true correction, visible triangles) in DIR and "
                         "read them from there when run again: the fits compared without scanning")
    args = ap.parse_args()
    ex = ROOT / "vpp/data/examples" / args.part
    part = load_part(ex / "part.step", edge_length=args.edge_length)
    req = face_requirements(load_roi(ex / "roi.json", part))
    scanner = Scanner.preset()
    md = MeshDistance(part.vertices, part.triangles)
    poses = [(np.asarray(q["T_part_scanner"]), float(q["exposure_us"]))
             for q in json.loads(Path(args.plan).read_text())["poses"]]
    fits = {"origin": lambda p: icp(part, p, distance=md, centred=False).T,
            "centred": lambda p: icp(part, p, distance=md, normal_deg=None).T,
            "normals": lambda p: icp(part, p, distance=md).T,
            "none": lambda p: np.eye(4)}
    visits, draws = [], []
    print(f"{'draw':>4}{'visit':>6}{'true mm':>8}" + "".join(f"{k + ' lost':>13}{k + ' gained':>15}" for k in fits))
    def shares(covered):
        return {int(f): float(part.areas[(part.face_ids == f) & covered].sum()
                              / part.areas[part.face_ids == f].sum()) for f in req}

    for draw in args.draws:
        execution = {name: np.zeros(part.n_triangles, bool) for name in ("truth", *fits)}
        for visit in robot_visits([T for T, _ in poses]):
            k = visit[0]
            t0 = time.perf_counter()
            clouds, C, vis = visit_scans(part, scanner, poses, visit, draw, args)
            truth = np.zeros(part.n_triangles, bool)
            union = {name: np.zeros(part.n_triangles, bool) for name in fits}
            true_mm = []
            for pts in clouds:
                if len(pts) == 0:
                    continue
                true_pts = transform(pts, C)
                truth |= covered_triangles(part, true_pts, mask=vis)
                true_mm.append(float(np.sqrt(np.mean(np.sum((true_pts - pts) ** 2, axis=1)))))
                for name, fit in fits.items():
                    R = fit(pts) if len(pts) >= FEW else np.eye(4)
                    union[name] |= covered_triangles(part, transform(pts, R), mask=vis)
            execution["truth"] |= truth
            for name in fits:
                execution[name] |= union[name]
            n = max(int(truth.sum()), 1)
            row = {"draw": draw, "visit": k, "scans": len(clouds), "truly_covered": int(truth.sum()),
                   "true_correction_mm": float(np.mean(true_mm)) if true_mm else 0.0,
                   "seconds": time.perf_counter() - t0}
            for name in fits:
                row[name] = {"lost": float((truth & ~union[name]).sum() / n),
                             "gained": float((union[name] & ~truth).sum() / n)}
            visits.append(row)
            print(f"{draw:>4}{k:>6}{row['true_correction_mm']:>8.3f}"
                  + "".join(f"{row[m]['lost']:>13.4f}{row[m]['gained']:>15.4f}" for m in fits), flush=True)
        d = {"draw": draw}
        for name, cov in execution.items():
            ok = met(part, cov, req)          # the benchmark's own verdict
            d[name] = {"faces": shares(cov), "first_time_right": all(ok.values()),
                       "short": sorted(int(f) for f, v in ok.items() if not v)}
        draws.append(d)
        print(f"  draw {draw}: first time right " + ", ".join(
            f"{name} {d[name]['first_time_right']} (short {d[name]['short']})" for name in execution), flush=True)
    summary = {name: {"lost_mean": float(np.mean([v[name]["lost"] for v in visits])),
                      "lost_max": float(np.max([v[name]["lost"] for v in visits])),
                      "gained_mean": float(np.mean([v[name]["gained"] for v in visits]))} for name in fits}
    for name in ("truth", *fits):
        summary.setdefault(name, {})["first_time_right"] = sum(d[name]["first_time_right"] for d in draws)
        summary[name]["verdict_as_truth"] = sum(d[name]["first_time_right"] == d["truth"]["first_time_right"]
                                                for d in draws)
        summary[name]["largest_face_share_error"] = max(
            abs(d[name]["faces"][f] - d["truth"]["faces"][f]) for d in draws for f in d["truth"]["faces"])
    print(f"of {len(draws)} draws first time right: " + ", ".join(
        f"{name} {summary[name]['first_time_right']} (verdict as the truth's in "
        f"{summary[name]['verdict_as_truth']}, face shares off by up to {summary[name]['largest_face_share_error']:.3f})"
        for name in ("truth", *fits)))
    for name, s in ((k, v) for k, v in summary.items() if k in fits):
        print(f"{name:8}: truly covered triangles lost per visit {s['lost_mean']:.4f} (max {s['lost_max']:.4f}), "
              f"gained {s['gained_mean']:.4f}")
    Path(args.out).write_text(json.dumps({"part": args.part, "plan": str(args.plan), "scale": args.scale,
                                          "edge_length": args.edge_length, "visits": visits, "draws": draws,
                                          "summary": summary}, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
