"""How many what-if setups, and what margin, a robust plan needs: poses against its first-time-right
estimate on setups it was not made with.

    python benchmarks/robust_tuning.py --part stair --configs 12 12+0.05 12+0.1 --holdout 12 \\
        --exposures-per-pose 2 --cache DIR

Each config ``K[+MARGIN]`` is ``vpp plan --robust K --robust-margin MARGIN --holdout M`` on the
example part: the plan is made against its first K what-if setups and checked on the next M
(the same M for every config with the same K; with a shared ``--cache`` those scans are made
once). Prints and writes per config: robot poses, scans, the setups met, the leave-one-out
and the hold-out estimates, planning seconds. The hold-out setups are draws of the same
nuisance distribution as the first-time-right benchmark's executions, through the planner's
what-if path (scale 0.2, one ICP per view on 4000 points); the executions are the check of that
(``benchmarks/first_time_right.py``).
"""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path

from vpp.planning.plan import plan
from vpp.planning.reach import Robot
from vpp.planning.roi import load_roi
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="stair")
    ap.add_argument("--configs", nargs="+", default=["12", "12+0.05", "12+0.1"])
    ap.add_argument("--holdout", type=int, default=12)
    ap.add_argument("--exposures-per-pose", type=int, default=2)
    ap.add_argument("--shortlist", type=int, default=24)
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--cache", default=None)
    ap.add_argument("-v", "--verbose", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "robust_tuning.json"))
    args = ap.parse_args()
    ex = ROOT / "vpp" / "data" / "examples" / args.part
    part = load_part(ex / "part.step", edge_length=args.edge_length)
    roi = load_roi(ex / "roi.json", part)
    scanner, robot = Scanner.preset(), Robot()
    say = (lambda m: print("  " + m, flush=True)) if args.verbose else None
    results = {}
    print(f"{'config':12}{'poses':>7}{'scans':>7}{'met':>7}{'LOO':>7}{'hold-out':>10}{'s':>7}")
    for config in args.configs:
        m = re.fullmatch(r"(\d+)(?:\+([0-9.]+))?", config)
        if m is None:
            raise SystemExit(f"robust_tuning.py: a config is K[+MARGIN], got {config!r}")
        k, margin = int(m.group(1)), float(m.group(2) or 0.0)
        t0 = time.perf_counter()
        p = plan(part, roi, scanner, coverage="simulated", robot=robot, seed=0, robust=k, robust_margin=margin,
                 holdout=args.holdout, shortlist=args.shortlist, exposures_per_pose=args.exposures_per_pose,
                 cache_dir=args.cache, progress=say)
        seconds = time.perf_counter() - t0
        r = p.solver["robust"]
        results[config] = {"setups": k, "margin": margin, "robot_poses": p.robot_poses, "scans": len(p.poses),
                           "setups_met": r["setups_met"], "leave_one_out": r.get("leave_one_out", {}).get("share"),
                           "holdout": r["holdout"]["share"], "holdout_setups": args.holdout, "seconds": seconds}
        x = results[config]
        print(f"{config:12}{x['robot_poses']:>7}{x['scans']:>7}{x['setups_met']:>4}/{k:<2}"
              f"{(x['leave_one_out'] or 0):>7.0%}{x['holdout']:>10.0%}{seconds:>7.0f}", flush=True)
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"part": args.part, "holdout": args.holdout,
                                              "exposures_per_pose": args.exposures_per_pose,
                                              "results": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
