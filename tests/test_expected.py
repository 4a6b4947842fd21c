"""Expected coverage (vpp.planning.expected) and the probability calibration behind it."""

import itertools
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

from vpp.coverage.train import calibrate_probabilities, calibrated
from vpp.planning.expected import LEVELS, instance, share, to_levels
from vpp.planning.robust import stack
from vpp.planning.setcover import group_coverage, solve


def test_levels_round_each_probability_to_the_nearest_fifth():
    p = np.array([0.0, 0.099, 0.1, 0.29, 0.3, 0.5, 0.69, 0.7, 0.9, 1.0, 1.2, -0.1])
    assert to_levels(p, 5).tolist() == [0, 0, 1, 1, 2, 3, 3, 4, 5, 5, 5, 0]
    assert share(to_levels(p, 5), 5)[5] == pytest.approx(0.6)
    assert to_levels(np.array([0.26]), 2).tolist() == [1]      # levels 0.25 and 0.75 of K = 2


def _random_levels(rng, n_c, n_t, density=0.5):
    Q = rng.integers(0, LEVELS + 1, size=(n_c, n_t)) * (rng.random((n_c, n_t)) < density)
    return Q.astype(np.uint8)


def _expected_by_hand(Q, areas, idx, chosen):
    """Σ a_i max_{j∈chosen} share(Q_ji) / Σ a_i over a face's triangles: comonotone scans."""
    if not len(chosen):
        return 0.0
    best = share(Q[list(chosen)][:, idx].max(axis=0))
    return float((areas[idx] * best).sum() / areas[idx].sum())


def test_the_instance_counts_each_face_at_its_expected_coverage():
    rng = np.random.default_rng(3)
    Q = _random_levels(rng, 6, 40)
    areas = rng.uniform(0.5, 2.0, 40)
    groups = [(np.arange(0, 25), 0.5), (np.arange(20, 40), 0.3)]      # overlapping faces count each
    A, areas_k, groups_k = instance(sp.csr_matrix(Q), areas, groups)
    assert A.shape == (6, 40 * LEVELS) and len(groups_k) == 2
    for chosen in ([], [0], [2, 5], [0, 1, 3], range(6)):
        got = group_coverage(A, areas_k, groups_k, chosen)
        want = [_expected_by_hand(Q, areas, idx, list(chosen)) if len(list(chosen)) else 0.0 for idx, _ in groups]
        assert got == pytest.approx(want, abs=1e-12)


def test_the_exact_cover_of_expected_coverage_equals_brute_force():
    """The fewest scans whose comonotone expected coverage meets each face, searched by the ILP
    on the level blocks, against every subset tried by hand on the probabilities themselves."""
    for seed in range(4):
        rng = np.random.default_rng(seed)
        n_c, n_t = 7, 30
        Q = _random_levels(rng, n_c, n_t, 0.4)
        areas = rng.uniform(0.5, 2.0, n_t)
        groups = [(np.arange(0, 15), 0.45), (np.arange(15, 30), 0.35)]
        best = None
        for k in range(1, n_c + 1):
            for sub in itertools.combinations(range(n_c), k):
                if all(_expected_by_hand(Q, areas, idx, sub) >= r - 1e-12 for idx, r in groups):
                    best = k
                    break
            if best:
                break
        A, areas_k, groups_k = instance(sp.csr_matrix(Q), areas, groups)
        res = solve(A, areas_k, groups_k, time_limit=10)
        if best is None:
            assert res.unmet
            continue
        assert len(res.chosen) == best and res.feasible
        assert all(_expected_by_hand(Q, areas, idx, res.chosen) >= r - 1e-9 for idx, r in groups)


def test_what_if_blocks_beside_an_expected_base_keep_their_own_columns():
    rng = np.random.default_rng(5)
    Q = _random_levels(rng, 4, 10)
    areas = rng.uniform(1.0, 2.0, 10)
    groups = [(np.arange(0, 6), 0.4), (np.arange(6, 10), 0.2)]
    S = [sp.csr_matrix(rng.random((4, 10)) < 0.4) for _ in range(2)]
    base = instance(sp.csr_matrix(Q), areas, groups)
    A, a, g = stack(base[0], S, base[1], base[2], areas, groups)
    assert A.shape == (4, 10 * LEVELS + 20) and len(g) == 6
    chosen = [1, 3]
    cov = group_coverage(A, a, g, chosen)
    assert cov[:2] == pytest.approx([_expected_by_hand(Q, areas, idx, chosen) for idx, _ in groups])
    for b, M in enumerate(S):
        assert cov[2 + 2 * b: 4 + 2 * b] == pytest.approx(group_coverage(M, areas, groups, chosen))
    with pytest.raises(ValueError, match="as many groups"):
        stack(base[0], S, base[1], base[2], areas, groups[:1])


def test_calibration_recovers_the_covered_frequency_of_a_known_map():
    """Labels drawn with P(covered | p) = p² (a network that overstates coverage): the fitted
    map is non-decreasing and gives p² back within sampling error; without a map, p is kept."""
    rng = np.random.default_rng(0)
    probs, samples = [], []
    for _ in range(4):
        p = rng.random(50_000)
        probs.append(p)
        samples.append(SimpleNamespace(labels=rng.random(50_000) < p ** 2))
    cal = calibrate_probabilities(probs, samples)
    assert cal["triangles"] == 200_000 and cal["scans"] == 4
    assert np.all(np.diff(cal["q"]) >= 0)
    x = np.linspace(0.05, 0.95, 19)
    assert calibrated(x, cal) == pytest.approx(x ** 2, abs=0.02)
    assert np.array_equal(calibrated(x, None), x)
    # a broken fit (the identity) would be far off in the middle
    assert abs(calibrated(np.array([0.5]), cal)[0] - 0.5) > 0.2
