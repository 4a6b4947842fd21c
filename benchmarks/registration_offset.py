"""Registration of a recording whose config pose is millimetres off (a hand–eye calibration
error): the fine ICP alone against coarse to fine (``register.icp_coarse_to_fine``).

    python benchmarks/registration_offset.py [--part stair] [--edge-length 1]

The example's config.json, a nominal recording (scale 0.5), its config moved by each offset; for
each, the share of the points within 0.3 mm of the surface after each registration, the
correction found, and the seconds.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from vpp.coverage.register import icp, icp_coarse_to_fine, on_surface_share
from vpp.simulation.config import ScanConfig
from vpp.simulation.geometry import MeshDistance
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.virtual import VirtualScanner

ROOT = Path(__file__).resolve().parents[1]
OFFSETS = ([0, 0, 0], [0, 0, 3], [0, 3, 0], [3, 0, 0], [2, 2, 2], [0, 0, 6], [0, 6, 0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="stair")
    ap.add_argument("--edge-length", type=float, default=1.0)
    args = ap.parse_args()
    ex = ROOT / "vpp" / "data" / "examples" / args.part
    part = load_part(ex / "part.step", edge_length=args.edge_length)
    cfg = ScanConfig.load(ex / "config.json")
    rec = VirtualScanner(Scanner.preset(), scale=0.5).scan(part, cfg).recording()
    md = MeshDistance(part.vertices, part.triangles)
    print(f"{part.name}: {part.n_triangles} triangles, {len(rec.points)} points")
    for off in OFFSETS:
        T = cfg.T_part_scanner.copy()
        T[:3, 3] += off
        pts = ScanConfig(T, cfg.exposure_us).to_part(rec.points)
        t = time.perf_counter()
        fine = icp(part, pts, distance=md)
        t_fine = time.perf_counter() - t
        t = time.perf_counter()
        both = icp_coarse_to_fine(part, pts, distance=md)
        t_both = time.perf_counter() - t
        print(f"offset {off} mm: fine alone {on_surface_share(md, pts, fine.T):.3f} on the surface "
              f"({t_fine:.1f} s, correction {np.round(fine.T[:3, 3], 2).tolist()}); coarse to fine "
              f"{on_surface_share(md, pts, both.T):.3f} ({t_both:.1f} s, correction "
              f"{np.round(both.T[:3, 3], 2).tolist()})", flush=True)


if __name__ == "__main__":
    main()
