"""The fewest-poses trade-off of a sampled-setups plan: the beam against the exhaustive search.

    python benchmarks/most_blocks.py [--part P --roi R] [--setups 40] [--cap-views 30]
                                     [--exposures 250 500 1000 2000 4000 8000 16000] [--workers 2]

Builds the set-cover instance that ``vpp plan --coverage learned --learned-objective setups
--exposures-per-pose N`` builds (the shipped model's calibrated probabilities, S sampled setups,
one set of every exposure per robot pose), then for each plan size 1–3 the most sampled setups a
plan of that size meets: by :func:`vpp.planning.setcover.most_blocks`'s beam alone
(``exhaustive=False``) and by the exhaustive search (:func:`vpp.planning.setcover.exhaustive_blocks`),
each timed. The exhaustive count is the true best; the beam's is a lower bound on it.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from vpp.coverage.predict import load_predictor
from vpp.planning.expected import SETUP_PER_FACE, pose_key, setup_instance
from vpp.planning.matrix import coverage_matrix, dominated_sets, exposure_sets
from vpp.planning.plan import face_requirements, placed, reachable_candidates
from vpp.planning.reach import Robot
from vpp.planning.roi import load_roi
from vpp.planning.setcover import BEAM, exhaustive_blocks, most_blocks
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "vpp" / "data" / "examples" / "stair"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default=str(EXAMPLE / "part.step"))
    ap.add_argument("--roi", default=str(EXAMPLE / "roi.json"))
    ap.add_argument("--setups", type=int, default=40)
    ap.add_argument("--cap-views", type=int, default=30)
    ap.add_argument("--exposures", type=float, nargs="+", default=[250, 500, 1000, 2000, 4000, 8000, 16000])
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    scanner = Scanner.preset()
    part = load_part(args.part, edge_length=args.edge_length)
    roi = load_roi(args.roi, part)
    part, robot, _, _ = placed(part, Robot())
    pred = load_predictor(None)
    spread = pred.checkpoint.meta["setup_spread"]
    roi_mask = roi.mask(part)
    roi_idx = np.flatnonzero(roi_mask)
    cands, _, _ = reachable_candidates(part, scanner, roi_mask, robot, "learned", args.seed,
                                       {"n_cap": args.cap_views, "exposures_us": tuple(args.exposures)}, print)
    t = time.perf_counter()
    P = coverage_matrix(part, scanner, cands, roi_mask, "learned", seed=args.seed, predictor=pred,
                        workers=args.workers, probabilities=True)
    print(f"coverage matrix: {time.perf_counter() - t:.0f} s")
    req = face_requirements(roi)
    groups, faces = [], []
    for f, r in sorted(req.items()):
        groups.append((np.flatnonzero(part.face_ids[roi_idx] == f), r))
        faces.append(f)
    A, areas, groups_s = setup_instance(P, part.areas[roi_idx], groups, [int(round(c.exposure_us)) for c in cands],
                                        spread["rho"], spread["kappa"], args.seed, args.setups, triangles=roi_idx,
                                        faces=faces, per_face=SETUP_PER_FACE,
                                        views=[pose_key(c.T_part_scanner) for c in cands],
                                        exposure_correlation=spread.get("exposure_correlation"))
    n = len(args.exposures)
    A, sets, _ = exposure_sets(A, cands, n, None, largest_only=True)
    exclusive = np.array([cands[m[0]].view for m in sets], np.int64)
    search = ~dominated_sets(sets, cands, n, exclusive=True)
    pool = int(search.sum())
    print(f"instance: {A.shape[0]} sets ({pool} searched), {A.shape[1]} columns, {args.setups} setups, "
          f"{len(groups)} faces")
    t = time.perf_counter()
    beam = most_blocks(A, areas, groups_s, args.setups, 3, search=search, exclusive=exclusive, exhaustive=False)
    t_beam = time.perf_counter() - t
    print(f"beam (width {BEAM}), sizes 1-{len(beam)}: {t_beam:.1f} s")
    print("| poses | plans | beam: setups met | exhaustive: setups met | exhaustive s |")
    print("| --- | --- | --- | --- | --- |")
    for size in range(1, 4):
        t = time.perf_counter()
        got = exhaustive_blocks(A, areas, groups_s, args.setups, size, search=search, exclusive=exclusive)
        dt = time.perf_counter() - t
        b = beam[size - 1][1] if size <= len(beam) else "—"
        print(f"| {size} | {math.comb(pool, size)} | {b} | {got[1] if got else '—'} | {dt:.1f} |")


if __name__ == "__main__":
    main()
