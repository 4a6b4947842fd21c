"""The expected-coverage set cover on every ROI triangle against a sample of each face.

    python benchmarks/expected_setcover.py [--part stair] [--edge-length 1.0] [--time-limit 60]

The example part, its roi.json, the UR5e cell and the default candidates; the learned model's
calibrated probabilities of every candidate (the shipped model), then the instance of
:mod:`vpp.planning.expected` built and solved twice in this run: on every ROI triangle
(``per_face=None``) and with each face standing on :data:`vpp.planning.expected.PER_FACE` of its
triangles (the planner's). For each: columns, merged elements, seconds (instance + set cover),
poses, status, bound, and the chosen poses' expected coverage of each face on every triangle
(exact for independent scans, 1 − Π(1 − p)), so that the sample's effect on the plan shows.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from vpp.coverage.predict import load_predictor
from vpp.planning.expected import instance
from vpp.planning.matrix import coverage_matrix
from vpp.planning.plan import BEST_EFFORT, face_requirements, placed, reachable_candidates
from vpp.planning.reach import Robot
from vpp.planning.roi import load_roi
from vpp.planning.setcover import group_coverage, solve
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="stair")
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--time-limit", type=float, default=60.0)
    args = ap.parse_args()
    ex = ROOT / "vpp/data/examples" / args.part
    part = load_part(ex / "part.step", edge_length=args.edge_length)
    roi = load_roi(ex / "roi.json", part)
    scanner = Scanner.preset()
    part, robot, _, _ = placed(part, Robot())
    mask = roi.mask(part)
    cands, _, _ = reachable_candidates(part, scanner, mask, robot, "learned", 0, None, lambda m: None)
    t = time.perf_counter()
    P = coverage_matrix(part, scanner, cands, mask, "learned", predictor=load_predictor(), probabilities=True)
    print(f"{args.part}: {part.n_triangles} triangles, {len(cands)} candidates; probabilities "
          f"{time.perf_counter() - t:.0f} s, {P.nnz} non-zeros")
    roi_idx = np.flatnonzero(mask)
    areas = part.areas[roi_idx]
    faces = sorted(face_requirements(roi).items())
    groups = [(np.flatnonzero(part.face_ids[roi_idx] == f), r) for f, r in faces]
    cost = np.array([1e-3 * np.log(c.exposure_us) for c in cands])
    dense = P.astype(float) / 250.0
    for label, per_face in (("every triangle", None), ("sample of each face", "default")):
        t = time.perf_counter()
        kw = {} if per_face == "default" else {"per_face": None}
        A, a, g = instance(P, areas, groups, triangles=roi_idx, **kw)
        best = group_coverage(A, a, g, range(A.shape[0]))
        need = [(idx, BEST_EFFORT * best[k] if best[k] + 1e-9 < r else r) for k, (idx, r) in enumerate(g)]
        res = solve(A, a, need, cost=cost, time_limit=args.time_limit)
        seconds = time.perf_counter() - t
        miss = np.ones(len(roi_idx))
        for j in res.chosen:
            miss *= 1.0 - dense[j].toarray().ravel()
        exact = [float((areas[idx] * (1 - miss[idx])).sum() / areas[idx].sum()) for idx, _ in groups]
        print(f"{label}: {A.shape[1]} columns, {res.n_elements} elements, {seconds:.1f} s, {len(res.chosen)} poses "
              f"({res.status}, bound {res.bound:.0f}); chosen {sorted(res.chosen)}")
        print("  expected coverage per face (all triangles): "
              + ", ".join(f"{f}: {e:.2f}/{r:.2f}" for (f, r), e in zip(faces, exact)))


if __name__ == "__main__":
    main()
