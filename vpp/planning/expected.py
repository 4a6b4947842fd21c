"""Expected coverage: the learned model's probabilities as the planner's objective.

3DSCP-Net gives each visible triangle of a scan a covered probability. Thresholding it (covered
when p ≥ 0.5) and taking the union over the chosen scans is wrong in both directions on glossy
metal, as the reality twin's executions measured (``benchmarks/expected_coverage.py``): a face
the network gives p ≈ 0.2 everywhere (a vertical side that glints in places no one can say in
advance) counts as not covered at all, though about a fifth of it is acquired; a face given
p ≈ 0.6–0.7 everywhere counts as fully covered, though a third of it is missed. With
``learned_objective="expected"`` the planner counts instead the *expected* covered share of each
face, from probabilities calibrated on validation scans (:func:`vpp.coverage.train.calibrate_probabilities`).

**The union of several scans.** The scans of one execution share its setup (the part's batch of
material, its tool marks, the room, the optics), so their outcomes are positively correlated: a
face that is dull today is dull in every pose. Independence (1 − Π(1 − p)) would let five views
of p = 0.2 promise 67 % of a face that the twin acquires a fifth of. The planner takes the
strongest positive dependence instead (comonotone outcomes): triangle i is then covered by a set
S of scans with probability max_{j∈S} p_ij, a lower bound on the union's probability under any
dependence, and the face's expected coverage is Σ_i a_i max_{j∈S} p_ij / Σ_i a_i.

**As a set cover.** E[max_j p_ij] = ∫₀¹ 1[max_j p_ij ≥ τ] dτ; on K levels τ_k = (k − ½)/K it is
(1/K) Σ_k 1[some chosen j has p_ij ≥ τ_k]: the union coverage of K thresholded matrices, each
triangle's area split K ways. That is the exact set cover of :mod:`vpp.planning.setcover` on K
blocks of columns (:func:`instance`): its reduction, core, bounds and one-set-per-pose constraint
all apply unchanged, and the model is exact for the quantised probabilities (each triangle's p
rounded to the nearest multiple of 1/K). :data:`LEVELS` = 5: ±0.1 per triangle, averaging out
over a face.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

#: Probability levels of the expected-coverage set cover (see the module docstring).
LEVELS = 5


def to_levels(probability: np.ndarray, levels: int = LEVELS) -> np.ndarray:
    """(T,) uint8: how many of the levels τ_k = (k − ½)/K, k = 1..K, each probability reaches
    (its value rounded to the nearest multiple of 1/K, in units of 1/K)."""
    p = np.clip(np.asarray(probability, float), 0.0, 1.0)
    return np.floor(p * levels + 0.5).astype(np.uint8)


def share(level: np.ndarray, levels: int = LEVELS) -> np.ndarray:
    """The expected covered share of triangles at these levels (:func:`to_levels`): level / K."""
    return np.asarray(level, float) / levels


def instance(Q: sp.spmatrix, areas: np.ndarray, groups, levels: int = LEVELS):
    """The set-cover instance of expected coverage from ``Q`` (n_candidates, n_triangles) uint8
    levels: columns ``[Q ≥ 1 | Q ≥ 2 | … | Q ≥ K]``, areas tiled and divided by K, each group's
    triangles in every block. Its union coverage of a group is the face's expected coverage under
    comonotone scans (module docstring), as :func:`vpp.planning.setcover.group_coverage` reports it."""
    Q = sp.csr_matrix(Q)
    n = Q.shape[1]
    blocks = []
    for k in range(1, levels + 1):
        B = Q.copy()
        B.data = (B.data >= k)
        B.eliminate_zeros()
        blocks.append(B.astype(bool))
    A = sp.hstack(blocks, format="csr") if blocks else sp.csr_matrix((Q.shape[0], 0), dtype=bool)
    areas_k = np.tile(np.asarray(areas, float) / levels, levels)
    groups_k = [(np.concatenate([np.asarray(idx, np.int64) + k * n for k in range(levels)]), r) for idx, r in groups]
    return A, areas_k, groups_k
