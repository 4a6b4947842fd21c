"""How predictable is a reality-twin scan at all? The ceiling of any coverage model's Fβ.

    python benchmarks/twin_ceiling.py [--parts stair cylinder car] [--poses 3] [--draws 3]

The twin draws its nuisance per scan (DESIGN.md: roughness and albedo per face, tool marks, pose
error, ambient light, LED drift, noise), so the same configuration scanned twice gives different
labels. No model that sees only the part and the configuration can predict a scan better than
one that knew the twin's per-triangle probability of coverage for that configuration. For
``--poses`` acquisition-protocol poses of each part (the dataset's sphere cap, standoff in the
middle of the range) at the dataset's four exposures, each configuration is scanned ``--draws``
times by the twin (independent nuisance, as a dataset draws it) and labelled (ICP, ε_d = 0.3 mm),
and the metrics of ``vpp evaluate`` (per configuration, then averaged, β = 1/√2) are computed for:

- *another draw*: one scan's labels predicting another's (every ordered pair);
- *frequency oracle*: the share of the other draws that cover a triangle, thresholded (at > 0,
  ≥ ½ and = 1): the Bayes predictor estimated from ``draws − 1`` samples (an estimate of the
  ceiling, optimistic for some configurations and pessimistic for others with few draws);
- *nominal simulation*: what the nominal virtual scanner decodes (the baseline of issue 4).

``--one-setup`` scans the draws of a part with one setup (``RealityTwin(setup_seed=...)``: the same
materials, tool marks, fixtures, room and optics; pose error, LED drift and noise per scan), which
separates what the part's setup makes unpredictable from what each scan adds.

Writes benchmarks/results/twin_ceiling.json.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np

from vpp.coverage.dataset import EXPOSURES_US, acquisition_poses
from vpp.coverage.label import covered_triangles, label_recording
from vpp.coverage.train import mean_metrics, metrics
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.twin import RealityTwin
from vpp.simulation.virtual import VirtualScanner

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", nargs="+", default=["stair", "cylinder", "car"])
    ap.add_argument("--poses", type=int, default=3)
    ap.add_argument("--draws", type=int, default=3)
    ap.add_argument("--scale", type=float, default=0.25)
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--one-setup", action="store_true", help="one setup for all scans of a part")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    args.out = args.out or str(ROOT / "benchmarks" / "results"
                               / ("twin_ceiling_one_setup.json" if args.one_setup else "twin_ceiling.json"))
    scanner = Scanner.preset()
    rows: dict[str, list] = {"another draw": [], "oracle > 0": [], "oracle >= 1/2": [], "oracle = 1": [],
                             "nominal simulation": []}
    per_part = {}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for name in args.parts:
        part = load_part(ROOT / "vpp" / "data" / "examples" / name / "part.step", edge_length=args.edge_length)
        # the dataset's protocol poses, spread over the cap: every k-th of a 6-pose sampling
        poses = acquisition_poses(part, scanner, 2 * args.poses)[::2][: args.poses]
        part_rows = {k: [] for k in rows}
        for i, T in enumerate(poses):
            for e in EXPOSURES_US:
                cfg = ScanConfig(T, e)
                labels, vis = [], None
                for d in range(args.draws):
                    twin = RealityTwin(scanner, seed=900_000 + 1000 * i + 10 * EXPOSURES_US.index(e) + d,
                                       scale=args.scale, setup_seed=800_000 if args.one_setup else None)
                    v, cov, _ = label_recording(part, scanner, twin.scan(part, cfg).recording(), strict=False)
                    vis = v if vis is None else vis
                    labels.append(cov[vis])
                nominal = VirtualScanner(scanner, seed=0, scale=args.scale).scan(part, cfg)
                nom = covered_triangles(part, cfg.to_part(nominal.points), mask=vis)[vis]
                L = np.array(labels)
                for a, b in itertools.permutations(range(args.draws), 2):
                    part_rows["another draw"].append(metrics(L[a], L[b]))
                for j in range(args.draws):
                    p = np.delete(L, j, axis=0).mean(axis=0)
                    part_rows["oracle > 0"].append(metrics(p > 0, L[j]))
                    part_rows["oracle >= 1/2"].append(metrics(p >= 0.5, L[j]))
                    part_rows["oracle = 1"].append(metrics(p >= 1, L[j]))
                    part_rows["nominal simulation"].append(metrics(nom, L[j]))
                print(f"{name} pose {i} {e:g} µs: twin covers {L.mean():.3f} of {vis.sum()} visible, "
                      f"draws agree on {np.mean(L.min(0) == L.max(0)):.3f}  {time.perf_counter() - t0:.0f} s",
                      flush=True)
        per_part[name] = {k: mean_metrics(v) for k, v in part_rows.items()}
        for k in rows:
            rows[k] += part_rows[k]
        Path(args.out).with_suffix(".partial.json").write_text(json.dumps(per_part, indent=2) + "\n")
    report = {"settings": vars(args), "all": {k: mean_metrics(v) for k, v in rows.items()}, "per_part": per_part}
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    print(f"{'predictor':22}{'recall':>8}{'precision':>11}{'accuracy':>10}{'Fβ':>7}")
    for k, m in report["all"].items():
        print(f"{k:22}{m['recall']:>8.3f}{m['precision']:>11.3f}{m['accuracy']:>10.3f}{m['fbeta']:>7.3f}")


if __name__ == "__main__":
    main()
