"""The view planner: GPS specifications in, a first-time-right scan plan out.

:func:`plan` runs the chain of DESIGN.md:

1. the ROI (the union of the specs' faces and datums) as a triangle mask;
2. candidate poses (:mod:`vpp.planning.candidates`), dropped where the scanner's body collides or
   the robot cannot reach them (:mod:`vpp.planning.reach`, inverse kinematics with casadi/IPOPT,
   a solution accepted only clear of the table and with the arm's links clear of the part);
3. the coverage matrix under the chosen model (:mod:`vpp.planning.matrix`: ``fov``,
   ``simulated`` or ``learned``);
4. the fewest poses such that every (spec, face) reaches its required coverage: an exact ILP with
   HiGHS started from a greedy solution (:mod:`vpp.planning.setcover`), bound and gap reported;
   with ``robust=K`` (``--robust K``) under K what-if setups of the part, room and optics as well
   (:mod:`vpp.planning.robust`), the worst case per face in ``solver["robust"]``; with
   ``exposures_per_pose=N`` ≥ 2 (``--exposures-per-pose N``) a robot pose takes one set of up to N
   of its exposures (the scanner's multiple-exposure mode, :func:`vpp.planning.matrix.exposure_sets`;
   one set per pose, ``exclusive`` in the set cover), and what is minimised is the number of
   robot poses; with N = 1 it is the number of scans (a view may still be scanned at two of its
   exposures, two scans from one robot pose); the scans of one pose follow each other in
   ``poses``, same ``T_part_scanner``, ascending exposure; over several setups (what-if, or
   the learned model's sampled setups) a pose budget below the optimum (``max_poses``) keeps the
   plan of that size that meets every face in the most setups
   (:func:`vpp.planning.setcover.most_blocks`), and a sampled-setups plan reports that plan for
   every smaller size with its first-time-right estimate (``solver["learned_setups"]["tradeoff"]``);
   sizes up to three are searched exhaustively there, so that a smaller plan meeting every setup
   replaces the set cover's (status ``"exhaustive"``, proved the fewest poses; ``"beam"`` where
   the beam of a larger size found it, ``"beam, optimal by exhaustive search"`` where every smaller
   size was searched and failed) and, where none exists, the set cover's size is proved the
   optimum (status ``"… optimal by exhaustive search"``) or its bound raised to one pose more than
   the largest size searched (``"… bound raised by exhaustive search"``);
   under sampled setups every pose takes all its exposures, up to N (no tie-break trims it: each
   exposure is another chance in the setups the plan was not made with);
5. optional nlopt refinement of each chosen pose (position, orientation, exposure) on the coverage
   model with a robustness margin to ±1 mm pose error (:mod:`vpp.planning.refine`);
6. the predicted per-face coverage of the final poses under every available model, and a status
   per spec.

The FOV-only model knows nothing of exposure: its candidates are scanned at the scanner's default
exposure (``sensor.exposure_default_us``), as a visibility-only planner leaves the scanner set,
unless ``candidate_options`` names exposures (with every exposure offered, its cheapest-first
tie-break would always pick the shortest, which acquires least on metal).

Requirements per face: a face named by several specs must meet the highest of their required
coverages. A face that no reachable candidate can cover to its requirement makes its specs fail
with the reason; the plan still covers what can be covered (such a face is planned for
:data:`BEST_EFFORT` of what all the candidates together acquire of it), and the command exits
non-zero.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import sparse

from vpp.planning import SIMULATED_SCALE
from vpp.planning.candidates import generate_candidates
from vpp.planning.matrix import coverage_matrix, dominated_sets, exposure_sets, face_coverage
from vpp.simulation.part import Part
from vpp.simulation.scanner import Scanner


#: A face that cannot reach its requirement is planned for this share of what every reachable
#: candidate together covers of it (all of it would take every candidate that sees a sliver).
BEST_EFFORT = 0.9
#: What ``coverage="learned"`` counts (:func:`plan`'s ``learned_objective``).
LEARNED_OBJECTIVES = ("threshold", "expected", "setups")


@dataclass
class PlannedPose:
    """One pose of the plan, in scanning order."""

    T_part_scanner: np.ndarray
    exposure_us: float
    joints_deg: list[float] | None = None
    candidate: int = -1
    kind: str = ""

    def to_dict(self) -> dict:
        out = {"T_part_scanner": np.asarray(self.T_part_scanner).tolist(), "exposure_us": float(self.exposure_us)}
        if self.joints_deg is not None:
            out["joints_deg"] = [float(q) for q in self.joints_deg]
        return out


@dataclass
class Plan:
    """A scan plan (``plan.json``, DESIGN.md "Plan")."""

    poses: list[PlannedPose]
    specs: list[dict]
    coverage_model: str
    solver: dict
    inputs: dict
    covered: dict[str, np.ndarray] = field(default_factory=dict)  # model → (T,) bool union
    candidates: int = 0
    setup_plans: list["Plan"] = field(default_factory=list)  # a plan over setups: each setup's own
    #: what :meth:`write` needs beside the plan (``vpp.plan`` keeps it): the part, scanner, ROI mask
    context: dict = field(default_factory=dict, repr=False, compare=False)

    def __repr__(self) -> str:
        from collections import Counter

        counts = Counter(s["status"] for s in self.specs)
        setups = f" in {len(self.setup_plans)} setups" if self.setup_plans else ""
        return (f"Plan({self.robot_poses} robot poses{setups}, {len(self.poses)} scans, coverage "
                f"{self.coverage_model!r}; specs: " + ", ".join(f"{n} {k}" for k, n in sorted(counts.items())) + ")")

    @property
    def ok(self) -> bool:
        return all(s["status"] == "ok" for s in self.specs)

    @property
    def at_risk(self) -> list[str]:
        """The specs ok under the planning model that the simulation of the plan's own poses
        leaves short (FOV-only plans: ``specs[].at_risk`` says by how much)."""
        return [s["name"] for s in self.specs if s.get("at_risk")]

    @property
    def robot_poses(self) -> int:
        """Robot poses: consecutive scans from the same pose (several exposures) count once."""
        if self.setup_plans:
            return sum(p.robot_poses for p in self.setup_plans)
        return len(robot_visits([p.T_part_scanner for p in self.poses]))

    def to_dict(self) -> dict:
        return {"poses": [p.to_dict() for p in self.poses], "specs": self.specs,
                "coverage_model": self.coverage_model, "solver": self.solver, "inputs": self.inputs}

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    def write(self, out_dir: str | Path) -> None:
        """Write what ``vpp plan --out`` writes (plan.json, report.html, its pictures, each
        setup's in ``setup-K/``) into ``out_dir``, whole or not at all; for a plan made by
        ``vpp.plan``, which keeps the part, scanner and ROI it was made for."""
        from vpp.planning.report import write_plan

        if not {"part", "scanner", "roi_mask"} <= set(self.context):
            raise ValueError("Plan.write needs the part, scanner and ROI the plan was made for: plan with vpp.plan, "
                             "or call vpp.planning.report.write_plan(out_dir, part, scanner, plan, roi_mask)")
        write_plan(out_dir, self.context["part"], self.context["scanner"], self, self.context["roi_mask"])

    @classmethod
    def load(cls, path: str | Path) -> "Plan":
        """A plan.json (DESIGN's format) as written by :meth:`save` (no coverage arrays)."""
        d = json.loads(Path(path).read_text())
        poses = [PlannedPose(np.asarray(q["T_part_scanner"], float), float(q["exposure_us"]), q.get("joints_deg"))
                 for q in d["poses"]]
        return cls(poses, d["specs"], d["coverage_model"], d.get("solver", {}), d.get("inputs", {}))


def robot_visits(transforms) -> list[list[int]]:
    """The scans of a plan grouped into robot poses: runs of consecutive scans whose
    ``T_part_scanner`` are equal (the exposures of one pose, see ``exposures_per_pose``)."""
    visits: list[list[int]] = []
    for k, T in enumerate(transforms):
        if visits and np.array_equal(np.asarray(transforms[visits[-1][0]]), np.asarray(T)):
            visits[-1].append(k)
        else:
            visits.append([k])
    return visits


def file_hash(path: str | Path | None) -> str | None:
    if path is None or not Path(path).is_file():
        return None
    return "sha256:" + hashlib.sha256(Path(path).read_bytes()).hexdigest()


def faces_text(faces, most: int | None = None) -> str:
    """"face 5" or "faces 3, 4": face ids for a sentence (the first ``most``, then "…")."""
    faces = [str(f) for f in faces]
    shown = faces if most is None else faces[:most]
    return (("face " if len(faces) == 1 else "faces ") + ", ".join(shown)
            + (" …" if len(shown) < len(faces) else ""))


def best_effort(best: float, requirements) -> float:
    """What a face that cannot reach the highest of its ``requirements`` (the specs naming it) is
    planned for, when every candidate together gives it ``best``: :data:`BEST_EFFORT` of that,
    or the highest of its other requirements that ``best`` reaches, if more (a face named by a
    50 % spec out of reach and by a 30 % one within it gets at least the 30 %)."""
    return max([BEST_EFFORT * float(best)] + [float(r) for r in requirements if r <= best + 1e-9])


def face_requirement_list(roi) -> dict[int, list[float]]:
    """Face id → the required coverages of every spec naming it (faces and datums)."""
    out: dict[int, list[float]] = {}
    for s in roi.specs:
        for f in tuple(s.faces) + tuple(s.datums):
            out.setdefault(int(f), []).append(float(s.required_coverage))
    return out


def face_requirements(roi) -> dict[int, float]:
    """Face id → the highest required coverage among the specs naming it (faces and datums)."""
    return {f: max(rs) for f, rs in face_requirement_list(roi).items()}


def plan(part: Part, roi, scanner: Scanner | None = None, coverage: str = "simulated",
         max_poses: int | None = None, seed: int = 0, robot=None, refine: bool = False,
         time_limit_s: float = 60.0, scale: float = SIMULATED_SCALE, predictor: Callable | None = None,
         candidate_options: dict | None = None, progress: Callable[[str], None] | None = None,
         inputs: dict | None = None, redundancy: int = 1, terms=(), robust: int = 0,
         shortlist: int = 24, exposures_per_pose: int = 1, cache_dir=None, robust_margin: float = 0.0,
         holdout: int = 0, leave_one_out: bool = True, workers: int = 1, candidate_roi=None,
         learned_objective: str = "threshold", learned_union: str = "independent",
         learned_setups: int | None = None, margin: bool = True, min_headroom: float = 0.0) -> Plan:
    """Plan the scans of ``roi`` on ``part`` (see the module docstring). ``cache_dir``: keep the
    what-if scans of ``robust`` there and reuse them (:class:`vpp.planning.whatif.WhatIfCache`).
    ``robust_margin``: under ``robust``, each what-if setup must give each face its requirement
    plus this much (capped at what the setup's short list can give it), a margin for the setups
    the plan was not made with; under ``learned_objective="setups"`` each sampled setup in the
    same way (capped at what every candidate gives the face in it; ``solver["learned_setups"]``
    counts the setups met at the requirement itself). ``holdout``: M more what-if setups, not planned for, on which the
    plan is checked (``solver["robust"]["holdout"]``: the share it meets in full, an estimate of
    its first-time-right rate from setups it has not seen). ``leave_one_out``: the leave-one-setup-out
    estimate under ``robust`` (K more set covers; ``solver["robust"]["leave_one_out"]``).
    ``workers``: the simulated or learned coverage matrix and the what-if scans in that many
    processes (:mod:`vpp.parallel`), the same plan as one. ``candidate_roi``: the ROI whose faces
    the candidate poses are generated around (default ``roi``; :mod:`vpp.planning.setups` plans a
    setup for some specs from the candidates it screened for more). ``learned_objective``: with
    ``coverage="learned"``, ``"threshold"`` (default) counts the union of the model's thresholded
    predictions, ``"expected"`` each face's expected coverage from the model's
    calibrated probabilities (:mod:`vpp.planning.expected`; ``learned_union``: how several scans'
    outcomes go together, ``"independent"`` or ``"comonotone"``; measured: closer to the twin on
    the faces of given plans, but the plans it chooses are further from it, benchmarks/RESULTS.md);
    ``"setups"`` each face's coverage in each of ``learned_setups`` (default
    :data:`vpp.planning.expected.SETUPS`) setups sampled from the model's calibrated probabilities
    and the setup spread its checkpoint carries (``meta["setup_spread"]``, fitted by
    ``vpp calibrate``; module :mod:`vpp.planning.expected`): the requirement must hold in every one.
    ``margin``: of the plans of the size the set cover finds, the one whose weakest face keeps the
    most headroom above its requirement (:func:`vpp.planning.setcover._margin_swaps`); False: the
    set cover's own plan, then the cheapest exposures. ``min_headroom`` H in [0, 1): each face
    must also be seen (by one pose or more) on its requirement plus H of its headroom, r + H ·
    (what every candidate sees − r), beside its requirement at ``redundancy``: the fewest poses
    that leave every face that much to spare (measured on the reality twin: the flange's short
    faces were its faces of least headroom, and 0.3 made its plan first time right in 10 of 10;
    the cylinder's faces are lost whole under some materials whatever their headroom, and 0.3
    took 7 poses for 6 of 10; benchmarks/RESULTS.md, session 29)."""
    from vpp.planning.expected import (PER_FACE, SETUP_PER_FACE, SETUPS, UNIONS, instance, pose_key, sampled_mask,
                                       setup_instance)
    from vpp.planning.setcover import _objective_weights, compress, group_coverage, most_blocks, scan_order, solve

    if learned_objective not in LEARNED_OBJECTIVES:
        raise ValueError(f"learned_objective must be one of {LEARNED_OBJECTIVES}, got {learned_objective!r}")
    if learned_union not in UNIONS:
        raise ValueError(f"learned_union must be one of {UNIONS}, got {learned_union!r}")
    # expected coverage's draws and each face's sample (module expected): the same for the set
    # cover and the report
    expected = ({"seed": seed, "union": learned_union}
                if coverage == "learned" and learned_objective == "expected" else None)
    # sampled setups (module expected): the model's setup spread, from its checkpoint
    setups = None
    if coverage == "learned" and learned_objective == "setups":
        spread = (getattr(getattr(predictor, "checkpoint", None), "meta", None) or {}).get("setup_spread") or {}
        if "rho" not in spread or "kappa" not in spread:
            raise ValueError(f"{getattr(predictor, 'path', 'the coverage model')}: the model carries no setup "
                             "spread (ρ and κ) for --learned-objective setups: fit one with `vpp calibrate "
                             "SCANS --one-setup SCANS_OF_ONE_SETUP`")
        n_setups = int(SETUPS if learned_setups is None else learned_setups)
        if n_setups < 1:
            raise ValueError(f"learned_setups must be at least 1, got {n_setups}")
        if robust:
            raise ValueError("--learned-objective setups samples its own setups: not with --robust")
        setups = {"seed": seed, "setups": n_setups, "rho": float(spread["rho"]), "kappa": float(spread["kappa"]),
                  # between exposures, measured (vpp calibrate); absent: independent
                  "exposure_correlation": spread.get("exposure_correlation")}
    graded = expected or setups        # the learned model's probabilities, not its decisions
    scanner = scanner or Scanner.preset()
    say = progress or (lambda m: None)
    t_start = time.perf_counter()
    part, robot, turn, placement = placed(part, robot)
    if robot is not None:       # its links kept clear of the part as planned (candidates and refinement)
        robot = robot.avoiding(part)
    roi_mask = roi.mask(part)
    roi_idx = np.flatnonzero(roi_mask)
    coarse = (coarse_note(part, roi_mask, LEARNED_COARSE_EDGE_MM if coverage == "learned" else COARSE_EDGE_MM)
              if coverage != "fov" else None)
    if coarse:
        say(f"warning: {coarse}")
    mount = mount_note(robot)
    if mount:
        say(f"warning: {mount}")
    sample = (sampled_mask(part.face_ids, roi_mask, seed, SETUP_PER_FACE if setups else PER_FACE) if graded
              else None)
    cand_mask = roi_mask if candidate_roi is None else candidate_roi.mask(part) | roi_mask
    unreachable_poses: dict[str, int] = {}
    cands, joints, out_of_reach = reachable_candidates(part, scanner, cand_mask, robot, coverage, seed,
                                                       candidate_options, say, rejected=unreachable_poses)
    A = coverage_matrix(part, scanner, cands, roi_mask, coverage, scale=scale, seed=seed,
                        predictor=predictor, progress=say, terms=terms, workers=workers,
                        probabilities=graded is not None) if cands else None
    req = face_requirements(roi)
    groups, group_faces = [], []
    for f, r in sorted(req.items()):
        cols = np.flatnonzero(part.face_ids[roi_idx] == f)
        groups.append((cols, r))
        group_faces.append(f)
    positions = np.array([c.T_part_scanner[:3, 3] for c in cands]) if cands else np.empty((0, 3))
    cost = np.array([1e-3 * np.log(c.exposure_us) for c in cands]) if cands else None
    robust_info = None
    tradeoff_scans: list = []        # fewer poses than the optimum: (scans, sampled setups met) per size
    if A is not None and A.shape[0]:
        areas = part.areas[roi_idx]
        rows = np.arange(A.shape[0])
        # expected coverage: sampled scenarios of every scan's outcome as blocks of boolean
        # columns, one group per face over all of them (module expected), the same requirements
        if expected:
            A, areas_A, groups_A = instance(A, areas, groups, triangles=roi_idx, **expected)
        elif setups:
            # one block per sampled setup, each face's requirement in each (module expected)
            P_learned = A
            A, areas_A, groups_A = setup_instance(A, areas, groups, [int(round(c.exposure_us)) for c in cands],
                                                  setups["rho"], setups["kappa"], seed, setups["setups"],
                                                  triangles=roi_idx, faces=group_faces, per_face=SETUP_PER_FACE,
                                                  views=[pose_key(c.T_part_scanner) for c in cands],
                                                  exposure_correlation=setups["exposure_correlation"])
        else:
            areas_A, groups_A = areas, groups
        # a face that no candidate set can give its requirement is planned for the most it can
        # get (BEST_EFFORT of what every candidate together covers), its specs then unreachable
        # (under sampled setups: in any one of them)
        best_A = group_coverage(A, areas_A, groups_A, range(A.shape[0]))
        short_A = [best_A[i] + 1e-9 < r for i, (_, r) in enumerate(groups_A)]
        unmet_groups = {i % len(groups) for i, s_ in enumerate(short_A) if s_}
        # (and for at least the highest requirement of its other specs that it can reach: a face
        # named by a 50 % spec out of reach and by a 30 % one within it gets the 30 %)
        req_list = face_requirement_list(roi)
        groups_plan = [(idx, best_effort(best_A[i], req_list[group_faces[i % len(groups)]]) if short_A[i] else r)
                       for i, (idx, r) in enumerate(groups_A)]
        best = best_A.reshape(-1, len(groups)).min(axis=0)
        A_opt, areas_opt, groups_opt = A, areas_A, groups_plan
        if setups and robust_margin > 0:
            # each sampled setup's requirement raised by the margin, no higher than what every
            # candidate together gives the face in that setup: slack for the setups the plan was
            # not made with (the plan is still judged by the requirement itself)
            groups_opt = [(idx, r if short_A[i] else max(r, min(r + robust_margin, float(best_A[i]))))
                          for i, (idx, r) in enumerate(groups_plan)]
        if robust:
            A_opt, areas_opt, groups_opt, rows, robust_info = _robust_instance(
                part, scanner, cands, roi_mask, A, areas_A, groups_plan, cost, robust, shortlist, seed, scale, say,
                cache_dir, robust_margin, workers,
                plain=(areas, [(idx, best_effort(best[g], req_list[group_faces[g]]) if g in unmet_groups else r)
                               for g, (idx, r) in enumerate(groups)]))
        if robust or setups or expected or (exposures_per_pose > 1 and coverage != "fov"):
            # the instance on its distinct columns (exact, setcover.compress): the blocks of the
            # setups repeat the ROI, and the exposure sets below are unions of up to N rows each
            n_columns = A_opt.shape[1]
            A_opt, areas_opt, (groups_opt, groups_plan) = compress(A_opt, areas_opt, [groups_opt, groups_plan])
            say(f"set cover: {n_columns} triangle columns, {A_opt.shape[1]} distinct")
        # one robot pose at several exposures (multiple-exposure mode): each set of a view's
        # exposures is one more element of the cover, whose size is then the robot poses
        members = [(int(i),) for i in rows]
        cost_opt = cost[rows]
        search = exclusive = None
        if exposures_per_pose > 1 and coverage != "fov":
            A_opt, sets, cost_opt = exposure_sets(A_opt, [cands[i] for i in rows], exposures_per_pose, cost_opt,
                                                  largest_only=bool(setups))
            members = [tuple(int(rows[m]) for m in mem) for mem in sets]
            # one set per robot pose (at most N exposures there), so a smaller set of a view is
            # dominated by any larger one containing it: not searched, only swapped to when cheaper
            exclusive = np.array([cands[m[0]].view for m in members], np.int64)
            search = ~dominated_sets(sets, [cands[i] for i in rows], exposures_per_pose, exclusive=True)
            if setups:
                # in sampled setups every exposure of a chosen pose is kept (no swap to a smaller
                # set): an exposure costs no robot motion, and the setups the plan was not made with
                # each get its chance (measured: two exposures three or more stops apart are anti-
                # correlated, the one saves the other; benchmarks/RESULTS.md, session 15)
                cost_opt = None
        # one CSC copy that every solver below reads as it is (setcover._check converts anything else)
        A_opt = sparse.csc_matrix(A_opt, dtype=bool) if sparse.issparse(A_opt) else A_opt
        A_solve, areas_solve, groups_solve, need = headroom_instance(A_opt, areas_opt, groups_opt, min_headroom,
                                                                     redundancy)
        if min_headroom > 0:
            say(f"set cover: every face also seen on its requirement plus {min_headroom:.0%} of its headroom")
        res = solve(A_solve, areas_solve, groups_solve, cost=cost_opt, positions=positions[[m[0] for m in members]],
                    time_limit=time_limit_s, redundancy=redundancy, search=search, exclusive=exclusive,
                    margin=margin, need=need)
        if len(groups_solve) > len(groups_opt):
            res = replace(res, unmet=[g for g in res.unmet if g < len(groups_opt)],
                          coverage=res.coverage[:len(groups_opt)])
        chosen = list(res.chosen)
        blocks = len(groups_opt) // max(1, len(groups))      # setups (sampled or what-if) in the cover
        tradeoff = None
        if blocks > 1 and len(chosen) > 1 and (setups or (max_poses is not None and len(chosen) > max_poses)):
            # fewer poses than the optimum: for each count, the plan that meets every face in the
            # most setups (a beam search), the price of a pose in first-time-right
            sizes = len(chosen) - 1 if max_poses is None else min(len(chosen) - 1, max_poses)
            t_search = time.perf_counter()
            tradeoff = most_blocks(A_opt, areas_opt, groups_opt, blocks, sizes, cost=cost_opt, search=search,
                                   exclusive=exclusive, redundancy=redundancy)
            t_search = time.perf_counter() - t_search
            # each as its scans (candidate indices) and the sampled setups it meets
            tradeoff_scans = [([i for j in sel for i in members[j]], met) for sel, met, _ in tradeoff]
            searched = [(len(t[0]), t[1]) for t in tradeoff if t[2]]
            if searched:
                say("exhaustive search: " + ", ".join(f"every {k}-pose plan meets at most {m}" for k, m in searched)
                    + f" of the {blocks} setups ({t_search:.0f} s, the trade-off's search in all)")
            sel, met, exact = tradeoff[-1]
            # no plan of k poses searched exhaustively meets every setup, nor, a fortiori, any
            # smaller one (a pose added never loses a setup): the optimum has at least k + 1 poses
            k = max((len(t[0]) for t in tradeoff if t[2] and t[1] < blocks), default=0)
            if met == blocks and len(sel) < len(chosen):
                # a plan with fewer poses than the set cover's incumbent (the ILP stopped at its
                # time limit or at greedy) meets every setup; the fewest when every smaller size
                # was searched exhaustively and met fewer setups
                proved = k + 1 >= len(sel)
                say(f"a {len(sel)}-pose plan meets every setup, where the set cover stopped at {len(chosen)}"
                    + (" (every smaller plan searched: the fewest poses)" if proved else ""))
                chosen = scan_order(sel, positions[[m[0] for m in members]])
                obj = float(_objective_weights(cost_opt, len(members))[chosen].sum())
                bound = obj if proved else min(max(float(res.bound), float(k + 1)), obj)
                status = "exhaustive" if proved and exact else "beam, optimal by exhaustive search" if proved else "beam"
                res = replace(res, chosen=chosen, status=status, objective=obj,
                              bound=bound, gap=max(0.0, (obj - bound) / obj),
                              coverage=group_coverage(A_opt, areas_opt, groups_opt, chosen, redundancy))
                tradeoff, tradeoff_scans = tradeoff[:-1], tradeoff_scans[:-1]
            elif res.gap > 0 and k + 1 > res.bound:
                # the bound raised to k + 1 poses; when that is the incumbent's size, the
                # incumbent is proved the optimum
                bound = min(float(k + 1), float(res.objective))
                optimal = k == len(chosen) - 1
                res = replace(res, status=f"{res.status}, " + ("optimal by exhaustive search" if optimal
                                                              else "bound raised by exhaustive search"),
                              bound=bound, gap=max(0.0, (res.objective - bound) / res.objective))
        optimum_poses = None
        if max_poses is not None and len(chosen) > max_poses:
            optimum_poses = len({cands[members[j][0]].view for j in chosen})
            # Keep the max_poses of the optimum that together meet the most requirements
            # (greedy on the optimum's own poses), in their scanning order; under --robust, first
            # the most what-if setups met in full (the blocks of groups_opt), then requirements.
            keep: list[int] = []
            need = np.array([r for _, r in groups_opt]) - 1e-9

            def score(sel):
                cov = group_coverage(A_opt, areas_opt, groups_opt, sel, redundancy)
                ok = cov >= need
                return int(ok.reshape(-1, len(groups)).all(axis=1).sum()), int(ok.sum()), float(cov.sum())

            for _ in range(max_poses):
                keep.append(max((j for j in chosen if j not in keep), key=lambda j: score(keep + [j])))
            say(f"the optimum needs {len(chosen)} poses; keeping {max_poses} (--max-poses)")
            if tradeoff and len(tradeoff[-1][0]) == max_poses and score(tradeoff[-1][0]) > score(keep):
                # the beam's plan of that size meets more setups than any of the optimum's poses
                say(f"keeping instead the {max_poses} poses that meet every face in the most setups")
                chosen = scan_order(tradeoff[-1][0], positions[[m[0] for m in members]])
            else:
                chosen = [j for j in chosen if j in keep]
        only_best_effort = 0
        if unmet_groups and len(chosen) > 1:
            # the poses that add only to faces that cannot be met: dropped one by one (the last
            # first) while every face that can be met still is
            met_need = np.array([r for _, r in groups_opt]) - 1e-9
            can = np.array([i % len(groups) not in unmet_groups for i in range(len(groups_opt))])
            keep = list(chosen)
            for j in reversed(chosen):
                trial = [k for k in keep if k != j]
                if trial and np.all(group_coverage(A_opt, areas_opt, groups_opt, trial, redundancy)[can]
                                    >= met_need[can]):
                    keep = trial
            only_best_effort = len({cands[members[j][0]].view for j in chosen}) - len(
                {cands[members[j][0]].view for j in keep})
        solver = {"status": res.status, "objective": res.objective, "bound": res.bound, "gap": res.gap,
                  "seconds": res.seconds, "greedy": res.greedy_size, "candidates": len(cands),
                  # with N = 1 a view scanned at two exposures is one robot pose (two scans)
                  "redundancy": int(redundancy), "robot_poses": len({cands[members[j][0]].view for j in chosen}),
                  "exposures_per_pose": int(exposures_per_pose)}
        if only_best_effort:
            solver["best_effort_poses"] = int(only_best_effort)
            say(f"{only_best_effort} of the {solver['robot_poses']} poses add only to faces that cannot be met; "
                f"the other {solver['robot_poses'] - only_best_effort} meet every spec that can be met")
        if optimum_poses is not None:
            # objective, bound and gap are the set cover's, of the plan before it was cut to max_poses
            solver["max_poses"] = {"max_poses": int(max_poses), "optimum_robot_poses": optimum_poses}
        if coverage == "learned":
            solver["learned_objective"] = learned_objective
            if expected:
                solver["learned_union"] = learned_union
            if setups:
                from vpp.planning.robust import setups_met as _met

                solver["learned_setups"] = {
                    "setups": setups["setups"], "rho": setups["rho"], "kappa": setups["kappa"],
                    "exposure_correlation": setups["exposure_correlation"],
                    # the plan's own estimate: the sampled setups in which it meets every face
                    "met": int(_met(A_opt, areas_opt, groups_plan, chosen, len(groups), redundancy)[1].sum()),
                    "margin": float(robust_margin)}
        if robust_info is not None:
            robust_info.update(_robust_report(A_opt, areas_opt, groups_opt, chosen, res.unmet, len(groups),
                                              group_faces, redundancy))
            if max_poses is None and robust > 1 and leave_one_out:
                # the plan's first-time-right estimate: a setup it was not made with (module robust)
                from vpp.planning.robust import leave_one_out as loo_estimate

                loo = loo_estimate(A_opt, areas_opt, groups_opt, len(groups), cost=cost_opt,
                                   time_limit=min(10.0, time_limit_s), redundancy=redundancy, progress=say,
                                   exclusive=exclusive, search=search)
                robust_info["leave_one_out"] = {"met": int(loo.sum()), "setups": int(len(loo)),
                                                "share": float(loo.mean())}
            if holdout:
                robust_info["holdout"] = _holdout(part, scanner, cands, roi_mask, rows, [i for j in chosen for i in members[j]],
                                                  groups, robust, int(holdout), seed, scale, cache_dir, redundancy, say,
                                                  workers)
            solver["robust"] = robust_info
        solver["headroom"] = plan_headroom(A_opt, areas_opt, groups_opt, chosen, [group_faces[i % len(groups)]
                                                                                 for i in range(len(groups_opt))])
        solver["headroom"]["tie_break"] = bool(margin)
        solver["headroom"]["min_headroom"] = float(min_headroom)
        chosen = [i for j in chosen for i in members[j]]
        achievable = {group_faces[g]: float(best[g]) for g in range(len(groups))}
    else:
        chosen, unmet_groups = [], set(range(len(groups)))
        achievable = {f: 0.0 for f in group_faces}
        solver = {"status": "no candidates", "objective": None, "bound": None, "gap": None,
                  "seconds": 0.0, "greedy": None, "candidates": 0}
    n_robot = solver.get("robot_poses", len(chosen))
    say(f"set cover: {n_robot} poses" + (f" ({len(chosen)} scans)" if n_robot != len(chosen) else "")
        + (f" ({solver['status']}, gap {solver['gap']:.2f})" if isinstance(solver.get("gap"), (int, float))
           else f" ({solver['status']})"))
    poses = [PlannedPose(cands[i].T_part_scanner, cands[i].exposure_us,
                         (np.degrees(joints[cands[i].view]).tolist() if cands[i].view in joints else None),
                         i, cands[i].kind) for i in chosen]
    if refine and poses and coverage != "fov":
        from vpp.planning.refine import refine_poses

        refined = refine_poses(part, scanner, poses, roi_mask, coverage, scale=scale, seed=seed,
                               predictor=predictor, robot=robot, progress=say, terms=terms,
                               expected=graded is not None)
        kw = dict(seed=seed, scale=scale, predictor=predictor, models=(coverage,), terms=terms, expected=expected,
                  setups=setups, within=sample)
        before = predicted_coverage(part, scanner, poses, **kw)[coverage]
        after = predicted_coverage(part, scanner, refined, **kw)[coverage]
        met = lambda cov: {f for f, r in req.items()  # noqa: E731
                           if face_coverage(part, cov, [f], within=sample)[f] + 1e-9 >= r}
        if met(before) <= met(after):
            poses = refined
        else:
            say("refinement lost a face requirement: kept the unrefined poses")
    moves, stuck = None, None
    if robot is not None and poses and all(q.joints_deg is not None for q in poses):
        # each pose's joints nearest the previous pose's (whole turns of the ±360° joints), then
        # the moves between them checked, a blocked one tried with the next pose's other joints
        from vpp.planning.moves import blocked_note, moves_summary, plan_moves

        chained = robot.chain([np.radians(q.joints_deg) for q in poses])
        chained, moves = plan_moves(robot, part, chained)
        poses = [replace(q, joints_deg=np.degrees(c).tolist()) for q, c in zip(poses, chained)]
        if moves:
            say(f"moves: {moves_summary(moves)}")
        stuck = blocked_note(moves)
    # the learned model's calibrated probabilities of the final poses: for the report and the
    # check on setups of other draws
    if poses:
        say(f"predicting the coverage of the plan's {len(poses)} scans (FOV-only, simulated"
            + (", learned)" if predictor else ")"))
    probs = (pose_probabilities(part, scanner, poses, predictor) if graded and predictor is not None else None)
    covered = predicted_coverage(part, scanner, poses, seed=seed, scale=scale, predictor=predictor,
                                 models=("fov", "simulated") + (("learned",) if predictor else ()), terms=terms,
                                 expected=expected, setups=setups, within=sample, probabilities=probs)
    if setups and poses and predictor is not None:
        # the plan checked on setups of other draws: its first-time-right estimate under the model
        from vpp.planning.expected import HOLDOUT_SETUPS, holdout_setups

        solver["learned_setups"]["holdout"] = holdout_setups(
            probs, [q.candidate for q in poses], [int(round(q.exposure_us)) for q in poses], part.face_ids, part.areas,
            req, sample, seed + 1_000_003, HOLDOUT_SETUPS, setups["rho"], setups["kappa"],
            [pose_key(q.T_part_scanner) for q in poses], setups["exposure_correlation"])
        say(f"sampled setups: the plan meets every face in {solver['learned_setups']['holdout']['met']:.0%} of "
            f"{HOLDOUT_SETUPS} setups it was not made with")
        if tradeoff_scans and max_poses is None:
            # the price of each pose: the best plans with fewer poses, checked on the same setups
            # (their probabilities from the coverage matrix, as the set cover counted them)
            solver["learned_setups"]["tradeoff"] = _setups_tradeoff(
                part, cands, P_learned, roi_idx, tradeoff_scans, req, sample, seed + 1_000_003, setups)
            say("fewer poses: " + ", ".join(
                f"{t['poses']} meet {t['holdout']:.0%}" for t in solver["learned_setups"]["tradeoff"]))
    unmet_faces = {group_faces[g] for g in unmet_groups}
    # what the reachable poses see of those faces: a face the coverage model does not acquire
    # though the poses see it is a limit of physics (or of the model), which no other placement lifts
    seen_best = (achievable if coverage == "fov" or not unmet_faces
                 else _visible_share(part, scanner, cands, unmet_faces))
    # and what the poses the robot cannot reach would see of them, where that is more than the
    # reachable ones see: then the placement is the likely cause
    beyond = _seen_out_of_reach(part, scanner, out_of_reach, unmet_faces, seen_best) if unmet_faces else {}
    specs = []
    for s in roi.specs:
        faces = tuple(s.faces) + tuple(s.datums)
        pred = {m: ({str(f): v for f, v in face_coverage(part, covered[m], faces,
                                                          within=sample if m == "learned" else None).items()}
                    if m in covered else None)
                for m in ("learned", "fov", "simulated")}
        have = pred[coverage] if pred.get(coverage) else pred["simulated"]
        short = [f for f in faces if have[str(f)] + 1e-9 < s.required_coverage]
        if not short:
            status, why = "ok", None
        elif any(f in unmet_faces for f in short):
            status = "unreachable"
            bad = sorted(f for f in short if f in unmet_faces)
            why = (f"{faces_text(bad)} cannot reach {s.required_coverage:.0%} coverage from any "
                   + ("reachable " if robot is not None else "")
                   + f"candidate pose under the {coverage} model (the most those poses give: "
                   + ", ".join(f"face {f} at {achievable[f]:.0%}" for f in bad) + ")")
            if coverage != "fov":
                why += ("; those poses see " + ", ".join(f"{seen_best[f]:.0%} of face {f}" for f in bad)
                        + " (theoretical visibility)")
                seen = [f for f in bad if seen_best[f] + 1e-9 >= s.required_coverage]
                if seen and not coarse:       # (on a coarse mesh, the mesh is the likelier cause: below)
                    why += (f"; they see enough of {faces_text(seen)}: what the {coverage} model predicts the scanner "
                            "acquires of them from those poses is short (how the surface reflects at those angles "
                            "and exposures), which another placement would not change")
                    sim = pred.get("simulated") or {}
                    kinder = [f for f in seen if coverage == "learned" and sim.get(str(f), 0.0) + 1e-9 >= s.required_coverage]
                    if kinder:
                        why += ("; yet the simulation of this plan's poses acquires "
                                + ", ".join(f"{sim[str(f)]:.0%} of face {f}" for f in kinder)
                                + ": the learned model, trained on the reality twin's spread of glossy finishes, is "
                                "the more pessimistic here (--coverage simulated plans on the simulation)")
                    if coverage == "learned" and learned_objective == "threshold":
                        why += ("; --learned-objective expected counts the model's probabilities, not only those "
                                "over its threshold, and meets some faces with more poses that this threshold calls short")
            far = [f for f in bad if f in beyond]
            if far:
                why += ("; poses out of the robot's reach"
                        + unreachable_text(unreachable_poses)
                        + " would see more of faces " + ", ".join(
                    f"{f} (up to {beyond[f]:.0%} visible)" for f in far) + ": place the part elsewhere in "
                    "the robot's base frame (--part-in-base X Y Z), or turn it (--part-yaw DEG, --part-up AXIS)")
            if coarse:
                why += f"; {coarse}"
        else:
            status = "unmet"
            why = f"{faces_text(short)} below {s.required_coverage:.0%} with at most {max_poses} poses"
            if coarse:
                why += f"; {coarse}"
        spec = {"name": s.name, "type": s.type, "faces": list(faces), "datums": list(s.datums),
                "required_coverage": s.required_coverage, "predicted": pred, "status": status}
        if why:
            spec["reason"] = why
        specs.append(spec)
    if turn is not None:
        for q in poses:
            q.T_part_scanner = turn.T @ np.asarray(q.T_part_scanner, float)
    if placement is not None:
        solver["part_in_base"] = placement.tolist()
        # the candidate poses the robot cannot take, by reason (Robot.ik's IKResult.why)
        solver["unreachable_poses"] = dict(unreachable_poses)
        # the scanner's mount on the flange, which the joints are for as much as the placement
        solver["flange_to_scanner"] = np.asarray(robot.T_flange_scanner, float).tolist()
        if moves is not None:
            # the moves between consecutive poses, checked for collisions (vpp.planning.moves)
            solver["moves"] = moves
    if coarse or mount or stuck:
        solver["warnings"] = [w for w in (coarse, mount, stuck) if w]
    if coverage == "fov":
        # FOV-only counts every visible triangle acquired; where the simulation of the same poses
        # acquires much less (glossy metal seen at the wrong angle or exposure), say so
        short = {}
        for sp in specs:
            sim = sp["predicted"].get("simulated")
            if sp["status"] != "ok" or not sim:
                continue
            r = sp["required_coverage"]
            low = {f: v for f, v in sim.items() if v + 1e-9 < r}
            if low:
                # ok under FOV-only, yet its own poses' simulation falls short: at risk (status stays
                # the planning model's, as DESIGN's format has it)
                sp["at_risk"] = ("the simulation of these poses acquires "
                                 + ", ".join(f"{percent_pair(v, r)[0]} of face {f}" for f, v in low.items())
                                 + f" ({r:.0%} required)")
            short.update({f: (v, r) for f, v in low.items() if f not in short or short[f][1] < r})
        if short:
            listed = sorted(short.items(), key=lambda x: int(x[0]))
            note = ("FOV-only: the simulation of these poses acquires less than required of "
                    + ", ".join(f"face {f} ({percent_pair(v, r)[0]}, {r:.0%} required)" for f, (v, r) in listed)
                    + ": the scanner may not acquire what theoretical visibility promises; plan with "
                    "--coverage simulated or learned")
            say(f"warning: {note}")
            solver.setdefault("warnings", []).append(note)
    if unmet_faces:
        solver["unreachable_faces"] = {str(f): {"required": float(req[f]), "achievable": float(achievable[f]),
                                                "visible": float(seen_best[f])} for f in sorted(unmet_faces)}
    solver["seconds_total"] = time.perf_counter() - t_start
    # what else made this plan: the mesh it was planned on, the simulation's camera scale, the code
    from vpp import __version__

    made_with = {"mesh": {"triangles": int(part.n_triangles), "mean_edge_mm": round(float(part.edge_lengths.mean()), 4)},
                 "simulation_scale": scale, "vpp": __version__}
    return Plan(poses, specs, coverage, solver, dict(inputs or {}, seed=seed, **made_with), covered, len(cands))


def headroom_instance(A, areas, groups, min_headroom: float, redundancy: int):
    """The set cover that also asks each group to be seen (once or more) on its requirement plus
    ``min_headroom`` of its headroom (:func:`plan_headroom`): ``(A, areas, groups, need)`` for
    :func:`vpp.planning.setcover.solve`. Under redundancy 1 the requirements are raised; under
    k > 1 the columns are repeated, the first copy needing min(k, its candidates) poses and the
    second, with the raised requirements, one (``need``). 0: the instance as it is, need None."""
    from vpp.planning.setcover import group_coverage

    if not min_headroom:
        return A, areas, groups, None
    reach = group_coverage(A, areas, groups, range(A.shape[0]))
    raised = [(idx, r + min_headroom * (m - r) if m > r + 1e-9 else r) for (idx, r), m in zip(groups, reach)]
    if redundancy <= 1:
        return A, areas, [(idx, max(r, q)) for (idx, r), (_, q) in zip(groups, raised)], None
    A = sparse.csc_matrix(A, dtype=bool)
    n = A.shape[1]
    need = np.concatenate([np.minimum(int(redundancy), np.diff(A.indptr)), np.ones(n, np.int64)])
    return (sparse.hstack([A, A], format="csc"), np.concatenate([areas, areas]),
            list(groups) + [(np.asarray(idx, np.int64) + n, q) for idx, q in raised], need)


def plan_headroom(A, areas, groups, chosen, faces) -> dict:
    """What a plan leaves to spare, per face: the share of its headroom (the area the chosen rows
    cover at all, less the requirement, over what every row together covers less the
    requirement; :func:`vpp.planning.setcover.headroom`), the least over a face's groups (the
    setups' blocks repeat each face). ``{"weakest_face", "share", "faces": {face: share}}``;
    a face without headroom (its requirement is all it can get) counts 1."""
    from vpp.planning.setcover import group_headroom

    share = group_headroom(A, areas, groups, chosen)
    per: dict[int, float] = {}
    for f, h in zip(faces, share):
        per[int(f)] = min(per.get(int(f), 1.0), float(h))
    weakest = min(per, key=per.get) if per else None
    return {"weakest_face": weakest, "share": per.get(weakest, 1.0) if per else None,
            "faces": {str(f): h for f, h in sorted(per.items())}}


def percent_pair(value: float, required: float) -> tuple[str, str]:
    """``value`` and ``required`` as percentages, with a decimal (or more) where whole ones would
    print the same for a value short of the requirement ("4.6%", "5%", not "5%", "5%")."""
    for digits in (0, 1, 2, 3):
        a = f"{100 * value:.{digits}f}%"
        if a != f"{100 * required:.{digits}f}%" or value >= required:
            return a, f"{100 * required:.0f}%"
    return a, f"{100 * required:.0f}%"


#: plan()'s whole-number options (and ``setups``, ``cap_views`` of the command and the library)
#: with the least value each may take
OPTION_MINIMA = {"max_poses": 1, "redundancy": 1, "exposures_per_pose": 1, "workers": 1, "setups": 1, "robust": 0,
                 "shortlist": 1, "holdout": 0, "cap_views": 1, "seed": 0}


def check_options(values: dict, name: Callable[[str], str] = str, error: type = ValueError) -> None:
    """Refuse the plan options in ``values`` that no plan can use, before any work: each whole
    number of :data:`OPTION_MINIMA` at least its minimum, ``scale`` in (0, 1],
    ``robust_margin`` and ``min_headroom`` in [0, 1). ``name`` spells an option in the message (the command: its
    flag); ``error`` is raised (TypeError for a value that is not a number)."""
    from numbers import Integral, Real

    for key, low in OPTION_MINIMA.items():
        v = values.get(key)
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, Integral):
            raise TypeError(f"{name(key)}: expected a whole number, got {v!r}")
        if v < low:
            raise error(f"{name(key)} must be ≥ {low}, got {v}")
    for key, ok, what in (("scale", lambda x: 0 < x <= 1, "in (0, 1]"),
                          ("robust_margin", lambda x: 0 <= x < 1, "in [0, 1)"),
                          ("min_headroom", lambda x: 0 <= x < 1, "in [0, 1)")):
        v = values.get(key)
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, Real):
            raise TypeError(f"{name(key)}: expected a number {what}, got {v!r}")
        if not ok(v):
            raise error(f"{name(key)} must be {what}, got {v:g}")


