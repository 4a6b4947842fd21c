"""`vpp check` on the reality twin's executions of plans: its verdict against the benchmark's.

    python benchmarks/check_execution.py [--part pocket] [--models fov simulated] [--plans P.plan.json...]
                                         [--draws 5] [--edge-length 1] [--scale 0.25] [--out J]

Plans the part with each coverage model (``vpp.plan``), executes each plan on the reality twin
as ``benchmarks/first_time_right.py`` does (one setup per draw, the robot's pose error and the
LED's drift per robot pose), and writes each scan as a recording folder: config.json at the
planned pose, points.ply in the scanner frame, as a real scanner would deliver them. Then runs
``vpp check PART --roi roi.json --plan plan.json --recordings DRAW/`` on those folders and compares
check.json's per-face shares and verdict with the benchmark's own (the same scans labelled in
memory, ``first_time_right.execute``'s way: ``strict=False``, the twin's pose known to be near).
Writes ``benchmarks/results/check_execution.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from first_time_right import met  # noqa: E402

import vpp  # noqa: E402
from vpp.cli import main as vpp_main  # noqa: E402
from vpp.coverage.label import label_recording  # noqa: E402
from vpp.planning.plan import face_requirements, robot_visits  # noqa: E402
from vpp.planning.roi import load_roi  # noqa: E402
from vpp.simulation.config import ScanConfig  # noqa: E402
from vpp.simulation.geometry import MeshDistance  # noqa: E402
from vpp.simulation.part import load_part  # noqa: E402
from vpp.simulation.scanner import Scanner  # noqa: E402
from vpp.simulation.twin import RealityTwin  # noqa: E402


def record_execution(part, scanner, poses, draw: int, scale: float, folder: Path, distance) -> np.ndarray:
    """Scan ``poses`` [(T, exposure)] on the twin as first_time_right.execute does, save every
    scan as a recording folder under ``folder``, and return the benchmark's union of labels."""
    covered = np.zeros(part.n_triangles, bool)
    n = 0
    for visit in robot_visits([T for T, _ in poses]):
        k = visit[0]
        T = np.asarray(poses[k][0])
        twin = RealityTwin(scanner, seed=10_000 * draw + k, scale=scale, setup_seed=10_000 * draw)
        for scan in twin.scan_exposures(part, ScanConfig(T, float(poses[k][1])), [float(poses[i][1]) for i in visit]):
            rec = scan.recording()
            rec.save(folder / f"scan_{n:02d}", images=False)
            n += 1
            _, cov, _ = label_recording(part, scanner, rec, strict=False, distance=distance)
            covered |= cov
    return covered


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="pocket")
    ap.add_argument("--models", nargs="*", default=["fov", "simulated"])
    ap.add_argument("--plans", nargs="*", default=[], help="plan.json files of the part made before, executed "
                                                         "as they stand (beside --models)")
    ap.add_argument("--draws", type=int, default=5)
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--scale", type=float, default=0.25, help="twin camera resolution")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/check_execution.json"))
    args = ap.parse_args()
    ex = ROOT / "vpp/data/examples" / args.part
    part = load_part(ex / "part.step", edge_length=args.edge_length)
    roi = load_roi(ex / "roi.json", part)
    req = face_requirements(roi)
    scanner = Scanner.preset()
    distance = MeshDistance(part.vertices, part.triangles)
    rows = []
    print(f"{'plan':10}{'draw':>5}{'scans':>6}{'check':>8}{'bench':>8}{'max |Δ share|':>15}{'check s':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for model in args.models + args.plans:
            if model in args.plans:
                plan_json = Path(model)
                poses = [(np.asarray(q["T_part_scanner"]), q["exposure_us"])
                         for q in json.loads(plan_json.read_text())["poses"]]
                model = plan_json.name.removesuffix(".plan.json")
            else:
                p = vpp.plan(part, roi, scanner, coverage=model)
                plan_json = tmp / f"{model}.plan.json"
                p.save(plan_json)
                poses = [(q.T_part_scanner, q.exposure_us) for q in p.poses]
            for draw in range(args.draws):
                folder = tmp / f"{model}_draw{draw}"
                bench = record_execution(part, scanner, poses, draw, args.scale, folder, distance)
                out = tmp / f"{model}_check{draw}"
                t0 = time.perf_counter()
                rc = vpp_main(["check", str(ex / "part.step"), "--edge-length", str(args.edge_length),
                               "--roi", str(ex / "roi.json"), "--plan", str(plan_json),
                               "--recordings", str(folder), "--out", str(out), "-q"])
                seconds = time.perf_counter() - t0
                d = json.loads((out / "check.json").read_text())
                bench_ok = all(met(part, bench, req).values())
                delta = max(abs(d["faces"][str(f)]["acquired"]
                                - float(part.areas[(part.face_ids == f) & bench].sum()
                                        / part.areas[part.face_ids == f].sum())) for f in req)
                rows.append({"model": model, "draw": draw, "scans": len(poses), "check_first_time_right":
                             d["first_time_right"], "benchmark_first_time_right": bench_ok, "exit": rc,
                             "max_face_share_difference": delta, "short_faces": d["short_faces"],
                             "promised_short": sorted({f for s in d["specs"] for f in s.get("promised", [])}),
                             "check_seconds": seconds})
                print(f"{model:10}{draw:>5}{len(poses):>6}{str(d['first_time_right']):>8}{str(bench_ok):>8}"
                      f"{delta:>15.4f}{seconds:>9.1f}", flush=True)
    agree = sum(r["check_first_time_right"] == r["benchmark_first_time_right"] for r in rows)
    print(f"verdicts agree in {agree} of {len(rows)} executions")
    Path(args.out).write_text(json.dumps({"part": args.part, "edge_length": args.edge_length, "scale": args.scale,
                                          "rows": rows, "agree": agree}, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
