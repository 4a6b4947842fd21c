"""The best plan of N robot poses in hindsight: how many of the twin's executions any one plan
of a short list can meet, knowing every execution's setup.

    python benchmarks/hindsight.py [--part stair] [--draws 20] [--shortlist 24] [--scale 0.25]
                                   [--max-poses 3] [--plans PLAN.json ...] [--workers 2]
                                   [--plan-out PLAN.json]

``vpp plan --robust K`` chooses poses for K what-if setups of its own and hopes that a new setup
behaves like them. This asks the question the other way round, as an upper bound: it scans each
short-listed view the what-if way (:mod:`vpp.planning.whatif`: the twin's physics, pose error,
all the view's exposures registered together) under *the executions' own setups*, draw by draw
(setup seed 10000·draw, as ``benchmarks/first_time_right.py`` draws them; the pose error of pool
view j from scan seed 10000·draw + 7·j), and searches every plan of 1..``--max-poses`` views
(:func:`vpp.planning.setcover.exhaustive_blocks`, one block per draw, every exposure of a chosen
view taken) for the one that meets every face in the most draws. No planner that picks its poses
from that short list before the executions can do better, up to the what-if's own error: with
the executions' pose errors, at their scale 0.25, it gave the executions' verdicts in 85–90 % of
draws and was never optimistic (``whatif_vs_twin.py``, session 18); with this script's pose
errors it calls about five of 20 draws short that the twin met and one or two met that the twin
failed (benchmarks/RESULTS.md, session 19). ``--plan-out`` writes the best plan as a plan.json,
so that ``first_time_right.py`` executes it on the twin itself.

The short list is the planner's (:func:`vpp.planning.robust.planner_shortlist` on the shipped
model's coverage matrix of every reachable candidate, the greedy plan's views first), so its first
24 views are those of ``--shortlist 24``; a longer list's bound is reported for its first 24
views and for all of them. ``--plans``: executed plans whose robot poses join the pool and are scored on the same
scans. Writes ``benchmarks/results/hindsight.json``.
"""

from __future__ import annotations

import argparse
import json
import pickle
import time
from pathlib import Path

import numpy as np
from scipy import sparse

from vpp.coverage.predict import load_predictor
from vpp.coverage.visibility import visible
from vpp.parallel import pool_map
from vpp.planning.matrix import coverage_matrix
from vpp.planning.plan import Plan, PlannedPose, face_requirements, placed, reachable_candidates, robot_visits
from vpp.planning.reach import Robot, default_placement
from vpp.planning.robust import planner_shortlist, setups_met
from vpp.planning.roi import load_roi
from vpp.planning.setcover import exhaustive_blocks
from vpp.planning.whatif import _scan, _scan_init
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "vpp" / "data" / "examples"
EXPOSURES = (250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0, 16000.0)


