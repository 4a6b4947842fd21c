"""Coverage matrices: which ROI triangles each candidate scan is predicted to cover.

Three coverage models (``--coverage``):

- ``fov``: theoretical visibility (:func:`vpp.coverage.visibility.visible`); exposure plays no part.
- ``simulated``: the nominal virtual scanner (direct light, nominal materials, sensor) at a reduced
  camera resolution; a triangle is covered when a decoded point lies within ε_d of it. Each
  geometric view is traced once and all its exposures come from the same signals. ``terms``
  (physics terms, e.g. the inter-reflection that ``vpp diagnose`` found) are switched on in it.
- ``learned``: a coverage predictor (3DSCP-Net) given as ``predictor(part, scanner, config) -> (T,)
  bool``; when it also has ``predictor.exposures(part, scanner, config, exposures_us)`` (the
  shipped one has) each view is traced once for all its exposures, as for ``simulated``.

The matrix is boolean, candidates × ROI triangles (columns in the order of ``np.flatnonzero(roi)``).
With ``probabilities`` (``learned`` only) it holds instead each triangle's calibrated covered
probability as uint8 (:func:`vpp.planning.expected.to_units`; 0 is not stored), from
``predictor.expected(part, scanner, config, exposures_us, visible=)``: the input of the
expected-coverage set cover (:mod:`vpp.planning.expected`).
"""

from __future__ import annotations

import time
from collections import defaultdict
from typing import Callable

import numpy as np
from scipy import sparse

from vpp.coverage.label import covered_triangles_sets
from vpp.coverage.visibility import visible
from vpp.planning.candidates import Candidate
from vpp.simulation.part import Part
from vpp.simulation.scanner import Scanner
from vpp.simulation.virtual import VirtualScanner

MODELS = ("fov", "simulated", "learned")


def coverage_matrix(part: Part, scanner: Scanner, candidates: list[Candidate], roi_mask: np.ndarray,
                    model: str = "fov", scale: float = 0.25, seed: int = 0,
                    predictor: Callable | None = None, progress: Callable[[str], None] | None = None,
                    terms=(), workers: int = 1, probabilities: bool = False) -> sparse.csr_matrix:
    """(n_candidates, n_roi_triangles) boolean CSR matrix, or uint8 probabilities with
    ``probabilities`` (see the module docstring).
    ``workers``: the views of ``simulated`` and ``learned`` in that many processes
    (:func:`vpp.parallel.pool_map`; ``learned`` then needs the predictor of
    :func:`vpp.coverage.predict.load_predictor`, which each process loads again from its file);
    the same matrix as one process."""
    from vpp.parallel import pool_map

    if model not in MODELS:
        raise ValueError(f"coverage model must be one of {MODELS}, got {model!r}")
    if model == "learned" and predictor is None:
        raise ValueError("the learned coverage model needs a predictor")
    if probabilities and (model != "learned" or not hasattr(predictor, "expected")):
        raise ValueError("probabilities need the learned model's predictor (load_predictor)")
    say = progress or (lambda m: None)
    by_view = views_of(candidates)
    reload = (predictor.path, predictor.seed) if hasattr(predictor, "path") else None
    if model == "fov" or (model == "learned" and reload is None):
        workers = 1                        # FOV is one Embree query per view; a bare function cannot travel
    tasks = [(view, [candidates[i] for i in members]) for view, members in by_view.items()]
    if workers > 1:       # each process builds its virtual scanner or loads the model once
        run = pool_map(_view_coverage, tasks, workers, _coverage_init,
                       (part, scanner, roi_mask, model, scale, seed, terms, reload, None, probabilities))
    else:
        shared = _coverage_init(part, scanner, roi_mask, model, scale, seed, terms, None, predictor, probabilities)
        run = (_view_coverage(shared, t) for t in tasks)
    covered: dict[int, np.ndarray] = {}
    start = time.perf_counter()
    for k, ((view, members), covs) in enumerate(zip(by_view.items(), run)):
        covered.update(zip(members, covs))
        if (k + 1) % 25 == 0 or k + 1 == len(by_view):
            say(f"coverage ({model}): {k + 1}/{len(by_view)} views"
                + eta_text(time.perf_counter() - start, k + 1, len(by_view)))
    return roi_matrix(covered, len(candidates), roi_mask)


def eta_text(elapsed_s: float, done: int, total: int) -> str:
    """", about N s left" (or min) at the rate so far; "" when done or too early to say."""
    if done <= 0 or done >= total:
        return ""
    left = elapsed_s / done * (total - done)
    return f", about {left:.0f} s left" if left < 120 else f", about {left / 60:.0f} min left"


