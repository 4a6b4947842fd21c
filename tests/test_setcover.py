import itertools
import time

import numpy as np
import pytest
import scipy.sparse as sp

from vpp.planning.setcover import brute_force, greedy_cover, group_coverage, scan_order, solve


def random_instance(rng, n_c=None, n_t=None, distinct=None):
    """Small random instance; ``distinct`` limits the number of different triangle columns."""
    n_c = int(rng.integers(3, 11)) if n_c is None else n_c
    n_t = int(rng.integers(15, 60)) if n_t is None else n_t
    density = rng.uniform(0.25, 0.5)
    if distinct is None:
        A = rng.random((n_c, n_t)) < density
    else:
        cols = rng.random((n_c, distinct)) < density
        A = cols[:, rng.integers(0, distinct, n_t)]
    areas = rng.uniform(0.1, 2.0, n_t)
    groups = []
    for _ in range(int(rng.integers(1, 6))):
        idx = rng.choice(n_t, int(rng.integers(1, min(15, n_t))), replace=False)
        groups.append((idx, float(rng.choice([0.3, 0.5, 0.8, 0.95, 1.0]))))
    return A, areas, groups


def satisfied(A, areas, groups, chosen, unmet):
    cov = group_coverage(A, areas, groups, chosen)
    return all(cov[g] >= req - 1e-9 for g, (_, req) in enumerate(groups) if g not in unmet)


def test_ilp_matches_brute_force(rng):
    for trial in range(30):
        A, areas, groups = random_instance(rng)
        r = solve(A, areas, groups, time_limit=10)
        best = brute_force(A, areas, groups)
        assert len(r.chosen) == len(best), trial
        assert r.feasible and satisfied(A, areas, groups, r.chosen, r.unmet), trial
        assert r.status in ("optimal", "empty")
        assert r.objective == len(r.chosen) and r.gap == 0.0
        assert r.greedy_size >= len(best)


def test_greedy_is_feasible_and_no_better_than_optimal(rng):
    for trial in range(30):
        A, areas, groups = random_instance(rng)
        g = greedy_cover(A, areas, groups)
        unmet = solve(A, areas, groups).unmet
        assert satisfied(A, areas, groups, g, unmet), trial
        assert len(g) >= len(brute_force(A, areas, groups))


def test_signature_merging_keeps_the_optimum(rng):
    for trial in range(15):
        A, areas, groups = random_instance(rng, n_t=80, distinct=6)
        merged = solve(A, areas, groups)
        plain = solve(A, areas, groups, merge=False)
        assert len(merged.chosen) == len(plain.chosen) == len(brute_force(A, areas, groups))
        assert merged.n_elements <= 6 < plain.n_elements or plain.n_elements <= 6


def test_ilp_beats_greedy_on_the_classic_trap():
    # rows {0..6} and {7..13} cover everything with 2 poses; greedy takes the 8-, 4-, 2-sets
    sets = [range(0, 7), range(7, 14), [0, 1, 2, 3, 7, 8, 9, 10], [4, 5, 11, 12], [6, 13]]
    A = np.zeros((5, 14), bool)
    for j, s in enumerate(sets):
        A[j, list(s)] = True
    groups = [(np.arange(14), 1.0)]
    assert sorted(greedy_cover(A, np.ones(14), groups)) == [2, 3, 4]
    r = solve(A, np.ones(14), groups)
    assert sorted(r.chosen) == [0, 1] and r.greedy_size == 3 and r.status == "optimal"


def test_small_plans_are_proved_optimal_by_every_plan_one_smaller(rng, monkeypatch):
    """Where the plan found has at most 4 candidates, every plan of one fewer is tried
    (exhaustive_blocks): the plan is then proved optimal, or bettered, without HiGHS, whose LP
    bound is too weak to prove a 3-pose plan in a minute on some parts (a new user's plate:
    bound 1, gap 0.67 at the time limit)."""
    import vpp.planning.setcover as S

    def no_highs(*args, **kwargs):
        raise AssertionError("HiGHS was called")

    monkeypatch.setattr(S, "milp", no_highs)
    # the classic trap: greedy takes 3 sets, the 2-set plan is found by trying every pair
    sets = [range(0, 7), range(7, 14), [0, 1, 2, 3, 7, 8, 9, 10], [4, 5, 11, 12], [6, 13]]
    A = np.zeros((5, 14), bool)
    for j, s_ in enumerate(sets):
        A[j, list(s_)] = True
    r = solve(A, np.ones(14), [(np.arange(14), 1.0)])
    assert sorted(r.chosen) == [0, 1] and r.status == "optimal" and r.bound == 2.0
    tried = 0
    for trial in range(60):
        A, areas, groups = random_instance(rng)
        if len(greedy_cover(A, areas, groups)) > 4:
            continue
        tried += 1
        best = brute_force(A, areas, groups)
        r = solve(A, areas, groups, time_limit=10)
        assert r.status in ("optimal", "empty") and len(r.chosen) == len(best), trial
        assert r.feasible and satisfied(A, areas, groups, r.chosen, r.unmet) and r.gap == 0.0, trial
    assert tried >= 30
    # one set per robot pose (labels): the pairs of one pose are not plans (HiGHS allowed again:
    # under labels the greedy can stall short, and then the search is its job)
    monkeypatch.undo()
    for trial in range(40):
        A, areas, groups = random_instance(rng)
        labels = rng.integers(-1, 3, A.shape[0])
        best = brute_force(A, areas, groups, exclusive=labels)
        r = solve(A, areas, groups, time_limit=10, exclusive=labels)
        if best is None:
            assert not r.feasible, trial
            continue
        assert len(r.chosen) == len(best) and r.status in ("optimal", "empty"), trial
        assert len({int(labels[j]) for j in r.chosen if labels[j] >= 0}) == int(np.sum(labels[r.chosen] >= 0))


def test_union_coverage_is_exact_not_additive():
    # two poses each cover the same 60 % of the face: together still 60 %, so 0.9 needs pose 2
    A = np.array([[1, 1, 1, 0, 0], [1, 1, 1, 0, 0], [0, 0, 1, 1, 1]], bool)
    areas = np.ones(5)
    r = solve(A, areas, [(np.arange(5), 0.9)])
    assert sorted(r.chosen) == [0, 2] or sorted(r.chosen) == [1, 2]
    assert r.coverage[0] == 1.0


