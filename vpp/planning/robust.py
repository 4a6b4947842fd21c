"""Plans that hold under the setup's spread: scenario-robust set covering (``--robust K``).

A coverage model predicts one outcome per scan; the shop floor gives another each time the part is
fixtured: one batch of milled aluminium is glossier or darker than the CAD's material, tool marks
run another way, the room is brighter, the optics are focused a little off, a clamp sits where it
sits. A plan with the fewest poses under one prediction leaves no margin, so a face that the model
says is just covered is short as soon as the setup is less kind (the first-time-right benchmark
measured this: nominal plans met every spec in 0 of 20 twin executions, each face in 15–85 %).

``--robust K`` plans against K *what-if setups* as well: each is the virtual scanner with every
physics term on, its parameters drawn from the nuisance distribution of
:mod:`vpp.simulation.twin` (materials per face, micro-geometry, ambient light, lens distortion,
inter-reflection, defocus, subsurface, fixtures; DESIGN.md's list), one draw per setup shared by all
the poses of that setup, as one execution shares them. Every requirement must then hold under the
base model *and* under each of the K setups: the set-cover ILP of :mod:`vpp.planning.setcover`
with K + 1 blocks of columns, one per setup (scenario-based robust optimisation; with K setups
drawn at random, a plan that holds in all of them fails a new setup with probability about
1/(K + 1) per binding requirement).

The setups' seeds are the planner's own (:func:`scenario_seeds`), disjoint from any execution's.
This is a calibrated prior: the planner knows the distribution of reality's nuisance but not the
draw of a given execution; with a real scanner the distribution is what ``vpp diagnose`` fits
over a shop's recordings. The robot's pose error is in the setups too, drawn per view as
each execution draws it per scan, and each what-if recording is registered to the part (ICP from
the nominal pose) and labelled as an execution's recordings are: on the small faces that glossy
metal returns light from only in a narrow glint, a pose 0.1–1 mm and 0.01–0.1° off takes coverage
away (the Stair's risers: 0.14 at the nominal pose, 0.00 after the miss and ICP, in one measured
setup), and a planner that leaves it out is optimistic there.

The what-if scans themselves, their registration and labelling, their cost and their cache are
in :mod:`vpp.planning.whatif`; this module chooses what to scan (the short list, the setups'
seeds), stacks the instance and estimates the plan's first-time-right rate.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy import sparse

from vpp.planning.candidates import Candidate

#: Offset of the planner's what-if seeds: execution draws (benchmarks, datasets) use small seeds.
SEED_BASE = 900_000_000


def scenario_seeds(seed: int, k: int) -> list[int]:
    """The setup seeds of the K what-if setups of a plan with ``seed`` (disjoint from executions)."""
    return [SEED_BASE + 100_000 * (int(seed) % 1000) + 1000 * s for s in range(int(k))]


def shortlist_views(A: sparse.csr_matrix, areas: np.ndarray, groups, candidates: list[Candidate],
                    n_views: int, first=()) -> list[int]:
    """Up to ``n_views`` view ids: those of ``first`` (e.g. the base model's greedy plan), then,
    round-robin over the groups (faces with fewer covering views first), each group's next best
    view by the fraction of its face that the view's best candidate covers under the base model.
    Views that cover nothing required are never listed."""
    A = sparse.csr_matrix(A, dtype=float)
    n_g = len(groups)
    W = np.zeros((A.shape[1], n_g))
    for g, (idx, _) in enumerate(groups):
        total = areas[idx].sum()
        if total > 0:
            W[idx, g] = areas[idx] / total
    frac = np.asarray(A @ W)                         # (n_candidates, n_groups)
    views = np.array([c.view for c in candidates])
    ids = np.unique(views)
    best = np.zeros((len(ids), n_g))
    np.maximum.at(best, np.searchsorted(ids, views), frac)
    picked: list[int] = []
    for v in dict.fromkeys(int(candidates[j].view) for j in first):
        if len(picked) < n_views:
            picked.append(v)
    ranked = [[int(ids[i]) for i in np.argsort(-best[:, g], kind="stable") if best[i, g] > 0] for g in range(n_g)]
    by_need = sorted(range(n_g), key=lambda g: (len(ranked[g]), g))
    while len(picked) < n_views and any(ranked):
        for g in by_need:
            while ranked[g] and ranked[g][0] in picked:
                ranked[g].pop(0)
            if ranked[g] and len(picked) < n_views:
                picked.append(ranked[g].pop(0))
    return picked


def planner_shortlist(A, areas, groups, candidates: list[Candidate], n_views: int, cost=None) -> list[int]:
    """The views ``vpp plan --robust`` scans under its what-if setups: the base model's greedy
    plan (``cost`` its tie-break) first, then :func:`shortlist_views`'s round-robin."""
    from vpp.planning.setcover import greedy_cover

    first = greedy_cover(A, areas, groups, cost=cost)
    return shortlist_views(A, areas, groups, candidates, int(n_views), first)


def stack(A: sparse.csr_matrix, scenarios: list[sparse.csr_matrix], areas: np.ndarray, groups,
          scenario_areas=None, scenario_groups=None):
    """The robust set-cover instance: columns = the base matrix's then each setup's, groups
    repeated per block with their columns offset (the base groups first, in order). The setups'
    blocks have ``scenario_areas`` and ``scenario_groups`` (default: the base's ``areas`` and
    ``groups``; they differ when the base is an expected-coverage instance of several columns per
    triangle, :func:`vpp.planning.expected.instance`), the same number of groups in every block."""
    s_areas = np.asarray(areas if scenario_areas is None else scenario_areas, float)
    s_groups = groups if scenario_groups is None else scenario_groups
    if len(s_groups) != len(groups):
        raise ValueError(f"the setups' blocks need as many groups as the base ({len(s_groups)} against {len(groups)})")
    n0, n = A.shape[1], len(s_areas)
    blocks = [sparse.csr_matrix(A, dtype=bool)] + [sparse.csr_matrix(S, dtype=bool) for S in scenarios]
    A_all = sparse.hstack(blocks, format="csr")
    areas_all = np.concatenate([np.asarray(areas, float)] + [s_areas] * len(scenarios))
    groups_all = [(np.asarray(idx), r) for idx, r in groups]
    groups_all += [(np.asarray(idx) + n0 + b * n, r) for b in range(len(scenarios)) for idx, r in s_groups]
    return A_all, areas_all, groups_all


def setups_met(A, areas, groups, chosen, n_groups: int, redundancy: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Of a stacked instance (:func:`stack`; ``n_groups`` groups per block, the base block
    first), the coverage of each block's groups by ``chosen`` (n_blocks, n_groups) and, per block,
    whether ``chosen`` meets every group's *base* requirement there (n_blocks,) bool: a setup
    met in full, as an execution in that setup would be first time right (the margin of
    ``--robust-margin`` is slack for the search, not part of the requirement)."""
    from vpp.planning.setcover import group_coverage

    cov = group_coverage(A, areas, groups, chosen, redundancy).reshape(-1, n_groups)
    req = np.array([r for _, r in groups[:n_groups]])
    return cov, (cov >= req[None, :] - 1e-9).all(axis=1)


def leave_one_out(A, areas, groups, n_groups: int, cost=None, time_limit: float = 10.0, redundancy: int = 1,
                  progress: Callable[[str], None] | None = None, exclusive=None, search=None) -> np.ndarray:
    """(K,) bool: for each what-if setup k of a stacked instance (:func:`stack`; ``n_groups`` groups
    per block, the base block first), whether the plan made without setup k meets every
    requirement under setup k.

    The plan's own setups say nothing about a new one (it was made to meet them all); its mean
    is the leave-one-out estimate of the probability that a plan made this way meets a setup it
    was not made with — one execution's setup, that is the first-time-right rate. Each of the K
    plans is solved as the plan itself is (greedy, local search, ILP within ``time_limit``, over
    ``search`` and with one set per robot pose under ``exclusive``, as :func:`solve` takes them),
    with setup k's requirements set to 0."""
    from vpp.planning.setcover import solve

    say = progress or (lambda m: None)
    K = len(groups) // n_groups - 1
    out = np.zeros(K, bool)
    for k in range(K):
        lo, hi = (k + 1) * n_groups, (k + 2) * n_groups
        without = [(idx, 0.0 if lo <= g < hi else r) for g, (idx, r) in enumerate(groups)]
        res = solve(A, areas, without, cost=cost, time_limit=time_limit, redundancy=redundancy, search=search,
                    exclusive=exclusive)
        out[k] = bool(setups_met(A, areas, groups, res.chosen, n_groups, redundancy)[1][k + 1])
        say(f"leave one setup out: {k + 1}/{K} ({int(out[:k + 1].sum())} met so far)")
    return out