def pool(part, roi_mask, scanner, workers: int, say):
    """The planner's reachable candidates at the seven exposures, their views' joints, and the
    shipped model's coverage matrix of them (what :func:`vpp.planning.plan.plan` short-lists from)."""
    robot = Robot(part_in_base=default_placement(part.vertices))
    part_p, robot, turn, _ = placed(part, robot)
    if turn is not None:
        raise SystemExit("hindsight.py: a part planned turned is not handled here")
    cands, joints, _ = reachable_candidates(part_p, scanner, roi_mask, robot, "learned", 0,
                                            {"exposures_us": EXPOSURES}, say)
    A = coverage_matrix(part_p, scanner, cands, roi_mask, "learned", seed=0, predictor=load_predictor(),
                        progress=say, workers=workers)
    return cands, joints, A


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="stair")
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--shortlist", type=int, default=24)
    ap.add_argument("--scale", type=float, default=0.25, help="what-if scale (the executions': 0.25)")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--max-poses", type=int, default=3)
    ap.add_argument("--plans", nargs="*", default=[], help="executed plans scored on the same scans")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--plan-out", default=None, help="write the best --max-poses plan of the whole list there")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/hindsight.json"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    say = lambda m: print(f"[{time.perf_counter() - t0:7.1f} s] {m}", flush=True)  # noqa: E731
    scanner = Scanner.preset()
    part = load_part(EXAMPLES / args.part / "part.step", edge_length=1.0)
    roi = load_roi(EXAMPLES / args.part / "roi.json", part)
    mask = roi.mask(part)
    roi_idx = np.flatnonzero(mask)
    req = face_requirements(roi)
    areas = part.areas[roi_idx]
    groups = [(np.flatnonzero(part.face_ids[roi_idx] == f), r) for f, r in sorted(req.items())]
    cands, joints, A = pool(part, mask, scanner, args.workers, say)
    views = planner_shortlist(A, areas, groups, cands, args.shortlist,
                              cost=np.array([1e-3 * np.log(c.exposure_us) for c in cands]))
    Ts = [next(c.T_part_scanner for c in cands if c.view == v) for v in views]
    names = [f"view {v}" for v in views]
    plans = {}
    for p in args.plans:
        q = json.loads(Path(p).read_text())["poses"]
        Tq = [np.asarray(x["T_part_scanner"], float) for x in q]
        idx = []
        for visit in robot_visits(Tq):
            T = Tq[visit[0]]
            at = [j for j, U in enumerate(Ts) if np.allclose(U, T, atol=1e-6)]
            if not at:
                Ts.append(T)
                names.append(f"{Path(p).name} pose {len(idx)}")
                at = [len(Ts) - 1]
            idx.append(at[0])
        plans[p] = sorted(idx)
    say(f"pool: {len(views)} short-listed views + {len(Ts) - len(views)} of the given plans, "
        f"{args.draws} draws at scale {args.scale}: {len(Ts) * args.draws} what-if scans of {len(EXPOSURES)} exposures")
    vis = {j: visible(part, scanner, ScanConfig(T, EXPOSURES[0]), mask=mask) for j, T in enumerate(Ts)}
    tasks = [(10_000 * d, 10_000 * d + 7 * j, T, list(EXPOSURES), j) for d in range(args.draws) for j, T in enumerate(Ts)]
    # the scans kept beside the JSON, keyed by their tasks' seeds, views and exposures: a second
    # run (another --max-poses, more --plans) reads them instead of scanning again
    keep = Path(args.out).with_suffix(".scans.pkl")
    key = [(t[0], t[1], np.round(t[2], 9).tobytes(), tuple(t[3]), args.scale, args.samples) for t in tasks]
    kept = pickle.loads(keep.read_bytes()) if keep.is_file() else {}
    todo = [i for i, k in enumerate(key) if k not in kept]
    say(f"{len(tasks) - len(todo)} of the scans from {keep.name}")
    scans = pool_map(_scan, [tasks[i] for i in todo], args.workers, _scan_init,
                     (part, scanner, args.scale, args.samples, vis))
    for n_done, (i, g) in enumerate(zip(todo, scans), 1):
        kept[key[i]] = g
        if n_done % 50 == 0 or n_done == len(todo):
            say(f"what-if scans {n_done}/{len(todo)}")
            keep.parent.mkdir(parents=True, exist_ok=True)
            keep.write_bytes(pickle.dumps(kept))
    got = [kept[k] for k in key]
    # one block per draw: (n_pool, n_roi) the ROI triangles each view acquires at all its exposures
    local = np.full(part.n_triangles, -1, np.int64)
    local[roi_idx] = np.arange(len(roi_idx))
    blocks = []
    for d in range(args.draws):
        M = np.zeros((len(Ts), len(roi_idx)), bool)
        for j in range(len(Ts)):
            for tri in got[d * len(Ts) + j]:
                M[j, local[tri]] = True
        blocks.append(M)
    n = len(roi_idx)
    # every draw a block of one stacked instance (module robust): per draw, does a plan meet it?
    A_all = sparse.csr_matrix(np.hstack(blocks))
    areas_all = np.tile(areas, args.draws)
    groups_all = [(idx + d * n, r) for d in range(args.draws) for idx, r in groups]
    draws_met = lambda chosen: setups_met(A_all, areas_all, groups_all, list(chosen), len(groups))[1]  # noqa: E731
    out = {"part": args.part, "draws": args.draws, "scale": args.scale, "exposures_us": list(EXPOSURES),
           "views": [int(v) for v in views], "bound": {}, "plans": {}}
    best = []
    for size_pool in sorted({min(24, len(views)), len(views)}):
        search = np.zeros(len(Ts), bool)
        search[:size_pool] = True
        # a draw in which even every view of the list together leaves a face short is met by no
        # plan; the search leaves it out (it would not count the faces no plan can meet there)
        every = draws_met(range(size_pool))
        live = np.flatnonzero(every)
        cols = np.concatenate([np.arange(d * n, (d + 1) * n) for d in live]) if len(live) else np.zeros(0, int)
        live_groups = [(idx + b * n, r) for b in range(len(live)) for idx, r in groups]
        row = {"draws_any_plan_of_every_view": int(every.sum())}
        for k in range(1, args.max_poses + 1):
            found = (exhaustive_blocks(A_all[:, cols], areas_all[cols], live_groups, len(live), k, search=search)
                     if len(live) else None)
            best = found[0] if found is not None else []
            ok = draws_met(best)
            row[str(k)] = {"views": [names[j] for j in best], "draws_met": int(ok.sum()), "met": ok.tolist()}
            say(f"short list of {size_pool}: the best {k}-pose plan in hindsight meets {ok.sum()} of {args.draws} "
                f"draws ({', '.join(names[j] for j in best)})")
        # per draw: does any plan of max_poses views meet that draw alone?
        alone = []
        for d in range(args.draws):
            f = (exhaustive_blocks(A_all[:, d * n:(d + 1) * n], areas, groups, 1, args.max_poses, search=search)
                 if every[d] else None)
            alone.append(bool(f is not None and draws_met(f[0])[d]))
        row["any_plan_per_draw"] = alone
        say(f"short list of {size_pool}: draws some {args.max_poses}-pose plan meets on its own: "
            f"{sum(alone)} of {args.draws} (not: {[d for d in range(args.draws) if not alone[d]]})")
        out["bound"][str(size_pool)] = row
    for p, idx in plans.items():
        ok = draws_met(idx)
        out["plans"][p] = {"pool": idx, "met": ok.tolist(), "draws_met": int(ok.sum())}
        say(f"{p}: meets {ok.sum()} of {args.draws} draws on these scans (not: {np.flatnonzero(~ok).tolist()})")
    if args.plan_out:
        # the whole list's best plan of --max-poses views as a plan.json (every exposure of each
        # view), for benchmarks/first_time_right.py to execute; not a planner's plan
        at = {v: [i for i, c in enumerate(cands) if c.view == v] for v in views}
        poses = [PlannedPose(cands[i].T_part_scanner, cands[i].exposure_us,
                             np.degrees(joints[views[j]]).tolist() if views[j] in joints else None, i, cands[i].kind)
                 for j in best for i in sorted(at[views[j]], key=lambda i: cands[i].exposure_us)]
        Plan(poses, [], "learned", {"status": "hindsight", "note": f"the best {args.max_poses}-pose plan of the "
                                    f"{len(views)}-view short list over {args.draws} executions' setups "
                                    "(benchmarks/hindsight.py): not a planner's plan"}, {"seed": 0}).save(args.plan_out)
        say(f"wrote {args.plan_out}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    say(f"wrote {args.out}")


if __name__ == "__main__":
    main()
