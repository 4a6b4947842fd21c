"""Covered fraction against exposure, nominal simulation and one reality-twin draw, from three
acquisition-protocol poses of an example part (benchmarks/RESULTS.md, "Exposure on glossy metal").

    python benchmarks/exposure_sweep.py [pocket]
"""
import numpy as np, time, sys
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.config import ScanConfig
from vpp.coverage.dataset import acquisition_poses
from vpp.coverage.label import covered_triangles, label_recording
from vpp.coverage.visibility import visible
from vpp.simulation.twin import RealityTwin
from vpp.simulation.virtual import VirtualScanner
name = sys.argv[1] if len(sys.argv) > 1 else "pocket"
part = load_part(f"vpp/data/examples/{name}/part.step", edge_length=1.0)
sc = Scanner.preset() if hasattr(Scanner, "preset") else Scanner.default()
poses = acquisition_poses(part, sc, 10)
exps = [250., 1000., 4000., 16000.]
for k in (0, 3, 7):
    T = poses[k]
    cfg = ScanConfig(T, 1000.)
    vis = visible(part, sc, cfg)
    t = time.time()
    noms = VirtualScanner(sc, seed=1, scale=0.25).scan_exposures(part, cfg, exps)
    row = []
    for e, s in zip(exps, noms):
        c = covered_triangles(part, cfg.to_part(s.points)) & vis
        row.append(c.sum() / vis.sum())
    tw = RealityTwin(sc, seed=1, scale=0.25)
    trow = []
    for e in exps:
        c2 = ScanConfig(T, e)
        rec = tw.scan(part, c2).recording(tw.describe())
        v, cov, reg = label_recording(part, sc, rec, strict=False)
        trow.append(cov.sum() / max(v.sum(), 1))
    print(k, "tilt", np.degrees(np.arccos(-T[2, 2])).round(1), "vis", vis.sum(), "nom", np.round(row, 3), "twin", np.round(trow, 3), f"{time.time()-t:.0f}s", flush=True)
