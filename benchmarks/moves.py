"""The robot's moves between a plan's poses, checked (vpp.planning.moves), for plans already made.

    python benchmarks/moves.py PLAN.json PART [--edge-length 1] [PLAN.json PART ...]

For each plan.json and its part (STEP or mesh): the robot of the plan (``solver.part_in_base``,
``solver.flange_to_scanner``) with the part attached, the plan's joints chained as the planner
chains them, and :func:`vpp.planning.moves.plan_moves`: how many moves are clear as joint moves,
cleared with the next pose's other joints or via postures, or blocked, the samples checked and the
seconds it took. Plans written since session 30 carry ``solver.moves`` already; this gives it for
older ones, and times it.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from vpp.planning.moves import moves_summary, plan_moves
from vpp.planning.reach import Robot
from vpp.simulation.part import load_part


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pairs", nargs="+", help="PLAN.json PART, repeated")
    ap.add_argument("--edge-length", type=float, default=1.0)
    args = ap.parse_args()
    if len(args.pairs) % 2:
        raise SystemExit("moves.py: give PLAN.json PART pairs")
    for plan_path, part_path in zip(args.pairs[::2], args.pairs[1::2]):
        plan = json.load(open(plan_path))
        part = load_part(part_path, edge_length=args.edge_length)
        solver = plan["solver"]
        robot = Robot(np.array(solver["part_in_base"]), np.array(solver["flange_to_scanner"])).avoiding(part)
        joints = robot.chain([np.radians(p["joints_deg"]) for p in plan["poses"]])
        t = time.perf_counter()
        _, moves = plan_moves(robot, part, joints)
        seconds = time.perf_counter() - t
        print(f"{plan_path}: {moves_summary(moves)}; {sum(m['samples'] for m in moves)} samples, {seconds:.1f} s")


if __name__ == "__main__":
    main()
