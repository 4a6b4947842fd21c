"""Expected coverage: the learned model's probabilities as the planner's objective.

3DSCP-Net gives each visible triangle of a scan a covered probability. Thresholding it (covered
when p ≥ 0.5) and taking the union over the chosen scans is wrong in both directions on glossy
metal, as the reality twin's executions measured (``benchmarks/expected_coverage.py``): a face
the network gives p ≈ 0.2 everywhere (a vertical side that glints in places no one can say in
advance) counts as not covered at all, though part of it is acquired; a face given p ≈ 0.6–0.7
everywhere counts as fully covered, though a third of it is missed. With
``learned_objective="expected"`` the planner counts instead the *expected* covered share of each
face, from probabilities calibrated on validation scans
(:func:`vpp.coverage.train.calibrate_probabilities`; the balanced loss makes the network's own
overstate coverage: 0.7–0.8 means 0.56–0.64 covered on training, validation and test scans alike).

**The union of several scans** depends on how their outcomes go together, which one scan's
probability does not say. Two models (``union``):

- ``"independent"`` (default): triangle i is missed by a set S of scans with probability
  Π_{j∈S} (1 − p_ij). Measured on the executed plans of the stair and the cylinder (20 faces,
  20 executions each), it predicts the twin's mean coverage within 0.069 on average, and calls no
  requirement met that the twin's mean misses (the thresholded union: 0.217, four such faces).
- ``"comonotone"``: the strongest positive dependence, covered with probability max_{j∈S} p_ij,
  a lower bound on the union under any dependence. It is too cautious on top faces, whose misses
  (glare, saturation) move with the view: 0.60 predicted where the twin acquires 0.99.

**As a set cover: sampled scenarios.** The expected coverage is the mean, over draws of every
scan's outcome, of the union coverage of that draw. :func:`instance` draws S scenarios and stacks
their boolean matrices as S blocks of columns, each triangle's area split S ways, one group per
face over all blocks: the exact set cover of :mod:`vpp.planning.setcover` then meets each face's
requirement on the scenarios' mean (sample average approximation; its reduction, core, bounds and
one-set-per-pose constraint apply unchanged). The draws are stratified: scan j covers triangle i
in scenario s when u < p_ij with u = ((s + k_ij) mod S + v_ij) / S, k_ij and v_ij hashed from (seed, j,
i), so each scan covers each triangle in round(S·p_ij) ± 1 of the S scenarios (one scan's expected
coverage is exact to 1/S per triangle, averaging out over a face), independently of the other
scans' draws. Under ``"comonotone"`` k and v depend on i alone, and the union in scenario s is
u_is < max_j p_ij. The draws are a function of (seed, candidate, triangle, scenario) only, so the
plan's report recomputes exactly what the set cover counted (:func:`union_share`).

**A sample of each face.** S blocks of every ROI triangle are large (the stair at 1 mm: 200 000
columns, 18 M non-zeros, minutes of greedy and local search), and a face's expected coverage needs
far fewer: each face is represented by at most :data:`PER_FACE` of its triangles, those of lowest
hash of (seed, triangle) (:func:`face_sample`), its coverage their covered area over their area
(a ratio estimator: ±0.015 for a face whose triangles' shares spread by 0.3). The report computes
each face's figure on the same sample.

**At a confidence: the setup's spread** (``learned_objective="quantile"``). A calibrated probability
is a mean over setups, and a face's setup (its roughness and albedo, the LED's output) is one draw
for every scan of an execution: a face acquired less than expected in one view of an execution is
acquired less in the others too. So faces miss their expected coverage together, and a plan made on
the mean meets a tight requirement in about half of the executions (measured on the twin,
benchmarks/RESULTS.md). The spread is modelled as a Gaussian copula: triangle i of face f is covered
by scan j when Φ(ρ·z_f + √(1 − ρ²)·ε_ij) < p_ij, z_f ~ N(0, 1) one latent per face shared by every
scan, ε_ij independent. Given z_f a scan covers the triangle with probability
p' = Φ((Φ⁻¹(p) − ρ·z_f) / √(1 − ρ²)), whose mean over z_f is p again. The planner takes z_f at the
``confidence`` quantile (:func:`setup_quantile`) and counts expected coverage on p' (the draws above,
independent given z_f): each face then reaches its requirement in about ``confidence`` of the
setups. ρ is fitted on scans that each have their own setup (:func:`vpp.coverage.train.fit_setup_spread`):
the value for which each face's covered share falls below the model's quantiles as often as they
say.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

#: Scenarios of the expected-coverage set cover (see the module docstring).
SCENARIOS = 8
#: Triangles of a face that stand for it in the set cover (see the module docstring).
PER_FACE = 400
#: Probabilities are stored in the coverage matrix as uint8 in units of 1/RESOLUTION.
RESOLUTION = 250
UNIONS = ("independent", "comonotone")


def setup_quantile(probability: np.ndarray, rho: float, confidence: float) -> np.ndarray:
    """Covered probabilities at the ``confidence`` quantile of a face's setup (module docstring):
    Φ((Φ⁻¹(p) − ρ·z) / √(1 − ρ²)), z = Φ⁻¹(confidence); unchanged for ρ = 0, 0 and 1 kept."""
    from scipy.special import ndtr, ndtri

    p = np.clip(np.asarray(probability, float), 0.0, 1.0)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if not 0.0 <= rho < 1.0:
        raise ValueError(f"rho must be in [0, 1), got {rho}")
    if rho == 0.0:
        return p
    with np.errstate(divide="ignore"):
        return ndtr((ndtri(p) - rho * ndtri(confidence)) / np.sqrt(1.0 - rho * rho))


def to_units(probability: np.ndarray) -> np.ndarray:
    """(T,) uint8: probabilities in [0, 1] in units of 1/:data:`RESOLUTION` (rounded)."""
    p = np.clip(np.asarray(probability, float), 0.0, 1.0)
    return np.rint(p * RESOLUTION).astype(np.uint8)


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on uint64 (a bijective hash; wraps modulo 2⁶⁴)."""
    with np.errstate(over="ignore"):
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return x ^ (x >> np.uint64(31))


