"""Planning time on a large part: ~300k triangles, ~500 candidate scans, each stage timed.

    python benchmarks/plan_speed.py [--part cylinder] [--edge-length 0.5] [--models fov simulated learned]
                                    [--workers 1 2]

The example part meshed finely (cylinder at ε_l = 0.5 mm: 278k triangles), its roi.json, the
UR5e cell, the default candidate set (sphere cap + face normals, 4 exposures). Stages timed
separately through ``plan(progress=...)`` timestamps: candidates and collision checks, robot
reachability (IK), the coverage matrix, set cover. Floor of the FOV matrix: the occlusion rays it
traced ÷ Embree's rate measured in the same run. Writes ``benchmarks/results/plan_speed.json``.
Goal (issue 5): under 2 minutes on this 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from vpp.planning.plan import plan
from vpp.planning.reach import Robot
from vpp.planning.roi import load_roi
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="cylinder")
    ap.add_argument("--edge-length", type=float, default=0.5)
    ap.add_argument("--models", nargs="+", default=["fov", "simulated"])
    ap.add_argument("--workers", type=int, nargs="+", default=[1],
                    help="worker processes (several: each model planned with each, in this run)")
    ap.add_argument("--model", nargs="+", default=[None], metavar="CHECKPOINT",
                    help="learned: the model(s) to plan with, each in this run (default the shipped one)")
    ap.add_argument("--learned-objective", default="threshold", choices=("threshold", "expected"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/plan_speed.json"))
    args = ap.parse_args()
    ex = ROOT / "vpp/data/examples" / args.part
    t0 = time.perf_counter()
    part = load_part(ex / "part.step", edge_length=args.edge_length)
    t_load = time.perf_counter() - t0
    roi = load_roi(ex / "roi.json", part)
    scanner = Scanner.preset()
    predictors = {None: None}
    if "learned" in args.models:
        from vpp.coverage.predict import load_predictor

        predictors = {m: load_predictor(m) for m in args.model}
    results = {"part": args.part, "triangles": int(part.n_triangles), "roi_triangles": int(roi.mask(part).sum()),
               "load_seconds": t_load, "models": {}}
    print(f"{args.part}: {part.n_triangles} triangles ({results['roi_triangles']} in the ROI), "
          f"meshed in {t_load:.1f} s", flush=True)
    runs = [(m, w, ck) for m in args.models for w in args.workers for ck in (args.model if m == "learned" else [None])]
    for model, workers, ck in runs:
        predictor = predictors[ck]
        marks = []
        start = time.perf_counter()

        def say(msg):
            marks.append((time.perf_counter() - start, msg))
            print(f"  [{marks[-1][0]:7.1f} s] {msg}", flush=True)

        p = plan(part, roi, scanner, coverage=model, robot=Robot(), seed=0, predictor=predictor, progress=say,
                 workers=workers, **({"learned_objective": args.learned_objective} if model == "learned" else {}))
        total = time.perf_counter() - start

        def at(text):
            return max((t for t, m in marks if text in m), default=None)

        t_cand, t_reach, t_cov = at("after collision checks"), at("reachable by the robot"), at("coverage (")
        stages = {"candidates": t_cand,
                  "reachability": None if None in (t_reach, t_cand) else t_reach - t_cand,
                  "coverage_matrix": None if None in (t_cov, t_reach) else t_cov - t_reach,
                  "set_cover_and_rest": None if t_cov is None else total - t_cov}
        name = model if args.workers == [1] else f"{model} workers={workers}"
        if ck is not None:
            name += f" model={Path(ck).name}"
        results["models"][name] = {"seconds": total, "candidates": p.candidates, "poses": len(p.poses),
                                   "ok": p.ok, "solver": p.solver, "stages": stages, "workers": workers,
                                   "chosen": [q.candidate for q in p.poses]}
        print(f"{name}: {total:.1f} s, {p.candidates} reachable candidates, {len(p.poses)} poses, "
              f"stages " + ", ".join(f"{k} {v:.1f} s" for k, v in stages.items() if v is not None)
              + f" — goal < 120 s {'reached' if total < 120 else 'NOT reached'}", flush=True)
    results["machine"] = {"platform": platform.platform(), "cpus": os.cpu_count()}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2, default=float) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
