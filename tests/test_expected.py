"""Expected coverage (vpp.planning.expected) and the probability calibration behind it."""

import itertools
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

from vpp.coverage.train import calibrate_probabilities, calibrated, fit_setup_sharing, fit_setup_spread
from vpp.planning.expected import (SCENARIOS, conditional, face_sample, instance, sampled_mask, scenario_hits,
                                   holdout_setups, setup_covered, setup_hits, setup_instance, to_units, union_share)
from vpp.planning.robust import stack
from vpp.planning.setcover import group_coverage, solve


def test_probabilities_are_stored_in_units_of_a_250th():
    p = np.array([0.0, 0.001, 0.002, 0.5, 0.999, 1.0, 1.3, -0.2])
    assert to_units(p).tolist() == [0, 0, 0, 125, 250, 250, 250, 0]


def test_each_scan_covers_a_triangle_in_its_share_of_the_scenarios():
    """Stratified draws: over the S scenarios a scan covers a triangle of probability p in
    floor(S·p) or ceil(S·p) of them, never more or fewer."""
    rng = np.random.default_rng(0)
    units = rng.integers(0, 251, 5000).astype(np.uint8)
    hits = scenario_hits(units, rng.integers(0, 40, 5000), np.arange(5000), seed=3)
    n = hits.sum(axis=0)
    sp_ = units / 250 * SCENARIOS
    assert np.all((n >= np.floor(sp_ - 1e-9)) & (n <= np.ceil(sp_ + 1e-9)))
    assert abs(n.mean() / SCENARIOS - (units / 250).mean()) < 0.01


@pytest.mark.parametrize("union,both", [("independent", 0.5 * 0.4), ("comonotone", 0.4)])
def test_two_scans_outcomes_are_independent_or_go_together(union, both):
    """Two scans of p = 0.5 and 0.4 on 40 000 triangles: the share of (triangle, scenario) pairs
    covered by both is p₁p₂ = 0.20 when independent, min = 0.40 when comonotone; either way
    the union's expected share is what the rule says, 1 − 0.5·0.6 or 0.5."""
    n = 40_000
    tri = np.arange(n)
    a = scenario_hits(np.full(n, 125, np.uint8), np.zeros(n, np.int64), tri, seed=1, union=union)
    b = scenario_hits(np.full(n, 100, np.uint8), np.ones(n, np.int64), tri, seed=1, union=union)
    assert (a & b).mean() == pytest.approx(both, abs=0.01)
    u = union_share([np.full(n, 0.5), np.full(n, 0.4)], [0, 1], seed=1, union=union)
    assert u.mean() == pytest.approx(1 - 0.5 * 0.6 if union == "independent" else 0.5, abs=0.01)
    with pytest.raises(ValueError, match="union"):
        scenario_hits(np.full(3, 1, np.uint8), np.zeros(3, np.int64), np.arange(3), union="mean")


def _random_probs(rng, n_c, n_t, density=0.5):
    return rng.random((n_c, n_t)) * (rng.random((n_c, n_t)) < density)


def _expected_by_hand(probs, areas, idx, chosen, seed=0, triangles=None):
    """A face's covered share over the scenarios by ``chosen``, from union_share (what the
    report shows), against which the instance's group coverage is checked."""
    if not len(chosen):
        return 0.0
    n = probs.shape[1]
    tri = np.arange(n) if triangles is None else triangles
    full = [np.zeros(tri.max() + 1) for _ in chosen]
    for f, j in zip(full, chosen):
        f[tri] = probs[j]
    u = union_share(full, list(chosen), seed=seed)[tri]
    return float((areas[idx] * u[idx]).sum() / areas[idx].sum())


def test_the_instance_counts_each_face_as_the_report_does():
    rng = np.random.default_rng(3)
    probs = _random_probs(rng, 6, 40)
    areas = rng.uniform(0.5, 2.0, 40)
    groups = [(np.arange(0, 25), 0.5), (np.arange(20, 40), 0.3)]      # overlapping faces count each
    tri = np.arange(100, 140)                                            # columns are these triangles
    A, areas_s, groups_s = instance(sp.csr_matrix(to_units(probs)), areas, groups, seed=4, triangles=tri,
                                    per_face=None)
    assert A.shape == (6, 40 * SCENARIOS) and len(groups_s) == 2
    for chosen in ([], [0], [2, 5], [0, 1, 3], list(range(6))):
        got = group_coverage(A, areas_s, groups_s, chosen)
        want = [_expected_by_hand(probs, areas, idx, chosen, seed=4, triangles=tri) for idx, _ in groups]
        assert got == pytest.approx(want, abs=1e-12)
    # and it is the expected coverage under independence, up to the sampling of 8 scenarios
    exact = 1 - np.prod(1 - probs, axis=0)
    g = group_coverage(A, areas_s, groups_s, range(6))[0]
    assert g == pytest.approx((areas[:25] * exact[:25]).sum() / areas[:25].sum(), abs=0.05)