def placed(part: Part, robot):
    """The part in the frame it is planned in, and the robot for it: a part placed turned
    (``robot.T_base_part`` with a rotation: laid on another face, or yawed) is planned in its
    placed frame, where the table is below and the sphere cap above, and its poses are turned
    back into the part's own frame at the end (the joints are the same).

    Returns ``(part, robot, turn, placement)``: the part (vertices turned where ``turn`` is not
    None), the robot with the placement's translation only, ``turn`` (4×4) or None, and the
    placement ``T_base_part`` the joints are for (None without a robot)."""
    placement = None if robot is None else np.array(robot.T_base_part, float)
    if robot is None or np.allclose(robot.T_base_part[:3, :3], np.eye(3), atol=1e-12):
        return part, robot, None, placement
    from vpp.simulation.linalg import transform

    turn = np.eye(4)
    turn[:3, :3] = robot.T_base_part[:3, :3]
    part = replace(part, vertices=np.ascontiguousarray(transform(part.vertices, turn)))
    moved = np.eye(4)
    moved[:3, 3] = robot.T_base_part[:3, 3]
    return part, robot.placed_at(moved), turn, placement


def unreachable_text(counts: dict) -> str:
    """`` (or whose every solution puts the arm's links through the part: 48 poses, or folds
    the arm into itself: 2)`` from :func:`reachable_candidates`' counts, "" where neither."""
    said = ([f"puts the arm's links through the part: {counts['part']} poses"] if counts.get("part") else []) + \
           ([f"folds the arm into itself or its scanner: {counts['self']} poses"] if counts.get("self") else [])
    return f" (or whose every solution {', or '.join(said)})" if said else ""


