"""Each face's headroom in a plan against how often the reality twin left it short.

    python benchmarks/headroom_vs_twin.py --pairs PLAN.json FTR.json [PLAN.json FTR.json ...] -- PLAN ARGUMENTS...

PLAN ARGUMENTS are the ``vpp plan`` arguments the plans were made with (after ``--``; e.g. the
flange's ``benchmarks/parts/flange/part.step --roi benchmarks/parts/flange/roi.json --coverage
simulated --terms benchmarks/parts/flange/terms_interreflection.json --redundancy 2 --exposures
250 500 1000 2000 4000 8000 16000 --exposures-per-pose 7 --edge-length 1 --workers 2 -q``). The
planner's instance is captured as ``benchmarks/setcover_search.py`` does, and what every candidate
sees of each face (at all) is its reach. For each plan, each face's headroom share is (what the
plan's model predicts of it, ``specs[].predicted[model]`` in plan.json, − its requirement) /
(reach − requirement), the :func:`vpp.planning.plan.plan_headroom` of plans made before it was
recorded; beside it the share of the twin's executions that met the face and the least it got
(``benchmarks/first_time_right.py``'s JSON ``faces``). Prints one row per (plan, face), sorted
by headroom, and writes them (``--out``, JSON).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def main() -> None:
    argv = sys.argv[1:]
    plan_args = argv[argv.index("--") + 1:] if "--" in argv else []
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", nargs="+", required=True, metavar="JSON", help="plan.json, FTR JSON, ...")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/headroom_vs_twin.json"))
    args = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    if not plan_args or len(args.pairs) % 2:
        ap.error("give plan.json / FTR JSON pairs, and the vpp plan arguments after --")
    from setcover_search import capture

    from vpp.planning.setcover import _headroom_share, group_coverage

    A, areas, groups, _ = capture(plan_args)
    reach = group_coverage(A, areas, groups, range(A.shape[0]))
    rows = []
    for plan_path, ftr_path in zip(args.pairs[::2], args.pairs[1::2]):
        plan = json.loads(Path(plan_path).read_text())
        faces = next(iter(json.loads(Path(ftr_path).read_text())["results"].values()))["faces"]
        predicted = {}
        for spec in plan["specs"]:
            predicted.update(spec["predicted"][plan["coverage_model"]] or {})
        # the planner's groups are its faces in ascending order (vpp.planning.plan.plan)
        for g, face in enumerate(sorted(int(f) for f in faces)):
            req = groups[g][1]
            have = float(predicted[str(face)])
            # the planner's own share (setcover.headroom's), of the plan's predicted coverage
            share = float(_headroom_share(np.array([have]), np.array([req]), reach[g:g + 1])[0])
            rows.append({"plan": plan_path, "face": face, "required": req, "predicted": have,
                         "reach": float(reach[g]), "headroom": share, "met": faces[str(face)]["met"],
                         "least": faces[str(face)]["min"]})
    rows.sort(key=lambda r: r["headroom"])
    for r in rows:
        print(f"{Path(r['plan']).name:48s} face {r['face']:2d}  required {r['required']:.2f}  predicted "
              f"{r['predicted']:.3f}  reach {r['reach']:.3f}  headroom {r['headroom']:.3f}  met {r['met']:.0%}  "
              f"least {r['least']:.3f}")
    Path(args.out).write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
