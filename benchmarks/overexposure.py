"""The shipped model where the cameras saturate: its prediction of a face facing the scanner
against the nominal simulation and reality-twin scans of the same configuration, per exposure.

    python benchmarks/overexposure.py [--part pocket] [--exposures 100 250 500 1000 2000] [--twins 3]

The example's config.json (the Pocket: its top facing the scanner at 249 mm), meshed at 1 mm;
for each exposure: the share of the largest visible face predicted covered (and its mean
probability), decoded by the nominal simulation (scale 0.5), and acquired by ``--twins``
reality-twin scans (seeds 0.., scale 0.5, labelled as ``vpp dataset`` labels them), with the
share of the face that saturates the cameras in the nominal simulation (``vpp predict``'s
``saturated_share``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from vpp.coverage.label import covered_triangles, label_recording
from vpp.coverage.predict import _load, predict_exposures, saturated_triangles
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.twin import RealityTwin
from vpp.simulation.virtual import VirtualScanner

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="pocket")
    ap.add_argument("--exposures", type=float, nargs="+", default=[100, 250, 500, 1000, 2000])
    ap.add_argument("--twins", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/overexposure.json"))
    args = ap.parse_args()
    ex = ROOT / "vpp" / "data" / "examples" / args.part
    part = load_part(ex / "part.step", edge_length=1.0)
    scanner = Scanner.preset()
    base = ScanConfig.load(ex / "config.json")
    ck = _load(None)
    res = predict_exposures(part, scanner, base, args.exposures, ck)
    area, fid = part.areas, part.face_ids
    vis = res[0][0]
    face = int(np.bincount(fid[vis], weights=area[vis]).argmax())
    on = vis & (fid == face)

    def share(mask):
        return float(area[on & mask].sum() / area[on].sum())

    rows = []
    for e, (_, p, c) in zip(args.exposures, res):
        cfg = ScanConfig(base.T_part_scanner, float(e))
        nominal = VirtualScanner(scanner, seed=0, scale=0.5).scan(part, cfg)
        nom = covered_triangles(part, cfg.to_part(nominal.points), mask=vis)
        sat = np.zeros(part.n_triangles, bool)
        sat[vis] = saturated_triangles(part, scanner, cfg, np.flatnonzero(vis))
        twins = []
        for s in range(args.twins):
            twin = RealityTwin(scanner, seed=s, scale=0.5)
            _, cov, _ = label_recording(part, scanner, twin.scan(part, cfg).recording(twin.describe()), strict=False)
            twins.append(share(cov))
        rows.append({"exposure_us": e, "predicted": share(c), "mean_probability": float(p[on].mean()),
                     "nominal": share(nom), "saturated": share(sat), "twin": twins})
        print(f"{e:6g} µs: face {face} predicted {share(c):.2f} (mean p {p[on].mean():.2f}), saturated "
              f"{share(sat):.2f}, nominal {share(nom):.2f}, twin {np.round(twins, 2).tolist()}", flush=True)
    Path(args.out).write_text(json.dumps({"part": args.part, "face": face, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