def _draws(seed: int, cand: np.ndarray, tri: np.ndarray, union: str, scenarios: int):
    """(k, v): each (candidate, triangle)'s stratum offset in [0, S) and position in [0, 1)."""
    if union not in UNIONS:
        raise ValueError(f"union must be one of {UNIONS}, got {union!r}")
    c = np.zeros_like(tri, dtype=np.uint64) if union == "comonotone" else np.asarray(cand).astype(np.uint64)
    with np.errstate(over="ignore"):
        base = _mix(np.uint64(int(seed) & 0xFFFFFFFF) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(1))
        h = _mix(base ^ _mix(c * np.uint64(0xD6E8FEB86659FD93) + np.asarray(tri).astype(np.uint64)))
        h2 = _mix(h + np.uint64(0x9E3779B97F4A7C15))
    k = (h % np.uint64(scenarios)).astype(np.int64)
    v = (h2 >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))
    return k, v


def scenario_hits(p_units: np.ndarray, cand: np.ndarray, tri: np.ndarray, seed: int = 0,
                  union: str = "independent", scenarios: int = SCENARIOS, spread=None) -> np.ndarray:
    """(S, n) bool: whether scan ``cand[n]`` covers triangle ``tri[n]`` in each scenario, for
    probabilities ``p_units`` (uint8, :func:`to_units`); ``spread``: ``(rho, confidence)``, the
    probabilities at that quantile of the setup first (:func:`setup_quantile`)."""
    k, v = _draws(seed, cand, tri, union, scenarios)
    p = np.asarray(p_units, float) / RESOLUTION
    if spread is not None:
        p = setup_quantile(p, *spread)
    s = np.arange(scenarios)[:, None]
    return (((s + k[None, :]) % scenarios) + v[None, :]) / scenarios < p[None, :]


def face_sample(triangles: np.ndarray, seed: int = 0, per_face: int = PER_FACE) -> np.ndarray:
    """The positions in ``triangles`` (one face's triangle ids) of the at most ``per_face`` that
    stand for the face: those of lowest hash of (seed, triangle), in ascending order."""
    triangles = np.asarray(triangles, np.int64)
    if len(triangles) <= per_face:
        return np.arange(len(triangles))
    with np.errstate(over="ignore"):
        h = _mix(triangles.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
                 + _mix(np.uint64(int(seed) & 0xFFFFFFFF) + np.uint64(0x632BE59BD9B4E019)))
    return np.sort(np.argsort(h, kind="stable")[:per_face])


