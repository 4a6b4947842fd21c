"""Scenario-robust planning (vpp.planning.robust): the short list, the stacked ILP, and a plan that
holds under each of its what-if setups."""

import itertools

import numpy as np
import pytest
from scipy import sparse

from scenes import faced_box
from vpp.planning.candidates import Candidate, generate_candidates
from vpp.planning.plan import plan
from vpp.planning.robust import scenario_seeds, shortlist_views, stack
from vpp.planning.whatif import scenario_matrices
from vpp.planning.roi import parse_roi
from vpp.planning.setcover import group_coverage, solve
from vpp.simulation.scanner import Scanner


def _cands(views):
    return [Candidate(np.eye(4), 500.0, "cap", 200.0, 0.0, int(v)) for v in views]


def test_shortlist_starts_with_the_given_plan_then_takes_each_faces_best_in_turn():
    # 6 candidates (views 0,0,1,2,3,4), 4 triangles of area 1; face A = {0, 1}, face B = {2, 3}
    A = sparse.csr_matrix(np.array([
        [1, 0, 0, 0],   # view 0: half of A
        [1, 1, 0, 0],   # view 0 (another exposure): all of A
        [0, 0, 1, 0],   # view 1: half of B
        [1, 0, 1, 1],   # view 2: half of A, all of B
        [0, 0, 0, 0],   # view 3: nothing
        [0, 1, 0, 0],   # view 4: half of A
    ], bool))
    groups = [(np.array([0, 1]), 0.5), (np.array([2, 3]), 0.5)]
    c = _cands([0, 0, 1, 2, 3, 4])
    # B has fewer covering views (1, 2) than A (0, 2, 4): B picks first, then A, alternately
    assert shortlist_views(A, np.ones(4), groups, c, 10) == [2, 0, 1, 4]
    assert shortlist_views(A, np.ones(4), groups, c, 2) == [2, 0]
    # the given plan's candidates (5 and 2: views 4 and 1) come first, once each; view 3 covers
    # nothing and is never listed
    assert shortlist_views(A, np.ones(4), groups, c, 10, first=[5, 5, 2]) == [4, 1, 2, 0]


def test_stacked_instance_is_solved_exactly_for_every_setup_at_once():
    """The robust ILP's answer equals brute force over 'every block meets every group'."""
    rng = np.random.default_rng(3)
    n_c, n_t, k = 7, 30, 3
    areas = rng.uniform(0.5, 2.0, n_t)
    groups = [(np.arange(0, 15), 0.6), (np.arange(15, 30), 0.5)]
    base = sparse.csr_matrix(rng.random((n_c, n_t)) < 0.35)
    setups = [sparse.csr_matrix((rng.random((n_c, n_t)) < 0.3) & base.toarray()) for _ in range(k)]
    A_all, areas_all, groups_all = stack(base, setups, areas, groups)
    assert A_all.shape == (n_c, (k + 1) * n_t) and len(groups_all) == (k + 1) * len(groups)
    res = solve(A_all, areas_all, groups_all)

    sizes = [len(s) for n in range(n_c + 1) for s in itertools.combinations(range(n_c), n)
             if all(_block_ok(M, areas, groups, s, res.unmet, b) for b, M in enumerate([base] + setups))]
    assert len(res.chosen) == min(sizes)
    for b, M in enumerate([base] + setups):
        assert _block_ok(M, areas, groups, res.chosen, res.unmet, b)


def _block_ok(M, areas, groups, chosen, unmet, b):
    cov = group_coverage(M, areas, groups, list(chosen))
    return all(cov[g] >= r - 1e-6 or b * len(groups) + g in unmet for g, (_, r) in enumerate(groups))


@pytest.fixture(scope="module")
def box():
    """A 60 x 40 x 25 mm box standing on z = 0, split into its 6 faces (ids 1..6 by normal)."""
    return faced_box()


OPTS = dict(n_cap=10, standoffs=(220.0,), normals_per_face=1, rolls_deg=(0.0,), exposures_us=(400.0, 1600.0))


