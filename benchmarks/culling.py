"""Visibility and collision checks of a part far larger than the scanner's volume: culled by grid
cell against moving every barycentre and vertex into the scanner frame.

    python benchmarks/culling.py [--part …/nist_ctc_01_asme1_ap242-e1.stp] [--roi ROI] [--edge-length 2]

The candidates are those of the part's ROI (default: the roi.json that `vpp roi` makes of the
STEP file's PMI), as a plan or a setup screening makes them; for each candidate pose, and the
same pose moved 150 mm along its optical axis (into the part, for most), the body-collision
check, and for each view
the theoretical visibility of the ROI triangles, each done both ways in the same run: the
baseline as vpp did it before (every vertex and barycentre moved into the scanner frame), and
now (only those in a sphere about the body box or the measurement volume, from the part's k-d
trees). Both must give the same answers. The floor is Embree alone on the occlusion rays those
views need. Prints a table and writes benchmarks/results/culling.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from vpp.coverage.visibility import visibility
from vpp.planning.candidates import BODY_MAX, BODY_MIN, body_collides, generate_candidates
from vpp.planning.roi import load_roi
from vpp.simulation.linalg import transform
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]
CTC01 = ROOT.parent / "shared/data/parts/nist/nist_ctc_01_asme1_ap242-e1.stp"


def collides_before(part, T, margin_mm=5.0) -> bool:
    """The body check as it was: every vertex into the scanner frame (the table test aside)."""
    v = transform(part.vertices, np.linalg.inv(T))
    return bool(np.any(np.all((v >= BODY_MIN - margin_mm) & (v <= BODY_MAX + margin_mm), axis=1)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default=str(CTC01))
    ap.add_argument("--roi", default=None, help="roi.json (default: from the STEP file's PMI)")
    ap.add_argument("--edge-length", type=float, default=2.0)
    args = ap.parse_args()
    t0 = time.perf_counter()
    part = load_part(args.part, edge_length=args.edge_length)
    t_mesh = time.perf_counter() - t0
    scanner = Scanner.preset()
    if args.roi:
        roi = load_roi(args.roi, part)
    else:
        from vpp.planning.pmi import extract_pmi
        from vpp.planning.roi import parse_roi

        roi = parse_roi(extract_pmi(args.part, part).roi, part, args.part)
    mask = roi.mask(part)
    part.tracer, part.barycentre_blocks, part.vertex_blocks, part.normals       # built once, outside the timers
    t0 = time.perf_counter()
    cands = generate_candidates(part, scanner, mask, exposures_us=(float(scanner.sensor.exposure_default_us),))
    t_cands = time.perf_counter() - t0
    poses = [c.T_part_scanner for c in {c.view: c for c in cands}.values()]
    for T in list(poses):                   # the same pose 150 mm nearer: most of these collide
        pushed = T.copy()
        pushed[:3, 3] += 150.0 * T[:3, 2]
        poses.append(pushed)
    configs = [c.config() for c in {c.view: c for c in cands}.values()]

    # body collisions of every kept pose (the candidates' generator tests more, dropped ones too)
    t0 = time.perf_counter()
    before = [collides_before(part, T) for T in poses]
    t_body0 = time.perf_counter() - t0
    t0 = time.perf_counter()
    now = [body_collides(part, T, table_z=None) for T in poses]
    t_body1 = time.perf_counter() - t0
    assert before == now, "the culled body check disagrees"

    # the visibility of every view: before, every masked barycentre into the scanner frame (the
    # cull made to keep every triangle); now, those of the cells the volume reaches
    import vpp.coverage.visibility as V

    culled = V.near_volume
    V.near_volume = lambda part, *a, **k: np.arange(part.n_triangles)
    try:
        t0 = time.perf_counter()
        vis0 = [visibility(part, scanner, c, mask=mask) for c in configs]
        t_vis0 = time.perf_counter() - t0
    finally:
        V.near_volume = culled
    t0 = time.perf_counter()
    vis = [visibility(part, scanner, c, mask=mask) for c in configs]
    t_vis1 = time.perf_counter() - t0
    assert all(np.array_equal(a.visible, b.visible) and np.array_equal(a.in_volume, b.in_volume)
               for a, b in zip(vis0, vis)), "the culled visibility disagrees"
    # the floor: Embree alone on the occlusion rays those views trace
    rays_o, rays_d = [], []
    for c, v in zip(configs, vis):
        idx = np.flatnonzero(v.in_volume)
        p, n = part.barycentres[idx], part.normals[idx]
        o = (p + V.OFFSET_MM * n).astype(np.float32)
        for name, centre in V.device_centres(scanner, c).items():
            f = v.facing[name][idx]
            rays_o.append(o[f])
            rays_d.append(centre.astype(np.float32)[None] - o[f])
    o, d = np.concatenate(rays_o), np.concatenate(rays_d)
    t0 = time.perf_counter()
    part.tracer.occluded(o, d, 1.0)
    t_floor = time.perf_counter() - t0

    res = {"part": str(args.part), "roi": args.roi, "triangles": int(part.n_triangles),
           "roi_triangles": int(mask.sum()), "vertices": int(len(part.vertices)), "mesh_seconds": t_mesh,
           "candidate_seconds_now": t_cands, "poses": len(poses), "views": len(configs),
           "body_seconds_before": t_body0, "body_seconds_now": t_body1, "colliding": int(sum(now)),
           "visibility_seconds_before": t_vis0, "visibility_seconds_now": t_vis1,
           "occlusion_rays": int(len(o)), "embree_floor_seconds": t_floor,
           "in_volume_mean": float(np.mean([v.in_volume.sum() for v in vis])),
           "machine": platform.processor() or platform.machine()}
    print(f"{Path(args.part).name}: {part.n_triangles} triangles ({int(mask.sum())} in the ROI), "
          f"{len(configs)} candidate poses")
    print("| check | before | now | ratio |")
    print("| --- | --- | --- | --- |")
    print(f"| body collision, {len(poses)} poses ({sum(now)} colliding) | {t_body0:.2f} s | {t_body1:.2f} s | {t_body0 / t_body1:.1f} |")
    print(f"| visibility of the ROI, {len(configs)} views | {t_vis0:.2f} s | {t_vis1:.2f} s | {t_vis0 / t_vis1:.1f} |")
    print(f"Embree floor: {len(o)} occlusion rays in {t_floor:.2f} s ({len(o) / t_floor / 1e6:.1f} Mrays/s); "
          f"visibility now {t_vis1 / t_floor:.1f}× the floor")
    out = ROOT / "benchmarks/results/culling.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