def mount_note(robot) -> str | None:
    """A warning where the robot's scanner mount puts the scanner's body into its wrist
    (:func:`vpp.planning.reach.mount_overlap`), else None (and None without a robot)."""
    from vpp.planning.candidates import BODY_MAX, BODY_MIN
    from vpp.planning.reach import mount_overlap

    if robot is None:
        return None
    overlap = mount_overlap(robot.T_flange_scanner)
    if overlap <= 0:
        return None
    size = " × ".join(f"{v:g}" for v in BODY_MAX - BODY_MIN)
    return (f"the scanner mount puts the scanner's body (a {size} mm box reaching {-BODY_MIN[2]:g} mm behind the "
            f"projector's centre) {overlap:.0f} mm into the robot's wrist: the joints are for a mount that cannot "
            "be built; move the scanner out along the flange axis (--scanner-mount; the default, 0 0 140, puts the "
            "housing's back on a 10 mm plate on the flange face)")


def reachable_candidates(part: Part, scanner: Scanner, roi_mask: np.ndarray, robot, coverage: str, seed: int,
                         candidate_options: dict | None, say: Callable[[str], None], rejected: dict | None = None):
    """The candidate scans of ``roi_mask`` on the (placed) part that the robot reaches, its
    links clear of the part (:meth:`vpp.planning.reach.Robot.avoiding`; a robot that carries
    the part already, as :func:`plan` attaches it, keeps it):
    ``(candidates, joints {view: (6,) rad}, out_of_reach candidates)``. FOV-only candidates are
    scanned at the scanner's default exposure unless ``candidate_options`` names exposures (see
    the module docstring). ``rejected``: a dict that gets the number of poses (views) the robot
    cannot take by reason: ``"reach"`` (out of reach or joint limits), ``"table"`` (every
    solution puts a link's capsule into the table), ``"self"`` (every solution clear of the
    table folds the arm into itself or swings the scanner into it,
    :func:`vpp.planning.reach.self_collisions`), ``"part"`` (every solution clear of the table
    and of itself puts a link into the part)."""
    options = dict(candidate_options or {})
    if coverage == "fov":
        options.setdefault("exposures_us", (float(scanner.sensor.exposure_default_us),))
    cands = generate_candidates(part, scanner, roi_mask, seed=seed, **options)
    say(f"{len(cands)} candidate scans ({len({c.view for c in cands})} poses) after collision checks")
    if robot is None or not cands:
        return cands, {}, []
    views = sorted({c.view for c in cands})
    first = {c.view: c for c in reversed(cands)}
    if robot.obstacle is None:
        robot = robot.avoiding(part)
    ok, q, why = robot.reachable([first[v].T_part_scanner for v in views], reasons=True)
    reach = {v: bool(o) for v, o in zip(views, ok)}
    joints = {v: qq for v, qq, o in zip(views, q, ok) if o}
    out_of_reach = [c for c in cands if not reach[c.view]]
    cands = [c for c in cands if reach[c.view]]
    counts = {w: sum(1 for x in why if x == w) for w in ("reach", "table", "self", "part")}
    if rejected is not None:
        rejected.update(counts)
    notes = ([f"{counts['part']} of {len(views)} poses rejected because every solution clear of the table puts "
              "the arm's links through the part"] if counts["part"] else []) + \
            ([f"{counts['self']} of {len(views)} because every solution clear of the table folds the arm into "
              "itself or swings the scanner into it"] if counts["self"] else [])
    say(f"{len(cands)} candidates reachable by the robot" + (f" ({'; '.join(notes)})" if notes else ""))
    return cands, joints, out_of_reach


