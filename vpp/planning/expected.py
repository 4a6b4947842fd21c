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

**In sampled setups: the setup's spread** (``learned_objective="setups"``). A calibrated
probability is a mean over setups, and on glossy metal one scan of a face is close to all or
nothing: of the faces given a mean of 0.4–0.6, a tenth are acquired under 1 % and a tenth over 99 %
(48 twin scans of unseen poses, each its own setup, benchmarks/RESULTS.md), and 67 % of the
faces get less than their mean: a plan that just meets a face's requirement on the mean misses
it in most setups. The spread is modelled as a Gaussian copula: scan j
covers triangle i of face f when Φ(ρ·w_fj + √(1 − ρ²)·ε_ij) < p_ij, ε_ij independent, and the
face's latent w_fj = √κ·z_{f,e(j)} + √(1 − κ)·η_fj shares a part z between the scans of the face
at one exposure e (the setup's albedo and roughness move them together) and keeps a part η of
its own. Given w, a scan covers the triangle with probability Φ((Φ⁻¹(p) − ρ·w) / √(1 − ρ²))
(:func:`conditional`), whose mean over w is p again. :func:`setup_instance` draws S setups of every
face's latents (z stratified over the S, η and ε hashed) and makes each setup its own block with
its own groups: the exact set cover then meets every face's requirement in each of the S sampled
setups, as ``--robust`` meets it in each of K what-if scans, without a scan. A plan met in S
setups misses a new one with probability about 1/(S + 1) per face, and more, since the set cover
picks the plan that just meets those S: :func:`holdout_setups` checks it on setups of other draws.
ρ and κ are fitted on scans (:func:`vpp.coverage.train.fit_setup_spread`, ρ at most 0.95, which
the twin's scans reach; κ from scans of one setup, :func:`vpp.coverage.train.fit_setup_sharing`).

Between two exposures the latents are independent unless the model carries their measured
correlation (``setup_spread["exposure_correlation"]``, :func:`vpp.coverage.train.exposure_correlation_fit`):
then z_{f,e} is correlated between exposures, and η between the exposures of one robot pose, by
the correlation measured at their distance in stops (the twin's: 0.69 one stop apart, 0.19 two,
−0.40 to −0.69 three to five: a setup that darkens a face at one exposure saves it from
saturating at a far one), drawn on a fixed grid of exposures so that a scan's draws do not
depend on the scans drawn with it (:func:`setup_hits`).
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


#: Setups sampled by :func:`setup_instance` (``vpp plan --learned-setups``).
SETUPS = 10
#: Triangles of a face that stand for it in each sampled setup (S blocks of them).
SETUP_PER_FACE = 100
#: Setups of other draws on which a plan is checked (:func:`holdout_setups`): its estimate of its
#: first-time-right rate from setups it was not made with.
HOLDOUT_SETUPS = 200


def conditional(probability: np.ndarray, rho: float, w) -> np.ndarray:
    """Covered probabilities given a face's setup latent ``w`` (module docstring):
    Φ((Φ⁻¹(p) − ρ·w) / √(1 − ρ²)); unchanged for ρ = 0, and 0 and 1 kept."""
    from scipy.special import ndtr, ndtri

    p = np.clip(np.asarray(probability, float), 0.0, 1.0)
    if not 0.0 <= rho < 1.0:
        raise ValueError(f"rho must be in [0, 1), got {rho}")
    if rho == 0.0:
        return np.broadcast_to(p, np.broadcast(p, np.asarray(w, float)).shape).copy()
    with np.errstate(divide="ignore"):
        return ndtr((ndtri(p) - rho * np.asarray(w, float)) / np.sqrt(1.0 - rho * rho))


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
                  union: str = "independent", scenarios: int = SCENARIOS) -> np.ndarray:
    """(S, n) bool: whether scan ``cand[n]`` covers triangle ``tri[n]`` in each scenario, for
    probabilities ``p_units`` (uint8, :func:`to_units`)."""
    k, v = _draws(seed, cand, tri, union, scenarios)
    p = np.asarray(p_units, float) / RESOLUTION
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


def _sampled(P, areas, groups, triangles, seed: int, per_face):
    """``P`` (csr), ``areas``, ``groups`` and the columns' triangle ids with each group standing
    on at most ``per_face`` of its columns (:func:`face_sample`; None: all)."""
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
    return P, np.asarray(areas, float), groups, tri_all


def _blocks(P: sp.csr_matrix, hits: np.ndarray) -> sp.csr_matrix:
    """The boolean blocks of ``P``'s sparsity pattern, one per row of ``hits`` ((S, nnz): which
    of its non-zeros are covered in that scenario or setup), side by side."""
    blocks = []
    for h in hits:
        B = sp.csr_matrix((h, P.indices.copy(), P.indptr.copy()), shape=P.shape)
        B.eliminate_zeros()
        blocks.append(B)
    return sp.hstack(blocks, format="csr") if blocks else sp.csr_matrix((P.shape[0], 0), dtype=bool)


def instance(P: sp.spmatrix, areas: np.ndarray, groups, seed: int = 0, union: str = "independent",
             scenarios: int = SCENARIOS, triangles: np.ndarray | None = None, per_face: int | None = PER_FACE):
    """The set-cover instance of expected coverage from ``P`` (n_candidates, n_columns) uint8
    probabilities (:func:`to_units`; rows are candidate indices, column c is triangle
    ``triangles[c]``, default c, as the draws are hashed from them):
    S scenario blocks of boolean columns, areas tiled and divided by S, each group's triangles in
    every block. Its union coverage of a group is the face's expected coverage averaged over the
    scenarios, as :func:`vpp.planning.setcover.group_coverage` reports it. ``per_face``: each
    group (one face) stands on at most that many of its columns (:func:`face_sample` of their
    triangles; None: all), the others dropped from the instance."""
    P, areas, groups, tri_all = _sampled(P, areas, groups, triangles, seed, per_face)
    n = P.shape[1]
    rows = np.repeat(np.arange(P.shape[0]), np.diff(P.indptr))
    hits = scenario_hits(P.data, rows, tri_all[P.indices], seed, union, scenarios)
    A = _blocks(P, hits)
    areas_s = np.tile(np.asarray(areas, float) / scenarios, scenarios)
    groups_s = [(np.concatenate([idx + s * n for s in range(scenarios)]), r) for idx, r in groups]
    return A, areas_s, groups_s


def union_share(probabilities: list[np.ndarray], candidates: list[int], seed: int = 0, union: str = "independent",
                scenarios: int = SCENARIOS) -> np.ndarray:
    """(T,) float: each triangle's covered share over the scenarios by the union of scans with
    these (T,) probabilities and candidate indices: what :func:`instance` counts for them."""
    n = len(probabilities[0]) if probabilities else 0
    covered = np.zeros((scenarios, n), bool)
    for p, c in zip(probabilities, candidates):
        units = to_units(p)
        tri = np.flatnonzero(units)
        covered[:, tri] |= scenario_hits(units[tri], np.full(len(tri), int(c)), tri, seed, union, scenarios)
    return covered.mean(axis=0)


def pose_key(T_part_scanner) -> int:
    """A robot pose's key in the draws of :func:`setup_hits` (``views``): a hash of its pose
    rounded to 1e-6 (mm and rotation entries), the same for every exposure of it, in the set
    cover's candidates and in the plan's poses alike."""
    import hashlib

    T = np.round(np.asarray(T_part_scanner, float)[:3, :4], 6) + 0.0     # no negative zero
    return int.from_bytes(hashlib.blake2b(T.tobytes(), digest_size=7).digest(), "little")


def exposure_correlation_matrix(grid_us, stops: dict) -> np.ndarray:
    """(L, L): the correlation of a face's latent between the exposures ``grid_us`` (µs) in one
    setup, ``stops`` {stops apart: correlation} as :func:`vpp.coverage.train.fit_setup_sharing`
    measures it (``by_stops``): each pair at the rounded |log2| of its ratio, the farthest measured
    distance for farther pairs, the nearest measured one for a gap; projected onto the
    correlation matrices (eigenvalues clipped at 0, unit diagonal), as measured figures of
    separate pairs need not make one."""
    lv = np.asarray(grid_us, float)
    d = np.rint(np.abs(np.log2(lv[:, None] / lv[None, :]))).astype(int)
    known = np.array(sorted(int(k) for k in stops), int)
    if len(known) == 0:
        raise ValueError("exposure correlation: no distance measured")
    value = {int(k): float(v) for k, v in stops.items()}
    C = np.eye(len(lv))
    for i, j in zip(*np.nonzero(d)):
        C[i, j] = value[int(known[np.argmin(np.abs(known - d[i, j]))])]
    w, V = np.linalg.eigh((C + C.T) / 2)
    C = (V * np.clip(w, 0.0, None)) @ V.T
    s = np.sqrt(np.clip(np.diag(C), 1e-12, None))
    return C / s[:, None] / s[None, :]


def grid_index(levels, grid_us) -> np.ndarray:
    """Each exposure level's nearest point of ``grid_us`` in stops (clamped at its ends)."""
    g = np.log2(np.asarray(grid_us, float))
    x = np.log2(np.maximum(np.asarray(levels, float), 1e-9))
    return np.argmin(np.abs(x[:, None] - g[None, :]), axis=1)


def _root(C: np.ndarray) -> np.ndarray:
    """Symmetric square root M of a correlation matrix (M Mᵀ = C)."""
    w, V = np.linalg.eigh(C)
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


def setup_hits(p_units: np.ndarray, cand: np.ndarray, tri: np.ndarray, face: np.ndarray, level: np.ndarray,
               seed: int = 0, setups: int = SETUPS, rho: float = 0.0, kappa: float = 0.0,
               views: np.ndarray | None = None, exposure_correlation: dict | None = None) -> np.ndarray:
    """(S, n) bool: whether scan ``cand[n]`` (at exposure ``level[n]``, an integer such as its
    exposure in µs) covers triangle ``tri[n]`` of face ``face[n]`` in each of S sampled setups
    (module docstring): z per (setup, face, exposure) stratified over the S setups, η per (setup,
    face, scan) and ε per (scan, triangle) hashed, so that each draw is a function of its keys and
    the seed only.

    With ``exposure_correlation`` (``{"stops": {stops apart: correlation}, "grid_us": [...]}``,
    the model's measured ``setup_spread["exposure_correlation"]``) a face's latents at two
    exposures are no longer independent: z of (face, exposure) correlated between the exposures
    by :func:`exposure_correlation_matrix`, and η per (setup, face, robot pose ``views[n]``,
    exposure) correlated in the same way between the exposures of one robot pose (two exposures
    one stop apart see a face darkened or saturated together, three stops apart the one is what
    saves the other). ``views``: each scan's robot pose (:func:`pose_key`), required then."""
    from scipy.special import ndtri

    if not 0.0 <= kappa <= 1.0:
        raise ValueError(f"kappa must be in [0, 1], got {kappa}")
    cand, tri = np.asarray(cand, np.int64), np.asarray(tri, np.int64)
    face, level = np.asarray(face, np.int64), np.asarray(level, np.int64)
    if exposure_correlation:
        if views is None:
            raise ValueError("exposure_correlation needs each scan's robot pose (views)")
        return _correlated_hits(p_units, cand, tri, face, level, np.asarray(views, np.int64), seed, setups,
                                rho, kappa, exposure_correlation)
    k, v = _draws(seed, cand, tri, "independent", setups)
    _, at, Z = _stratified_z(seed, face, level, setups)                         # (keys, S)
    p = np.asarray(p_units, float) / RESOLUTION
    out = np.empty((setups, len(p)), bool)
    for s in range(setups):
        z = Z[at, s]
        eta = ndtri(np.clip(_draws(seed + 0xE7A000 + 7919 * s, cand, face, "independent", setups)[1], 1e-12, 1 - 1e-12))
        w = np.sqrt(kappa) * z + np.sqrt(1.0 - kappa) * eta
        out[s] = ((s + k) % setups + v) / setups < conditional(p, rho, w)
    return out


def _stratified_z(seed: int, face: np.ndarray, level: np.ndarray, setups: int):
    """(keys (2, K) of (face, level), at (n,) each entry's key, Z (K, S)): z per (face, exposure),
    for each key a random permutation of the S strata (not a cyclic shift, which would tie the
    few faces' latents to one another) and a hashed position within each stratum."""
    from scipy.special import ndtri

    keys, at = np.unique(np.stack([face, level]), axis=1, return_inverse=True)
    at = np.asarray(at).reshape(-1)
    s_idx = np.arange(setups, dtype=np.int64)
    rank_h, pos_h = _draws(seed + 0x5A5A5A, keys[1][:, None] + 0 * s_idx, keys[0][:, None] * setups + s_idx,
                           "independent", 1 << 30)
    strata = np.argsort(np.argsort(rank_h, axis=1, kind="stable"), axis=1, kind="stable")
    return keys, at, ndtri(np.clip((strata + pos_h) / setups, 1e-12, 1 - 1e-12))


def _correlated_hits(p_units, cand, tri, face, level, views, seed, setups, rho, kappa, correlation):
    """:func:`setup_hits` with a face's latents correlated between exposures (its docstring): the
    latents drawn on the fixed exposure grid ``correlation["grid_us"]`` (each level at its
    nearest grid point), so that a scan's draws do not depend on which other exposures are drawn
    with it (the set cover's candidates and the plan's poses get the same)."""
    from scipy.special import ndtri

    grid = np.unique(np.asarray(correlation["grid_us"], float))
    M = _root(exposure_correlation_matrix(grid, correlation["stops"]))
    G = len(grid)
    gi = grid_index(level, grid)
    k, v = _draws(seed, cand, tri, "independent", setups)
    # z per (face, grid exposure), stratified, mixed over the grid
    fu, f_at = np.unique(face, return_inverse=True)
    f_at = np.asarray(f_at).reshape(-1)
    fk = np.repeat(fu, G)
    gk = np.tile(np.rint(grid).astype(np.int64), len(fu))
    _, at, Z0 = _stratified_z(seed, fk, gk, setups)
    # _stratified_z's keys are sorted (face, level): the rows of face f are f's G grid points in order
    Z = np.einsum("gh,fhs->fgs", M, Z0.reshape(len(fu), G, setups))            # (faces, G, S)
    # η per (robot pose, face, grid exposure), mixed over the grid
    pf, p_at = np.unique(np.stack([views, face]), axis=1, return_inverse=True)
    p_at = np.asarray(p_at).reshape(-1)
    key_c = ((np.repeat(pf[0], G) * 1_000_003 + np.tile(np.arange(G), pf.shape[1])) & 0x7FFFFFFFFFFFFFFF)
    key_f = np.repeat(pf[1], G)
    p = np.asarray(p_units, float) / RESOLUTION
    out = np.empty((setups, len(p)), bool)
    for s in range(setups):
        eta0 = ndtri(np.clip(_draws(seed + 0xE7A000 + 7919 * s, key_c, key_f, "independent", setups)[1],
                             1e-12, 1 - 1e-12)).reshape(-1, G)
        eta = eta0 @ M.T                                                          # (pose-faces, G)
        w = np.sqrt(kappa) * Z[f_at, gi, s] + np.sqrt(1.0 - kappa) * eta[p_at, gi]
        out[s] = ((s + k) % setups + v) / setups < conditional(p, rho, w)
    return out


def setup_instance(P: sp.spmatrix, areas: np.ndarray, groups, levels: np.ndarray, rho: float, kappa: float,
                   seed: int = 0, setups: int = SETUPS, triangles: np.ndarray | None = None,
                   per_face: int | None = PER_FACE, faces=None, views=None, exposure_correlation: dict | None = None):
    """The set-cover instance of S sampled setups (module docstring) from ``P`` (n_candidates,
    n_columns) uint8 probabilities, as :func:`instance` takes it, and ``levels`` (n_candidates,)
    each candidate's exposure level: S blocks of boolean columns, the groups repeated in each
    block with their columns offset (setup-major, the layout of :func:`vpp.planning.robust.stack`),
    so that a face's requirement must hold in every setup. ``faces``: the key of each group in
    the draws (its face id; default its index). ``views`` (n_candidates,) each candidate's robot
    pose (:func:`pose_key`) and ``exposure_correlation``: as :func:`setup_hits` takes them."""
    P, areas, groups, tri_all = _sampled(P, areas, groups, triangles, seed, per_face)
    n = P.shape[1]
    key = np.full(n, -1, np.int64)
    for g, (idx, _) in enumerate(groups):
        key[idx] = g if faces is None else int(faces[g])
    rows = np.repeat(np.arange(P.shape[0]), np.diff(P.indptr))
    hits = setup_hits(P.data, rows, tri_all[P.indices], key[P.indices], np.asarray(levels, np.int64)[rows],
                      seed, setups, rho, kappa, None if views is None else np.asarray(views, np.int64)[rows],
                      exposure_correlation)
    A = _blocks(P, hits)
    return A, np.tile(areas, setups), [(idx + s * n, r) for s in range(setups) for idx, r in groups]


def setup_covered(probabilities: list[np.ndarray], candidates: list[int], levels: list[int], faces: np.ndarray,
                  seed: int = 0, setups: int = SETUPS, rho: float = 0.0, kappa: float = 0.0,
                  views: list[int] | None = None, exposure_correlation: dict | None = None) -> np.ndarray:
    """(S, T) bool: the triangles the union of scans with these (T,) probabilities, candidate
    indices and exposure levels (and robot poses ``views``, :func:`pose_key`) covers in each
    sampled setup, ``faces`` every triangle's draw key (face id): what :func:`setup_instance`
    counts for them."""
    n = len(faces)
    covered = np.zeros((setups, n), bool)
    # a scan's draws do not depend on the scans drawn with it (setup_hits): one at a time
    for j, (p, c, lv) in enumerate(zip(probabilities, candidates, levels)):
        units = to_units(p)
        tri = np.flatnonzero(units)
        covered[:, tri] |= setup_hits(units[tri], np.full(len(tri), int(c)), tri, np.asarray(faces)[tri],
                                      np.full(len(tri), int(lv)), seed, setups, rho, kappa,
                                      None if views is None else np.full(len(tri), int(views[j])),
                                      exposure_correlation)
    return covered


def face_setup_shares(covered: np.ndarray, faces: np.ndarray, areas: np.ndarray, within=None,
                      which=None) -> dict:
    """{face: (S,) its covered share in each setup} from ``covered`` ((S, T) bool,
    :func:`setup_covered`), each face's share over its triangles in ``within`` (default all) by
    area; ``which``: those faces (default every face of ``faces``), a face with no triangle in
    ``within`` left out."""
    faces = np.asarray(faces)
    within = np.ones(len(faces), bool) if within is None else np.asarray(within, bool)
    out = {}
    for f in (np.unique(faces) if which is None else which):
        m = (faces == f) & within
        if m.any() and areas[m].sum() > 0:
            out[int(f)] = covered[:, m] @ areas[m] / areas[m].sum()
    return out


def holdout_setups(probabilities: list[np.ndarray], candidates: list[int], levels: list[int], faces: np.ndarray,
               areas: np.ndarray, requirements: dict, within: np.ndarray, seed: int, setups: int = HOLDOUT_SETUPS,
               rho: float = 0.0, kappa: float = 0.0, views: list[int] | None = None,
               exposure_correlation: dict | None = None) -> dict:
    """A plan's scans (their (T,) probabilities, candidate keys and exposure levels) checked in
    ``setups`` sampled setups of the draws of ``seed``: per face of ``requirements`` ({face:
    required share}, each face's share over its triangles in ``within``), the share of the setups
    that give it its requirement, and the share that give every face its own (the plan's
    first-time-right estimate under the model)."""
    within = np.asarray(within, bool)
    cov = setup_covered([np.asarray(p, float) * within for p in probabilities], candidates, levels, faces, seed,
                        setups, rho, kappa, views, exposure_correlation)
    shares = face_setup_shares(cov, faces, areas, within, sorted(requirements))
    ok = np.ones(setups, bool)
    per = {}
    for f, share in shares.items():
        met = share + 1e-9 >= requirements[f]
        per[str(f)] = float(met.mean())
        ok &= met
    return {"setups": int(setups), "seed": int(seed), "met": float(ok.mean()), "faces": per}