def test_robust_plan_meets_every_requirement_under_each_of_its_setups(box, tmp_path):
    """The chosen poses, re-scanned under the plan's own what-if setups, meet what the ILP was
    asked for; the report's worst case is that coverage (the candidates' rows map back right)."""
    scanner = Scanner.preset()
    roi = parse_roi({"specs": [{"name": "top_flat", "type": "flatness", "faces": [1], "required_coverage": 0.5},
                               {"name": "side", "type": "perpendicularity", "faces": [3], "datums": [1],
                                "required_coverage": 0.2}]}, box)
    p = plan(box, roi, scanner, coverage="simulated", candidate_options=OPTS, scale=0.15, robust=2, shortlist=5,
             robust_margin=0.05, holdout=1)
    info = p.solver["robust"]
    assert info["margin"] == 0.05 and info["holdout"]["setup_seeds"] == scenario_seeds(0, 3)[2:]
    assert info["setups"] == 2 and info["setup_seeds"] == scenario_seeds(0, 2) and info["views"] <= 5
    loo = info["leave_one_out"]
    assert loo["setups"] == 2 and 0 <= loo["met"] <= 2 and loo["share"] == loo["met"] / 2
    cands = generate_candidates(box, scanner, roi.mask(box), seed=0, **OPTS)
    chosen = [cands[q.candidate] for q in p.poses]
    assert [c.exposure_us for c in chosen] == [q.exposure_us for q in p.poses]
    # every exposure of the chosen views, as the planner scanned them (one registration per view)
    sub = [i for i, c in enumerate(cands) if c.view in {x.view for x in chosen}]
    mats = scenario_matrices(box, scanner, [cands[i] for i in sub], roi.mask(box), info["setup_seeds"], scale=0.15)
    rows = [sub.index(q.candidate) for q in p.poses]
    roi_idx = np.flatnonzero(roi.mask(box))
    for f, r in ((1, 0.5), (3, 0.2)):
        cols = np.flatnonzero(box.face_ids[roi_idx] == f)
        worst = min(group_coverage(M, box.areas[roi_idx], [(cols, r)], rows)[0] for M in mats)
        assert worst == pytest.approx(info["faces"][str(f)]["worst"], abs=1e-12)
        if not info["faces"][str(f)]["setups_unreachable"]:
            assert worst >= r - 1e-6
        for M in mats:  # the margin: r + 0.05 where the setup's short list allows it
            can = group_coverage(M, box.areas[roi_idx], [(cols, r)], range(M.shape[0]))[0]
            if can >= r:
                assert group_coverage(M, box.areas[roi_idx], [(cols, r)], rows)[0] >= min(r + 0.05, can) - 1e-9
    # the hold-out setup (seed 3 of the plan's sequence, not planned for): the plan checked on it
    held = scenario_matrices(box, scanner, [cands[i] for i in sub], roi.mask(box), scenario_seeds(0, 3)[2:],
                             scale=0.15)[0]
    ok = all(group_coverage(held, box.areas[roi_idx], [(np.flatnonzero(box.face_ids[roi_idx] == f), r)],
                            rows)[0] >= r - 1e-9 for f, r in ((1, 0.5), (3, 0.2)))
    assert info["holdout"]["met"] == int(ok) and info["holdout"]["setups"] == 1
    met = [all(group_coverage(M, box.areas[roi_idx], [(np.flatnonzero(box.face_ids[roi_idx] == f), r)],
                              rows)[0] >= r - 1e-9 for f, r in ((1, 0.5), (3, 0.2))) for M in mats]
    assert info["setups_met"] == sum(met) and info["setups_met_share"] == pytest.approx(sum(met) / 2)
    from vpp.planning.report import write_report

    write_report(tmp_path, box, scanner, p, roi.mask(box))
    page = (tmp_path / "report.html").read_text()
    assert f"met in {info['setups_met']} of 2 what-if setups" in page
    assert f"On 1 what-if setup it was not made with, the plan meets every requirement in {int(ok)}" in page
    assert "worst of 2 what-if setups" in page and f"3: {info['faces']['3']['worst']:.0%}" in page
    # the what-if setups are the planner's own: not an execution's, and another seed, other setups
    assert min(scenario_seeds(0, 2)) > 10_000 * 1000 and set(scenario_seeds(1, 2)).isdisjoint(scenario_seeds(0, 2))


