"""A plan's first-time-right estimate under the learned model's sampled setups, for any plan.json.

    python benchmarks/setups_holdout.py PLAN.json --part P --roi R [--model M] [--setups 200]
                                         [--seeds 1000003 12345] [--edge-length 1]

What ``vpp plan --learned-objective setups`` reports as ``solver.learned_setups.holdout``, for a
plan made any way (a threshold plan, an older plan, a plan of another planner): the plan's scans
checked in ``--setups`` setups sampled from the model's calibrated probabilities and its setup
spread (:func:`vpp.planning.expected.holdout_setups`), each face on the triangles that stand for it
(:data:`vpp.planning.expected.SETUP_PER_FACE`), once per seed. plan.json does not keep the
candidate index that keys a scan's draws in the planner: scan k is keyed 100000 + k here, which is
another sample of the same model. Compare with the twin's executions
(``benchmarks/first_time_right.py``).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from vpp.coverage.predict import load_predictor
from vpp.coverage.visibility import visible
from vpp.planning.expected import HOLDOUT_SETUPS, SETUP_PER_FACE, holdout_setups, pose_key, sampled_mask
from vpp.planning.plan import face_requirements
from vpp.planning.roi import load_roi
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner


def plan_scans(pred, part, scanner, plan: dict):
    """What :func:`vpp.planning.expected.holdout_setups` needs of a plan's scans: each scan's
    calibrated probabilities, its draws' key (100000 + its index), its exposure level and its robot
    pose (:func:`vpp.planning.expected.pose_key`)."""
    probs, keys, levels = [], [], []
    for k, q in enumerate(plan["poses"]):
        cfg = ScanConfig(np.asarray(q["T_part_scanner"], float), float(q["exposure_us"]))
        probs.append(pred.expected(part, scanner, cfg, [cfg.exposure_us], visible=visible(part, scanner, cfg))[0])
        keys.append(100_000 + k)
        levels.append(int(round(cfg.exposure_us)))
    return probs, keys, levels, [pose_key(q["T_part_scanner"]) for q in plan["poses"]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("plan", help="plan.json")
    ap.add_argument("--part", required=True)
    ap.add_argument("--roi", required=True)
    ap.add_argument("--model", default=None, help="checkpoint with a setup spread (default: the shipped one)")
    ap.add_argument("--setups", type=int, default=HOLDOUT_SETUPS)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1_000_003, 12345])
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--faces", type=int, default=5, help="how many of the weakest faces to list (0: every face)")
    args = ap.parse_args()
    plan = json.loads(open(args.plan).read())
    part = load_part(args.part, edge_length=args.edge_length)
    roi = load_roi(args.roi, part)
    pred = load_predictor(args.model)
    spread = pred.checkpoint.meta["setup_spread"]
    within = sampled_mask(part.face_ids, roi.mask(part), 0, SETUP_PER_FACE)
    probs, keys, levels, views = plan_scans(pred, part, Scanner.preset(), plan)
    corr = spread.get("exposure_correlation")
    print(f"{args.plan}: {len(probs)} scans; setup spread rho {spread['rho']:.2f}, kappa {spread['kappa']:.2f}, "
          f"between exposures {corr['stops'] if corr else 'independent'}")
    for seed in args.seeds:
        r = holdout_setups(probs, keys, levels, part.face_ids, part.areas, face_requirements(roi), within, seed,
                           args.setups, spread["rho"], spread["kappa"], views, spread.get("exposure_correlation"))
        ranked = sorted(r["faces"].items(), key=lambda t: t[1])
        faces = ", ".join(f"{f} {v:.3f}" for f, v in ranked[:args.faces or len(ranked)])
        print(f"seed {seed}: every face met in {r['met']:.1%} of {args.setups} setups; "
              f"{'weakest faces' if args.faces else 'faces'}: {faces}")


if __name__ == "__main__":
    main()