def test_the_exact_cover_of_expected_coverage_equals_brute_force():
    """The fewest scans whose expected coverage (over the scenarios) meets each face, searched
    by the ILP on the scenario blocks, against every subset tried by hand."""
    for seed in range(4):
        rng = np.random.default_rng(seed)
        n_c, n_t = 7, 30
        probs = _random_probs(rng, n_c, n_t, 0.4)
        areas = rng.uniform(0.5, 2.0, n_t)
        groups = [(np.arange(0, 15), 0.45), (np.arange(15, 30), 0.35)]
        best = None
        for k in range(1, n_c + 1):
            for sub in itertools.combinations(range(n_c), k):
                if all(_expected_by_hand(probs, areas, idx, sub) >= r - 1e-12 for idx, r in groups):
                    best = k
                    break
            if best:
                break
        A, areas_s, groups_s = instance(sp.csr_matrix(to_units(probs)), areas, groups)
        res = solve(A, areas_s, groups_s, time_limit=10)
        if best is None:
            assert res.unmet
            continue
        assert len(res.chosen) == best and res.feasible
        assert all(_expected_by_hand(probs, areas, idx, res.chosen) >= r - 1e-9 for idx, r in groups)


def test_what_if_blocks_beside_an_expected_base_keep_their_own_columns():
    rng = np.random.default_rng(5)
    probs = _random_probs(rng, 4, 10)
    areas = rng.uniform(1.0, 2.0, 10)
    groups = [(np.arange(0, 6), 0.4), (np.arange(6, 10), 0.2)]
    S = [sp.csr_matrix(rng.random((4, 10)) < 0.4) for _ in range(2)]
    base = instance(sp.csr_matrix(to_units(probs)), areas, groups)
    A, a, g = stack(base[0], S, base[1], base[2], areas, groups)
    assert A.shape == (4, 10 * SCENARIOS + 20) and len(g) == 6
    chosen = [1, 3]
    cov = group_coverage(A, a, g, chosen)
    assert cov[:2] == pytest.approx([_expected_by_hand(probs, areas, idx, chosen) for idx, _ in groups])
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
    assert cal["triangles"] == 200_000 and cal["scans"] == 4 and sum(cal["n"]) == 200_000
    assert np.all(np.diff(cal["q"]) >= 0)
    # isotonic regression keeps the weighted mean: the map's mean over the triangles is their covered share
    covered = np.mean(np.concatenate([s.labels for s in samples]))
    assert np.dot(cal["n"], cal["q"]) / 200_000 == pytest.approx(covered, abs=1e-9)
    x = np.linspace(0.05, 0.95, 19)
    assert calibrated(x, cal) == pytest.approx(x ** 2, abs=0.02)
    assert np.array_equal(calibrated(x, None), x)
    # a broken fit (the identity) would be far off in the middle
    assert abs(calibrated(np.array([0.5]), cal)[0] - 0.5) > 0.2


def test_each_face_stands_on_a_sample_of_its_triangles():
    """A face of 1 000 triangles is represented by 400 of them, the same ones for the set cover
    and for the report (sampled_mask), and its coverage estimated on them is within 0.05 of the
    whole face's (shares spread uniformly over [0, 1]: the estimator's error ~0.3/√400)."""
    rng = np.random.default_rng(2)
    n = 1000
    tri = np.arange(5000, 5000 + n)
    pos = face_sample(tri, seed=1, per_face=400)
    assert len(pos) == 400 and np.all(np.diff(pos) > 0)
    assert np.array_equal(pos, face_sample(tri, seed=1, per_face=400))
    assert not np.array_equal(pos, face_sample(tri, seed=2, per_face=400))
    assert len(face_sample(tri[:300], seed=1, per_face=400)) == 300          # small faces whole
    faces = np.zeros(6000, np.int64)
    faces[tri] = 7
    mask = np.zeros(6000, bool)
    mask[tri] = True
    assert np.array_equal(np.flatnonzero(sampled_mask(faces, mask, seed=1, per_face=400)), tri[pos])
    probs = rng.random((3, n))
    areas = rng.uniform(0.5, 1.5, n)
    A, a, g = instance(sp.csr_matrix(to_units(probs)), areas, [(np.arange(n), 0.5)], seed=1, triangles=tri,
                       per_face=400)
    assert A.shape[1] == 400 * SCENARIOS
    whole = _expected_by_hand(probs, areas, np.arange(n), [0, 1, 2], seed=1, triangles=tri)
    part = group_coverage(A, a, g, [0, 1, 2])[0]
    assert part == pytest.approx(whole, abs=0.05) and part != whole


