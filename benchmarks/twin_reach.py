"""How much of each ROI face can the reality twin acquire at all, from the planner's own candidates?

    python benchmarks/twin_reach.py PART [--views 24] [--scale 0.25] [--seed 777]

PART is an example name (pocket, stair, cylinder, car). The planner's candidates for the part's
roi.json (collision-free, reachable by the default UR5e cell) are grouped into poses; ``--views``
of them are chosen greedily by theoretical visibility so that every ROI face is seen as fully as
possible (each step adds the pose that raises the sum over faces of their visible area fractions
the most), each pose is scanned by the reality twin at all of its exposures (one nuisance draw per
scan), labelled (ICP, ε_d = 0.3 mm) and the coverage united per face: what a plan of all those
scans would acquire, an upper estimate of what a plan of a few of them can reach. For each spec it
also prints the coverage of its weakest face (faces and datums) and the requirement that the
examples' roi.json derives from it (``required_from_reach``). Writes
benchmarks/results/twin_reach_PART.json.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from vpp.coverage.label import label_recording
from vpp.coverage.visibility import visible
from vpp.planning.candidates import generate_candidates
from vpp.planning.plan import face_requirements
from vpp.planning.reach import Robot, default_placement
from vpp.planning.roi import load_roi
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.twin import RealityTwin

ROOT = Path(__file__).resolve().parents[1]
#: A spec asks for this share of what the twin can acquire of its weakest face at all, rounded
#: down to 5 % (to 1 % below 5 %), at most 95 % and at least 1 %.
REACH_SHARE = 0.8


def required_from_reach(reach: float) -> float:
    """The examples' rule (see :data:`REACH_SHARE`)."""
    r = REACH_SHARE * reach
    step = 0.05 if r >= 0.05 else 0.01
    return round(min(0.95, max(0.01, math.floor(r / step + 1e-9) * step)), 2)


def greedy_views(part, scanner, views: dict, faces: list[int], n: int) -> list[int]:
    """``n`` poses chosen greedily for the sum over ``faces`` of the visible area fraction."""
    target = np.isin(part.face_ids, faces)
    vis = {v: visible(part, scanner, cs[0].config(), mask=target) for v, cs in views.items()}
    total = {f: part.areas[part.face_ids == f].sum() for f in faces}
    seen = np.zeros(part.n_triangles, bool)
    chosen: list[int] = []

    def score(mask):
        return sum(part.areas[mask & (part.face_ids == f)].sum() / total[f] for f in faces)

    base = 0.0
    for _ in range(min(n, len(views))):
        gains = {v: score(seen | m) - base for v, m in vis.items() if v not in chosen}
        v = max(sorted(gains), key=lambda k: gains[k])
        chosen.append(v)
        seen |= vis[v]
        base = score(seen)
    return chosen


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("part")
    ap.add_argument("--views", type=int, default=24)
    ap.add_argument("--scale", type=float, default=0.25, help="twin camera resolution")
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=777, help="first nuisance seed")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    ex = ROOT / "vpp" / "data" / "examples" / args.part
    part = load_part(ex / "part.step", edge_length=args.edge_length)
    roi = load_roi(ex / "roi.json", part)
    scanner = Scanner.preset()
    faces = sorted(face_requirements(roi))
    cands = generate_candidates(part, scanner, roi.mask(part), seed=0)
    views: dict[int, list] = {}
    for c in cands:
        views.setdefault(c.view, []).append(c)
    order = sorted(views)
    # the robot as the planner has it: placed as `vpp plan` places the part, its links kept clear of it
    robot = Robot(default_placement(part.vertices)).avoiding(part)
    ok, _ = robot.reachable([views[v][0].T_part_scanner for v in order])
    views = {v: views[v] for v, o in zip(order, ok) if o}
    chosen = greedy_views(part, scanner, views, faces, args.views)
    covered = np.zeros(part.n_triangles, bool)
    t0, scans = time.perf_counter(), 0
    for n, v in enumerate(chosen):
        for k, c in enumerate(views[v]):
            twin = RealityTwin(scanner, seed=args.seed + 10 * n + k, scale=args.scale)
            rec = twin.scan(part, c.config()).recording()
            _, cov, _ = label_recording(part, scanner, rec, strict=False)
            covered |= cov
            scans += 1
        print(f"pose {n + 1}/{len(chosen)}  {time.perf_counter() - t0:.0f} s", flush=True)
    reach = {f: round(float(part.areas[(part.face_ids == f) & covered].sum()
                            / part.areas[part.face_ids == f].sum()), 3) for f in faces}
    specs = {}
    for s in roi.specs:
        fs = list(s.faces) + list(s.datums)
        weakest = min(reach[int(f)] for f in fs)
        specs[s.name] = {"faces": fs, "required": s.required_coverage, "weakest_reach": weakest,
                         "required_from_reach": required_from_reach(weakest)}
    out = {"part": args.part, "views": len(chosen), "scans": scans, "seconds": time.perf_counter() - t0,
           "candidate_poses": len(views), "scale": args.scale, "reach": {str(f): r for f, r in reach.items()},
           "specs": specs}
    path = Path(args.out or ROOT / "benchmarks" / "results" / f"twin_reach_{args.part}.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
