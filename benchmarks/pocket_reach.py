"""How much of the Pocket's walls and floor can the reality twin acquire at all, from the planner's
own candidates?

    python benchmarks/pocket_reach.py

The 30 candidate poses that see most of the pocket's walls (faces 10–26) and floor (27) by
theoretical visibility, each at its 4 exposures (120 scans), scanned by the reality twin (one
nuisance draw per scan, scale 0.25), labelled (ICP, ε_d = 0.3 mm) and their coverage united per
face: what a plan of all those poses would acquire, an upper estimate of what any plan drawn
from fewer of them can reach. Prints the per-face coverage as JSON.
"""
import time, json, numpy as np
from pathlib import Path
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.planning.roi import load_roi
from vpp.planning.candidates import generate_candidates
from vpp.planning.plan import face_requirements
from vpp.coverage.visibility import visible
from vpp.coverage.label import label_recording
from vpp.simulation.twin import RealityTwin
ROOT = Path(__file__).resolve().parents[1] / "vpp/data/examples/pocket"
part = load_part(ROOT / "part.step", edge_length=1.0)
roi = load_roi(ROOT / "roi.json", part); scanner = Scanner.preset(); mask = roi.mask(part)
req = face_requirements(roi)
walls = [f for f in req if 10 <= f <= 26]
target = np.isin(part.face_ids, walls + [27])
cands = generate_candidates(part, scanner, mask, seed=0)
views = {}
for c in cands: views.setdefault(c.view, []).append(c)
score = []
for v, cs in views.items():
    vis = visible(part, scanner, cs[0].config(), mask=target)
    score.append((part.areas[vis].sum(), v))
score.sort(reverse=True)
TOP = 30
covered = np.zeros(part.n_triangles, bool); t = time.perf_counter()
for n, (_, v) in enumerate(score[:TOP]):
    for k, c in enumerate(views[v]):
        twin = RealityTwin(scanner, seed=777 + 10 * n + k, scale=0.25)
        rec = twin.scan(part, c.config()).recording()
        _, cov, _ = label_recording(part, scanner, rec, strict=False)
        covered |= cov
    print(n, round(time.perf_counter() - t), flush=True)
out = {}
for f in walls + [27]:
    m = part.face_ids == f
    out[f] = round(float(part.areas[m & covered].sum() / part.areas[m].sum()), 3)
print(json.dumps({"views": TOP, "scans": sum(len(views[v]) for _, v in score[:TOP]), "coverage": out}))