def test_what_if_cache_gives_the_same_matrices_without_scanning(box, tmp_path, monkeypatch):
    """A second plan with more setups scans only the new setup; the cached setup's matrix is the
    scanned one, and an entry of another part or scale is not read."""
    from vpp.planning import whatif
    from vpp.simulation.twin import RealityTwin

    scanner = Scanner.preset()
    mask = np.ones(box.n_triangles, bool)
    cands = generate_candidates(box, scanner, mask, seed=0, **OPTS)[:6]
    fresh = scenario_matrices(box, scanner, cands, mask, scenario_seeds(0, 2), scale=0.15)
    first = scenario_matrices(box, scanner, cands, mask, scenario_seeds(0, 1), scale=0.15, cache_dir=tmp_path)
    assert (first[0] != fresh[0]).nnz == 0
    calls = []
    scan = RealityTwin.scan_exposures
    monkeypatch.setattr(RealityTwin, "scan_exposures", lambda self, *a, **k: calls.append(1) or scan(self, *a, **k))
    said = []
    again = scenario_matrices(box, scanner, cands, mask, scenario_seeds(0, 2), scale=0.15, cache_dir=tmp_path,
                              progress=said.append)
    views = len({c.view for c in cands})
    assert len(calls) == views  # setup 2 only
    assert all((a != b).nnz == 0 for a, b in zip(again, fresh))
    assert any(f"{views} from the cache" in m for m in said)
    assert fresh[1].nnz > 0 and (fresh[0] != fresh[1]).nnz > 0  # the setups differ: the test can fail
    calls.clear()
    scenario_matrices(box, scanner, cands, mask, scenario_seeds(0, 1), scale=0.2, cache_dir=tmp_path)
    assert len(calls) == views  # another scale: nothing reused
    assert not list(tmp_path.rglob("*.tmp"))
    monkeypatch.setenv("VPP_CACHE", str(tmp_path / "mine"))
    assert whatif.default_cache_dir() == tmp_path / "mine"
    monkeypatch.delenv("VPP_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert whatif.default_cache_dir() == tmp_path / "xdg" / "vpp"


def test_what_if_scans_in_worker_processes_equal_one_process(box, tmp_path):
    """Two worker processes scan the same (setup, view) pairs as one process, bit for bit (each
    scan is seeded by its own setup and view), and what they leave in the cache is read back."""
    scanner = Scanner.preset()
    mask = np.ones(box.n_triangles, bool)
    cands = generate_candidates(box, scanner, mask, seed=0, **OPTS)[:8]
    seeds = scenario_seeds(0, 1)
    one = scenario_matrices(box, scanner, cands, mask, seeds, scale=0.15)
    two = scenario_matrices(box, scanner, cands, mask, seeds, scale=0.15, workers=2, cache_dir=tmp_path)
    assert len({c.view for c in cands}) >= 2 and all(M.nnz > 0 for M in one)
    assert all((a != b).nnz == 0 for a, b in zip(one, two))
    said = []
    again = scenario_matrices(box, scanner, cands, mask, seeds, scale=0.15, cache_dir=tmp_path, progress=said.append)
    assert all((a != b).nnz == 0 for a, b in zip(one, again))
    assert any("from the cache" in m for m in said)


def test_cache_code_key_ignores_comments_and_docstrings_not_code(tmp_path):
    """The what-if cache's code key: a reworded comment or docstring keeps it, a changed constant
    or statement does not (each would otherwise throw away hours of what-if scans or keep stale ones)."""
    from vpp.planning.whatif import _code_text

    def text(src):
        f = tmp_path / "m.py"
        f.write_text(src)
        return _code_text(f)

    base = text('"""Module."""\nX = 1  # mm\n\ndef f(a):\n    """Doc."""\n    return a * X\n')
    assert text('"""Other words."""\nX = 1  # metres, say\n\ndef f(a):\n    """More."""\n    return a * X\n') == base
    assert text('X = 1\n\ndef f(a):\n    return a * X\n') == base
    assert text('"""Module."""\nX = 2  # mm\n\ndef f(a):\n    """Doc."""\n    return a * X\n') != base
    assert text('"""Module."""\nX = 1\n\ndef f(a):\n    """Doc."""\n    return a + X\n') != base
    assert text('"""Module."""\nX = 1\n\ndef f(a):\n    """Doc."""\n    return "Doc."\n') != base
    j = tmp_path / "t.json"
    j.write_text('{"a": 1}')
    assert _code_text(j) == b'{"a": 1}'


def test_cli_rejects_a_negative_setup_count(box, tmp_path):
    import json

    from vpp.cli import main
    from vpp.simulation.plyio import write_mesh_ply

    mesh, r = tmp_path / "box.ply", tmp_path / "roi.json"
    write_mesh_ply(mesh, box.vertices, box.triangles, box.face_ids)
    r.write_text(json.dumps({"specs": [{"name": "t", "type": "flatness", "faces": [1]}]}))
    assert main(["plan", str(mesh), "--roi", str(r), "--robust", "-1", "--out", str(tmp_path / "o"), "-q"]) == 2
    for bad in (["--robust-margin", "1.5"], ["--robust-margin", "-0.1"], ["--holdout", "-1"], ["--workers", "0"],
                ["--min-headroom", "1"], ["--min-headroom", "-0.2"],
                ["--exposures-per-pose", "0"]):
        assert main(["plan", str(mesh), "--roi", str(r), "--robust", "2", *bad, "--out", str(tmp_path / "o"),
                     "-q"]) == 2
    assert not (tmp_path / "o").exists()


def test_cli_robust_plan_without_its_leave_one_out_estimate(box, tmp_path):
    import json

    from vpp.cli import main
    from vpp.simulation.plyio import write_mesh_ply

    mesh, r = tmp_path / "box.ply", tmp_path / "roi.json"
    write_mesh_ply(mesh, box.vertices, box.triangles, box.face_ids)
    r.write_text(json.dumps({"specs": [{"name": "t", "type": "flatness", "faces": [1], "required_coverage": 0.3}]}))
    out = tmp_path / "o"
    assert main(["plan", str(mesh), "--roi", str(r), "--coverage", "fov", "--robust", "2", "--shortlist", "2",
                 "--scale", "0.15", "--no-leave-one-out", "--no-cache", "--no-robot", "--out", str(out), "-q"]) in (0, 2)
    robust = json.loads((out / "plan.json").read_text())["solver"]["robust"]
    assert robust["setups"] == 2 and "leave_one_out" not in robust


def test_a_pose_budget_keeps_the_poses_that_meet_the_most_setups_in_full(box):
    """--max-poses below the optimum keeps the plan of that size that meets every requirement in
    the most setups (base and what-if; then the most requirements, then coverage): never worse
    than the best of the optimum's own poses, and here better, from a pose the optimum did not
    take (the beam of setcover.most_blocks); its setups met recomputed from the scans."""
    scanner = Scanner.preset()
    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1], "required_coverage": 0.6},
                               {"name": "ends", "type": "parallelism", "faces": [3, 4], "required_coverage": 0.2}]},
                    box)
    kw = dict(coverage="simulated", candidate_options=OPTS, scale=0.15, robust=2, shortlist=5)
    full = plan(box, roi, scanner, **kw)
    assert len(full.poses) >= 2
    cut = plan(box, roi, scanner, max_poses=1, **kw)
    assert "leave_one_out" not in cut.solver["robust"]  # the estimate is of the full plan's method
    pool = sorted(q.candidate for q in full.poses)
    kept = sorted(q.candidate for q in cut.poses)
    assert len(kept) == 1
    both = sorted(set(pool) | set(kept))
    cands = generate_candidates(box, scanner, roi.mask(box), seed=0, **OPTS)
    sub = [i for i, c in enumerate(cands) if c.view in {cands[j].view for j in both}]
    mats = [M[[sub.index(i) for i in both]] for M in scenario_matrices(
        box, scanner, [cands[i] for i in sub], roi.mask(box), full.solver["robust"]["setup_seeds"], scale=0.15)]
    roi_idx = np.flatnonzero(roi.mask(box))
    groups = [(np.flatnonzero(box.face_ids[roi_idx] == f), r) for f, r in ((1, 0.6), (3, 0.2), (4, 0.2))]

    from vpp.planning.matrix import coverage_matrix

    blocks = [coverage_matrix(box, scanner, [cands[i] for i in both], roi.mask(box), "simulated", scale=0.15)] + mats

    def score(rows):  # what the budget maximises, in order: blocks met in full, requirements met, coverage
        cov = [group_coverage(M, box.areas[roi_idx], groups, rows) for M in blocks]
        ok = [c >= [r - 1e-9 for _, r in groups] for c in cov]
        return sum(o.all() for o in ok), sum(int(o.sum()) for o in ok), round(float(sum(c.sum() for c in cov)), 9)

    each = [score([both.index(k)]) for k in pool]
    assert len(set(each)) > 1                     # the choice matters on this instance
    assert score([both.index(kept[0])]) > max(each) and kept[0] not in pool
    assert cut.solver["robust"]["setups_met"] == sum(
        all(group_coverage(M, box.areas[roi_idx], groups, [both.index(i) for i in kept]) >= [r - 1e-9 for _, r in groups])
        for M in mats)