def _coverage_init(part, scanner, roi_mask, model, scale, seed, terms, reload, predictor=None,
                   probabilities=False) -> dict:
    """What the views of one matrix share, built once per process (``reload``: the learned
    predictor's (file, seed), to load it again there)."""
    if model == "learned" and predictor is None:
        from vpp.coverage.predict import load_predictor

        predictor = load_predictor(*reload)
    vs = VirtualScanner(scanner, terms, seed=seed, scale=scale) if model == "simulated" else None
    return {"part": part, "scanner": scanner, "roi": roi_mask, "model": model, "vs": vs, "predictor": predictor,
            "probabilities": bool(probabilities)}


def _view_coverage(shared: dict, task) -> list[np.ndarray]:
    """(T,) bool covered for each candidate of one view (its exposures), by the shared model
    (uint8 probabilities with ``shared["probabilities"]``)."""
    part, scanner, roi_mask, model = shared["part"], shared["scanner"], shared["roi"], shared["model"]
    view, cands = task
    cfg = cands[0].config()
    predictor = shared["predictor"]
    # only ROI triangles count here; the learned features need every visible triangle, found once
    everything = model == "learned" and hasattr(predictor, "exposures")
    seen = visible(part, scanner, cfg) if everything else None
    vis = seen & roi_mask if everything else visible(part, scanner, cfg, mask=roi_mask)
    exposures = [c.exposure_us for c in cands]
    if model == "fov":
        return [vis] * len(cands)
    if not (vis & roi_mask).any():
        return [np.zeros(part.n_triangles, np.uint8 if shared.get("probabilities") else bool)] * len(cands)
    if shared.get("probabilities"):
        from vpp.planning.expected import to_units

        return [to_units(p) * vis for p in predictor.expected(part, scanner, cfg, exposures, visible=seen)]
    if model == "simulated":
        scans = shared["vs"].scan_exposures(part, cfg, exposures)
        return covered_triangles_sets(part, [cfg.to_part(s.points) for s in scans], mask=vis & roi_mask)
    if everything:  # one trace for all exposures of the view
        return [np.asarray(c, bool) & vis for c in predictor.exposures(part, scanner, cfg, exposures, visible=seen)]
    return [np.asarray(predictor(part, scanner, c.config()), bool) & vis for c in cands]


def views_of(candidates: list[Candidate]) -> dict[int, list[int]]:
    """View id → the indices of its candidates (the exposures of one pose), in candidate order."""
    by_view: dict[int, list[int]] = defaultdict(list)
    for i, c in enumerate(candidates):
        by_view[c.view].append(i)
    return dict(by_view)


def roi_matrix(covered: dict[int, np.ndarray], n_candidates: int, roi_mask: np.ndarray) -> sparse.csr_matrix:
    """(n_candidates, n_roi_triangles) bool CSR from candidate index → (T,) bool covered (missing
    candidates cover nothing; triangles outside the ROI are dropped); uint8 CSR of the non-zero
    values when the arrays are uint8 (probabilities)."""
    roi_idx = np.flatnonzero(roi_mask)
    col = np.full(len(roi_mask), -1, np.int64)
    col[roi_idx] = np.arange(len(roi_idx))
    dtype = np.uint8 if any(np.asarray(v).dtype == np.uint8 for v in covered.values()) else bool
    rows, cols, vals = [], [], []
    for i, cov in covered.items():
        cov = np.asarray(cov)
        at = np.flatnonzero((cov != 0) & roi_mask)
        rows.append(np.full(len(at), i))
        cols.append(col[at])
        vals.append(cov[at].astype(dtype))
    r = np.concatenate(rows) if rows else np.empty(0, np.int64)
    c = np.concatenate(cols) if cols else np.empty(0, np.int64)
    v = np.concatenate(vals) if vals else np.empty(0, dtype)
    return sparse.csr_matrix((v, (r, c)), shape=(n_candidates, len(roi_idx)))


def face_coverage(part: Part, covered: np.ndarray, faces, within: np.ndarray | None = None) -> dict[int, float]:
    """Face id → covered fraction of its area, for a (T,) bool ``covered`` (or a (T,) float
    covered share in [0, 1]: the expected fraction); ``within``: of its triangles in this (T,)
    bool mask only (the sample that stands for it, :mod:`vpp.planning.expected`)."""
    out = {}
    w = np.asarray(covered, float)
    for f in faces:
        m = part.face_ids == f
        if within is not None and (m & within).any():
            m = m & within
        out[int(f)] = float((part.areas[m] * w[m]).sum() / max(part.areas[m].sum(), 1e-300))
    return out


