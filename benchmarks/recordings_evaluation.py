"""A new user's evaluation path, end to end: recordings of the Cylinder (a part the shipped model was
not trained on) made by another renderer than the one the model learned from — the virtual scanner
with inter-reflection and ambient light, not the reality twin — saved as DESIGN's recording folders:

    python benchmarks/recordings_evaluation.py OUT/recs
    vpp dataset vpp/data/examples/cylinder/part.step --recordings OUT/recs --out OUT/ds --edge-length 1
    vpp evaluate OUT/ds --out OUT/eval.json
"""
import sys
import time
from pathlib import Path

from vpp.coverage.dataset import acquisition_poses
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.terms import make_term
from vpp.simulation.virtual import VirtualScanner
out = Path(sys.argv[1]); step = "vpp/data/examples/cylinder/part.step"
part = load_part(step, edge_length=1.0); scanner = Scanner.preset()
vs = VirtualScanner(scanner, [make_term({"type": "interreflection"}), make_term({"type": "ambient_light"})], seed=7, scale=0.4)
t0 = time.perf_counter()
for k, T in enumerate(acquisition_poses(part, scanner, 6)):
    for e in (1000.0, 4000.0):
        vs.scan(part, ScanConfig(T, e)).recording().save(out / f"rec_{k}_{int(e)}", images=False)
print(f"{len(list(out.iterdir()))} recordings in {time.perf_counter() - t0:.0f} s")