def test_infeasible_groups_are_reported_and_the_rest_is_planned():
    A = np.array([[1, 1, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0]], bool)
    areas = np.ones(6)
    groups = [(np.array([0, 1]), 1.0),          # pose 0
              (np.array([2, 3, 4, 5]), 0.8),    # at most 50 %: unmet
              (np.array([3]), 1.0)]             # pose 1
    r = solve(A, areas, groups)
    assert r.unmet == [1]
    assert sorted(r.chosen) == [0, 1] and r.feasible
    np.testing.assert_allclose(r.coverage, [1.0, 0.5, 1.0])


def test_cost_breaks_ties_only():
    A = np.array([[1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 0, 0], [0, 0, 1, 1]], bool)
    areas = np.ones(4)
    groups = [(np.arange(4), 1.0)]
    assert solve(A, areas, groups, cost=[5.0, 1.0, 0.0, 0.0]).chosen == [1]
    assert solve(A, areas, groups, cost=[1.0, 5.0, 0.0, 0.0]).chosen == [0]


def test_sparse_input_and_zero_requirement():
    A = sp.csr_matrix(np.array([[1, 0], [0, 1]], bool))
    r = solve(A, np.ones(2), [(np.array([0]), 1.0), (np.array([1]), 0.0)])
    assert r.chosen == [0]
    assert solve(A, np.ones(2), [(np.array([1]), 0.0)]).status == "empty"


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="areas"):
        solve(np.ones((2, 3), bool), np.ones(2), [])
    with pytest.raises(ValueError, match="group 0"):
        solve(np.ones((2, 3), bool), np.ones(3), [(np.array([5]), 1.0)])
    with pytest.raises(ValueError, match="fraction"):
        solve(np.ones((2, 3), bool), np.ones(3), [(np.array([0]), 1.5)])


def test_scan_order_walks_a_line(rng):
    x = rng.permutation(8).astype(float)
    positions = np.c_[x, np.zeros(8), np.zeros(8)]
    order = scan_order(list(range(8)), positions)
    walked = x[order]
    assert np.all(np.diff(walked) > 0) or np.all(np.diff(walked) < 0)


def disk_instance(rng, n_t, n_c, radius=(0.06, 0.15)):
    """Triangles as points in a unit square split into 20 faces; candidates cover random disks."""
    pts = rng.random((n_t, 2))
    areas = rng.uniform(0.5, 1.5, n_t)
    face = np.minimum((pts[:, 0] * 5).astype(int), 4) * 4 + np.minimum((pts[:, 1] * 4).astype(int), 3)
    groups = [(np.flatnonzero(face == f), 0.95) for f in range(20)]
    groups += [(np.flatnonzero(face == f), 0.5) for f in range(0, 20, 3)]   # second specs
    centres = rng.random((n_c, 2)) * 1.1 - 0.05
    radii = rng.uniform(*radius, n_c)
    rows, cols = [], []
    for j in range(n_c):
        idx = np.flatnonzero(((pts - centres[j]) ** 2).sum(axis=1) < radii[j] ** 2)
        rows.append(np.full(len(idx), j))
        cols.append(idx)
    A = sp.csr_matrix((np.ones(sum(map(len, cols)), bool), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n_c, n_t))
    return A, areas, groups, np.c_[centres, np.zeros(n_c)]


def test_medium_instance_solves_to_optimality(rng):
    A, areas, groups, pos = disk_instance(rng, 3000, 60, radius=(0.15, 0.3))
    r = solve(A, areas, groups, positions=pos, time_limit=20)
    assert r.status == "optimal" and r.feasible and r.unmet == []
    assert len(r.chosen) <= r.greedy_size
    assert np.all(r.coverage[:20] >= 0.95 - 1e-9)


@pytest.mark.slow
def test_100k_triangles_500_candidates_within_30_s(rng):
    A, areas, groups, pos = disk_instance(rng, 100_000, 500)
    t = time.perf_counter()
    r = solve(A, areas, groups, positions=pos, time_limit=20)
    assert time.perf_counter() - t < 30
    assert r.feasible and r.unmet == [] and np.all(r.coverage[:20] >= 0.95 - 1e-9)
    assert r.bound <= len(r.chosen) <= r.greedy_size
    assert r.n_elements < 20_000            # the merge leaves the disks' arrangement cells


def test_redundant_cover_matches_brute_force(rng):
    """k = 2: every counted triangle seen by two chosen poses (or by all that can see it)."""
    for trial in range(25):
        A, areas, groups = random_instance(rng)
        r = solve(A, areas, groups, time_limit=10, redundancy=2)
        best = brute_force(A, areas, groups, redundancy=2)
        assert len(r.chosen) == len(best), trial
        assert r.feasible and r.status in ("optimal", "empty"), trial
        cov = group_coverage(A, areas, groups, r.chosen, redundancy=2)
        assert all(cov[g] >= q - 1e-9 for g, (_, q) in enumerate(groups) if g not in r.unmet), trial
        g = greedy_cover(A, areas, groups, redundancy=2)
        cov_g = group_coverage(A, areas, groups, g, redundancy=2)
        assert all(cov_g[i] >= q - 1e-9 for i, (_, q) in enumerate(groups) if i not in r.unmet), trial
        assert len(g) >= len(best)
        # redundancy never needs fewer poses, and leaves what is reachable unchanged
        assert len(best) >= len(brute_force(A, areas, groups)) and r.unmet == solve(A, areas, groups).unmet


def test_redundancy_two_on_a_closed_form_instance():
    # face of 4 triangles; poses 0 and 1 cover all of it, pose 2 half, pose 3 the other half
    A = np.array([[1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 0, 0], [0, 0, 1, 1]], bool)
    groups = [(np.arange(4), 1.0)]
    assert len(solve(A, np.ones(4), groups).chosen) == 1
    r = solve(A, np.ones(4), groups, redundancy=2)
    assert len(r.chosen) == 2   # {0, 1}, or {0 or 1} with... no: {0, 2} leaves half once; only {0, 1}
    assert sorted(r.chosen) == [0, 1]
    assert group_coverage(A, np.ones(4), groups, r.chosen, redundancy=2)[0] == 1.0
    assert group_coverage(A, np.ones(4), groups, [0, 2], redundancy=2)[0] == 0.5
    # a triangle only one candidate sees needs only that one
    A2 = np.array([[1, 1, 0], [1, 1, 1]], bool)
    assert group_coverage(A2, np.ones(3), [(np.arange(3), 1.0)], [1], redundancy=2)[0] == pytest.approx(1 / 3)
    assert group_coverage(A2, np.ones(3), [(np.arange(3), 1.0)], [0, 1], redundancy=2)[0] == 1.0