#: a ROI whose triangles are longer than this (area-weighted median of their longest edge, mm) is
#: too coarse for coverage counted per triangle (the shipped model learnt on 1 mm meshes)
COARSE_EDGE_MM = 4.0
#: the same for the learned model, which learnt on 1 mm meshes: on 2 mm ones it predicts a small
#: share of what it predicts on 1 mm ones for the same faces (a new user's 30° wedge: 8.6 % of a
#: flat top where the simulation gives 100 %, and where 1 mm meshes give it too)
LEARNED_COARSE_EDGE_MM = 1.5


def coarse_note(part: Part, roi_mask: np.ndarray, limit_mm: float = COARSE_EDGE_MM) -> str | None:
    """A warning when the ROI's triangles are too coarse for coverage counted per triangle (the
    simulation's and the learned model's), or None: half the ROI's area in triangles whose
    longest edge is over ``limit_mm`` (:data:`COARSE_EDGE_MM`; :data:`LEARNED_COARSE_EDGE_MM`
    for the learned model)."""
    idx = np.flatnonzero(roi_mask)
    if not len(idx):
        return None
    longest, w = part.edge_lengths[idx].max(axis=1), part.areas[idx]
    order = np.argsort(longest)
    median = float(longest[order][np.searchsorted(np.cumsum(w[order]), 0.5 * w.sum())])
    if median <= limit_mm:
        return None
    how = ("give --edge-length 1 (vpp.plan: edge_length=1) to subdivide the mesh"
           if Path(part.source).suffix.lower() in (".ply", ".obj", ".stl") else "mesh the part finer (--edge-length 1)")
    return (f"{part.source}: the ROI's triangles are coarse for coverage counted per triangle (half its area "
            f"in triangles with edges over {median:.1f} mm; the learned model learnt on 1 mm meshes): {how}")


