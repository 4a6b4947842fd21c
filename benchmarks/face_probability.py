"""What the learned model says of one face from the candidate views that see it best.

    python benchmarks/face_probability.py [--part stair] [--face 14] [--views 12] [--model M]

The example part at ε_l = 1 mm, its roi.json and the planner's default candidates. The views that
see the largest share of the face (theoretical visibility) are predicted at their exposures; for
each view: the share of the face visible, the mean covered probability over the face's triangles
(the highest over the view's exposures), and the share at or above 0.5 (the decision threshold)
and 0.3. Then the same shares for the union of those views. It shows whether a face the planner
calls out of reach is given a low probability everywhere, or a middling one that the threshold
turns into "not covered".
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vpp.coverage.predict import _load, predict_exposures
from vpp.coverage.visibility import visible
from vpp.planning.candidates import generate_candidates
from vpp.planning.roi import load_roi
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="stair")
    ap.add_argument("--face", type=int, default=14)
    ap.add_argument("--views", type=int, default=12)
    ap.add_argument("--model", default=None, help="checkpoint (default: the shipped one)")
    args = ap.parse_args()
    ex = ROOT / "vpp/data/examples" / args.part
    part = load_part(ex / "part.step", edge_length=1.0)
    roi = load_roi(ex / "roi.json", part)
    scanner = Scanner.preset()
    ck = _load(args.model)
    face = part.face_ids == args.face
    if not face.any():
        raise SystemExit(f"{args.part} has no face {args.face}")
    area = part.areas[face]
    views: dict[int, list] = {}
    for c in generate_candidates(part, scanner, roi.mask(part)):
        views.setdefault(c.view, []).append(c)
    ranked = sorted(((visible(part, scanner, cands[0].config(), mask=face)[face].mean(), v, cands)
                     for v, cands in views.items()), key=lambda r: (-r[0], r[1]))[: args.views]
    best = np.zeros(int(face.sum()))
    print(f"{args.part} face {args.face}: {face.sum()} triangles, {area.sum():.0f} mm²")
    for share, v, cands in ranked:
        res = predict_exposures(part, scanner, cands[0].config(), [c.exposure_us for c in cands], ck)
        p = np.max([r[1] for r in res], axis=0)[face]
        best = np.maximum(best, p)
        print(f"view {v}: visible {share:.2f}; probability mean {p.mean():.3f}, "
              f"≥ 0.5 {(p >= 0.5).mean():.3f}, ≥ 0.3 {(p >= 0.3).mean():.3f}")
    for t in (0.5, 0.3, 0.2):
        print(f"union of the {len(ranked)} views, area at probability ≥ {t}: "
              f"{(area * (best >= t)).sum() / area.sum():.3f}")


if __name__ == "__main__":
    main()