def test_repeated_rows_do_not_change_the_optimum(rng):
    """Each pose repeated at several exposures with the same coverage (FOV-only): same optimum as
    without the repeats, and with redundancy 2 the repeats may stand in for a second pose."""
    for trial in range(10):
        A, areas, groups = random_instance(rng, n_c=5)
        rep = np.repeat(A, 3, axis=0)
        cost = np.tile([1.0, 2.0, 3.0], 5)
        r = solve(rep, areas, groups, cost=cost)
        assert len(r.chosen) == len(brute_force(A, areas, groups)), trial
        assert all(j % 3 == 0 for j in r.chosen), trial      # the cheapest of each repeat
        r2 = solve(rep, areas, groups, cost=cost, redundancy=2)
        assert len(r2.chosen) == len(brute_force(rep, areas, groups, redundancy=2)), trial


def test_reported_bound_never_exceeds_the_optimum(rng, monkeypatch):
    """With HiGHS given no time the bound is the area bound alone; it stays a lower bound."""
    import vpp.planning.setcover as S

    for trial in range(20):
        A, areas, groups = random_instance(rng)
        best = len(brute_force(A, areas, groups))
        r = solve(A, areas, groups, time_limit=1e-6)
        assert r.bound <= best + 1e-9 and len(r.chosen) >= best, trial
        monkeypatch.setattr(S, "PRESOLVE_MAX_NNZ", 0)           # the no-presolve path, same optimum
        assert len(solve(A, areas, groups, time_limit=10).chosen) == best, trial
        monkeypatch.undo()


def test_core_solution_is_feasible_and_between_optimum_and_greedy(rng, monkeypatch):
    """Large models are solved on a core of the candidates (greedy ∪ each step's runners-up):
    always feasible for the whole problem, never worse than greedy, and optimal when it says so."""
    import vpp.planning.setcover as S

    milp_orig = S.milp
    monkeypatch.setattr(S, "CORE_FIRST_ELEMENTS", 0)
    monkeypatch.setattr(S, "CORE_MIN_ELEMENTS", 0)      # the core's plan is the answer
    monkeypatch.setattr(S, "WHOLE_MAX_CANDIDATES", 0)   # however few the candidates
    monkeypatch.setattr(S, "CORE_PER_STEP", 2)
    monkeypatch.setattr(S, "PAIRS_MAX_CELLS", 0)        # no proof by trying every smaller plan:
    monkeypatch.setattr(S, "EXHAUSTIVE_MAX_PLANS", 0)   # the core path alone (those have their test)
    used_core = 0
    for trial in range(30):
        A, areas, groups = random_instance(rng, n_c=int(rng.integers(6, 12)))
        best = len(brute_force(A, areas, groups))
        r = solve(A, areas, groups, time_limit=10)
        assert r.feasible and satisfied(A, areas, groups, r.chosen, r.unmet), trial
        assert best <= len(r.chosen) <= r.greedy_size, trial
        assert r.bound <= best + 1e-9, trial
        if r.status == "optimal":
            assert len(r.chosen) == best, trial
        used_core += r.status == "core_optimal"
    assert used_core > 0                     # the core path ran (and did not meet the bound)
    # core first, then the whole model below the core's plan: optimal again
    monkeypatch.setattr(S, "WHOLE_MAX_CANDIDATES", 64)  # few candidates: the whole model after all
    for trial in range(15):
        A, areas, groups = random_instance(rng, n_c=int(rng.integers(6, 12)))
        r = solve(A, areas, groups, time_limit=10)
        assert len(r.chosen) == len(brute_force(A, areas, groups)) and r.status in ("optimal", "empty"), trial
    # a whole model too large for HiGHS to keep its time limit: the core's plan, not searched further
    monkeypatch.setattr(S, "WHOLE_MAX_NNZ", 0)
    milps = []
    monkeypatch.setattr(S, "milp", lambda *a, **k: milps.append(1) or milp_orig(*a, **k))
    for trial in range(10):
        A, areas, groups = random_instance(rng, n_c=int(rng.integers(6, 12)))
        r = solve(A, areas, groups, time_limit=10)
        assert r.feasible and r.status in ("core_optimal", "optimal", "greedy", "empty"), (trial, r.status)
    assert len(milps) <= 10                  # at most the core's one each, never the whole model's
    monkeypatch.setattr(S, "WHOLE_MAX_NNZ", 2_000_000)
    monkeypatch.setattr(S, "WHOLE_MAX_CANDIDATES", 0)
    monkeypatch.setattr(S, "CORE_MIN_ELEMENTS", 10 ** 9)
    for trial in range(15):
        A, areas, groups = random_instance(rng, n_c=int(rng.integers(6, 12)))
        r = solve(A, areas, groups, time_limit=10)
        assert len(r.chosen) == len(brute_force(A, areas, groups)) and r.status in ("optimal", "empty"), trial
    # the classic trap, with small sets beside it that the core leaves out: the two 7-sets are
    # runners-up of the greedy's first step, so the core finds the optimum that greedy misses
    sets = [range(0, 7), range(7, 14), [0, 1, 2, 3, 7, 8, 9, 10], [4, 5, 11, 12], [6, 13], [0], [1], [13]]
    A = np.zeros((len(sets), 14), bool)
    for j, s in enumerate(sets):
        A[j, list(s)] = True
    monkeypatch.setattr(S, "CORE_PER_STEP", 3)
    r = solve(A, np.ones(14), [(np.arange(14), 1.0)])
    assert sorted(r.chosen) == [0, 1] and r.greedy_size == 3 and r.status == "optimal"  # meets the area bound


