"""Does the twin's inter-reflection depend on its Monte-Carlo sample count?

    python benchmarks/interreflection_samples.py [PART ...]   (default: stair pocket)

The nominal simulation plus the inter-reflection term (1 bounce) at 0, 4 (the twin's default),
16 and 64 samples per camera sample, for the third acquisition-protocol pose of a 6-pose sampling
at 1000 and 4000 µs (seed 1, scale 0.25, ε_l = 1 mm): the covered share of the visible triangles
(ICP, ε_d = 0.3 mm) and the number of points. If few samples made wrong phases out of Monte-Carlo
noise rather than out of the light's transport, coverage would rise with the sample count.
"""

from __future__ import annotations

import sys
import time

from vpp.coverage.dataset import acquisition_poses
from vpp.coverage.label import label_recording
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.terms import make_term
from vpp.simulation.virtual import VirtualScanner


def main() -> None:
    scanner = Scanner.preset()
    for name in sys.argv[1:] or ["stair", "pocket"]:
        part = load_part(f"vpp/data/examples/{name}/part.step", edge_length=1.0)
        T = acquisition_poses(part, scanner, 6)[2]
        for e in (1000.0, 4000.0):
            cfg = ScanConfig(T, e)
            for samples in (0, 4, 16, 64):
                t = time.perf_counter()
                terms = [make_term({"type": "interreflection", "bounces": 1, "samples": samples}, "<benchmark>")] \
                    if samples else []
                rec = VirtualScanner(scanner, terms, seed=1, scale=0.25).scan(part, cfg).recording()
                vis, cov, _ = label_recording(part, scanner, rec, strict=False)
                print(f"{name} {e:g} µs, {samples:2d} samples: covered {cov.sum() / vis.sum():.3f} of visible, "
                      f"{len(rec.points)} points, {time.perf_counter() - t:.1f} s", flush=True)


if __name__ == "__main__":
    main()