def _copula_faces(rho, faces=400, n=200, seed=0):
    """Faces of a scan with its own setup, drawn from the Gaussian copula of the planner's setup
    spread: triangle i covered when Φ(ρ·z + √(1 − ρ²)·ε_i) < p_i, one z per face."""
    from scipy.special import ndtr

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(faces):
        p = rng.uniform(0.05, 0.95, n)
        y = ndtr(rho * rng.standard_normal() + np.sqrt(1 - rho * rho) * rng.standard_normal(n)) < p
        out.append((p, y.astype(float), rng.uniform(0.5, 1.5, n)))
    return out


def test_the_conditional_probability_keeps_the_mean_and_is_the_copulas():
    """Over w ~ N(0, 1) the conditional probability Φ((Φ⁻¹p − ρw)/√(1 − ρ²)) averages back to p
    (Gauss–Hermite, 60 nodes); at a given w it is what a brute-force draw of the copula covers;
    it falls as w grows, and ρ = 0, p = 0 and p = 1 are left as they are."""
    from scipy.special import ndtr

    p = np.array([0.0, 0.02, 0.2, 0.5, 0.8, 0.99, 1.0])
    x, wt = np.polynomial.hermite_e.hermegauss(60)
    rho = 0.6
    mean = sum(wi * conditional(p, rho, xi) for xi, wi in zip(x, wt)) / wt.sum()
    np.testing.assert_allclose(mean, p, atol=1e-9)
    at = conditional(p, rho, 1.3)
    e = np.random.default_rng(1).standard_normal((200_000, 1))
    brute = (ndtr(rho * 1.3 + np.sqrt(1 - rho ** 2) * e) < p[None, :]).mean(axis=0)
    np.testing.assert_allclose(at, brute, atol=0.004)
    assert np.all(conditional(p, rho, 2.0)[1:-1] < at[1:-1]) and np.all(at[1:-1] < p[1:-1])
    assert at[[0, -1]].tolist() == [0.0, 1.0]
    np.testing.assert_array_equal(conditional(p, 0.0, 1.3), p)