@pytest.mark.parametrize("redundancy", [1, 2])
def test_two_for_one_search_shrinks_greedy_plans_and_stays_feasible(redundancy):
    """On random instances the 2-for-1 local search never breaks a requirement, never adds a
    pose, never goes below the optimum, and finds a smaller plan where greedy was one too many."""
    from vpp.planning.setcover import _check, _covered_by, _feasible, _greedy, _reduce, _two_for_one

    shrunk = 0
    for seed in range(150):
        rng = np.random.default_rng(seed)
        A = rng.random((8, 12)) < 0.35
        groups = [(np.arange(6), 1.0), (np.arange(6, 12), 0.75)]
        model = _reduce(*_check(A, np.ones(12), groups)[:3], redundancy=redundancy)
        if not model.active.any():
            continue
        greedy = _greedy(model, None)
        local = _two_for_one(model, greedy)
        assert _feasible(model, _covered_by(model, local)) and len(local) <= len(greedy)
        opt = brute_force(A, np.ones(12), groups, redundancy=redundancy)
        if opt is not None and not model.unmet:
            assert len(local) >= len(opt)
        shrunk += len(local) < len(greedy)
    assert shrunk >= 3


def _cands(exposures_per_view):
    from vpp.planning.candidates import Candidate

    out = []
    for view, exposures in enumerate(exposures_per_view):
        T = np.eye(4)
        T[0, 3] = 100.0 * view
        out += [Candidate(T, float(e), "cap", 200.0, 0.0, view) for e in exposures]
    return out


def test_exposure_sets_are_unions_of_one_views_exposures():
    from vpp.planning.matrix import exposure_sets

    cands = _cands([(500.0, 250.0, 1000.0), (400.0,)])
    A = sp.csr_matrix(np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], bool))
    same, members, cost = exposure_sets(A, cands, 1, np.arange(4.0))
    assert same.shape == A.shape and members == [(0,), (1,), (2,), (3,)] and list(cost) == [0, 1, 2, 3]
    A2, members, cost = exposure_sets(A, cands, 2, np.arange(4.0))
    # the one view with 3 exposures gives its 3 pairs, by ascending exposure (250, 500, 1000 µs)
    assert members[4:] == [(1, 0), (1, 2), (0, 2)]
    assert A2.shape == (7, 4)
    np.testing.assert_array_equal(A2.toarray()[4:], [[1, 1, 0, 0], [0, 1, 1, 0], [1, 0, 1, 0]])
    np.testing.assert_array_equal(cost[4:], [1, 3, 2])
    A3, members, _ = exposure_sets(A, cands, 3)
    assert members[-1] == (1, 0, 2) and A3.toarray()[-1].tolist() == [True, True, True, False]


def test_one_robot_pose_at_two_exposures_replaces_two_poses():
    """Face 1 is lit only at the short exposure, face 2 only at the long one, from either view:
    two poses without multiple exposures, one robot pose (two scans) with them; where one exposure
    covers both faces it is taken alone."""
    from vpp.planning.matrix import exposure_sets

    cands = _cands([(250.0, 2000.0), (250.0, 2000.0)])
    areas = np.ones(4)
    groups = [(np.array([0, 1]), 1.0), (np.array([2, 3]), 1.0)]
    A = sp.csr_matrix(np.array([[1, 1, 0, 0], [0, 0, 1, 1], [1, 1, 0, 0], [0, 0, 1, 1]], bool))
    assert len(solve(A, areas, groups).chosen) == 2
    A2, members, cost = exposure_sets(A, cands, 2, np.log([250.0, 2000.0, 250.0, 2000.0]))
    res = solve(A2, areas, groups, cost=cost)
    assert len(res.chosen) == 1 and len(members[res.chosen[0]]) == 2 and res.status == "optimal"
    A = sp.csr_matrix(np.array([[1, 1, 0, 0], [0, 0, 1, 1], [1, 1, 1, 1], [0, 0, 1, 1]], bool))
    A2, members, cost = exposure_sets(A, cands, 2, np.log([250.0, 2000.0, 250.0, 2000.0]))
    res = solve(A2, areas, groups, cost=cost)
    assert [members[j] for j in res.chosen] == [(2,)]


def test_a_views_smaller_exposure_sets_are_dominated_by_its_largest():
    from vpp.planning.matrix import dominated_sets, exposure_sets

    cands = _cands([(250.0, 500.0, 1000.0, 2000.0), (400.0,)])
    A = sp.csr_matrix(np.eye(5, dtype=bool))
    _, m2, _ = exposure_sets(A, cands, 2)
    d = dominated_sets(m2, cands, 2)
    # 4 singles of view 0 (each in 3 of its pairs) dominated; the pairs and view 1's lone exposure not
    assert d.tolist() == [True] * 4 + [False] + [False] * 6
    assert dominated_sets(m2, cands, 2, redundancy=3).tolist() == d.tolist()
    assert not dominated_sets(m2, cands, 2, redundancy=4).any()  # 3 pairs cannot stand for 4 poses
    _, m4, _ = exposure_sets(A, cands, 4)
    d4 = dominated_sets(m4, cands, 4)
    assert [m for m, x in zip(m4, d4) if not x] == [(4,), (0, 1, 2, 3)]  # the view's four exposures at once
    assert not dominated_sets(m4, cands, 4, redundancy=2).any()
    # the tie-break still reaches a row not searched: one exposure covers the face, so it is taken alone
    cover = sp.csr_matrix(np.array([[1, 1, 0, 0, 0], [1, 1, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 0, 0, 0],
                                    [0, 0, 0, 0, 0]], bool))
    A4, m4, cost = exposure_sets(cover, cands, 4, np.log([c.exposure_us for c in cands]))
    res = solve(A4, np.ones(5), [(np.array([0, 1]), 1.0)], cost=cost, search=~dominated_sets(m4, cands, 4))
    assert [m4[j] for j in res.chosen] == [(0,)] and res.status == "optimal"