def sampled_mask(part_faces: np.ndarray, candidates_mask: np.ndarray, seed: int = 0,
                 per_face: int = PER_FACE) -> np.ndarray:
    """(T,) bool: the triangles that stand for each face (:func:`face_sample`) among those of
    ``candidates_mask`` (the ROI), given every triangle's face id."""
    out = np.zeros(len(part_faces), bool)
    tri = np.flatnonzero(candidates_mask)
    for f in np.unique(part_faces[tri]):
        t = tri[part_faces[tri] == f]
        out[t[face_sample(t, seed, per_face)]] = True
    return out


def instance(P: sp.spmatrix, areas: np.ndarray, groups, seed: int = 0, union: str = "independent",
             scenarios: int = SCENARIOS, triangles: np.ndarray | None = None, per_face: int | None = PER_FACE,
             spread=None):
    """The set-cover instance of expected coverage from ``P`` (n_candidates, n_columns) uint8
    probabilities (:func:`to_units`; rows are candidate indices, column c is triangle
    ``triangles[c]``, default c, as the draws are hashed from them):
    S scenario blocks of boolean columns, areas tiled and divided by S, each group's triangles in
    every block. Its union coverage of a group is the face's expected coverage averaged over the
    scenarios, as :func:`vpp.planning.setcover.group_coverage` reports it. ``per_face``: each
    group (one face) stands on at most that many of its columns (:func:`face_sample` of their
    triangles; None: all), the others dropped from the instance. ``spread``: ``(rho, confidence)``,
    expected coverage at that quantile of each face's setup (module docstring)."""
    P = sp.csr_matrix(P)
    tri_all = np.arange(P.shape[1]) if triangles is None else np.asarray(triangles, np.int64)
    groups = [(np.asarray(idx, np.int64), r) for idx, r in groups]
    if per_face is not None:
        keep = np.zeros(P.shape[1], bool)
        for idx, _ in groups:
            keep[idx[face_sample(tri_all[idx], seed, per_face)]] = True
        cols = np.flatnonzero(keep)
        at = np.full(P.shape[1], -1, np.int64)
        at[cols] = np.arange(len(cols))
        groups = [(at[idx][keep[idx]], r) for idx, r in groups]
        P, areas, tri_all = P[:, cols], np.asarray(areas, float)[cols], tri_all[cols]
    n = P.shape[1]
    rows = np.repeat(np.arange(P.shape[0]), np.diff(P.indptr))
    hits = scenario_hits(P.data, rows, tri_all[P.indices], seed, union, scenarios, spread)
    blocks = []
    for s in range(scenarios):
        B = sp.csr_matrix((hits[s], P.indices.copy(), P.indptr.copy()), shape=P.shape)
        B.eliminate_zeros()
        blocks.append(B)
    A = sp.hstack(blocks, format="csr") if blocks else sp.csr_matrix((P.shape[0], 0), dtype=bool)
    areas_s = np.tile(np.asarray(areas, float) / scenarios, scenarios)
    groups_s = [(np.concatenate([idx + s * n for s in range(scenarios)]), r) for idx, r in groups]
    return A, areas_s, groups_s


def union_share(probabilities: list[np.ndarray], candidates: list[int], seed: int = 0, union: str = "independent",
                scenarios: int = SCENARIOS, spread=None) -> np.ndarray:
    """(T,) float: each triangle's covered share over the scenarios by the union of scans with
    these (T,) probabilities and candidate indices: what :func:`instance` counts for them."""
    n = len(probabilities[0]) if probabilities else 0
    covered = np.zeros((scenarios, n), bool)
    for p, c in zip(probabilities, candidates):
        units = to_units(p)
        tri = np.flatnonzero(units)
        covered[:, tri] |= scenario_hits(units[tri], np.full(len(tri), int(c)), tri, seed, union, scenarios,
                                         spread)
    return covered.mean(axis=0)