def test_leave_one_out_counts_the_setups_a_plan_made_without_them_misses():
    """Candidate 0 covers the one face in the base block and in setups 1 and 2; setup 3 needs
    candidate 1 as well. The plan made without setup 3 is {0}, which misses setup 3; the plans made
    without setup 1 or 2 still carry candidate 1 for setup 3 and meet them: 2 of 3."""
    from vpp.planning.robust import leave_one_out

    base = sparse.csr_matrix(np.array([[1, 1], [0, 0]], bool))
    s1 = s2 = base
    s3 = sparse.csr_matrix(np.array([[1, 0], [0, 1]], bool))
    groups = [(np.array([0, 1]), 1.0)]
    A_all, areas_all, groups_all = stack(base, [s1, s2, s3], np.ones(2), groups)
    assert sorted(solve(A_all, areas_all, groups_all).chosen) == [0, 1]
    np.testing.assert_array_equal(leave_one_out(A_all, areas_all, groups_all, len(groups)), [True, True, False])
    # with only the setups that candidate 0 meets, every left-out setup is met
    A2, areas2, groups2 = stack(base, [s1, s2], np.ones(2), groups)
    assert leave_one_out(A2, areas2, groups2, len(groups)).all()


def test_report_flags_a_spec_its_worst_what_if_setup_leaves_short(tmp_path):
    """The status is the coverage model's; a robust plan's report marks a spec 'at risk' when a
    face of it falls below the requirement in the worst what-if setup."""
    from vpp.planning.plan import Plan, PlannedPose
    from vpp.planning.report import write_report

    box = faced_box()
    roi = parse_roi({"specs": [{"name": "top", "type": "flatness", "faces": [1], "required_coverage": 0.5},
                               {"name": "side", "type": "surface", "faces": [3], "required_coverage": 0.2}]}, box)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 250.0
    specs = [{"name": n, "faces": [f], "required_coverage": r, "predicted": {"learned": None, "fov": {str(f): 1.0},
              "simulated": {str(f): 0.9}}, "status": "ok"} for n, f, r in (("top", 1, 0.5), ("side", 3, 0.2))]
    solver = {"status": "optimal", "objective": 1.0, "bound": 1.0, "gap": 0.0, "seconds": 0.1,
              "robust": {"setups": 3, "views": 2, "setups_met": 2, "faces": {"1": {"worst": 0.7}, "3": {"worst": 0.1}}}}
    p = Plan([PlannedPose(T, 500.0)], specs, "simulated", solver, {},
             {m: np.zeros(box.n_triangles, bool) for m in ("fov", "simulated")})
    write_report(tmp_path, box, Scanner.preset(), p, roi.mask(box))
    html = (tmp_path / "report.html").read_text()
    assert "<tr class='ok'><td>top" in html and "<tr class='at-risk'><td>side" in html
    assert "faces 3 below 20% in the worst what-if setup" in html