@pytest.mark.parametrize("seed", range(25))
def test_searching_the_largest_exposure_sets_only_keeps_the_optimum(seed):
    """Random views of 2–4 exposures: the cover searched over each view's largest sets (the others
    only for the cost swaps) has brute force's pose count, and meets every group; with one set
    per robot pose (``exclusive``, as the planner runs it) as well as without."""
    from vpp.planning.matrix import dominated_sets, exposure_sets

    rng = np.random.default_rng(seed)
    n_views, per_pose = int(rng.integers(2, 5)), int(rng.integers(2, 4))
    cands = _cands([tuple(float(e) for e in rng.choice([250, 500, 1000, 2000], int(rng.integers(2, 5)), replace=False))
                    for _ in range(n_views)])
    A, areas, groups = random_instance(rng, n_c=len(cands))
    A_all, members, cost = exposure_sets(sp.csr_matrix(A), cands, per_pose, np.log([c.exposure_us for c in cands]))
    search = ~dominated_sets(members, cands, per_pose)
    assert search.sum() < len(members)
    res = solve(A_all, areas, groups, cost=cost, search=search)
    ref = brute_force(A_all, areas, groups)
    assert ref is not None and len(res.chosen) == len(ref) and res.feasible
    assert satisfied(A_all.toarray(), areas, groups, res.chosen, res.unmet)
    assert len(solve(A_all, areas, groups, cost=cost).chosen) == len(res.chosen)
    # only the largest sets built (largest_only): the same rows searched, the same pose count
    A_top, top, _ = exposure_sets(sp.csr_matrix(A), cands, per_pose, largest_only=True)
    assert set(top[len(cands):]) == {m for m, s in zip(members, search) if s and len(m) > 1}
    assert len(top) <= len(members)
    ex = np.array([cands[m[0]].view for m in top])
    lean = solve(A_top, areas, groups, search=~dominated_sets(top, cands, per_pose, exclusive=True), exclusive=ex)
    assert len(lean.chosen) == len(ref) and satisfied(A_top.toarray(), areas, groups, lean.chosen, lean.unmet)


def _views_that_need_all_their_exposures(rng):
    """2–3 views of 3–4 exposures; a view sees each face with probability 0.7, each of its
    exposures then a random 40 % of that face's triangles: a face often needs several exposures
    of one view, more than two."""
    cands = _cands([tuple(float(e) for e in rng.choice([250, 500, 1000, 2000], int(rng.integers(3, 5)),
                                                       replace=False)) for _ in range(int(rng.integers(2, 4)))])
    n_f, per = int(rng.integers(2, 5)), 6
    A = np.zeros((len(cands), n_f * per), bool)
    for j in range(len(cands)):
        for f in range(n_f):
            if rng.random() < 0.6:
                A[j, f * per:(f + 1) * per] = rng.random(per) < 0.4
    groups = [(np.arange(f * per, (f + 1) * per), float(rng.choice([0.8, 1.0]))) for f in range(n_f)]
    return cands, sp.csr_matrix(A), np.ones(n_f * per), groups


def test_one_set_per_robot_pose_equals_brute_force():
    """Random views whose faces want more exposures than a pose may take (two): with one set per
    robot pose (``exclusive``, as the planner runs it), searched whole or over the largest sets
    only, the plan has brute force's pose count, one set per view, and meets every group; where
    brute force finds no such plan, the result says it is not feasible. The instances do what
    they are for: unconstrained optima that put three or four exposures at one view, and
    instances with no plan of one set per view."""
    from vpp.planning.matrix import dominated_sets, exposure_sets

    conflicts = infeasible = 0
    for seed in range(60):
        cands, A, areas, groups = _views_that_need_all_their_exposures(np.random.default_rng(2000 + seed))
        A2, members, cost = exposure_sets(A, cands, 2, np.log([c.exposure_us for c in cands]))
        views = np.array([cands[m[0]].view for m in members])
        free = solve(A2, areas, groups, cost=cost)
        conflicts += len(set(views[free.chosen])) < len(free.chosen)
        ref = brute_force(A2, areas, groups, exclusive=views)
        infeasible += ref is None
        for search in (None, ~dominated_sets(members, cands, 2, exclusive=True)):
            res = solve(A2, areas, groups, cost=cost, search=search, exclusive=views)
            if ref is None:
                assert not res.feasible, seed
                continue
            assert len(res.chosen) == len(ref) and res.feasible, seed
            assert len(set(views[res.chosen])) == len(res.chosen), seed
            assert satisfied(A2.toarray(), areas, groups, res.chosen, res.unmet), seed
    assert conflicts >= 5 and infeasible >= 2, (conflicts, infeasible)


def _three_faces_three_exposures():
    """View 0 lights face k only at its k-th exposure (three exposures); view 1, at its one long
    exposure, lights face 2. Faces: triangles 0–1, 2–3, 4–5, each required in full."""
    cands = _cands([(250.0, 1000.0, 4000.0), (16000.0,)])
    A = sp.csr_matrix(np.array([[1, 1, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0], [0, 0, 0, 0, 1, 1],
                                [0, 0, 0, 0, 1, 1]], bool))
    groups = [(np.array([0, 1]), 1.0), (np.array([2, 3]), 1.0), (np.array([4, 5]), 1.0)]
    return cands, A, groups


def test_one_set_per_robot_pose_keeps_the_exposure_cap():
    """With two exposures per pose, the cheapest two elements are a pair and a single of view 0:
    three exposures at one robot pose. One set per pose takes view 0's pair and view 1."""
    from vpp.planning.matrix import dominated_sets, exposure_sets

    cands, A, groups = _three_faces_three_exposures()
    A2, members, cost = exposure_sets(A, cands, 2, np.log([c.exposure_us for c in cands]))
    views = np.array([cands[m[0]].view for m in members])
    free = solve(A2, np.ones(6), groups, cost=cost)
    assert len(free.chosen) == 2 and set(views[free.chosen]) == {0}       # 3 exposures at view 0
    for search in (None, ~dominated_sets(members, cands, 2, exclusive=True)):
        res = solve(A2, np.ones(6), groups, cost=cost, exclusive=views, search=search)
        assert res.feasible and res.status == "optimal" and sorted(views[res.chosen]) == [0, 1]
        assert members[next(j for j in res.chosen if views[j] == 0)] == (0, 1)   # 250 + 1000 µs
    # without view 1 no plan of one set per pose exists: said so, not hidden
    A2, members, cost = exposure_sets(A[:3], cands[:3], 2, np.log([c.exposure_us for c in cands[:3]]))
    res = solve(A2, np.ones(6), groups, cost=cost, exclusive=np.zeros(len(members), np.int64))
    assert not res.feasible and res.status == "infeasible"
    assert brute_force(A2, np.ones(6), groups, exclusive=np.zeros(len(members), np.int64)) is None


