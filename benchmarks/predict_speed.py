"""The learned coverage of one robot pose at several exposures: where the time goes, and the
shared pass against one pass per exposure, in the same run.

    python benchmarks/predict_speed.py [--part cylinder] [--edge-length 0.5] [--views 6]

The planner's learned coverage matrix asks, for each view, the shipped 3DSCP-Net's prediction at
each of the view's exposures (4 by default). Stages, per view: features (visibility, the nominal
trace and sensor at every exposure), voxelisation and the network. ``one pass each`` voxelises
and runs each exposure alone (the code before session 9); ``shared`` bins the exposures once and
runs them as feature sets on shared sites (:func:`vpp.coverage.predict.predict_features`), on the
same features. Both
give the same probabilities (checked here, and in ``tests/test_features.py``). Writes
``benchmarks/results/predict_speed.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from vpp.coverage.features import features_exposures
from vpp.coverage.predict import _load, predict_features
from vpp.coverage.sparse import SparseTensor
from vpp.coverage.train import GROUPS
from vpp.coverage.voxels import voxelize
from vpp.planning.candidates import generate_candidates
from vpp.planning.roi import load_roi
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]


def one_pass_each(ck, fs):
    """The reference: each exposure voxelised and run alone."""
    vs, group = ck.meta.get("voxel_size", 0.28), ck.meta.get("group", 5)
    out = []
    for f in fs:
        v = voxelize(f.values[:, :3], f.values, None, vs)
        x = SparseTensor.from_batch([v.coords], [ck.normalizer.transform(v.features)[:, GROUPS[group]]])
        with torch.no_grad():
            out.append(torch.softmax(ck.model(x), dim=1)[:, 1].numpy()[v.tri_to_voxel])
    return out


def planner_views(part_name: str, edge_length: float):
    """The example part meshed at ``edge_length``, the preset scanner, the shipped checkpoint
    (eval mode, torch on the planner's thread count) and the planner's default candidates grouped
    by view: ``(part, scanner, checkpoint, [[candidate of each exposure], ...])``."""
    ex = ROOT / "vpp/data/examples" / part_name
    part = load_part(ex / "part.step", edge_length=edge_length)
    roi = load_roi(ex / "roi.json", part)
    scanner = Scanner.preset()
    ck = _load(None)
    ck.model.eval()
    torch.set_num_threads(max(1, (os.cpu_count() or 2) - 1))   # as the planner's predictor runs
    views: dict[int, list] = {}
    for c in generate_candidates(part, scanner, roi.mask(part)):
        views.setdefault(c.view, []).append(c)
    return part, scanner, ck, list(views.values())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="cylinder")
    ap.add_argument("--edge-length", type=float, default=0.5)
    ap.add_argument("--views", type=int, default=6)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/predict_speed.json"))
    args = ap.parse_args()
    part, scanner, ck, views = planner_views(args.part, args.edge_length)
    # every k-th view: poses from all over the cap, not one neighbourhood
    chosen = views[:: max(1, len(views) // args.views)][: args.views]
    t = {"features": 0.0, "one_pass_each": 0.0, "shared": 0.0}
    worst, voxels = 0.0, 0
    for members in chosen:
        cfg = ScanConfig(members[0].T_part_scanner, members[0].exposure_us)
        exps = [c.exposure_us for c in members]
        t0 = time.perf_counter()
        fs = features_exposures(part, scanner, cfg, exps)
        t1 = time.perf_counter()
        ref = one_pass_each(ck, fs)
        t2 = time.perf_counter()
        new = predict_features(fs, ck, part.n_triangles)
        t3 = time.perf_counter()
        t["features"] += t1 - t0
        t["one_pass_each"] += t2 - t1
        t["shared"] += t3 - t2
        for f, r, (_, p, _) in zip(fs, ref, new):
            worst = max(worst, float(np.abs(p[f.triangles] - r).max()) if len(r) else 0.0)
        voxels += len(np.unique(np.floor(fs[0].values[:, :3] / ck.meta.get("voxel_size", 0.28)), axis=0))
    n = len(chosen)
    res = {"part": args.part, "triangles": int(part.n_triangles), "views": n,
           "exposures_per_view": len(chosen[0]), "voxels_per_view": voxels / n,
           "seconds_per_view": {k: v / n for k, v in t.items()},
           "network_speedup": t["one_pass_each"] / t["shared"] if t["shared"] else None,
           "max_probability_difference": worst, "torch_threads": torch.get_num_threads()}
    print(json.dumps(res, indent=2))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
