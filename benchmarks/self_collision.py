"""How often the arm's joint solutions fold it into itself or swing the scanner into it, and what
the self-collision check costs.

    python benchmarks/self_collision.py [--parts stair cylinder pocket flange] [--mounts 80 140]

For each example part (placed as `vpp plan` places it by default, meshed at 1 mm) and each scanner
mount (the projector's centre Z mm out from the flange along its axis), the planner's candidate
poses are solved by IK twice in the same run: by a robot built without the self-collision check
(``self_clearance_mm=None``, the planner before session 30) and by the default robot. Printed: the
poses reachable, how many of the unchecked robot's answers collide with themselves
(:func:`vpp.planning.reach.self_collisions`) and by which pair, how many poses the checked robot
answers with another branch and how many it loses (``why == "self"``), and the IK time per pose of
each robot. Writes ``benchmarks/results/self_collision.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

from vpp.planning.plan import reachable_candidates
from vpp.planning.reach import Robot, _translation, default_placement, self_collisions
from vpp.planning.roi import load_roi
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]
PARTS = {"stair": ROOT / "vpp/data/examples/stair", "cylinder": ROOT / "vpp/data/examples/cylinder",
         "pocket": ROOT / "vpp/data/examples/pocket", "car": ROOT / "vpp/data/examples/car",
         "flange": ROOT / "benchmarks/parts/flange"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", nargs="+", default=["stair", "cylinder", "pocket", "flange"], choices=sorted(PARTS))
    ap.add_argument("--mounts", nargs="+", type=float, default=[80.0, 140.0],
                    help="projector centre's distance from the flange face, mm")
    ap.add_argument("--edge-length", type=float, default=1.0)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/self_collision.json"))
    args = ap.parse_args()
    scanner = Scanner.preset()
    rows = []
    for name in args.parts:
        part = load_part(PARTS[name] / "part.step", edge_length=args.edge_length)
        roi = load_roi(PARTS[name] / "roi.json", part)
        for z in args.mounts:
            row = {"part": name, "mount_mm": z}
            for label, clearance in (("unchecked", None), ("checked", "default")):
                kw = {} if clearance == "default" else {"self_clearance_mm": None}
                robot = Robot(default_placement(part.vertices), flange_to_scanner=_translation(0.0, 0.0, z), **kw)
                rejected: dict = {}
                t = time.perf_counter()
                _, joints, _ = reachable_candidates(part, scanner, roi.mask(part), robot, "simulated", 0, None,
                                                    lambda m: None, rejected)
                seconds = time.perf_counter() - t
                hits = [self_collisions(q, robot.T_flange_scanner) for q in joints.values()]
                row[label] = {"reachable_poses": len(joints), "colliding_answers": sum(1 for h in hits if h),
                              "pairs": dict(Counter(p for h in hits for p in h)),
                              "rejected": rejected, "ik_ms_per_pose": 1000 * seconds / max(1, len(joints) +
                                                                                            sum(rejected.values()))}
            u, c = row["unchecked"], row["checked"]
            row["lost_to_self"] = c["rejected"].get("self", 0)
            print(f"{name:9s} mount {z:5.0f} mm: unchecked {u['reachable_poses']} poses reachable, "
                  f"{u['colliding_answers']} of their answers self-colliding {u['pairs']}; checked "
                  f"{c['reachable_poses']} reachable ({row['lost_to_self']} lost: no branch clear of itself), "
                  f"{c['colliding_answers']} colliding; IK {u['ik_ms_per_pose']:.1f} → {c['ik_ms_per_pose']:.1f} "
                  "ms a pose", flush=True)
            rows.append(row)
    Path(args.out).write_text(json.dumps({"rows": rows}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
