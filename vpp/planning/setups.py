"""Plans over several setups: the part re-fixtured on another face for the specs one setup leaves.

A part rests on the table on one of its faces, and what lies on the table (or faces it, or faces
away from the robot) no pose of that setup sees. A machined part's specifications are often on
every side (NIST FTC 06: datum A on one side, 14 of its 27 specs on the others), so the plan a
metrologist needs is a few setups, each with its poses: :func:`plan_setups`.

1. Setup 1 is the placement given (``robot.T_base_part``), planned for every spec by
   :func:`vpp.planning.plan.plan` with the chosen coverage model (with ``choose_first``, the
   placement that the screening of step 2 finds best for every spec, the given one on a tie).
2. While specs are left unmet and fewer than ``max_setups`` setups are planned, each placement
   not yet used (the part with each of its axes up, :data:`vpp.planning.reach.AXES`, where it
   rests on the table by itself (:func:`tipping_angle` ≥ :data:`TIP_DEG`: not on a rim, an edge,
   or a face its centre of mass is not over; a fixture that holds it otherwise is not modelled), at the
   first setup's yaw and turned by quarter turns from it, resting on the same table: its lowest point at the
   first placement's lowest point, its footprint centred where the first one was) is screened
   by theoretical visibility: for
   each unmet spec, can the reachable candidates of that placement (those generated for the specs
   left) give every face of the spec its requirement (:func:`achievable`)? The placement that can
   meet the most unmet specs (then the most of their area) becomes the next setup, planned for
   those specs with the chosen model, from the same candidates.
   Screening by visibility is cheap (one Embree query per view) and an upper bound of what any
   model acquires, so a placement it rejects cannot meet the spec under the chosen model either;
   one it accepts is then planned, and checked, under that model. With ``workers`` the
   placements are screened in that many processes.
3. A spec is measured in one setup, datums included (re-fixturing between a feature and its
   datum would add the fixture's repeatability to the tolerance): its entry comes from the first
   setup that meets it, else from the last one that tried.

The result is one :class:`vpp.planning.plan.Plan` in DESIGN's plan.json format: the setups' poses
in scanning order, setup after setup, each ``T_part_scanner`` in the part's own frame and its
joints for its own setup; ``solver["setups"]`` says which poses and specs belong to which setup
(``specs``; ``planned_for``: every spec its plan tried, setup 1's all of them) and where the part
lies (``part_in_base``, ``part_up``, ``turn_deg`` about the vertical from setup 1's yaw); each
spec names its ``setup`` (1-based). ``setup_plans`` holds each setup's own plan (what the robot
cell runs between two re-fixturings). With ``max_setups`` = 1 the result is that one setup's plan
itself.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from vpp.planning.plan import Plan, face_requirements, placed, plan, reachable_candidates
from vpp.planning.reach import AXES, Robot, part_placement
from vpp.simulation.part import Part
from vpp.simulation.scanner import Scanner


#: a placement is kept when the part must be tipped by at least this much (degrees) before it
#: falls over: its centre of mass above its support polygon, this far inside it for its height
TIP_DEG = 5.0


def centre_of_mass(part: Part) -> np.ndarray:
    """(3,) the centre of mass of the solid the closed mesh bounds, of uniform density (trimesh's
    mass properties); the area-weighted centre of the surface where the mesh encloses no volume."""
    import trimesh

    mesh = trimesh.Trimesh(part.vertices, part.triangles, process=False)
    size = float(np.ptp(part.vertices, axis=0).max()) if len(part.vertices) else 0.0
    if abs(mesh.volume) <= 1e-9 * max(size, 1e-9) ** 3:
        return (part.areas @ part.barycentres) / max(part.areas.sum(), 1e-300)
    return np.asarray(mesh.center_mass, float)


def tipping_angle(part: Part, up: str, centre: np.ndarray | None = None) -> float:
    """How far (degrees) the part, resting on the table with axis ``up`` up, must be tipped
    before it falls: atan(the distance from its centre of mass, seen from above, to the edge of
    its support polygon (the convex hull of the points it touches the table with) / the centre's
    height). Negative where the centre is outside the polygon (it falls); 0 where it touches the
    table along a line or at a point only (a cylinder on its side, a part on an edge)."""
    from scipy.spatial import ConvexHull, QhullError

    R = part_placement((0.0, 0.0, 0.0), up)[:3, :3]
    v = part.vertices @ R.T
    com = R @ (centre_of_mass(part) if centre is None else centre)
    size = float(np.ptp(v, axis=0).max())
    low = v[:, 2].min()
    touch = v[v[:, 2] <= low + 1e-6 * size + 1e-4][:, :2]
    try:
        hull = ConvexHull(touch)
    except (QhullError, ValueError):          # fewer than 3 points, or all on one line
        return 0.0
    if hull.volume <= 1e-9 * size * size:     # (the area, in 2-D)
        return 0.0
    inside = -float(np.max(hull.equations[:, :2] @ com[:2] + hull.equations[:, 2]))   # to the nearest edge
    return float(np.degrees(np.arctan2(inside, max(com[2] - low, 1e-9))))


def resting_placement(part: Part, like: np.ndarray, up: str, yaw_deg: float = 0.0) -> np.ndarray:
    """``T_base_part`` of ``part`` with axis ``up`` pointing up (then turned ``yaw_deg``), lying
    on the table where the placement ``like`` has it: the lowest point at ``like``'s lowest
    point, the centre of the footprint (the bounding box in x, y) where ``like`` puts it."""
    T = part_placement((0.0, 0.0, 0.0), up, yaw_deg)

    def box(M):
        v = part.vertices @ M[:3, :3].T + M[:3, 3]
        return v.min(axis=0), v.max(axis=0)

    lo0, hi0 = box(np.asarray(like, float))
    lo, hi = box(T)
    T[:3, 3] = [(lo0[0] + hi0[0] - lo[0] - hi[0]) / 2, (lo0[1] + hi0[1] - lo[1] - hi[1]) / 2, lo0[2] - lo[2]]
    return T


def achievable(part: Part, roi, scanner: Scanner, robot: Robot, seed: int = 0,
               candidate_options: dict | None = None) -> dict[int, float]:
    """Face → the share of its area that the reachable candidates of this placement together
    see (theoretical visibility): the most any plan of that setup can acquire of it."""
    from vpp.planning.matrix import coverage_matrix, face_coverage

    part, robot, _, _ = placed(part, robot)
    mask = roi.mask(part)
    cands, _, _ = reachable_candidates(part, scanner, mask, robot, "fov", seed, candidate_options, lambda m: None)
    faces = sorted(face_requirements(roi))
    if not cands:
        return {f: 0.0 for f in faces}
    A = coverage_matrix(part, scanner, cands, mask, "fov", seed=seed)
    seen = np.zeros(part.n_triangles, bool)
    seen[np.flatnonzero(mask)[np.unique(A.indices)]] = True
    return face_coverage(part, seen, faces)


def _meets(spec, share: dict[int, float]) -> bool:
    return all(share.get(int(f), 0.0) + 1e-9 >= spec.required_coverage for f in spec.faces + spec.datums)


def plan_setups(part: Part, roi, scanner: Scanner | None = None, robot: Robot | None = None, max_setups: int = 2,
                progress: Callable[[str], None] | None = None, choose_first: bool = False, **options) -> Plan:
    """Plan ``roi`` over at most ``max_setups`` setups of the part (see the module docstring).
    ``robot``: the first setup's cell (default :class:`vpp.planning.reach.Robot`); ``options``
    go to :func:`vpp.planning.plan.plan` for every setup (``coverage``, ``seed``, ...;
    ``max_poses`` then bounds each setup's poses). ``choose_first``: setup 1 too is chosen by
    the screening, among the placement given and the others (``vpp plan --part-up auto``): the
    one that can meet the most specs, the given one on a tie."""
    from dataclasses import replace

    if max_setups < 1:
        raise ValueError(f"max_setups must be ≥ 1, got {max_setups}")
    scanner = scanner or Scanner.preset()
    robot = robot or Robot()
    say = progress or (lambda m: None)
    seed = int(options.get("seed", 0))
    t0 = time.perf_counter()
    first = np.array(robot.T_base_part, float)
    up_of = {0: (_up_axis(first), 0.0)}
    turned = first[:3, :3] @ part_placement((0.0, 0.0, 0.0), up_of[0][0])[:3, :3].T   # the yaw about the vertical
    yaw = float(np.degrees(np.arctan2(turned[1, 0], turned[0, 0])))
    # each axis up, at the first setup's yaw and a quarter, half and three quarters of a turn
    # from it (a side that faced away from the robot, or stood side-on to it, then faces it)
    # only placements the part rests in by itself (a part on its rim or on an edge needs a fixture,
    # which the cell does not model)
    centre = centre_of_mass(part)
    tips = {up: tipping_angle(part, up, centre) for up in AXES}
    falls = [up for up in AXES if tips[up] < TIP_DEG]
    if falls:
        why = {up: ("its centre of mass is outside its support" if tips[up] < 0 else
                    "on a line or a point" if tips[up] == 0 else f"tips over at {tips[up]:.1f}°") for up in falls}
        say("placements left out: the part does not rest by itself with "
            + ", ".join(f"{up} up ({why[up]})" for up in falls))
    free = {(up, turn): resting_placement(part, first, up, yaw + turn) for up in AXES for turn in TURNS_DEG
            if up not in falls}
    if choose_first:
        given = {(up_of[0][0], 0.0): first}
        others = {k: T for k, T in free.items() if not np.allclose(T[:3, :3], first[:3, :3], atol=1e-9)}
        key, _ = _best_placement(part, roi, list(roi.specs), scanner, robot, seed, options, given | others,
                                 say, 1)
        first = (given | others)[key]
        up_of[0] = key
        say(f"setup 1: the part {_label(key)} (of {len(given | others)} placements, the one that can meet the most specs)")
    else:
        say(f"setup 1: the part as placed ({up_of[0][0]} up)")
    tried = [first]
    plans = [plan(part, roi, scanner, robot=robot.placed_at(first) if choose_first else robot,
                  progress=_prefixed(say, 1), **options)]
    where = [first]
    spec_setup = {s["name"]: 0 for s in plans[0].specs}
    met = {s["name"] for s in plans[0].specs if s["status"] == "ok"}
    free = {k: T for k, T in free.items() if not any(np.allclose(T[:3, :3], t[:3, :3], atol=1e-9) for t in tried)}
    screened_out: list[str] = []             # the placements screened that could meet none of the specs left
    while len(plans) < max_setups and len(met) < len(roi.specs) and free:
        unmet = [s for s in roi.specs if s.name not in met]
        left = replace(roi, specs=tuple(unmet))
        key, can = _best_placement(part, left, unmet, scanner, robot, seed, options, free, say, len(plans) + 1)
        if not can:
            say(f"no other placement can meet the {len(unmet)} specs left")
            screened_out = sorted({up for up, _ in free})
            break
        T = free.pop(key)
        k = len(plans) + 1
        sub = replace(roi, specs=tuple(can))
        say(f"setup {k}: the part {_label(key)}, for {', '.join(s.name for s in sub.specs)}")
        # from the candidates screened (those of every spec left), so that what the screening
        # found visible is what this setup's plan can choose from
        p = plan(part, sub, scanner, robot=robot.placed_at(T), progress=_prefixed(say, k), candidate_roi=left,
                 **options)
        plans.append(p)
        where.append(T)
        up_of[k - 1] = key
        for s in p.specs:
            spec_setup[s["name"]] = k - 1
            if s["status"] == "ok":
                met.add(s["name"])
    if max_setups == 1:          # one setup: its own plan (placed where the screening chose, if asked)
        return plans[0]
    out = _combine(roi, plans, where, up_of, spec_setup, time.perf_counter() - t0)
    for s in out.specs:
        if s["status"] != "ok" and screened_out:
            s["reason"] = (s.get("reason", "") + f"; nor can any other setup of the part (with "
                           f"{', '.join(screened_out)} up) meet it, by theoretical visibility").lstrip("; ")
    return out


def _best_placement(part, roi, specs, scanner, robot, seed, options, placements: dict, say, k):
    """The placement of ``placements`` whose reachable candidates can meet the most of
    ``specs`` (then the most of their area) by theoretical visibility, the first on a tie:
    ``(key, the specs it can meet)``."""
    from vpp.parallel import pool_map

    screened = {}
    shares = pool_map(_screen, list(placements.values()), int(options.get("workers", 1)), _screen_init,
                      (part, roi, scanner, (robot.T_flange_scanner, robot.limits, robot.q_reference), seed,
                       options.get("candidate_options")))
    for key, share in zip(placements, shares):
        ok = [s for s in specs if _meets(s, share)]
        area = sum(share.get(int(f), 0.0) for s in specs for f in s.faces + s.datums)
        screened[key] = (len(ok), area, ok)
        say(f"setup {k}?: {_label(key)} could meet {len(ok)} of the {len(specs)} specs left (visibility)")
    key = max(screened, key=lambda u: screened[u][:2])
    return key, screened[key][2]


def _screen_init(part, roi, scanner, robot_args, seed, candidate_options) -> dict:
    """What the screening of placements shares in a process (the robot's IK solver is built there)."""
    return {"part": part, "roi": roi, "scanner": scanner, "robot": Robot(None, *robot_args), "seed": seed,
            "options": candidate_options}


def _screen(shared: dict, T_base_part: np.ndarray) -> dict[int, float]:
    """:func:`achievable` of one placement."""
    return achievable(shared["part"], shared["roi"], shared["scanner"], shared["robot"].placed_at(T_base_part),
                      shared["seed"], shared["options"])


#: turns about the vertical tried for each axis up, from the first setup's yaw
TURNS_DEG = (0.0, 90.0, 180.0, 270.0)


def _label(key) -> str:
    up, turn = key
    return f"{up} up" + (f", turned {turn:g}°" if turn else "")


def _up_axis(T: np.ndarray) -> str:
    """The part axis that points up under placement ``T``."""
    col = np.asarray(T, float)[2, :3]          # base z expressed in the part frame
    i = int(np.argmax(np.abs(col)))
    return ("+" if col[i] > 0 else "-") + "xyz"[i]


def _prefixed(say, k):
    return lambda m: say(f"setup {k}: {m}")


def _combine(roi, plans: list[Plan], where, up_of, spec_setup, seconds: float) -> Plan:
    """One plan of the setups' plans (the module docstring's format)."""
    poses, setups, start = [], [], 0
    for k, (p, T) in enumerate(zip(plans, where)):
        poses += p.poses
        setups.append({"setup": k + 1, "part_in_base": np.asarray(T).tolist(), "part_up": up_of[k][0],
                       "turn_deg": up_of[k][1],
                       "poses": list(range(start, start + len(p.poses))), "robot_poses": p.robot_poses,
                       # the specs that belong to this setup (judged by its poses), and all it was planned for
                       "specs": [s.name for s in roi.specs if spec_setup[s.name] == k],
                       "planned_for": [s["name"] for s in p.specs], "solver": p.solver})
        start += len(p.poses)
    by_name = {}
    for k, p in enumerate(plans):
        for s in p.specs:
            by_name.setdefault(s["name"], {})[k] = s
    specs = []
    for s in roi.specs:
        entries = by_name[s.name]
        k = next((k for k in sorted(entries) if entries[k]["status"] == "ok"), spec_setup[s.name])
        specs.append(dict(entries[k], setup=k + 1))
    statuses = [p.solver.get("status") for p in plans]
    solver = {"status": next((st for st in statuses if st != "optimal"), "optimal"),
              "objective": sum(float(p.solver["objective"] or 0) for p in plans),
              "bound": (sum(float(p.solver["bound"]) for p in plans)
                        if all(p.solver.get("bound") is not None for p in plans) else None),
              "gap": max((float(p.solver["gap"]) for p in plans if p.solver.get("gap") is not None), default=None),
              "seconds": sum(float(p.solver.get("seconds") or 0) for p in plans),
              "robot_poses": sum(p.robot_poses for p in plans), "setups": setups, "seconds_total": seconds}
    warnings = [f"setup {k + 1}: {w}" for k, p in enumerate(plans) for w in p.solver.get("warnings", [])]
    if warnings:
        solver["warnings"] = warnings
    covered = {}
    for p in plans:
        for m, c in p.covered.items():
            covered[m] = np.maximum(covered.get(m, np.zeros(len(c), c.dtype)), c)   # bool, or expected shares
    return Plan(poses, specs, plans[0].coverage_model, solver, dict(plans[0].inputs, setups=len(plans)), covered,
                sum(p.candidates for p in plans), setup_plans=plans)