def _blocks_met(A, areas, groups, chosen, blocks, unmet):
    """Blocks (equal runs of ``groups``) in which ``chosen`` meets every group not in ``unmet``."""
    cov = group_coverage(A, areas, groups, chosen)
    per = len(groups) // blocks
    return sum(all(cov[g] >= groups[g][1] - 1e-9 for g in range(b * per, (b + 1) * per) if g not in unmet)
               for b in range(blocks))


def _blocked_instance(rng, n_c: int, blocks: int, n_t: int = 30, density: float = 0.45):
    """A random instance in ``blocks`` blocks: the same groups over independent columns of one
    wide matrix (a scenario each)."""
    A, areas, base = random_instance(rng, n_c=n_c, n_t=n_t)
    A = np.hstack([A] + [rng.random(A.shape) < density for _ in range(blocks - 1)])
    groups = [(idx + b * n_t, r) for b in range(blocks) for idx, r in base]
    return A, np.tile(areas, blocks), groups


def test_most_blocks_equals_brute_force_when_the_beam_holds_every_plan(rng):
    """A beam as wide as the number of plans of any size makes the search exhaustive: for each
    size, the most blocks met equals brute force over all subsets (and over one candidate per
    label under ``exclusive``); the plans are of that size and meet what they claim; a narrow beam
    never claims more than brute force."""
    import itertools

    from vpp.planning.setcover import most_blocks

    tried = 0
    for trial in range(25):
        n_c = int(rng.integers(4, 8))
        blocks = int(rng.integers(2, 5))
        A, areas, groups = _blocked_instance(rng, n_c, blocks)
        labels = np.arange(n_c) // 2 if trial % 2 else None
        unmet = solve(A, areas, groups).unmet
        wide = most_blocks(A, areas, groups, blocks, n_c, exclusive=labels, beam=10_000, exhaustive=False)
        narrow = most_blocks(A, areas, groups, blocks, n_c, exclusive=labels, beam=2, exhaustive=False)
        for size, (chosen, met, exact) in enumerate(wide, 1):
            assert not exact
            subsets = [s for s in itertools.combinations(range(n_c), size)
                       if labels is None or len(set(labels[list(s)])) == size]
            best = max(_blocks_met(A, areas, groups, s, blocks, unmet) for s in subsets)
            assert len(chosen) == size and met == best == _blocks_met(A, areas, groups, chosen, blocks, unmet), trial
            if size <= len(narrow):
                assert narrow[size - 1][1] <= best, trial
                assert not narrow[size - 1][2]
            tried += 1
        # it stops at the first size that meets every block, or when no candidate is left
        assert wide[-1][1] == blocks or len(wide) == (n_c if labels is None else len(set(labels))), trial
    assert tried >= 50


def test_most_blocks_refuses_unequal_blocks():
    from vpp.planning.setcover import most_blocks

    A = np.ones((2, 3), bool)
    with pytest.raises(ValueError, match="equal blocks"):
        most_blocks(A, np.ones(3), [(np.array([0]), 0.5)] * 3, 2, 2)


def test_exhaustive_blocks_equals_brute_force(rng, monkeypatch):
    """Every plan of 1–3 candidates searched: the most blocks met equals brute force over all
    subsets (one candidate per label under ``exclusive``, only ``search`` candidates when given),
    the plan meets what it claims, and, without costs, it is the plan a beam wide enough to hold
    every plan picks (the same ranking: blocks, then shortfall, then indices). A small chunk runs
    the batched pair products over several slices."""
    import itertools

    import vpp.planning.setcover as sc

    monkeypatch.setattr(sc, "CHUNK", 3)
    tried = 0
    for trial in range(30):
        n_c = int(rng.integers(4, 11))
        blocks = int(rng.integers(2, 5))
        A, areas, groups = _blocked_instance(rng, n_c, blocks, density=0.4)
        labels = np.arange(n_c) // 2 if trial % 3 == 1 else None
        search = (rng.random(n_c) < 0.8) if trial % 3 == 2 else None
        unmet = solve(A, areas, groups).unmet
        pool = range(n_c) if search is None else np.flatnonzero(search)
        wide = sc.most_blocks(A, areas, groups, blocks, 3, search=search, exclusive=labels, beam=10_000,
                              exhaustive=False)
        for size in (1, 2, 3):
            subsets = [s for s in itertools.combinations(pool, size)
                       if labels is None or len(set(labels[list(s)])) == size]
            got = sc.exhaustive_blocks(A, areas, groups, blocks, size, search=search, exclusive=labels)
            if not subsets:
                assert got is None
                continue
            best = max(_blocks_met(A, areas, groups, s, blocks, unmet) for s in subsets)
            chosen, met = got
            assert len(chosen) == size and met == best == _blocks_met(A, areas, groups, chosen, blocks, unmet), trial
            assert search is None or all(search[chosen])
            assert labels is None or len(set(labels[chosen])) == size
            if size <= len(wide):
                assert wide[size - 1][0] == chosen, trial
            # asking for more than the best: nothing
            assert sc.exhaustive_blocks(A, areas, groups, blocks, size, search=search, exclusive=labels,
                                        at_least=best + 1) is None
            tried += 1
    assert tried >= 60


def test_most_blocks_searches_small_sizes_exhaustively(rng):
    """With the exhaustive search a one-plan beam finds, for sizes 1–3, what brute force finds
    (and says so); without it, the same beam falls short on some of these instances."""
    import itertools

    from vpp.planning.setcover import most_blocks

    short = 0
    for trial in range(30):
        n_c = 9
        blocks = 4
        A, areas, groups = _blocked_instance(rng, n_c, blocks, n_t=24, density=0.35)
        unmet = solve(A, areas, groups).unmet
        exact = most_blocks(A, areas, groups, blocks, 4, beam=1)
        beam = most_blocks(A, areas, groups, blocks, 4, beam=1, exhaustive=False)
        for size, (chosen, met, is_exact) in enumerate(exact, 1):
            assert is_exact == (size <= 3)
            assert met == _blocks_met(A, areas, groups, chosen, blocks, unmet)
            if size <= 3:
                assert met == max(_blocks_met(A, areas, groups, s, blocks, unmet)
                                  for s in itertools.combinations(range(n_c), size)), trial
                if size <= len(beam):
                    short += beam[size - 1][1] < met
    assert short >= 1