def test_what_if_cache_removes_the_least_recently_used_entries(box, tmp_path, monkeypatch):
    """Under $VPP_CACHE_MAX_MB the cache keeps its size: opening it (a plan) removes whole
    entries of other parts or code versions, least recently used first, never the one in use;
    within the limit nothing is removed; a malformed limit is refused by name."""
    import os

    from vpp.errors import ConfigError
    from vpp.planning import whatif

    root = tmp_path / "whatif"
    sizes = {"old": 300_000, "mid": 300_000, "new": 300_000}
    for k, (name, n) in enumerate(sizes.items()):
        d = root / name
        d.mkdir(parents=True)
        (d / "a.npz").write_bytes(b"x" * n)
        os.utime(d, (1_000_000 + 1000 * k, 1_000_000 + 1000 * k))
    scanner = Scanner.preset()
    mask = np.ones(box.n_triangles, bool)
    monkeypatch.setenv("VPP_CACHE_MAX_MB", "1")                   # 1 MiB: all three fit
    cache = whatif.WhatIfCache(tmp_path, box, scanner, mask, 0.15, 4)
    assert sorted(p.name for p in root.iterdir()) == ["mid", "new", "old"]
    # the entry in use, written after the others, is the most recent
    cache.put(1, 2, np.eye(4), [1000.0], [np.ones(box.n_triangles, bool)])
    os.utime(cache.folder, (1_000_000 + 5000, 1_000_000 + 5000))
    monkeypatch.setenv("VPP_CACHE_MAX_MB", str(400_000 / (1 << 20)))   # room for one old entry
    again = whatif.WhatIfCache(tmp_path, box, scanner, mask, 0.15, 4)
    assert again.folder == cache.folder
    assert sorted(p.name for p in root.iterdir()) == sorted(["new", cache.folder.name])
    assert again.get(1, 2, np.eye(4), [1000.0], box.n_triangles)[0].all()
    # a limit below the entry in use removes every other, and keeps it
    assert whatif.prune_cache(tmp_path, cache.folder, 0) == [root / "new"]
    assert [p.name for p in root.iterdir()] == [cache.folder.name]
    monkeypatch.setenv("VPP_CACHE_MAX_MB", "lots")
    with pytest.raises(ConfigError, match="VPP_CACHE_MAX_MB"):
        whatif.WhatIfCache(tmp_path, box, scanner, mask, 0.15, 4)