def exposure_sets(A: sparse.csr_matrix, candidates: list[Candidate], per_pose: int,
                  cost: np.ndarray | None = None, largest_only: bool = False):
    """Rows for scanning one robot pose at several exposures (multiple-exposure mode, as the
    Gocator's firmware offers it): for every view, each set of 2..``per_pose`` of its exposures
    becomes one more row, the union of those exposures' rows (an element of the set cover is one
    robot pose, whatever the number of exposures taken there). ``A`` has one row per candidate,
    in candidate order; ``A`` may have several column blocks (the what-if setups of
    :mod:`vpp.planning.robust`): a union row is the union in every block.

    Returns ``(A_all, members, cost_all)``: the candidates' rows followed by the sets' rows;
    ``members[r]`` the candidate indices of row r, in ascending exposure (a 1-tuple for the first
    ``len(candidates)`` rows); ``cost_all`` the sum of the members' costs (a tie-break that
    makes a single exposure preferred wherever it suffices), None when ``cost`` is None.

    With ``largest_only`` a view gets only its sets of the largest size (min(``per_pose``, its
    exposures)): for a planner that never trims a chosen pose's exposures (sampled setups, where
    each exposure is another chance) the smaller sets are dominated and would only cost rows: seven
    exposures give 120 sets of 2..7 a view, and one of 7.
    """
    from itertools import combinations

    A = sparse.csr_matrix(A, dtype=bool)
    members: list[tuple[int, ...]] = [(i,) for i in range(len(candidates))]
    if per_pose > 1:
        for view, idx in views_of(candidates).items():
            idx = sorted(idx, key=lambda i: candidates[i].exposure_us)
            top = min(per_pose, len(idx))
            for k in range(top if largest_only else 2, top + 1):
                if k >= 2:
                    members.extend(combinations(idx, k))
    extra = members[len(candidates):]
    if not extra:
        return A, members, None if cost is None else np.asarray(cost, float)
    r = np.repeat(np.arange(len(extra)), [len(m) for m in extra])
    c = np.concatenate([np.asarray(m) for m in extra])
    S = sparse.csr_matrix((np.ones(len(r)), (r, c)), shape=(len(extra), len(candidates)))
    U = sparse.csr_matrix(S, dtype=bool) @ A                        # boolean product: the union, no counts
    cost_all = None if cost is None else np.array([float(np.sum(np.asarray(cost)[list(m)])) for m in members])
    return sparse.vstack([A, U], format="csr"), members, cost_all


def dominated_sets(members: list[tuple[int, ...]], candidates: list[Candidate], per_pose: int,
                   redundancy: int = 1, exclusive: bool = False) -> np.ndarray:
    """(len(members),) bool: the rows of :func:`exposure_sets` that the set cover need not search.

    A set of a view's exposures covers a subset of what any larger set of that view containing
    it covers (a row is the union of its members' rows), so a plan that takes it can take the
    larger set instead, at the same pose count. A set is dominated when at least ``redundancy``
    of its view's sets of the largest size allowed (min(per_pose, the view's exposures)) contain
    it: a plan with it then has a containing set to swap it for, or k of them already, which make
    it redundant. With ``exclusive`` (one set per robot pose, ``exclusive`` of
    :func:`vpp.planning.setcover.solve`) one containing set is enough under any redundancy: the
    plan holds no other set of that view, and the larger set covers each element at least as
    often. On the stair's 24-setup robust instance with four exposures per pose this
    leaves one row per view of 15 (24 of 360), and HiGHS proves the optimum on the whole model
    in 9 s where the core's search stopped one pose above it. Dominated rows stay in the matrix:
    :func:`vpp.planning.setcover.solve` may still swap a chosen set for one of them when it is
    cheaper (fewer exposures) and keeps every requirement met."""
    from math import comb

    n_exp: dict[int, int] = {}
    for c in candidates:
        n_exp[c.view] = n_exp.get(c.view, 0) + 1
    out = np.zeros(len(members), bool)
    for r, mem in enumerate(members):
        n = n_exp[candidates[mem[0]].view]
        top = min(int(per_pose), n)
        # sets of size `top` of this view that contain `mem`
        k = 1 if exclusive else max(1, int(redundancy))
        out[r] = len(mem) < top and comb(n - len(mem), top - len(mem)) >= k
    return out