def _visible_share(part, scanner, cands, faces, max_views: int | None = None) -> dict[int, float]:
    """Face → the share of its area theoretically visible from the union of the views of
    ``cands`` (the first ``max_views`` of them)."""
    from vpp.coverage.visibility import visible

    mask = np.isin(part.face_ids, list(faces))
    seen = np.zeros(part.n_triangles, bool)
    for c in list({c.view: c for c in cands}.values())[:max_views]:
        seen |= visible(part, scanner, c.config(), mask=mask)
    return face_coverage(part, seen, faces)


def _seen_out_of_reach(part, scanner, out_of_reach, faces, seen, max_views: int = 400) -> dict[int, float]:
    """Face → the share of its area theoretically visible from the union of the candidate views
    that the robot cannot reach, for those of ``faces`` where that is more than ``seen`` (what
    the reachable candidates see of them) by at least 5 %: faces that a robot placed
    differently would see better."""
    if not out_of_reach:
        return {}
    share = _visible_share(part, scanner, out_of_reach, faces, max_views)
    return {f: v for f, v in share.items() if v >= seen.get(f, 0.0) + 0.05}


def _holdout(part, scanner, cands, roi_mask, rows, chosen, groups, k, m, seed, scale, cache_dir, redundancy, say,
             workers: int = 1):
    """The plan checked on M what-if setups it was not made with (the K + 1st to K + Mth of its
    seed): per setup, does every face reach its requirement?"""
    from vpp.planning.robust import scenario_seeds, setups_met
    from vpp.planning.whatif import scenario_matrices

    seeds = scenario_seeds(seed, k + m)[k:]
    say(f"hold-out: the plan under {m} what-if setups it was not made with")
    # only the plan's views are scanned, each at all its short-listed exposures (one rendering and
    # one registration per view, as in the instance: the same scans, the same cache entries)
    views = {cands[i].view for i in chosen}
    rows = [int(r) for r in rows if cands[r].view in views]
    S = scenario_matrices(part, scanner, [cands[i] for i in rows], roi_mask, seeds, scale=scale, progress=say,
                          cache_dir=cache_dir, workers=workers)
    at = {r: n for n, r in enumerate(rows)}
    sel = [at[i] for i in chosen]
    areas = part.areas[roi_mask]
    met = np.array([bool(setups_met(M, areas, groups, sel, len(groups), redundancy)[1][0]) for M in S])
    return {"met": int(met.sum()), "setups": int(m), "share": float(met.mean()), "setup_seeds": seeds}