def test_sampled_setups_keep_each_scans_mean_and_share_the_latent_by_kappa():
    """Over 200 sampled setups one scan covers each face's triangles in their mean probability's
    share (within 0.02); two scans of a face at one exposure move together across the setups
    with κ = 1 (face shares correlated > 0.8) and hardly with κ = 0 (< 0.3); at two exposures
    their latents are independent whatever κ."""
    rng = np.random.default_rng(2)
    n = 300
    p = rng.uniform(0.2, 0.8, n)
    units = to_units(p)
    tri = np.arange(n)
    face = np.repeat([7, 8], n // 2)

    def shares(kappa, levels=(1000, 1000)):
        h = [setup_hits(units, np.full(n, c), tri, face, np.full(n, lv), seed=5, setups=200, rho=0.9, kappa=kappa)
             for c, lv in zip((3, 4), levels)]
        return [x[:, face == 7].mean(axis=1) for x in h]

    a, b = shares(1.0)
    assert abs(a.mean() - p[face == 7].mean()) < 0.02 and abs(b.mean() - p[face == 7].mean()) < 0.02
    assert np.corrcoef(a, b)[0, 1] > 0.8
    assert abs(np.corrcoef(*shares(0.0))[0, 1]) < 0.3
    assert abs(np.corrcoef(*shares(1.0, (1000, 4000)))[0, 1]) < 0.3


@pytest.mark.parametrize("correlated", [False, True])
def test_a_setups_instance_needs_each_face_in_every_setup_as_the_report_counts(correlated):
    """setup_instance: S blocks with the groups repeated per block; each block's coverage of a
    group is what setup_covered (the report) gives for that setup, and the exact set cover on it
    meets every face in every setup (brute force over all candidate subsets finds no smaller);
    the same with the latents correlated between exposures (the candidates in three robot
    poses of two exposures each)."""
    rng = np.random.default_rng(4)
    T, C, S = 40, 6, 4
    P = sp.csr_matrix(rng.integers(60, 251, (C, T)) * (rng.random((C, T)) < 0.7)).astype(np.uint8)
    areas = rng.uniform(0.5, 1.5, T)
    groups = [(np.arange(0, 20), 0.6), (np.arange(20, 40), 0.3)]
    faces = np.repeat([11, 12], 20)
    levels = np.array([250, 1000, 1000, 4000, 4000, 16000])
    views = np.array([101, 101, 202, 202, 303, 303])
    corr = dict(views=views, exposure_correlation=EXPO_CORR) if correlated else {}
    A, a, g = setup_instance(P, areas, groups, levels, 0.8, 0.5, seed=2, setups=S, per_face=None, faces=[11, 12],
                             **corr)
    assert A.shape == (C, S * T) and len(g) == S * len(groups)
    sel = [0, 2, 3]
    cov = group_coverage(A, a, g, sel).reshape(S, -1)
    rep = setup_covered([P[j].toarray()[0] / 250 for j in sel], sel, levels[sel].tolist(), faces, seed=2, setups=S,
                        rho=0.8, kappa=0.5, **({"views": views[sel].tolist(), "exposure_correlation": EXPO_CORR}
                                              if correlated else {}))
    want = [[float(areas[idx] @ rep[s, idx] / areas[idx].sum()) for idx, _ in groups] for s in range(S)]
    np.testing.assert_allclose(cov, want, atol=1e-12)
    res = solve(A, a, g, time_limit=10)
    ok = lambda sub: np.all(group_coverage(A, a, g, list(sub)) >= np.array([r for _, r in g]) - 1e-9)  # noqa: E731
    feasible = [sub for k in range(1, C + 1) for sub in itertools.combinations(range(C), k) if ok(sub)]
    assert ok(res.chosen) and len(res.chosen) == min(len(x) for x in feasible)


@pytest.mark.parametrize("rho", [0.0, 0.6])
def test_the_setup_spread_fit_recovers_the_copulas_rho(rho):
    """Faces drawn from the copula with a known ρ: the fit finds it (within 0.05; with ρ = 0 the
    200 triangles' own sampling noise reads as a little spread, under 0.2), and at the fitted ρ
    the faces fall below each quantile's share as often as its level says."""
    fit = fit_setup_spread(_copula_faces(rho))
    if rho:
        assert fit["rho"] == pytest.approx(rho, abs=0.05)
    else:
        assert fit["rho"] < 0.2
    np.testing.assert_allclose(fit["below"], 1 - np.array(fit["levels"]), atol=0.04)
    # without the spread every quantile is the mean: about half the faces fall below each
    assert fit["below_without_spread"][-1] > 0.3


def test_the_setup_sharing_fit_recovers_kappa():
    """Faces of one setup seen from 4 poses at one exposure, their latents sharing κ = 0.5: the
    quadrant fit finds κ within 0.1; from scans of independent setups (κ = 0) it finds under 0.1."""
    from scipy.special import ndtr

    def pairs(kappa, rho=0.9, groups=300, poses=4, n=100, seed=0):
        rng = np.random.default_rng(seed)
        out = []
        for g in range(groups):
            z = rng.standard_normal()
            for k in range(poses):
                w = np.sqrt(kappa) * z + np.sqrt(1 - kappa) * rng.standard_normal()
                p = rng.uniform(0.1, 0.9, n)
                y = ndtr(rho * w + np.sqrt(1 - rho * rho) * rng.standard_normal(n)) < p
                out.append((p, y.astype(float), np.ones(n), (f"d{g % 3}", g, (float(k), 0.0, 0.0), 1000)))
        return out

    assert fit_setup_sharing(pairs(0.5), 0.9)["kappa"] == pytest.approx(0.5, abs=0.1)
    assert fit_setup_sharing(pairs(0.0), 0.9)["kappa"] < 0.1


def test_the_setup_sharing_fit_between_exposures_by_stops():
    """Faces of one setup seen from one pose at 1000, 2000, 4000 and 8000 µs, their latents
    correlated 0.6 one stop apart, 0.2 two stops apart, 0 three: the fit between exposures finds
    each distance's correlation within 0.1, and the pooled figure lies between them."""
    from scipy.special import ndtr

    C = np.array([[1.0, 0.6, 0.2, 0.0], [0.6, 1.0, 0.6, 0.2], [0.2, 0.6, 1.0, 0.6], [0.0, 0.2, 0.6, 1.0]])
    L = np.linalg.cholesky(C)
    rng = np.random.default_rng(1)
    rho, n, out = 0.9, 100, []
    for g in range(600):
        w = L @ rng.standard_normal(4)
        for e, wk in zip((1000, 2000, 4000, 8000), w):
            p = rng.uniform(0.1, 0.9, n)
            y = ndtr(rho * wk + np.sqrt(1 - rho * rho) * rng.standard_normal(n)) < p
            out.append((p, y.astype(float), np.ones(n), (f"d{g % 3}", g, (0.0, 0.0, 0.0), e)))
    fit = fit_setup_sharing(out, rho, between="exposures")
    assert sorted(fit["by_stops"]) == [1, 2, 3]
    for d, want in ((1, 0.6), (2, 0.2), (3, 0.0)):
        assert fit["by_stops"][d]["correlation"] == pytest.approx(want, abs=0.1), d
    assert fit["by_stops"][1]["pairs"] == 3 * 600 and fit["pairs"] == 6 * 600
    assert fit["by_stops"][3]["correlation"] < fit["correlation"] < fit["by_stops"][1]["correlation"]
    # as vpp calibrate stores it: the grid one stop a step over these and the planner's exposures
    from vpp.coverage.train import exposure_correlation_fit

    ec = exposure_correlation_fit(out, rho)
    assert ec["grid_us"] == [250.0 * 2 ** i for i in range(7)] and set(ec["stops"]) == {"1", "2", "3"}
    assert ec["stops"]["1"] == pytest.approx(fit["by_stops"][1]["correlation"], abs=1e-4)
    assert exposure_correlation_fit([q for q in out if q[3][3] == 1000], rho) is None   # one exposure



def test_a_plan_checked_in_held_out_setups_meets_a_face_as_its_spread_says():
    """holdout_setups: one scan of a face of 2000 triangles at p = 0.5. Without spread (ρ = 0) every
    setup gives it about half (0.45 met everywhere, 0.55 nowhere); with ρ = 0.9 and the face's
    latent its own, the share of setups giving it at least the share at latent w is Φ(w)-like:
    the share at w = 0 (the median, 0.5) is met in about half of 400 setups."""
    n = 2000
    faces = np.full(n, 3)
    areas = np.ones(n)
    p = [np.full(n, 0.5)]
    within = np.ones(n, bool)
    flat = [holdout_setups(p, [1], [1000], faces, areas, {3: r}, within, seed=1, setups=50)["met"] for r in (0.45, 0.55)]
    assert flat == [1.0, 0.0]
    spread = holdout_setups(p, [1], [1000], faces, areas, {3: 0.5}, within, seed=1, setups=400, rho=0.9, kappa=0.5)
    assert 0.4 < spread["met"] < 0.6 and spread["faces"] == {"3": spread["met"]}


EXPO_CORR = {"stops": {1: 0.7, 2: 0.2, 3: -0.4}, "grid_us": [1000.0, 2000.0, 4000.0, 8000.0]}


def test_correlated_exposures_keep_each_scans_mean_and_the_fitted_correlation():
    """Draws with a face's latents correlated between exposures (setup_hits' exposure_correlation):
    every scan still covers each triangle with its probability on average over the setups, and
    the quadrant fit between exposures of one pose (fit_setup_sharing, as vpp calibrate runs it on
    twin scans) finds the correlation each distance was drawn with, within 0.1; without it the
    exposures are independent (correlation under 0.1)."""
    from vpp.planning.expected import pose_key

    S, n, faces, rho, kappa = 400, 60, 8, 0.95, 0.5
    levels = (1000, 2000, 4000, 8000)
    view = pose_key(np.eye(4))
    tri = np.arange(faces * n)
    face = tri // n
    p = np.full(len(tri), 0.5)
    units = to_units(p)
    cand, lv = np.concatenate([np.full(len(tri), c) for c in range(4)]), np.repeat(levels, len(tri))
    args = (np.tile(units, 4), cand, np.tile(tri, 4), np.tile(face, 4), lv)
    for corr, want in ((EXPO_CORR, {1: 0.7, 2: 0.2, 3: -0.4}), (None, {1: 0.0, 2: 0.0, 3: 0.0})):
        h = setup_hits(*args, seed=3, setups=S, rho=rho, kappa=kappa, views=np.full(len(cand), view),
                       exposure_correlation=corr)
        np.testing.assert_allclose(h.mean(axis=0).reshape(4, -1).mean(axis=1), 0.5, atol=0.03)
        pairs = []
        for s in range(S):
            for c, e in enumerate(levels):
                for f in range(faces):
                    m = slice(c * len(tri) + f * n, c * len(tri) + (f + 1) * n)
                    pairs.append((p[:n], h[s, m].astype(float), np.ones(n), (f"s{s}", f, (0.0, 0.0, 0.0), e)))
        fit = fit_setup_sharing(pairs, rho, between="exposures")
        for d, r in want.items():
            assert fit["by_stops"][d]["correlation"] == pytest.approx(r, abs=0.1), (corr is None, d)


def test_correlated_draws_of_a_scan_do_not_depend_on_the_others_drawn_with_it():
    """The set cover draws every candidate at once, the plan's report only its poses: a scan's
    draws must be the same either way (the latents live on the fixed exposure grid)."""
    from vpp.planning.expected import pose_key

    rng = np.random.default_rng(0)
    tri = np.arange(300)
    face = tri // 50
    p_units = to_units(rng.uniform(0.05, 0.95, len(tri)))
    views = [pose_key(np.diag([1.0, 1.0, 1.0, 1.0])), pose_key(np.diag([1.0, -1.0, -1.0, 1.0]))]
    scans = [(0, 1000, views[0]), (1, 4000, views[0]), (2, 2000, views[1]), (3, 8000, views[1])]
    every = setup_covered([p_units / 250.0] * 4, [c for c, _, _ in scans], [e for _, e, _ in scans], face, seed=2,
                          setups=30, rho=0.9, kappa=0.4, views=[v for *_, v in scans],
                          exposure_correlation=EXPO_CORR)
    n = len(tri)
    at_once = setup_hits(np.tile(p_units, 4), np.repeat([c for c, _, _ in scans], n), np.tile(tri, 4),
                         np.tile(face, 4), np.repeat([e for _, e, _ in scans], n), seed=2, setups=30, rho=0.9,
                         kappa=0.4, views=np.repeat([v for *_, v in scans], n), exposure_correlation=EXPO_CORR)
    union = at_once.reshape(30, 4, n).any(axis=1)
    np.testing.assert_array_equal(every, union)
    alone = setup_hits(p_units, np.full(n, 2), tri, face, np.full(n, 2000), seed=2, setups=30, rho=0.9, kappa=0.4,
                       views=np.full(n, views[1]), exposure_correlation=EXPO_CORR)
    np.testing.assert_array_equal(alone, at_once[:, 2 * n:3 * n])
    assert 0.1 < every.mean() < 0.99
    with pytest.raises(ValueError, match="robot pose"):
        setup_hits(p_units, np.zeros(len(tri)), tri, face, np.full(len(tri), 1000), exposure_correlation=EXPO_CORR)


def test_the_exposure_correlation_matrix_is_a_correlation_matrix():
    """The measured figures of separate pairs (the twin's: 0.69 one stop apart, −0.69 five) need not
    make a correlation matrix; the projection gives one, close to them where they do."""
    from vpp.planning.expected import exposure_correlation_matrix, grid_index

    stops = {1: 0.69, 2: 0.19, 3: -0.40, 4: -0.60, 5: -0.69}
    grid = 250.0 * 2.0 ** np.arange(7)
    C = exposure_correlation_matrix(grid, stops)
    assert np.linalg.eigvalsh(C).min() > -1e-9 and np.allclose(np.diag(C), 1.0)
    assert C[0, 1] == pytest.approx(0.69, abs=0.1) and C[0, 5] == pytest.approx(-0.69, abs=0.15)
    C4 = exposure_correlation_matrix(grid[::2], stops)        # 2, 4, 6 stops apart: already one
    assert C4[0, 1] == pytest.approx(0.19, abs=1e-6) and C4[0, 2] == pytest.approx(-0.60, abs=1e-6)
    assert C4[0, 3] == pytest.approx(-0.69, abs=0.05)         # 6 stops: the farthest measured
    assert grid_index([250, 300, 20000, 10], grid).tolist() == [0, 0, 6, 0]