def test_compressed_instance_gives_every_plan_the_same_coverage(rng):
    """``compress`` merges equal columns within the same groups only: on instances with few
    distinct columns and overlapping groups, every subset of rows covers each group by the same
    fraction (redundancy 1 and 2) as on the triangles, the optimum and most_blocks' answers are
    the same, and the columns shrink; two triangles with equal columns in different groups stay
    apart (merged, a group would gain its neighbour's area)."""
    import itertools

    from vpp.planning.setcover import compress, most_blocks

    shrunk = 0
    for trial in range(20):
        n_c, blocks = int(rng.integers(3, 7)), int(rng.integers(1, 4))
        A, areas, base = random_instance(rng, n_c=n_c, n_t=40, distinct=5)
        A = np.hstack([A] + [A[:, rng.permutation(40)] for _ in range(blocks - 1)])
        groups = [(idx + b * 40, r) for b in range(blocks) for idx, r in base]
        other = [(idx, min(1.0, r + 0.1)) for idx, r in groups]          # a second list, same triangles
        Ac, ac, (gc, oc) = compress(A, np.tile(areas, blocks), [groups, other])
        assert [r for _, r in gc] == [r for _, r in groups] and [r for _, r in oc] == [r for _, r in other]
        assert Ac.shape[0] == n_c and Ac.shape[1] == len(ac) <= A.shape[1]
        shrunk += Ac.shape[1] < A.shape[1]
        for k in (1, 2):
            for s in range(n_c + 1):
                for sel in itertools.combinations(range(n_c), s):
                    np.testing.assert_allclose(group_coverage(Ac, ac, gc, sel, k),
                                               group_coverage(A, np.tile(areas, blocks), groups, sel, k), atol=1e-12)
        assert len(solve(Ac, ac, gc).chosen) == len(solve(A, np.tile(areas, blocks), groups).chosen), trial
        if blocks > 1:
            got = most_blocks(Ac, ac, gc, blocks, 3)
            ref = most_blocks(A, np.tile(areas, blocks), groups, blocks, 3)
            assert [m for _, m, _ in got] == [m for _, m, _ in ref], trial
    assert shrunk >= 15
    # equal columns, different groups: group 0 holds triangle 0 only (1 mm² of 1), group 1 both
    # others; merging triangles 0 and 1 would give group 0 two of three mm² instead of all
    A = np.array([[1, 1, 0], [0, 0, 1]], bool)
    Ac, ac, (gc,) = compress(A, np.array([1.0, 2.0, 3.0]), [[(np.array([0]), 1.0), (np.array([1, 2]), 0.5)]])
    assert Ac.shape[1] == 3
    np.testing.assert_allclose(group_coverage(Ac, ac, gc, [0]), [1.0, 0.4])
    # a triangle in no group drops out
    Ac, ac, (gc,) = compress(A, np.array([1.0, 2.0, 3.0]), [[(np.array([0, 1]), 1.0)]])
    assert Ac.shape[1] == 1 and ac.tolist() == [3.0]


def test_destroy_and_repair_finds_the_optimum_the_greedy_misses():
    """Random instances (14 candidates, 60 triangles, two faces) on which the greedy and its
    2-for-1 search stop one pose above the optimum (brute force): re-choosing 2–3 poses at a time
    reaches the optimum, seeded (the same plan twice), and every plan it returns is feasible.
    (Of seeds 0–700 at redundancy 2 one such instance, 166, turned up; there it stays at the
    greedy's 12 against 11.)"""
    from vpp.planning.setcover import _check, _covered_by, _destroy_repair, _feasible, _greedy, _reduce, _two_for_one

    for seed, redundancy in [(15, 1), (51, 1), (115, 1), (236, 1)]:
        rng = np.random.default_rng(seed)
        A = rng.random((14, 60)) < 0.22
        areas = rng.uniform(0.5, 2.0, 60)
        groups = [(np.arange(0, 30), 1.0), (np.arange(30, 60), 0.9)]
        model = _reduce(*_check(A, areas, groups)[:3], redundancy=redundancy)
        start = _two_for_one(model, _greedy(model, None))
        opt = brute_force(A, areas, groups, redundancy=redundancy)
        assert len(start) == len(opt) + 1, seed                  # the instances where the greedy misses
        found, rounds = _destroy_repair(model, start, None, None, budget_s=60.0, seed=0)
        assert _feasible(model, _covered_by(model, found)), seed
        assert len(found) == len(opt) and rounds >= 1, seed
        assert _destroy_repair(model, start, None, None, budget_s=60.0, seed=0)[0] == found, seed
        # a lower bound met stops it at once
        assert _destroy_repair(model, start, None, None, budget_s=60.0, lower=len(start))[1] == 0


def test_the_core_asks_each_triangle_the_whole_problems_redundancy(monkeypatch):
    """Under redundancy 2 a triangle needs min(2, its candidates) poses. Four triangles, each
    seen by three candidates: the core {0, 2} sees two of them once, and its own count asked
    those for one pose; with the whole problem's need it cannot meet the face (and says so), where
    before it returned a plan that fails the whole problem. On random instances the core's plans
    are then accepted (status core_optimal), feasible for the whole problem."""
    import vpp.planning.setcover as S

    A = np.array([[1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 0, 0], [0, 0, 1, 1]], bool)
    groups = [(np.arange(4), 1.0)]
    whole = np.minimum(2, A.sum(axis=0))
    alone = solve(A[[0, 2]], np.ones(4), groups, redundancy=2)
    assert alone.feasible and group_coverage(A, np.ones(4), groups, [0, 1], redundancy=2)[0] == 1.0
    assert group_coverage(A, np.ones(4), groups, [0, 2], redundancy=2)[0] == 0.5   # fails the whole problem
    core = solve(A[[0, 2]], np.ones(4), groups, redundancy=2, need=whole)
    assert core.unmet == [0]
    r = solve(A, np.ones(4), groups, redundancy=2)
    assert sorted(r.chosen) == [0, 1] and r.status == "optimal"

    monkeypatch.setattr(S, "CORE_FIRST_ELEMENTS", 0)
    monkeypatch.setattr(S, "CORE_MIN_ELEMENTS", 0)      # the core's plan is the answer
    monkeypatch.setattr(S, "WHOLE_MAX_CANDIDATES", 0)
    monkeypatch.setattr(S, "CORE_PER_STEP", 2)
    monkeypatch.setattr(S, "DESTROY_MIN_ELEMENTS", 10 ** 9)
    core_solve, refused = S._solve_core, []

    def counted(*args, **kwargs):
        chosen, status = core_solve(*args, **kwargs)
        refused.append(chosen is None)               # the core's plan failed the whole problem
        return chosen, status

    monkeypatch.setattr(S, "_solve_core", counted)
    rng = np.random.default_rng(7)
    accepted = 0
    for trial in range(60):
        A, areas, groups = random_instance(rng, n_c=int(rng.integers(6, 12)))
        r = solve(A, areas, groups, time_limit=10, redundancy=2)
        cov = group_coverage(A, areas, groups, r.chosen, redundancy=2)
        assert r.feasible and all(cov[g] >= q - 1e-9 for g, (_, q) in enumerate(groups) if g not in r.unmet), trial
        assert len(r.chosen) <= r.greedy_size, trial
        accepted += r.status == "core_optimal"
    # with the core's own counts, 6 of these 60 cores gave a plan the whole problem refuses
    assert len(refused) >= 30 and not any(refused) and accepted >= 30


