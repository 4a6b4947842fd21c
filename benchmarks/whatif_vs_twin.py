"""The planner's what-if scans against the twin's executions, draw for draw.

    python benchmarks/whatif_vs_twin.py EXEC.json ... [--scale 0.2 0.25] [--workers 2] [--draws N]
                                        [--execution]

``vpp plan --robust K`` judges a plan by *what-if setups*: the reality twin's physics with the
planner's own seeds, scanned the planner's way (:mod:`vpp.planning.whatif`: scale 0.2, all a
view's exposures registered together on 4 000 points). An execution of the first-time-right
benchmark scans the same twin at scale 0.25 and registers each recording on its own. This script
scans each executed plan's robot poses the what-if way *under the executions' own setups and
pose-error draws* (setup seed 10000·draw, scan seed 10000·draw + the visit's first scan, as
``benchmarks/first_time_right.py`` draws them), so that the only differences left are the
planner's shortcuts, and sets the what-if verdict (every face at its requirement) beside the
execution's, draw by draw (read from the execution's ``.log`` beside its JSON). Per face: the
share of draws the what-if meets it against the twin's share.

An agreement near 1 means the what-if setups stand for the twin's executions, so the planner's
statement "every 3-pose plan meets at most m of K setups" is a statement about the twin; a what-if
that meets fewer draws than the twin is pessimistic by that much. ``--execution`` scans each draw
the execution's way instead (``first_time_right.execute``): at the execution's scale it must give
the log's verdict in every draw, the check that the draws, seeds and faces are matched. Writes
``benchmarks/results/whatif_vs_twin.json``.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from estimate_vs_twin import executions  # the executions of one plan pooled over files
from first_time_right import _draw, _draw_init  # an execution, as the benchmark makes it
from first_time_right import met as face_met  # its verdict per face

from vpp.coverage.visibility import visible
from vpp.parallel import pool_map
from vpp.planning.plan import face_requirements, robot_visits
from vpp.planning.roi import load_roi
from vpp.planning.whatif import _scan, _scan_init
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "vpp" / "data" / "examples"
LINE = re.compile(r"execution \d+/\d+ \(draw (\d+)\): (first time right|short)")


def twin_draws(exec_json: Path) -> dict[int, bool]:
    """Draw → first time right, from the execution's log (the JSON keeps only the rates)."""
    log = exec_json.with_suffix(".log")
    if not log.is_file():
        raise SystemExit(f"whatif_vs_twin.py: {log}: no log beside {exec_json.name} (its per-draw outcomes)")
    return {int(d): what == "first time right" for d, what in LINE.findall(log.read_text())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("executions", nargs="+", help="first_time_right JSONs (each with its .log beside it)")
    ap.add_argument("--scale", type=float, nargs="+", default=[0.2], help="what-if scales (the planner's: 0.2)")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--draws", type=int, default=None, help="only each plan's first N executed draws")
    ap.add_argument("--execution", action="store_true", help="scan the execution's way (the script's check)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/whatif_vs_twin.json"))
    args = ap.parse_args()
    scanner = Scanner.preset()
    runs = executions(args.executions)                # (part, plan path) → counts, per-face [met, n]
    for f in map(Path, args.executions):
        outcome = twin_draws(f)
        for key, r in json.loads(f.read_text())["results"].items():
            part, _, path = key.partition("/")
            if (part, path) not in runs:              # its plan file is not there: nothing to scan
                continue
            e = runs[(part, path)]
            first = int(r.get("first_draw", 0))
            for draw in range(first, first + int(r["draws"])):
                if draw not in outcome:
                    raise SystemExit(f"whatif_vs_twin.py: {f.with_suffix('.log')}: draw {draw} not in the log")
                e.setdefault("draws", {})[draw] = outcome[draw]
    rows = []
    for (part_name, path), e in sorted(runs.items()):
        part = load_part(EXAMPLES / part_name / "part.step", edge_length=1.0)
        roi = load_roi(EXAMPLES / part_name / "roi.json", part)
        mask = roi.mask(part)
        req = face_requirements(roi)
        poses = json.loads((ROOT / path).read_text())["poses"]
        Ts = [np.asarray(q["T_part_scanner"], float) for q in poses]
        visits = robot_visits(Ts)
        vis = {k: visible(part, scanner, ScanConfig(Ts[v[0]], float(poses[v[0]]["exposure_us"])), mask=mask)
               for k, v in enumerate(visits)}
        draws = sorted(e["draws"])[:args.draws]
        row = {"part": part_name, "plan": path, "robot_poses": len(visits), "scans": len(poses),
               "draws": draws, "twin": [e["draws"][d] for d in draws],
               "twin_faces": {f: m[0] / m[1] for f, m in e["faces"].items()}, "whatif": {}}
        for scale in args.scale:
            if args.execution:
                plan_poses = [(T, float(q["exposure_us"])) for T, q in zip(Ts, poses)]
                unions = iter(pool_map(_draw, [(plan_poses, d) for d in draws], args.workers, _draw_init,
                                       (part, scanner, scale)))
            else:
                tasks = [(10_000 * d, 10_000 * d + v[0], Ts[v[0]], [float(poses[i]["exposure_us"]) for i in v], k)
                         for d in draws for k, v in enumerate(visits)]
                got = iter(pool_map(_scan, tasks, args.workers, _scan_init,
                                    (part, scanner, scale, args.samples, vis)))
            ok, faces = [], {f: 0 for f in req}
            for d in draws:
                if args.execution:
                    covered = next(unions)
                else:
                    covered = np.zeros(part.n_triangles, bool)
                    for _ in visits:
                        for idx in next(got):
                            covered[idx] = True
                met = face_met(part, covered, req)
                ok.append(all(met.values()))
                for f, m in met.items():
                    faces[f] += int(m)
            twin = row["twin"]
            agree = float(np.mean([a == b for a, b in zip(ok, twin)]))
            row["whatif"][str(scale)] = {
                "ftr": ok, "rate": float(np.mean(ok)), "agreement": agree,
                "whatif_only": int(sum(a and not b for a, b in zip(ok, twin))),
                "twin_only": int(sum(b and not a for a, b in zip(ok, twin))),
                "faces": {str(f): faces[f] / len(draws) for f in req}}
            short = [f"{f} {faces[f] / len(draws):.2f}/{row['twin_faces'].get(str(f), float('nan')):.2f}"
                     for f in req if faces[f] < len(draws) or row["twin_faces"].get(str(f), 1) < 1]
            mode = "execution" if args.execution else "what-if"
            print(f"{part_name} {Path(path).name} {mode} scale {scale}: twin {sum(twin)}/{len(twin)}, what-if "
                  f"{sum(ok)}/{len(ok)}, same verdict in {agree:.0%} of draws (what-if only "
                  f"{row['whatif'][str(scale)]['whatif_only']}, twin only {row['whatif'][str(scale)]['twin_only']}); "
                  f"faces what-if/twin: {', '.join(short) or 'every face met in every draw'}", flush=True)
        rows.append(row)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"scales": args.scale, "samples": args.samples,
                                          "mode": "execution" if args.execution else "what-if", "plans": rows},
                                         indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
