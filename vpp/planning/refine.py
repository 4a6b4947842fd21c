"""Continuous refinement of chosen poses with nlopt, robust to the robot's pose error.

Each pose of the set-cover solution is refined on its own, the others fixed. Parameters (a flat
named map, as the optimiser sees it): ``dx_mm``, ``dy_mm``, ``dz_mm`` (translation in the scanner
frame, ±10 mm), ``rx_deg``, ``ry_deg`` (tilt about the scanner's x and y axes, ±5°) and
``log2_exposure`` (within the scanner's exposure range). Objective: the ROI area the pose covers
under the coverage model, taken as the *minimum* over the pose itself and two copies displaced by
1 mm in fixed random directions (the robustness margin to ±1 mm pose error), so that a pose is
not placed on a cliff edge of its coverage. nlopt's BOBYQA (derivative-free, bounded) with a small
evaluation budget; a refined pose is kept when its robust coverage improved, and the planner keeps
the refined plan only when it still meets every face requirement the unrefined plan met.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from vpp.planning.plan import PlannedPose, robot_visits
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import Part
from vpp.simulation.scanner import Scanner

NAMES = ("dx_mm", "dy_mm", "dz_mm", "rx_deg", "ry_deg", "log2_exposure")


def _apply(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    from vpp.coverage.register import _rodrigues

    d = np.eye(4)
    d[:3, :3] = _rodrigues(np.radians([x[3], x[4], 0.0]))
    d[:3, 3] = x[:3]
    return T @ d


def refine_poses(part: Part, scanner: Scanner, poses: list[PlannedPose], roi_mask: np.ndarray, model: str,
                 scale: float = 0.2, seed: int = 0, predictor: Callable | None = None, robot=None,
                 max_eval: int = 12, margin_mm: float = 1.0, progress: Callable[[str], None] | None = None,
                 terms=(), expected: bool = False) -> list[PlannedPose]:
    """Refined copies of ``poses`` (see the module docstring); ``expected``: the learned model's
    expected covered area (its calibrated probabilities, :mod:`vpp.planning.expected`) instead of
    its thresholded one."""
    import nlopt

    from vpp.coverage.label import covered_triangles
    from vpp.coverage.visibility import visible
    from vpp.simulation.virtual import VirtualScanner

    say = progress or (lambda m: None)
    vs = VirtualScanner(scanner, terms, seed=seed, scale=scale)
    lo_e, hi_e = scanner.sensor.exposure_range_us
    rng = np.random.default_rng([seed, 99])

    def cover(T, exposure):
        cfg = ScanConfig(T, float(np.clip(exposure, lo_e, hi_e)))
        vis = visible(part, scanner, cfg)
        if not (vis & roi_mask).any():
            return vis & roi_mask
        if model == "learned" and expected:
            return predictor.expected(part, scanner, cfg, [cfg.exposure_us], visible=vis)[0] * (vis & roi_mask)
        if model == "learned":
            return np.asarray(predictor(part, scanner, cfg), bool) & vis & roi_mask
        try:
            pts = vs.scan(part, cfg).points
        except Exception:  # outside the volume etc.: covers nothing
            return np.zeros(part.n_triangles, bool)
        return covered_triangles(part, cfg.to_part(pts), mask=vis & roi_mask)

    out = list(poses)
    shared = {k for visit in robot_visits([p.T_part_scanner for p in poses]) if len(visit) > 1 for k in visit}
    for k, p in enumerate(poses):
        if k in shared:  # one of several exposures of one robot pose: moving it would split the pose
            say(f"pose {k + 1}: one of several exposures at one robot pose, not refined")
            continue
        shifts = rng.normal(size=(2, 3))
        shifts = margin_mm * shifts / np.linalg.norm(shifts, axis=1, keepdims=True)

        def robust(x, grad=None):
            T = _apply(p.T_part_scanner, x)
            e = 2.0 ** x[5]
            best = np.inf
            for s in [np.zeros(3), *shifts]:
                Ts = T.copy()
                Ts[:3, 3] += Ts[:3, :3] @ s
                best = min(best, float((part.areas * cover(Ts, e)).sum()))
            return best

        x0 = np.array([0, 0, 0, 0, 0, np.log2(p.exposure_us)])
        f0 = robust(x0)
        opt = nlopt.opt(nlopt.LN_BOBYQA, 6)
        opt.set_lower_bounds([-10, -10, -10, -5, -5, np.log2(lo_e)])
        opt.set_upper_bounds([10, 10, 10, 5, 5, np.log2(hi_e)])
        opt.set_initial_step([3, 3, 3, 1.5, 1.5, 0.5])
        opt.set_max_objective(robust)
        opt.set_maxeval(max_eval)
        try:
            x = opt.optimize(x0)
            f = opt.last_optimum_value()
        except (nlopt.RoundoffLimited, RuntimeError, ValueError):
            x, f = x0, f0
        if f > f0 * 1.001:
            T = _apply(p.T_part_scanner, x)
            joints = p.joints_deg
            if robot is not None:
                ok, q = robot.reachable([T])
                if not ok[0]:
                    say(f"pose {k + 1}: refined pose unreachable, kept the original")
                    continue
                joints = np.degrees(q[0]).tolist()
            out[k] = PlannedPose(T, float(2.0 ** x[5]), joints, p.candidate, p.kind + "+refined")
            say(f"pose {k + 1}: robust coverage {f0:.0f} → {f:.0f} mm² ({dict(zip(NAMES, np.round(x, 2)))})")
        else:
            say(f"pose {k + 1}: no robust improvement ({f0:.0f} mm²)")
    return out
