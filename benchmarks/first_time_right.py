"""First-time-right rates of plans made with each coverage model, executed on the reality twin.

    python benchmarks/first_time_right.py [--parts pocket stair cylinder car] [--draws 20]
                                          [--models fov simulated learned] [--scale 0.25] [--quick]

For each example part and its roi.json: a plan per coverage model (FOV-only, nominal simulation,
learned when a model is available; ``MODEL:K`` plans with redundancy K, every counted triangle
covered by K poses; ``MODEL~R`` plans robust to R what-if setups (:mod:`vpp.planning.robust`, on
``--shortlist`` views); ``MODELxN`` lets a robot pose take up to N exposures (the count of
poses is then of robot poses; each exposure is a scan, registered and labelled on its own);
a ``plan.json`` made before for the part (``vpp plan``) is executed as it stands;
``MODEL@terms.json`` switches those physics terms on in the simulated model),
then each plan executed under ``--draws`` seeded nuisance draws
of the reality twin (every physics term on, :mod:`vpp.simulation.twin`; one setup per execution:
the part's materials, tool marks, fixtures, the room and the optics are drawn once for all the
scans of an execution, the robot's pose error and the LED's drift per scan): every pose is scanned by
the twin, the recordings are registered and labelled (ICP, ε_d = 0.3 mm), the coverage of each
face is the union over the poses. First time right = every spec's faces reach their required
coverage on that first execution. When an execution falls short, the robot poses of a finishing
plan are tried in its order, each scanned by the same twin at all its exposures, until the
requirements are met or 5 extra robot poses (or all of that plan's poses) were spent: "extra
poses" is that count, "finished" the share of executions met in the end. The finishing plan is
a simulated plan of seed 1: for a plan of several exposures a robot pose, a plan of the faces the
execution missed, from candidates around them, offered the plan's exposures, as many a pose, each
face covered twice, and when its poses are spent, a plan of what is still missing (seed 2, …) (since
session 26: one scan a pose at the default exposures left the short executions of seven-exposure
plans unfinished); else, as before, a plan of the whole ROI, one scan a pose at the default
exposures. The finishing plans' model is the nominal simulation, or with ``--finish-terms
terms.json`` the simulation with those terms (for a part where inter-reflection takes a face away,
finishing plans that do not foresee it finish nothing). Writes
benchmarks/results/first_time_right.json.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path

import numpy as np

from vpp.coverage.label import label_recording
from vpp.coverage.register import MeshDistance
from vpp.parallel import pool_map
from vpp.planning.plan import Plan, face_requirements, plan, robot_visits
from vpp.planning.reach import Robot
from vpp.planning.roi import load_roi, parse_roi
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner
from vpp.simulation.terms import load_terms
from vpp.simulation.twin import RealityTwin

ROOT = Path(__file__).resolve().parents[1]
#: a benchmark model: MODEL[:redundancy][~what-if setups[+margin]][x exposures per pose][@terms.json]
VARIANT = re.compile(r"(?P<model>fov|simulated|learned)(?::(?P<k>\d+))?(?:~(?P<r>\d+)(?:\+(?P<m>[0-9.]+))?)?"
                     r"(?:x(?P<e>\d+))?(?:@(?P<terms>.+))?")
MAX_EXTRA = 5


def execute(part, scanner, poses, draw: int, scale: float, first: int = 0, distance=None, make_scanner=None):
    """Union of the twin-acquired triangles over ``poses`` for one execution (nuisance draw): one
    setup (materials, tool marks, fixtures, room, optics) for all its scans, the robot's pose error
    and the LED's drift per robot pose (``RealityTwin(setup_seed=...)``; the exposures of one
    robot pose, consecutive scans with the same ``T``, share its visit); ``first`` numbers the
    scans. Each recording is registered and labelled on its own, as a real one would be.
    ``make_scanner(k)``: another scanner for the visit whose first scan is ``k`` (default that twin)."""
    covered = np.zeros(part.n_triangles, bool)
    for visit in robot_visits([T for T, _ in poses]):
        k = visit[0]
        T = np.asarray(poses[k][0])
        if make_scanner is None:
            twin = RealityTwin(scanner, seed=10_000 * draw + first + k, scale=scale, setup_seed=10_000 * draw)
        else:
            twin = make_scanner(k)
        cfg = ScanConfig(T, float(poses[k][1]))
        for scan in twin.scan_exposures(part, cfg, [float(poses[i][1]) for i in visit]):
            _, cov, _ = label_recording(part, scanner, scan.recording(), strict=False, distance=distance)
            covered |= cov
    return covered


def _draw_init(part, scanner, scale: float) -> dict:
    return {"part": part, "scanner": scanner, "scale": scale, "distance": MeshDistance(part.vertices, part.triangles)}


def _draw(shared: dict, task) -> np.ndarray:
    """One execution (a worker's job under ``--workers``)."""
    poses, draw = task
    return execute(shared["part"], shared["scanner"], poses, draw, shared["scale"], distance=shared["distance"])


def finishing_key(poses, missing) -> tuple:
    """What the finishing plan of a short execution depends on: the executed plan's exposures, the
    most of them one robot pose takes, and (where that is several) the faces the execution missed."""
    visits = robot_visits([T for T, _ in poses])
    per_pose = max(len(v) for v in visits)
    return (tuple(sorted({float(e) for _, e in poses})), per_pose,
            tuple(sorted(missing)) if per_pose > 1 else ())


def finishing_visits(part, roi, req, scanner, robot, exposures, per_pose: int, missing, seed: int = 1,
                     workers: int = 1, candidate_options: dict | None = None, terms=()) -> list[list]:
    """The robot poses that finish a short execution, in order, each a list of (T_part_scanner,
    exposure_us): a simulated plan of another ``seed``; with ``per_pose`` > 1 of the ``missing`` faces
    alone (each at its requirement ``req``, twice), from candidates around them, offered
    ``exposures``, ``per_pose`` of them a pose; else of ``roi``, one scan a pose at the default
    exposures. ``candidate_options``: the candidates' other options (the planner's defaults)."""
    if per_pose > 1:
        roi = parse_roi({"specs": [{"name": f"face {f}", "type": "surface", "faces": [int(f)],
                                    "required_coverage": float(req[f])} for f in missing]}, part)
        kw = dict(redundancy=2, exposures_per_pose=per_pose,
                  candidate_options=dict(candidate_options or {}, exposures_us=exposures))
    else:
        kw = dict(candidate_options=candidate_options)
    fix = plan(part, roi, scanner, coverage="simulated", robot=robot, seed=seed, workers=workers, terms=terms, **kw)
    scans = [(q.T_part_scanner, q.exposure_us) for q in fix.poses]
    return [[scans[i] for i in v] for v in robot_visits([T for T, _ in scans])]


def part_folder(arg: str) -> tuple[Path, str]:
    """An example's name (``stair``) or a folder of one's own holding part.step (or part.ply/.obj/.stl)
    and roi.json: the folder and the name the results go under."""
    folder = Path(arg) if ("/" in arg or Path(arg).is_dir()) else ROOT / "vpp" / "data" / "examples" / arg
    return folder, folder.name


def part_file(folder: Path) -> Path:
    """The part file of a folder: part.step first, then a mesh."""
    for suffix in (".step", ".stp", ".ply", ".obj", ".stl"):
        if (folder / f"part{suffix}").is_file():
            return folder / f"part{suffix}"
    raise SystemExit(f"first_time_right.py: {folder}: no part.step (or part.ply/.obj/.stl) in it")


def met(part, covered, req) -> dict[int, bool]:
    out = {}
    for f, r in req.items():
        m = part.face_ids == f
        out[f] = part.areas[m & covered].sum() >= r * part.areas[m].sum() - 1e-9
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", nargs="+", default=["pocket", "stair", "cylinder", "car"],
                    help="example names, or folders of your own with part.step (or a mesh) and roi.json")
    ap.add_argument("--models", nargs="+", default=["fov", "simulated", "learned", "simulated:2", "learned:2"],
                    help="coverage models, MODEL:K for redundancy K")
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--first-draw", type=int, default=0, help="the first execution's draw (executions are draws "
                                                             "FIRST … FIRST+DRAWS-1: a run stopped part-way "
                                                             "is finished from its plan.json)")
    ap.add_argument("--max-poses", type=int, default=None, help="the planner's pose budget (default none)")
    ap.add_argument("--shortlist", type=int, default=24, help="views short-listed for MODEL~K (default 24)")
    ap.add_argument("-v", "--verbose", action="store_true", help="the planner's progress")
    ap.add_argument("--scale", type=float, default=0.25, help="twin camera resolution")
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--quick", action="store_true", help="pocket only, 4 draws")
    ap.add_argument("--model", default=None, help="coverage model checkpoint (default: the shipped one)")
    ap.add_argument("--learned-objective", choices=("threshold", "expected", "setups"), default="threshold",
                    help="what learned plans count (vpp plan --learned-objective; default threshold)")
    ap.add_argument("--learned-setups", type=int, default=None,
                    help="the setups objective's sampled setups (vpp plan --learned-setups; default 10)")
    ap.add_argument("--learned-union", choices=("independent", "comonotone"), default="independent",
                    help="expected coverage's union (vpp plan --learned-union; default independent)")
    ap.add_argument("--holdout", type=int, default=0, help="MODEL~K plans: M hold-out what-if setups (the "
                                                               "plan's estimate from setups it has not seen)")
    ap.add_argument("--no-loo", action="store_true", help="MODEL~K plans without their leave-one-out estimate "
                                                            "(K more set covers)")
    ap.add_argument("--cache", default=None, help="what-if scan cache of MODEL~K plans (default none: planning "
                                                  "seconds are then those of a first plan)")
    ap.add_argument("--workers", type=int, default=1, help="processes for the plans' matrices and what-if scans and "
                                                           "for the executions (the same results as one)")
    ap.add_argument("--finish-terms", default=None,
                    help="terms.json of the finishing plans' simulated model (default none: the nominal "
                         "simulation; a part whose faces inter-reflection takes away is finished only by "
                         "a model that foresees it)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "first_time_right.json"))
    args = ap.parse_args()
    finish_terms = load_terms(args.finish_terms)
    if args.quick:
        args.parts, args.draws = ["pocket"], 4
    scanner = Scanner.preset()
    predictor = None
    if any(m.startswith("learned") for m in args.models):
        try:
            from vpp.coverage.predict import load_predictor

            predictor = load_predictor(args.model)
        except Exception as exc:  # no shipped model yet
            print(f"learned: skipped ({exc})")
            args.models = [m for m in args.models if not m.startswith("learned")]
    results = {}
    say = (lambda m: print("  " + m, flush=True)) if args.verbose else None
    print(f"{'part':10}{'model':11}{'FTR':>8}{'poses':>7}{'extra':>7}{'plan s':>8}")
    for part_arg in args.parts:
        ex, name = part_folder(part_arg)
        part = load_part(part_file(ex), edge_length=args.edge_length)
        roi = load_roi(ex / "roi.json", part)
        req = face_requirements(roi)
        robot = Robot()
        distance = MeshDistance(part.vertices, part.triangles)  # shared by every labelling of the part
        fixes = {}  # the robot poses tried to finish a failed execution, by the plan's exposures
        for variant in args.models:
            if variant.endswith(".json"):  # a plan.json made before (by `vpp plan`) for this part
                p = Plan.load(variant)
                seconds = float(p.solver.get("seconds_total", float("nan")))
                robust = p.solver.get("robust", {}).get("setups", 0)
                k, per_pose = p.solver.get("redundancy", 1), p.solver.get("exposures_per_pose", 1)
            else:
                v = VARIANT.fullmatch(variant)
                if v is None:
                    raise SystemExit("first_time_right.py: a model is MODEL[:K][~R[+MARGIN]][xN][@terms.json] or a "
                                     f"plan.json, got {variant!r}")
                model, k, robust, margin, per_pose, terms_path = v.group("model", "k", "r", "m", "e", "terms")
                t0 = time.perf_counter()
                p = plan(part, roi, scanner, coverage=model, robot=robot, seed=0, redundancy=int(k or 1),
                         predictor=predictor if model == "learned" else None, terms=load_terms(terms_path or None),
                         robust=int(robust or 0), shortlist=args.shortlist, progress=say, max_poses=args.max_poses,
                         exposures_per_pose=int(per_pose or 1), cache_dir=args.cache,
                         robust_margin=float(margin or 0.0), holdout=args.holdout if robust else 0,
                         leave_one_out=not args.no_loo, workers=args.workers,
                         learned_objective=args.learned_objective, learned_union=args.learned_union,
                         learned_setups=args.learned_setups)
                seconds = time.perf_counter() - t0
                # the plan itself, beside the results (to execute again, or to look at)
                p.save(Path(args.out).with_name(f"{Path(args.out).stem}.{name}.{re.sub(r'[^A-Za-z0-9~:x.-]', '_', variant)}.plan.json"))
            poses = [(q.T_part_scanner, q.exposure_us) for q in p.poses]
            ftr, extras, finished, achieved = [], [], [], {f: [] for f in req}
            draws = range(args.first_draw, args.first_draw + args.draws)
            runs = pool_map(_draw, [(poses, d) for d in draws], args.workers, _draw_init, (part, scanner, args.scale))
            for n, (draw, covered) in enumerate(zip(draws, runs)):
                ok = met(part, covered, req)
                for f in req:
                    m = part.face_ids == f
                    achieved[f].append(float(part.areas[m & covered].sum() / part.areas[m].sum()))
                ftr.append(all(ok.values()))
                extra, done = 0, ftr[-1]
                attempt = 0
                while not done and extra < MAX_EXTRA:
                    # finish the job: the poses a simulated plan of what is missing predicts best;
                    # when one is spent (several exposures a pose), plan what is still missing again
                    missing = [f for f, v in met(part, covered, req).items() if not v]
                    key = finishing_key(poses, missing) + (1 + attempt,)
                    if key not in fixes:
                        fixes[key] = finishing_visits(part, roi, req, scanner, robot, *key, workers=args.workers,
                                                      terms=finish_terms)
                    for visit in fixes[key][:MAX_EXTRA - extra]:
                        extra += 1
                        covered |= execute(part, scanner, visit, draw, args.scale, first=100 + extra,
                                          distance=distance)
                        if all(met(part, covered, req).values()):
                            done = True
                            break
                    if not fixes[key] or key[1] == 1:   # one exposure a pose: the whole ROI's plan, tried once
                        break
                    attempt += 1
                extras.append(extra)
                finished.append(done)
                if say:
                    say(f"execution {n + 1}/{args.draws} (draw {draw}): {'first time right' if ftr[-1] else 'short'}"
                        + ("" if ftr[-1] else f", {extra} extra poses, {'finished' if done else 'unfinished'}")
                        + f" (so far {np.mean(ftr):.0%} first time right)")
            r = {"ftr_rate": float(np.mean(ftr)), "poses": p.robot_poses, "scans": len(poses), "extra_poses_mean": float(np.mean(extras)),
                 # executions met after the extra poses (the rest ran out of the second plan's poses)
                 "finished_rate": float(np.mean(finished)),
                 "planning_seconds": seconds, "draws": args.draws, "first_draw": args.first_draw, "plan_ok": p.ok,
                 "redundancy": int(k or 1),
                 "robust_setups": int(robust or 0), "max_poses": args.max_poses,
                 "exposures_per_pose": int(per_pose or 1),
                 "setups_met": p.solver.get("robust", {}).get("setups_met"),
                 # the plan's own estimate of its FTR (leave one what-if setup out)
                 "ftr_estimate": (p.solver.get("robust", {}).get("leave_one_out") or {}).get("share"),
                 "ftr_holdout": (p.solver.get("robust", {}).get("holdout") or {}).get("share"),
                 # the plan's own objective (a plan.json passed in keeps its own, whatever the flags say)
                 "learned_objective": p.solver.get("learned_objective"),
                 "learned_setups": (p.solver.get("learned_setups") or {}).get("setups"),
                 # its estimate under the model's setup spread (--learned-objective setups)
                 "ftr_setups_holdout": ((p.solver.get("learned_setups") or {}).get("holdout") or {}).get("met"),
                 "robust_margin": p.solver.get("robust", {}).get("margin"), "shortlist": args.shortlist if robust else None,
                 "solver": {key: p.solver.get(key) for key in ("status", "objective", "bound", "gap", "candidates")},
                 # per face: required, and the twin's achieved coverage over the draws (min, mean)
                 "faces": {str(f): {"required": req[f], "min": min(v), "mean": float(np.mean(v)),
                                    "met": float(np.mean([x >= req[f] - 1e-9 for x in v]))}
                           for f, v in achieved.items()}}
            results[f"{name}/{variant}"] = r
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            Path(args.out).with_suffix(".partial.json").write_text(json.dumps(results, indent=2) + "\n")
            short = sorted((v["met"], f) for f, v in r["faces"].items())[:2]
            print(f"{name:10}{variant[:24]:25}{r['ftr_rate']:>8.0%}{p.robot_poses:>7}{r['extra_poses_mean']:>7.2f}{seconds:>8.0f}"
                  f"   weakest faces (met rate): " + ", ".join(f"{f} {v:.0%}" for v, f in short), flush=True)
    Path(args.out).write_text(json.dumps({"settings": {"draws": args.draws, "first_draw": args.first_draw, "scale": args.scale,
                                                       "edge_length": args.edge_length, "cache": args.cache,
                                                       "learned_objective": args.learned_objective,
                                                       "learned_union": args.learned_union,
                                                       "learned_setups": args.learned_setups,
                                                       "finish_terms": args.finish_terms},
                                          "results": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