def _robust_instance(part, scanner, cands, roi_mask, A, areas, groups, cost, k, n_views, seed, scale, say,
                     cache_dir=None, margin: float = 0.0, workers: int = 1, plain=None):
    """The scenario-robust instance (:mod:`vpp.planning.robust`): the short-listed candidates'
    rows of the base matrix beside their K what-if setups' matrices. ``plain``: the (areas,
    groups) of one column per ROI triangle, as the what-if matrices have them, when the base
    matrix's differ (expected coverage's scenario blocks)."""
    from vpp.planning.robust import planner_shortlist, scenario_seeds, stack
    from vpp.planning.setcover import group_coverage
    from vpp.planning.whatif import scenario_matrices

    views = set(planner_shortlist(A, areas, groups, cands, n_views, cost))
    rows = np.array([i for i, c in enumerate(cands) if c.view in views], np.int64)
    say(f"robust: {len(views)} short-listed views ({len(rows)} candidate scans) under {k} what-if setups")
    seeds = scenario_seeds(seed, k)
    S = scenario_matrices(part, scanner, [cands[i] for i in rows], roi_mask, seeds, scale=scale, progress=say,
                          cache_dir=cache_dir, workers=workers)
    s_areas, s_groups = plain if plain is not None else (areas, groups)
    A_opt, areas_opt, groups_opt = stack(A[rows], S, areas, groups, s_areas, s_groups)
    if margin > 0:
        # each setup's requirement raised by the margin, no higher than its short list can give
        n = len(groups)
        for b, M in enumerate(S, start=1):
            best = group_coverage(M, s_areas, s_groups, range(M.shape[0]))
            for g, (idx, r) in enumerate(s_groups):
                if best[g] + 1e-9 >= r:
                    groups_opt[b * n + g] = (groups_opt[b * n + g][0], max(r, min(r + margin, float(best[g]))))
    return A_opt, areas_opt, groups_opt, rows, {"setups": int(k), "setup_seeds": seeds, "views": len(views),
                                                "candidates": int(len(rows)), "margin": float(margin)}


