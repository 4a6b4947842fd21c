"""Does the learned model's first-time-right estimate predict the twin? Every executed plan at once.

    python benchmarks/estimate_vs_twin.py [EXEC.json ...] [--setups 200] [--seed 1000003]

For each plan that ``benchmarks/first_time_right.py`` executed on the reality twin (the JSONs
given, default every ``benchmarks/results/first_time_right_s1[3-9]*.json`` whose plan file is
there; the executions of one plan in several files, e.g. draws 0–9 and 10–19, are pooled), the
plan's estimate under the shipped model's sampled setups (:func:`vpp.planning.expected.holdout_setups`,
as ``benchmarks/setups_holdout.py``) beside the twin's measured rate, for several variants of the
setup spread:

- ``fitted``: the checkpoint's ρ, κ and correlation between exposures, as the planner uses them;
- ``no rescue``: the negative correlations between far exposures set to 0 (a setup that darkens
  a face at one exposure no longer saves it at another);
- ``shared 0.8``: that, and κ = 0.8 (a face's scans from several poses move together more);
- ``independent exposures``: no correlation between exposures at all (the model before session 15);
- ``face error λ``: a part λ of each face's latent shared by all its scans, at every exposure and
  pose (the network's own error on the face, which no exposure undoes): correlations between
  exposures c → λ + (1 − λ) c, κ → λ + (1 − λ) κ, for λ = 0.15 (the sharing measured across
  setups, session 13) and 0.3.

Per face too: the model's rate of meeting the face against the twin's. Scores per variant: the
mean signed error of the estimate (estimate − twin), the mean absolute error, and the binomial
log-likelihood of the twin's counts under the estimates (clipped to [0.5/n, 1 − 0.5/n]).
Writes ``benchmarks/results/estimate_vs_twin.json``.
"""

from __future__ import annotations

import argparse
import glob
import json
from pathlib import Path

import numpy as np

from setups_holdout import plan_scans  # the same scans, keys and draws as benchmarks/setups_holdout.py

from vpp.coverage.predict import load_predictor
from vpp.planning.expected import SETUP_PER_FACE, holdout_setups, sampled_mask
from vpp.planning.plan import face_requirements
from vpp.planning.roi import load_roi
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "vpp" / "data" / "examples"


def variants(spread: dict) -> dict:
    corr = spread.get("exposure_correlation")
    clipped = None
    if corr:
        clipped = {**corr, "stops": {k: max(0.0, float(v)) for k, v in corr["stops"].items()}}
    out = {"fitted": (spread["rho"], spread["kappa"], corr),
           "no rescue": (spread["rho"], spread["kappa"], clipped),
           "shared 0.8": (spread["rho"], max(0.8, spread["kappa"]), clipped),
           "independent exposures": (spread["rho"], spread["kappa"], None)}
    if corr:
        for lam in (0.15, 0.3):
            shared = {**corr, "stops": {k: lam + (1 - lam) * float(v) for k, v in corr["stops"].items()}}
            out[f"face error {lam}"] = (spread["rho"], lam + (1 - lam) * spread["kappa"], shared)
    return out


def executions(files) -> dict:
    """{(part, plan path): {"k": first-time-right count, "n": executions, "faces": {face: [met, n]}}}."""
    out: dict = {}
    for f in files:
        d = json.loads(Path(f).read_text())
        for key, r in d["results"].items():
            part, _, path = key.partition("/")
            if not Path(ROOT / path).is_file():
                continue
            e = out.setdefault((part, path), {"k": 0, "n": 0, "faces": {}, "files": []})
            n = int(r["draws"])
            e["k"] += int(round(r["ftr_rate"] * n))
            e["n"] += n
            e["files"].append(str(Path(f).name))
            for face, v in r["faces"].items():
                m = e["faces"].setdefault(face, [0, 0])
                m[0] += int(round(v["met"] * n))
                m[1] += n
    return out


def loglik(k: int, n: int, p: float) -> float:
    p = min(max(p, 0.5 / n), 1 - 0.5 / n)
    return k * np.log(p) + (n - k) * np.log(1 - p)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("executions", nargs="*", help="first_time_right JSONs (default: sessions 13 on)")
    ap.add_argument("--setups", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1_000_003)
    ap.add_argument("--model", default=None)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/estimate_vs_twin.json"))
    args = ap.parse_args()
    files = args.executions or sorted(f for f in glob.glob(str(ROOT / "benchmarks/results/first_time_right_s1[3-9]*.json"))
                                      if not f.endswith((".partial.json", ".plan.json")))
    runs = executions(files)
    pred = load_predictor(args.model)
    spread = pred.checkpoint.meta["setup_spread"]
    vs = variants(spread)
    scanner = Scanner.preset()
    parts: dict = {}
    rows = []
    for (part_name, path), e in sorted(runs.items()):
        if part_name not in parts:
            part = load_part(EXAMPLES / part_name / "part.step", edge_length=1.0)
            roi = load_roi(EXAMPLES / part_name / "roi.json", part)
            parts[part_name] = (part, roi, sampled_mask(part.face_ids, roi.mask(part), 0, SETUP_PER_FACE))
        part, roi, within = parts[part_name]
        plan = json.loads((ROOT / path).read_text())
        probs, keys, levels, views = plan_scans(pred, part, scanner, plan)
        est = {}
        for name, (rho, kappa, corr) in vs.items():
            est[name] = holdout_setups(probs, keys, levels, part.face_ids, part.areas, face_requirements(roi), within,
                                       args.seed, args.setups, rho, kappa, views, corr)
        twin = e["k"] / e["n"]
        rows.append({"part": part_name, "plan": path, "scans": len(probs), "robot_poses": len(set(views)),
                     "twin": twin, "k": e["k"], "n": e["n"], "files": e["files"],
                     "estimate": {k: v["met"] for k, v in est.items()},
                     "faces": {f: {"twin": m[0] / m[1], **{k: v["faces"].get(f) for k, v in est.items()}}
                               for f, m in sorted(e["faces"].items(), key=lambda t: int(t[0]))}})
        line = "  ".join(f"{k} {v['met']:.3f}" for k, v in est.items())
        print(f"{part_name} {Path(path).name}: {len(probs)} scans, twin {e['k']}/{e['n']} = {twin:.2f}; {line}",
              flush=True)
        short = [f"{f} twin {v['twin']:.2f} / model {v['fitted']:.3f}" for f, v in rows[-1]["faces"].items()
                 if v["twin"] < 1 or (v["fitted"] is not None and v["fitted"] < 0.97)]
        print("    faces: " + ("; ".join(short) or "every face met in every execution and ≥ 0.97 under the model"))
    scores = {}
    for name in vs:
        err = [r["estimate"][name] - r["twin"] for r in rows]
        scores[name] = {"mean_signed_error": float(np.mean(err)), "mean_abs_error": float(np.mean(np.abs(err))),
                        "log_likelihood": float(sum(loglik(r["k"], r["n"], r["estimate"][name]) for r in rows))}
    print("\nvariant: mean signed error, mean |error|, log-likelihood of the twin's counts")
    for name, s in scores.items():
        print(f"  {name}: {s['mean_signed_error']:+.3f}, {s['mean_abs_error']:.3f}, {s['log_likelihood']:.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"spread": spread, "setups": args.setups, "seed": args.seed,
                                          "variants": {k: {"rho": v[0], "kappa": v[1], "exposure_correlation": v[2]}
                                                       for k, v in vs.items()},
                                          "plans": rows, "scores": scores}, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
