"""The planner's what-if scan against an execution's, per face (session 5 check of vpp.planning.robust).

    python benchmarks/whatif_check.py

Four random 4000 µs Stair candidates × two execution setups (setup seed 10000·draw, as the
first-time-right benchmark draws them); per face with any coverage: the what-if scan without the
robot's pose error labelled at the nominal pose at scale 0.2 / the same at 0.25 / the execution's
scan at 0.25 with pose error, ICP-registered and labelled (``label_recording``). Prints one line
per pose: face:coverage/coverage/coverage.
"""
import numpy as np
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.twin import RealityTwin
from vpp.planning.roi import load_roi
from vpp.planning.candidates import generate_candidates
from vpp.planning.plan import face_requirements
from vpp.coverage.label import covered_triangles, label_recording
from vpp.coverage.visibility import visible
from vpp.planning.matrix import face_coverage
ex="vpp/data/examples/stair/"
part=load_part(ex+"part.step", edge_length=1.0); roi=load_roi(ex+"roi.json",part); sc=Scanner.preset()
m=roi.mask(part); c=generate_candidates(part, sc, m, seed=0)
req=face_requirements(roi); faces=sorted(req)
rng=np.random.default_rng(1)
picks=[x for x in c if x.exposure_us==4000.0]
picks=[picks[i] for i in rng.choice(len(picks),4,replace=False)]
for draw in (0,1):
  setup=10000*draw
  for k,v in enumerate(picks):
    cfg=v.config()
    rows=[]
    for mode in ("plan0.2","plan0.25","exec0.25"):
        if mode.startswith("plan"):
            tw=RealityTwin(sc, seed=setup+1+k, scale=float(mode[4:]), exclude=("pose_error",), setup_seed=setup)
            sc_=tw.scan(part,cfg); vis=visible(part,sc,cfg)
            cov=covered_triangles(part, cfg.to_part(sc_.points), mask=vis)
        else:
            tw=RealityTwin(sc, seed=setup+1+k, scale=0.25, setup_seed=setup)
            rec=tw.scan(part,cfg).recording(); _,cov,_=label_recording(part, sc, rec, strict=False)
        fc=face_coverage(part,cov,faces); rows.append(fc)
    print(draw,k," ".join(f"{f}:"+"/".join(f"{r[f]:.2f}" for r in rows) for f in faces if max(r[f] for r in rows)>0.005), flush=True)
