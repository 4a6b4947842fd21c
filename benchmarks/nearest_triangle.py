"""Nearest-triangle queries (MeshDistance.nearest): the k nearest barycentres first, against
examining every triangle within reach (the method before session 22, kept as its fallback).

    python benchmarks/nearest_triangle.py [--part stair] [--edge-length 1] [--points 20000]

Points drawn on the part's triangles and moved off the surface by Gaussian noise of 0.05 mm (a
recording) and 1.5 mm (before registration); both methods in the same run, their answers
compared (distance exactly, triangle up to ties); then one fine ICP of a simulated recording.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from vpp.coverage.register import icp
from vpp.simulation.config import ScanConfig
from vpp.simulation.geometry import MeshDistance
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.virtual import VirtualScanner

ROOT = Path(__file__).resolve().parents[1]


def timed(f, *a):
    t = time.perf_counter()
    out = f(*a)
    return out, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="stair")
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--points", type=int, default=20000)
    args = ap.parse_args()
    ex = ROOT / "vpp" / "data" / "examples" / args.part
    part = load_part(ex / "part.step", edge_length=args.edge_length)
    md = MeshDistance(part.vertices, part.triangles)
    rng = np.random.default_rng(0)
    print(f"{part.name}: {part.n_triangles} triangles; {platform.processor() or platform.machine()}")
    for sigma in (0.05, 1.5):
        pts = part.barycentres[rng.choice(part.n_triangles, args.points)] + rng.normal(0, sigma, (args.points, 3))
        (d, tri), t_new = timed(md.nearest, pts, 2.0)
        (d0, tri0), t_old = timed(md._nearest_in_balls, pts, 2.0)
        same = np.array_equal(np.isfinite(d), np.isfinite(d0)) and np.allclose(d[np.isfinite(d)], d0[np.isfinite(d0)],
                                                                                 rtol=0, atol=1e-12)
        print(f"noise {sigma} mm, radius 2: every triangle within reach {t_old:.2f} s, nearest barycentres first "
              f"{t_new:.2f} s ({t_old / t_new:.1f}x); distances equal: {same}; triangles differing (ties) "
              f"{int((tri != tri0).sum())}")
    cfg = ScanConfig.load(ex / "config.json")
    rec = VirtualScanner(Scanner.preset(), scale=0.5).scan(part, cfg).recording()
    reg, t = timed(icp, part, rec.points_in_part(), 2.0, 60, 1e-4, 20000, 0, md)
    print(f"fine ICP of a nominal recording ({len(rec.points)} points, 20000 used): {t:.2f} s, "
          f"{reg.iterations} iterations")


if __name__ == "__main__":
    main()
