"""Which physics term of the reality twin takes a face away: a plan's poses scanned by the nominal
virtual scanner, by the nominal one plus each twin term of one draw's setup alone, and by the twin
itself, and the face's acquired share of the union over the plan's scans for each.

    python benchmarks/face_terms.py PART ROI_PLAN_JSON --faces F [F ...] [--draw D] [--workers 2]
                                    [--scale 0.25] [--edge-length 1] [--out JSON]

The terms are those of ``draw_nuisance(10000 * D)`` (the setup of the first-time-right
benchmark's execution D, :mod:`benchmarks.first_time_right`), pose error excluded from the
single-term rows (it moves the scan, not the light); the twin row is that execution's twin
(setup seed 10000 · D, the benchmark's scan seeds). Every scan is registered and labelled
(ICP, ε_d = 0.3 mm) as the benchmark labels it. A generalisation of ``floor_terms.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from first_time_right import execute  # benchmarks/ is the script's own folder on sys.path
from vpp.coverage.register import MeshDistance
from vpp.parallel import pool_map
from vpp.planning.plan import Plan
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.terms import make_term
from vpp.simulation.twin import draw_nuisance
from vpp.simulation.virtual import VirtualScanner

TERMS = ("interreflection", "micro_geometry", "material_mismatch", "defocus", "subsurface", "ambient_light",
         "lens_distortion", "unmodelled_geometry")


def _init(part, scanner, poses, scale, draw):
    return {"part": part, "scanner": scanner, "poses": poses, "scale": scale, "draw": draw,
            "distance": MeshDistance(part.vertices, part.triangles)}


def _variant(shared, name):
    """The union of covered triangles over the plan's scans under one variant: the benchmark's
    execution of draw ``draw``, by its twin or by another scanner."""
    part, sc, draw, scale = shared["part"], shared["scanner"], shared["draw"], shared["scale"]
    if name == "twin":
        make = None
    else:
        spec = [] if name == "nominal" else [next(t for t in draw_nuisance(10_000 * draw)[0] if t["type"] == name)]

        def make(k):
            return VirtualScanner(sc, terms=[make_term(e) for e in spec], seed=k, scale=scale)
    return execute(part, sc, shared["poses"], draw, scale, distance=shared["distance"], make_scanner=make)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("part")
    ap.add_argument("plan")
    ap.add_argument("--faces", type=int, nargs="+", required=True)
    ap.add_argument("--draw", type=int, default=0)
    ap.add_argument("--scale", type=float, default=0.25)
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    part = load_part(args.part, edge_length=args.edge_length)
    plan = Plan.load(args.plan)
    poses = [(np.asarray(q.T_part_scanner), float(q.exposure_us)) for q in plan.poses]
    names = ["nominal", *TERMS, "twin"]
    t0 = time.perf_counter()
    got = list(pool_map(_variant, names, workers=args.workers, init=_init,
                        init_args=(part, Scanner.preset(), poses, args.scale, args.draw)))
    rows = {}
    print(f"{len(poses)} scans, draw {args.draw}, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    print("| variant | " + " | ".join(f"face {f}" for f in args.faces) + " |")
    print("| --- |" + " --- |" * len(args.faces))
    for name, cov in zip(names, got):
        shares = {}
        for f in args.faces:
            m = part.face_ids == f
            shares[f] = float(part.areas[m & cov].sum() / part.areas[m].sum())
        rows[name] = shares
        label = name if name in ("nominal", "twin") else f"nominal + {name}"
        print(f"| {label} | " + " | ".join(f"{shares[f]:.3f}" for f in args.faces) + " |")
    if args.out:
        Path(args.out).write_text(json.dumps({"part": args.part, "plan": args.plan, "draw": args.draw,
                                              "scale": args.scale, "faces": args.faces, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