def _robust_report(A, areas, groups, chosen, unmet, n_base, group_faces, redundancy) -> dict:
    """Per face, the chosen poses' coverage under each what-if setup (worst, mean) and the setups
    under which no short-listed pose set meets the face's requirement (left out of the ILP); the
    setups in which the plan meets every requirement (count and share)."""
    from vpp.planning.robust import setups_met

    cov, met = setups_met(A, areas, groups, chosen, n_base, redundancy)
    cov, met = cov[1:], met[1:]                                      # the K setups: (K, n_groups), (K,)
    faces = {}
    for g, f in enumerate(group_faces):
        faces[str(f)] = {"worst": float(cov[:, g].min()) if len(cov) else None,
                         "mean": float(cov[:, g].mean()) if len(cov) else None,
                         "setups_unreachable": [int(u // n_base) - 1 for u in unmet if u >= n_base and u % n_base == g]}
    # the plan's own estimate of its first-time-right rate: the share of its setups it meets in full
    return {"faces": faces, "setups_met": int(met.sum()), "setups_met_share": float(met.mean()) if len(met) else None}


def _setups_tradeoff(part: Part, cands: list, P, roi_idx: np.ndarray, plans, req: dict,
                     within: np.ndarray, seed: int, setups: dict) -> list[dict]:
    """Each plan of ``plans`` (``(candidate indices, sampled setups met)``, from
    :func:`vpp.planning.setcover.most_blocks`) checked on the hold-out setups of ``seed``: robot
    poses, scans, sampled setups met of ``setups["setups"]``, and the share of the hold-out setups
    in which it meets every face (its first-time-right estimate under the model). ``P``: the
    (n_candidates, n_roi) uint8 calibrated probabilities of the coverage matrix."""
    from vpp.planning.expected import HOLDOUT_SETUPS, RESOLUTION, holdout_setups, pose_key

    out = []
    for scans, met in plans:
        probs = []
        for c in scans:
            p = np.zeros(part.n_triangles)
            p[roi_idx] = P[int(c)].toarray().ravel() / RESOLUTION
            probs.append(p)
        h = holdout_setups(probs, list(scans), [int(round(cands[c].exposure_us)) for c in scans], part.face_ids,
                           part.areas, req, within, seed, HOLDOUT_SETUPS, setups["rho"], setups["kappa"],
                           [pose_key(cands[c].T_part_scanner) for c in scans], setups.get("exposure_correlation"))
        out.append({"poses": len({cands[c].view for c in scans}), "scans": len(scans), "setups_met": int(met),
                    "holdout": h["met"]})
    return out


def pose_probabilities(part: Part, scanner: Scanner, poses: list[PlannedPose], predictor) -> list[np.ndarray]:
    """Each pose's (T,) calibrated covered probabilities by the learned ``predictor`` (0 where not
    theoretically visible)."""
    from vpp.coverage.visibility import visible
    from vpp.simulation.config import ScanConfig

    out = []
    for p in poses:
        cfg = ScanConfig(p.T_part_scanner, p.exposure_us)
        out.append(predictor.expected(part, scanner, cfg, [p.exposure_us], visible=visible(part, scanner, cfg))[0])
    return out


def predicted_coverage(part: Part, scanner: Scanner, poses: list[PlannedPose], seed: int = 0, scale: float = SIMULATED_SCALE,
                       predictor: Callable | None = None, models=("fov", "simulated"), terms=(),
                       expected: dict | None = None, setups: dict | None = None,
                       within: np.ndarray | None = None, probabilities: list | None = None) -> dict[str, np.ndarray]:
    """Model → (T,) bool union over the poses of the triangles each model predicts covered; with
    ``expected`` (``{"seed": …, "union": …}``), ``learned`` is instead the (T,) float expected
    covered share over the scenarios of :mod:`vpp.planning.expected`, as the set cover counts it
    (each pose's draws are its ``candidate``'s); with ``setups`` (``{"seed", "setups", "rho",
    "kappa"}``) each face's triangles covered in the sampled setup where the face gets least (its
    share over the triangles of ``within``, the sample that stands for it), as the set cover
    requires it of every setup. ``probabilities``: the poses' calibrated probabilities
    (:func:`pose_probabilities`), when already known."""
    from vpp.planning.expected import face_setup_shares, pose_key, setup_covered, union_share
    from vpp.coverage.label import covered_triangles
    from vpp.coverage.visibility import visible
    from vpp.simulation.config import ScanConfig
    from vpp.simulation.virtual import VirtualScanner

    out = {m: np.zeros(part.n_triangles, bool) for m in models}
    probs = []
    vs = VirtualScanner(scanner, terms, seed=seed, scale=scale)
    for p in poses:
        cfg = ScanConfig(p.T_part_scanner, p.exposure_us)
        vis = visible(part, scanner, cfg)
        if "fov" in out:
            out["fov"] |= vis
        if "simulated" in out:
            out["simulated"] |= covered_triangles(part, cfg.to_part(vs.scan(part, cfg).points), mask=vis)
        if "learned" in out and predictor is not None:
            if not (expected or setups):
                out["learned"] |= np.asarray(predictor(part, scanner, cfg), bool) & vis
            elif probabilities is None:
                probs.append(predictor.expected(part, scanner, cfg, [p.exposure_us], visible=vis)[0])
    if probabilities is not None:
        probs = list(probabilities)
    if "learned" in out and predictor is not None and expected:
        out["learned"] = (union_share(probs, [p.candidate for p in poses], **expected) if poses
                          else np.zeros(part.n_triangles))
    if "learned" in out and predictor is not None and setups:
        cov = setup_covered(probs, [p.candidate for p in poses], [int(round(p.exposure_us)) for p in poses],
                            part.face_ids, views=[pose_key(p.T_part_scanner) for p in poses], **setups)
        worst = np.zeros(part.n_triangles, bool)
        shares = face_setup_shares(cov, part.face_ids, part.areas, within)
        for f in np.unique(part.face_ids):      # a face outside ``within``: its first setup
            m = part.face_ids == f
            worst[m] = cov[int(np.argmin(shares[f])) if f in shares else 0, m]
        out["learned"] = worst
    return out
