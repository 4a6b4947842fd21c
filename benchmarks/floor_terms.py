"""Which physics term takes the pocket floor (face 27) away: the poses of the example plan
(run `bash scripts/example.sh` first), nominal simulation plus one twin term at a time
(benchmarks/RESULTS.md, "First time right ... session 2").

    python benchmarks/floor_terms.py
"""
import json, numpy as np
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.config import ScanConfig
from vpp.simulation.virtual import VirtualScanner
from vpp.simulation.twin import RealityTwin, draw_nuisance
from vpp.simulation.terms import make_term
from vpp.coverage.label import label_recording
part = load_part("vpp/data/examples/pocket/part.step", edge_length=1.0)
sc = Scanner.preset()
plan = json.load(open("out/example/plan.json"))
m = part.face_ids == 27
def cov27(vs, cfg):
    rec = vs.scan(part, cfg).recording()
    v, c, _ = label_recording(part, sc, rec, strict=False)
    return round(part.areas[m & c].sum() / part.areas[m].sum(), 3), round(part.areas[m & v].sum() / part.areas[m].sum(), 3)
terms_all, _ = draw_nuisance(3)
for p in plan["poses"]:
    cfg = ScanConfig(np.array(p["T_part_scanner"]), p["exposure_us"])
    row = {"exp": p["exposure_us"], "nominal": cov27(VirtualScanner(sc, seed=1, scale=0.25), cfg)}
    for name in ("interreflection", "micro_geometry", "material_mismatch", "defocus"):
        e = [t for t in terms_all if t["type"] == name][0]
        row[name] = cov27(VirtualScanner(sc, terms=[make_term(e)], seed=1, scale=0.25), cfg)
    row["twin"] = cov27(RealityTwin(sc, seed=3, scale=0.25), cfg)
    print(row, flush=True)
