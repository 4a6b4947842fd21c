"""What the learned model predicts of each face of an executed plan, against what the twin acquired.

    python benchmarks/expected_coverage.py RESULTS.json [...] [--model M] [--edge-length 1.0]

RESULTS.json: the output of ``benchmarks/first_time_right.py`` (its plans are next to it,
``<stem>.<part>.<variant>.plan.json``, and it holds each face's mean coverage over the twin's
executions). For each plan's poses the learned model is asked again, and each face's predicted
coverage is computed four ways:

- *threshold*: the union of the thresholded predictions (covered when p ≥ the checkpoint's
  threshold), what the planner counted until session 12;
- *independent*: the expected coverage of independent scans from the calibrated probabilities
  q, over the planner's scenarios (:mod:`vpp.planning.expected`): what it counts now;
- *comonotone*: the same with scans whose outcomes go together (Σ a·max_j q_j / Σ a);
- *uncalibrated*: *independent* with the network's own probabilities.

The table gives each face's required and twin-mean coverage and the four predictions; the last
lines the mean absolute error of each against the twin's mean over the faces, and the faces whose
requirement each prediction calls met when the twin's mean falls short of it, or the reverse.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from vpp.coverage.predict import _load, predict
from vpp.coverage.train import calibrated
from vpp.planning.expected import union_share
from vpp.planning.plan import Plan
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]
WAYS = ("threshold", "independent", "comonotone", "uncalibrated")


def predictions(part, scanner, plan: Plan, ck) -> dict[str, np.ndarray]:
    """Way → (T,) covered share of each triangle by the plan's poses."""
    threshold = float(ck.meta.get("threshold", 0.5))
    cal = ck.meta.get("calibration")
    raw, seen = [], []
    for q in plan.poses:
        vis, p, _ = predict(part, scanner, ScanConfig(np.asarray(q.T_part_scanner, float), q.exposure_us), ck)
        raw.append(p * vis)
        seen.append(vis)
    raw = np.array(raw)
    cq = [calibrated(p, cal) * v for p, v in zip(raw, seen)]
    ids = list(range(len(cq)))
    return {"threshold": (raw >= threshold).any(axis=0).astype(float),
            "independent": union_share(cq, ids),
            "comonotone": union_share(cq, ids, union="comonotone"),
            "uncalibrated": union_share(list(raw), ids)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", nargs="+", help="first_time_right.py output JSON")
    ap.add_argument("--model", default=None, help="checkpoint (default: the shipped one)")
    ap.add_argument("--edge-length", type=float, default=None, help="default: the results' own")
    args = ap.parse_args()
    ck = _load(args.model)
    scanner = Scanner.preset()
    errors = {w: [] for w in WAYS}
    wrong = {w: [] for w in WAYS}
    for path in map(Path, args.results):
        data = json.loads(path.read_text())
        edge = args.edge_length or data["settings"].get("edge_length", 1.0)
        for key, res in data["results"].items():
            part_name, variant = key.split("/")
            plan_file = path.with_name(f"{path.stem}.{part_name}.{variant}.plan.json")
            if not plan_file.is_file():
                print(f"{key}: no plan file {plan_file.name}, skipped")
                continue
            part = load_part(ROOT / "vpp/data/examples" / part_name / "part.step", edge_length=edge)
            plan = Plan.load(plan_file)
            pred = predictions(part, scanner, plan, ck)
            print(f"\n{key}: {len(plan.poses)} scans, {res['draws']} twin executions")
            print(f"{'face':>5} {'required':>9} {'twin mean':>10} " + " ".join(f"{w:>12}" for w in WAYS))
            for f, d in res["faces"].items():
                m = part.face_ids == int(f)
                a = part.areas[m]
                vals = {w: float((a * pred[w][m]).sum() / a.sum()) for w in WAYS}
                print(f"{f:>5} {d['required']:>9.2f} {d['mean']:>10.3f} " + " ".join(f"{vals[w]:>12.3f}" for w in WAYS))
                for w in WAYS:
                    errors[w].append(abs(vals[w] - d["mean"]))
                    if (vals[w] + 1e-9 >= d["required"]) != (d["mean"] + 1e-9 >= d["required"]):
                        wrong[w].append(f"{part_name} {f}")
    print(f"\nover {len(errors[WAYS[0]])} faces: mean |prediction − twin mean|")
    for w in WAYS:
        print(f"  {w:12} {np.mean(errors[w]):.3f}; requirement called wrongly on {len(wrong[w])}: "
              + ", ".join(wrong[w]))


if __name__ == "__main__":
    main()