def _min_headroom(A, areas, groups, chosen, redundancy=1):
    """The weakest group's share of its headroom, computed on the triangles (not the model)."""
    cov = group_coverage(A, areas, groups, chosen, redundancy)
    reach = group_coverage(A, areas, groups, range(len(A)), redundancy)
    shares = [(c - r) / (m - r) for c, m, (_, r) in zip(cov, reach, groups) if m - r > 1e-9]
    return min(shares, default=1.0)


def test_the_margin_tie_break_takes_the_plan_with_the_most_headroom():
    # one face of 10 unit triangles, 30 % required: candidate 0 gives exactly 30 %, candidate 1
    # gives 60 % (all that can be had): both are one-pose plans; the plain solver takes the first
    A = np.zeros((2, 10), bool)
    A[0, :3] = True
    A[1, :6] = True
    areas = np.ones(10)
    groups = [(np.arange(10), 0.3)]
    assert solve(A, areas, groups).chosen == [0]
    r = solve(A, areas, groups, margin=True)
    assert r.chosen == [1] and r.status == "optimal" and r.feasible


def test_the_margin_tie_break_keeps_the_size_and_raises_the_weakest_face(rng):
    raised = reached = several = 0
    for trial in range(40):
        A, areas, groups = random_instance(rng, n_c=int(rng.integers(5, 10)))
        plain = solve(A, areas, groups, time_limit=10)
        r = solve(A, areas, groups, time_limit=10, margin=True)
        assert len(r.chosen) == len(plain.chosen), trial
        assert r.feasible and satisfied(A, areas, groups, r.chosen, r.unmet), trial
        if not plain.chosen:
            continue
        sat = [g for g in range(len(groups)) if g not in r.unmet and groups[g][1] > 0]
        sub = [groups[g] for g in sat]
        h_plain, h = _min_headroom(A, areas, sub, plain.chosen), _min_headroom(A, areas, sub, r.chosen)
        assert h >= h_plain - 1e-9, trial
        raised += h > h_plain + 1e-9
        # the best of every plan of that size, by brute force: one swap reaches it from a
        # one-pose plan; a swap search from a larger one nearly always (37 of 38 of seed 1's)
        best = max(_min_headroom(A, areas, sub, c) for c in itertools.combinations(range(len(A)), len(r.chosen))
                   if satisfied(A, areas, groups, list(c), r.unmet))
        assert h >= best - 1e-9 or len(r.chosen) > 1, trial
        several += len(r.chosen) > 1
        reached += len(r.chosen) > 1 and h >= best - 1e-9
    assert raised >= 5 and several >= 10 and reached >= 0.85 * several, (raised, reached, several)


def test_the_margin_tie_break_under_redundancy_and_one_set_per_pose(rng):
    for trial in range(20):
        A, areas, groups = random_instance(rng, n_c=8)
        labels = np.repeat(np.arange(4), 2)
        plain = solve(A, areas, groups, time_limit=10, redundancy=2, exclusive=labels)
        r = solve(A, areas, groups, time_limit=10, redundancy=2, exclusive=labels, margin=True)
        if not plain.feasible:
            continue
        assert len(r.chosen) == len(plain.chosen) and r.feasible, trial
        assert len({int(labels[j]) for j in r.chosen}) == len(r.chosen), trial
        cov = group_coverage(A, areas, groups, r.chosen, 2)
        assert all(cov[g] >= q - 1e-9 for g, (_, q) in enumerate(groups) if g not in r.unmet), trial


def test_a_headroom_floor_is_met_by_the_fewest_poses(rng):
    from vpp.planning.plan import headroom_instance, plan_headroom

    for trial in range(25):
        A, areas, groups = random_instance(rng, n_c=7)
        for k in (1, 2):
            A2, areas2, groups2, need = headroom_instance(sp.csc_matrix(A), areas, groups, 0.4, k)
            r = solve(A2, areas2, groups2, redundancy=k, need=need, time_limit=10)
            reach = group_coverage(A, areas, groups, range(len(A)))
            can = [g for g, (_, q) in enumerate(groups) if reach[g] >= q - 1e-9]

            def ok(c):
                cov_k = group_coverage(A, areas, groups, c, k)
                cov_1 = group_coverage(A, areas, groups, c, 1)
                return all(cov_k[g] >= groups[g][1] - 1e-9 and
                           cov_1[g] >= groups[g][1] + 0.4 * max(0.0, reach[g] - groups[g][1]) - 1e-9 for g in can)

            fewest = next((n for n in range(len(A) + 1) for c in itertools.combinations(range(len(A)), n)
                           if ok(list(c))), None)
            assert r.feasible and ok(r.chosen), (trial, k)
            assert len(r.chosen) == fewest, (trial, k, len(r.chosen), fewest)
            h = plan_headroom(A, areas, [groups[g] for g in can], r.chosen, can)
            assert h["share"] is None or h["share"] >= 0.4 - 1e-6, (trial, k)
