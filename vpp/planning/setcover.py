"""Set cover: the fewest scanner poses that give every specified face its required coverage.

Inputs (shapes and units):

- ``A``: (n_candidates, n_triangles) bool, dense or scipy sparse: ``A[j, i]`` is True when
  candidate pose j covers triangle i (from the coverage model: learned, FOV-only or simulated).
- ``areas``: (n_triangles,) float, mm², triangle areas.
- ``groups``: list of ``(triangles, required)``: the triangle indices (int array) of one face and
  the fraction of that face's area that must be covered. One group per (spec, face) pair, so the
  same face may appear in several groups with different requirements.
- ``cost``: optional (n_candidates,) float ≥ 0, a tie-break only (exposure time, robot motion...):
  among plans with the fewest poses, the cheapest.

**The exact model.** Coverage of a face by a *set* of poses is the area of the union of what each
pose covers, which is not linear in the choice. With binary x_j (pose j chosen) and one variable
y_i per triangle::

    minimise    Σ_j x_j  +  ε Σ_j cost'_j x_j
    subject to  y_i ≤ Σ_{j covers i} x_j               for every triangle i
                Σ_{i ∈ face g} area_i y_i ≥ req_g · area(face g)   for every group g
                x_j ∈ {0, 1},   0 ≤ y_i ≤ 1   (y continuous)

y may stay continuous. For integral x the first and last constraints say y_i ≤ min(1, Σ x_j),
which is 1 when some chosen pose covers i and 0 when none does. The group constraints only ever
need y large, so an x is feasible exactly when setting every y_i to that bound, the indicator
"i is covered by the chosen set", meets every group: the union coverage, computed exactly. Making
y binary would add nothing but branching. (The LP relaxation, with fractional x, is weaker; that
is what branch and bound closes.)

**Reduction.** Triangles with the same coverage signature (the same set of covering candidates)
have the same y in every solution that matters, so they merge into one element whose weight in
each group is the summed area of that group's triangles with that signature. Signatures are
computed once over all grouped triangles and shared across groups; triangles no candidate covers
drop out (their y is 0). What is left are the cells of the arrangement of the candidates'
patches: 100k triangles under 500 random disk-shaped patches leave about 12.7k elements.

**Solving.** A greedy solution (largest capped, requirement-normalised gain first, then redundant
poses removed, then pairs of poses replaced by one candidate while one can: a 2-for-1 local
search) gives an upper bound; on models of more than :data:`DESTROY_MIN_ELEMENTS` elements a
destroy-and-repair search (:func:`_destroy_repair`: 2–3 poses out at random, the greedy
completes the rest, seeded) then looks for a smaller plan for a share of the time limit; then
``scipy.optimize.milp`` (HiGHS branch and cut) minimises the pose count alone (an integral
objective, which HiGHS uses to prune) under a time limit, and the tie-break cost is applied
afterwards by swapping chosen poses for cheaper ones that keep every requirement met.
Candidates whose coverage rows repeat another's are dropped from the ILP
(all but the cheapest, or the k cheapest under redundancy k). The best plan found is returned,
with a lower bound (HiGHS's dual bound or the area bound, whichever is higher) and the gap.

**Margin** (``margin``). Plans of the fewest poses are many, and the set cover alone cannot tell
them apart; on the reality twin they differ (the cylinder's two 5-pose plans: first time right in
4 and in 8 of 10 draws). With ``margin`` the plan returned is, among those of its size met, the one
whose weakest face keeps the most of its :func:`headroom` (what the poses see at all above the
requirement, over what every candidate sees above it): the destroy-and-repair walk keeps the best
of the equal plans it meets, and :func:`_margin_swaps` swaps single poses while the margin rises.
A floor on the headroom (``vpp plan --min-headroom``) is a constraint instead, at the price of
poses: :func:`vpp.planning.plan.headroom_instance`.

**Core.** On models of more than :data:`CORE_FIRST_ELEMENTS` merged elements the ILP is first
solved on a *core* of the candidates, as large set-covering codes do: the greedy solution and the
:data:`CORE_PER_STEP` best-scoring candidates of each greedy step. Restricted to the core, the
elements merge by their coverage over the core alone, so the model shrinks by orders of
magnitude (under redundancy each triangle keeps the whole problem's need, min(k, all its
candidates), not the core's count of them, so that the core's plan meets the whole problem). The
core's plan is feasible for the whole problem (its coverage is checked on all elements), at most
the greedy size, and optimal among the core (``core_optimal``). On models of
at most :data:`CORE_MIN_ELEMENTS` elements, or of at most :data:`WHOLE_MAX_CANDIDATES`
candidates, the whole model is then searched for a plan with fewer poses than that; above both
(simulated matrices: noisy coverage edges leave 33k elements on the Pocket example, 134k on a
158k-triangle ROI, on which HiGHS finds neither a plan nor a bound in a minute) the core's plan
is the answer. The bound reported is then the area bound of the
whole problem (HiGHS's holds for the core only); a plan that meets it is ``optimal``.

**Small plans proved by enumeration.** HiGHS's LP bound of a covering with fractional
requirements is weak (1 pose where 3 are needed, on a new user's 120 × 80 mm plate), and proving
a 3-pose plan optimal took it past the 60 s limit. Where the best plan known has at most 4
candidates, every plan of one candidate fewer is tried instead: pairs all at once from the sparse
coverage (their union's area per group is the two areas less the overlap, one sparse product
per group), triples by :func:`exhaustive_blocks`. None meets every requirement: the plan is
optimal (bound = its size, gap 0); one does: it is the new incumbent, and one fewer is tried.
The plate: 66 s → 0.7 s for the FOV-only plan, proved optimal (benchmarks/RESULTS.md, session 20).

**Searching below the incumbent.** The whole model's ILP carries the cut Σ x_j ≤ (best plan
known) − 1: HiGHS stops as soon as it finds a smaller plan or proves there is none, in which case
the plan known is optimal.

**Redundancy.** With ``redundancy`` k > 1 a triangle counts as covered only when k chosen poses
cover it (or, where fewer than k candidates can, all of those): the link becomes
k_e · y_e ≤ Σ_{j covers e} x_j with k_e = min(k, number of candidates covering e), and the y_e
with k_e > 1 are binary (a continuous one would credit a partial count). A plan with
k = 2 survives the loss of any one pose's view of a triangle (a specular highlight that the model
missed, a pose error, a noisy scan), at the price of more poses; what each face can reach is the
same as with k = 1, so no requirement becomes infeasible by asking for redundancy.

**One element per robot pose** (``exclusive``). When the rows are sets of one robot pose's
exposures (:func:`vpp.planning.matrix.exposure_sets`), a plan may take at most one set per pose:
Σ_{j of pose v} x_j ≤ 1 for every pose v, so the objective counts robot poses and no pose takes
more exposures than a set holds. The greedy, the local searches, the core and the whole ILP
all keep it; rows that repeat another's are merged only within one pose.

**Fewer poses than the optimum** (:func:`most_blocks`). A cover over scenarios (what-if or
sampled setups, the groups repeated block after block) asks every requirement in every block; with
a pose budget below its optimum, the question becomes which plan of that size meets every
requirement in the most blocks. A beam search answers it for each size, exhaustively when the beam
holds every plan, so the planner can show what each pose buys and ``--max-poses`` can keep the
best plan of its size rather than a subset of the optimum's poses.

**Infeasible requirements.** Before solving, each group is checked against the union of *all*
candidates; a group that even all candidates together cannot satisfy is listed in ``unmet`` and
left out of the optimisation (its faces still count wherever other groups use them), so the rest
of the plan is still optimal. Lower its requirement or add candidates to satisfy it.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.optimize import Bounds, LinearConstraint, milp

#: Relative slack on each group's requirement, in units of the face's area, so that a face
#: required at 100 % and covered by every triangle is not refused for rounding.
REQ_TOL = 1e-9
#: Sum of the tie-break terms over any plan stays below this, far under the value of one pose,
#: so that HiGHS's relative gap can never trade a pose for a cheaper plan.
TIE_BREAK_TOTAL = 0.1
#: Link non-zeros above which HiGHS runs without presolve, so that its time limit holds.
PRESOLVE_MAX_NNZ = 4_000_000
#: Merged elements above which the ILP is solved on a core of the candidates only (see the
#: module docstring), and the candidates that each greedy step adds to the core. Measured: a
#: FOV-only matrix of the 158k-triangle cylinder ROI merges to 20k elements, which HiGHS solves to
#: optimality in 14 s; the Pocket example's simulated matrix to 33k, on which it finds nothing in
#: 60 s (its core: 3 poses, proved optimal among the core in 3 s); the cylinder's simulated one
#: to 134k.
CORE_MIN_ELEMENTS = 25_000
#: Merged elements above which the core is solved first, its plan the whole model's incumbent.
CORE_FIRST_ELEMENTS = 5_000
CORE_PER_STEP = 8
#: Candidates up to which the whole model is searched after the core however many elements it has:
#: few binary variables branch little. Measured: the stair's robust instance (24 what-if setups,
#: 24 views at their four exposures, 107 515 elements): the whole model proved optimal in 9 s,
#: 29 s for the whole solve beside a benchmark job.
WHOLE_MAX_CANDIDATES = 64
#: Link non-zeros above which the whole model is not searched after the core has a plan: HiGHS
#: overruns its time limit there (measured: the Pocket's learned matrix at 1 mm, 800 candidates,
#: 4.7 M non-zeros without presolve: 157 s against a 57 s limit, nothing found).
WHOLE_MAX_NNZ = 2_000_000


#: What each status says of the plan's pose count, in words for the report.
STATUS_MEANING = {
    "optimal": "proved the fewest poses",
    "exhaustive": "found by trying every plan of its size; the fewest poses where the gap is 0",
    "core_optimal": ("the fewest poses among the core's candidates (the greedy's and their runners-up); the bound "
                     "holds for all candidates, and the gap is what is left unproved, not what the plan loses"),
    "time_limit": "HiGHS's best plan at its time limit; the gap is what is left unproved",
    "greedy": ("the greedy plan (improved by swaps and by re-choosing a few poses at a time): nothing better was "
               "found in time; the gap is what is left unproved"),
    "beam": "the beam search's plan, fewer poses than the set cover's",
    "empty": "nothing to choose",
    "infeasible": "no plan with one exposure set per pose meets every face",
}


def status_meaning(status: str) -> str:
    """:data:`STATUS_MEANING` of a status, also of a compound one ("core_optimal, optimal by
    exhaustive search"), "" for an unknown one."""
    head = str(status).split(",")[0].strip()
    text = STATUS_MEANING.get(head, "")
    if "optimal by exhaustive search" in str(status):
        text = "proved the fewest poses by an exhaustive search of the smaller plans"
    return text


@dataclass(frozen=True)
class CoverResult:
    """A set-cover answer.

    Attributes:
        chosen: candidate indices, in scanning order (nearest-neighbour tour improved by 2-opt
            over ``positions`` when given; otherwise ascending).
        status: ``"optimal"`` (HiGHS proved it, or the count meets the area bound),
            ``"core_optimal"`` (optimal among the core's candidates, large models),
            ``"time_limit"`` (HiGHS's incumbent at the limit, gap > 0 possible), ``"greedy"``
            (HiGHS had nothing better than the greedy solution in time), ``"empty"`` (no group
            is both required and satisfiable: nothing to choose), or ``"infeasible"`` (under
            ``exclusive``, HiGHS proved that no plan with one candidate per label meets every
            satisfiable group; ``chosen`` is then the greedy's, ``feasible`` False).
        objective: Σ x_j + ε Σ cost'_j x_j of ``chosen`` (= the number of poses when no cost).
        bound: HiGHS's dual bound on that objective (a lower bound on any plan).
        gap: (objective − bound) / objective, 0 when proved optimal or empty.
        seconds: wall time of the whole call.
        greedy_size: poses in the greedy solution (an upper bound on the optimum).
        feasible: ``chosen`` meets every group not in ``unmet``.
        unmet: indices of groups that no set of candidates can satisfy (the union of all
            candidates falls short), left out of the optimisation.
        coverage: (n_groups,) covered fraction of each group's face area by ``chosen``.
        n_elements: merged elements (y variables) in the model, for reporting.
    """

    chosen: list[int]
    status: str
    objective: float
    bound: float
    gap: float
    seconds: float
    greedy_size: int
    feasible: bool
    unmet: list[int]
    coverage: np.ndarray = field(repr=False)
    n_elements: int = 0


# --- input ------------------------------------------------------------------------------------

def _check(A, areas, groups, cost=None):
    """Validated (A as CSC bool, areas, [(unique indices, required)], cost or None)."""
    A = sp.csc_matrix(A, dtype=bool) if sp.issparse(A) else sp.csc_matrix(np.asarray(A, bool))
    n_c, n_t = A.shape
    areas = np.asarray(areas, float)
    if areas.shape != (n_t,):
        raise ValueError(f"set cover: areas must have shape ({n_t},) to match A {A.shape}, got {areas.shape}")
    if np.any(areas < 0) or not np.all(np.isfinite(areas)):
        raise ValueError("set cover: areas must be finite and ≥ 0")
    out = []
    for g, (idx, req) in enumerate(groups):
        idx = np.unique(np.asarray(idx, np.int64).ravel())
        if idx.size and (idx[0] < 0 or idx[-1] >= n_t):
            raise ValueError(f"set cover: group {g} names triangles outside 0..{n_t - 1}")
        req = float(req)
        if not 0.0 <= req <= 1.0:
            raise ValueError(f"set cover: group {g} requires a fraction in [0, 1], got {req}")
        out.append((idx, req))
    if cost is not None:
        cost = np.asarray(cost, float)
        if cost.shape != (n_c,) or np.any(cost < 0) or not np.all(np.isfinite(cost)):
            raise ValueError(f"set cover: cost must be finite, ≥ 0 and of shape ({n_c},)")
    return A, areas, out, cost


def _row_counts(M: sp.spmatrix, chosen) -> np.ndarray:
    """(n_columns,) int64: how many of the rows ``chosen`` of the sparse ``M`` cover each column.
    Rows taken from a CSC matrix as it is: converting a robust instance to CSR for a few rows
    would copy all of it each time."""
    return np.asarray(M[np.asarray(chosen, np.int64), :].sum(axis=0)).ravel().astype(np.int64)


def group_coverage(A, areas, groups, chosen, redundancy: int = 1, need=None) -> np.ndarray:
    """(n_groups,) fraction of each group's face area covered by the union of ``chosen`` poses
    (with ``redundancy`` k: by k of them, or by all candidates that cover the triangle; ``need``:
    (n_triangles,) the poses each triangle needs instead, as :func:`solve` takes it).

    A face of zero area counts as fully covered.
    """
    A, areas, groups, _ = _check(A, areas, groups)
    chosen = np.asarray(list(chosen), np.int64)
    covered = np.zeros(A.shape[1], bool)
    if chosen.size:
        count = _row_counts(A, chosen)
        need = (np.minimum(int(redundancy), np.diff(A.indptr)) if need is None
                else np.asarray(need, np.int64))
        covered = (count >= need) & (count > 0)
    out = np.ones(len(groups))
    for g, (idx, _) in enumerate(groups):
        total = areas[idx].sum()
        if total > 0:
            out[g] = areas[idx][covered[idx]].sum() / total
    return out


# --- reduction --------------------------------------------------------------------------------

@dataclass
class _Model:
    """The reduced problem: elements (merged triangles) and the groups that count."""

    B: sp.csc_matrix          # (n_candidates, n_elements) bool: candidate covers element
    W: sp.csr_matrix          # (n_groups, n_elements) mm²: area of group g in element e
    face_area: np.ndarray     # (n_groups,)
    required: np.ndarray      # (n_groups,) mm², the requirement less REQ_TOL slack
    unmet: list[int]
    active: np.ndarray        # (n_groups,) bool: in the optimisation
    need: np.ndarray          # (n_elements,) int ≥ 1: chosen poses an element needs (redundancy)


def _signatures(A_sel: sp.csc_matrix, chunk: int = 16384) -> np.ndarray:
    """(n_columns,) int label per column of A_sel; equal labels ⇔ identical columns (exact)."""
    n_c, n_t = A_sel.shape
    rows = []
    for s in range(0, n_t, chunk):
        block = A_sel[:, s:s + chunk].T.toarray()          # (chunk, n_c) bool
        rows.append(np.packbits(block, axis=1))
    packed = np.ascontiguousarray(np.concatenate(rows) if rows else np.zeros((0, 1), np.uint8))
    keys = packed.view(np.dtype((np.void, packed.shape[1]))).ravel()
    _, inverse = np.unique(keys, return_inverse=True)
    return inverse.ravel()


def compress(A, areas, group_lists):
    """The same set-cover instance on fewer columns: triangles whose columns of ``A`` are equal
    and that belong to the same groups of every list of ``group_lists`` become one column, of
    their summed area; triangles in no group drop out. Every group's coverage by any choice of
    rows (and with any redundancy: equal columns have equal counts) is then what it was, so
    every solver here gives the same answer on it; only the triangle-level columns are gone.

    A robust instance repeats the ROI in each of its K + 1 blocks, and its exposure sets take
    the union of up to seven rows each (:func:`vpp.planning.matrix.exposure_sets`: 3 048 rows for
    24 views at seven exposures). On the stair (25.5 k ROI triangles a block) under 4 what-if
    setups, 128 k columns are 73 k distinct ones; compressed first, the sets are formed on those.

    Returns ``(A (n_rows, n_columns) CSC bool, areas (n_columns,), [groups remapped, one list per
    list given, requirements unchanged])``."""
    A = sp.csc_matrix(A, dtype=bool) if sp.issparse(A) else sp.csc_matrix(np.asarray(A, bool))
    n_t = A.shape[1]
    areas = np.asarray(areas, float)
    r, c, off = [], [], 0
    for groups in group_lists:
        for g, (idx, _) in enumerate(groups):
            idx = np.unique(np.asarray(idx, np.int64).ravel())
            r.append(np.full(len(idx), off + g, np.int64))
            c.append(idx)
        off += len(groups)
    r = np.concatenate(r) if r else np.zeros(0, np.int64)
    c = np.concatenate(c) if c else np.zeros(0, np.int64)
    M = sp.csc_matrix((np.ones(len(r), bool), (r, c)), shape=(off, n_t))
    used = np.flatnonzero(np.diff(M.indptr) > 0)
    labels = _signatures(sp.vstack([A[:, used], M[:, used]], format="csc")) if len(used) else np.zeros(0, np.int64)
    n_e = int(labels.max(initial=-1)) + 1
    _, first = np.unique(labels, return_index=True)
    column = np.full(n_t, -1, np.int64)
    column[used] = labels
    A_c = A[:, used[first]]
    areas_c = np.bincount(labels, weights=areas[used], minlength=n_e)
    remapped = [[(np.unique(column[np.unique(np.asarray(idx, np.int64).ravel())]), req) for idx, req in groups]
                for groups in group_lists]
    return A_c, areas_c, remapped


def _reduce(A: sp.csc_matrix, areas: np.ndarray, groups, merge: bool = True, redundancy: int = 1,
            need=None) -> _Model:
    """The reduced model of an instance (module docstring, "Reduction"). ``need``: optional
    (n_triangles,) int, the poses each triangle needs, where the candidates here are a part of
    a larger problem's (the core of :func:`solve`): the larger problem's min(redundancy, its
    candidates covering the triangle). A triangle that the candidates here cover fewer times
    cannot count and drops out; triangles merge only with triangles of the same need. Default:
    min(redundancy, the candidates here covering it)."""
    tri = np.unique(np.concatenate([g[0] for g in groups])) if groups else np.zeros(0, np.int64)
    # columns selected only where the selection drops some (a robust instance's matrix is
    # gigabytes: each copy counts); sel sorted and unique, so its ends say whether it is all
    every = lambda sel, n: len(sel) == n and (n == 0 or (sel[0] == 0 and sel[-1] == n - 1))  # noqa: E731
    A_sel = A if every(tri, A.shape[1]) else A[:, tri]
    nnz = np.diff(A_sel.indptr)
    t_need = None if need is None else np.asarray(need, np.int64)[tri]
    keep = nnz > 0 if t_need is None else (nnz > 0) & (nnz >= t_need)     # uncovered triangles drop out
    kept = np.flatnonzero(keep)
    A_kept = A_sel if every(kept, A_sel.shape[1]) else A_sel[:, kept]
    element = np.full(A.shape[1], -1, np.int64)
    if merge:
        labels = _signatures(A_kept)
        if t_need is not None:                              # one need per element
            labels = np.unique(labels * (int(t_need.max(initial=1)) + 1) + t_need[kept], return_inverse=True)[1]
        uniq, first = np.unique(labels, return_index=True)
        element[tri[keep]] = labels
        B = A_kept if np.array_equal(first, np.arange(A_kept.shape[1])) else A_kept[:, first]
        n_e = len(uniq)
    else:
        element[tri[keep]] = np.arange(len(kept))
        B = A_kept
        n_e = len(kept)
    del A_sel, A_kept
    r, c, v = [], [], []
    face_area = np.zeros(len(groups))
    req = np.zeros(len(groups))
    for g, (idx, frac) in enumerate(groups):
        face_area[g] = areas[idx].sum()
        req[g] = frac * face_area[g] - REQ_TOL * face_area[g]
        e = element[idx]
        m = e >= 0
        r.append(np.full(int(m.sum()), g))
        c.append(e[m])
        v.append(areas[idx][m])
    W = sp.csr_matrix((np.concatenate(v) if v else [], (np.concatenate(r) if r else [],
                                                       np.concatenate(c) if c else [])),
                      shape=(len(groups), n_e))
    W.sum_duplicates()
    reachable = np.asarray(W.sum(axis=1)).ravel()
    unmet = [g for g in range(len(groups)) if reachable[g] < req[g]]
    active = (req > 0) & (reachable >= req)
    B = sp.csc_matrix(B, dtype=bool)
    if t_need is None:
        need = np.minimum(max(1, int(redundancy)), np.diff(B.indptr)).astype(np.int64)
    else:
        # every triangle of an element has its need (merged by it); the element's first one's
        first_kept = first if merge else np.arange(len(kept))
        need = t_need[kept][first_kept].astype(np.int64)
    return _Model(B, W, face_area, req, unmet, active, need)


# --- greedy -----------------------------------------------------------------------------------

def _feasible(model: _Model, covered: np.ndarray) -> bool:
    got = model.W @ covered.astype(float)
    return bool(np.all(got[model.active] >= model.required[model.active]))


def _count(model: _Model, chosen) -> np.ndarray:
    chosen = list(chosen)
    if not chosen:
        return np.zeros(model.B.shape[1], np.int64)
    return _row_counts(model.B, chosen)


def _covered_by(model: _Model, chosen) -> np.ndarray:
    return _count(model, chosen) >= model.need


def _greedy(model: _Model, cost: np.ndarray | None, runners_up: set | None = None,
            labels: np.ndarray | None = None, start=()) -> list[int]:
    """Greedy cover of the active groups, then reverse deletion of redundant poses.

    Each step takes the candidate with the largest Σ_g min(gain_g, deficit_g) / required_g
    (gain capped at what the group still needs, and normalised so that a small face counts as
    much as a large one); ties go to the lower cost, then the lower index. With redundancy an
    element's gain is its area / k_e for each pose it still lacks (progress towards k_e).
    ``runners_up``, when given, receives the :data:`CORE_PER_STEP` best-scoring candidates of
    every step (the core of :func:`solve`). ``labels`` (``exclusive`` of :func:`solve`): a
    candidate whose label ≥ 0 is another chosen one's is not taken. ``start``: candidates taken
    before the first step (the repair of :func:`_destroy_repair`); the reverse deletion looks at
    them too.
    """
    B = model.B.tocsr().astype(float)
    act = np.flatnonzero(model.active)
    W = model.W[act].T.tocsc()                              # (n_e, n_active)
    need = model.required[act]
    count = np.zeros(B.shape[1], np.int64)
    k_e = model.need.astype(float)
    chosen: list[int] = []
    blocked = np.zeros(B.shape[0], bool)
    tie = np.zeros(B.shape[0]) if cost is None else cost / (cost.max() + 1.0) * 1e-9

    def take(j: int) -> None:
        chosen.append(int(j))
        if labels is not None and labels[j] >= 0:
            blocked[:] |= labels == labels[j]
        count[:] += (np.asarray(B[j].todense()).ravel() > 0)

    for j in start:
        take(j)
    while True:
        # what each group still lacks in area covered k_e times (> 0 until it is met) caps the
        # gain, which counts progress 1 / k_e per pose towards an element's k_e
        deficit = need - W.T @ (count >= model.need).astype(float)
        if np.all(deficit <= 0):
            break
        open_ = np.flatnonzero(count < model.need)
        gain = B[:, open_] @ sp.diags(1.0 / k_e[open_]) @ W[open_]      # (n_c, n_active) mm²
        gain = np.asarray(gain.todense()) if sp.issparse(gain) else gain
        score = (np.minimum(gain, np.maximum(deficit, 0)) / np.maximum(need, 1e-300)).sum(axis=1)
        score[chosen] = -1.0
        score[blocked] = -1.0
        j = int(np.argmax(score - tie))
        if score[j] <= 0:                                   # cannot happen for active groups
            break
        if runners_up is not None:
            top = np.argsort(-(score - tie), kind="stable")[:CORE_PER_STEP]
            runners_up.update(int(k) for k in top if score[k] > 0)
        take(j)
    # reverse deletion: drop poses that the others make redundant (costliest first)
    order = sorted(chosen, key=lambda j: (-(0 if cost is None else cost[j]), -chosen.index(j)))
    for j in order:
        rest = [k for k in chosen if k != j]
        if _feasible(model, _covered_by(model, rest)):
            chosen = rest
    return chosen


def greedy_cover(A, areas, groups, cost=None, redundancy: int = 1) -> list[int]:
    """Greedy candidate indices meeting every satisfiable group (see :func:`solve`)."""
    A, areas, groups, cost = _check(A, areas, groups, cost)
    return sorted(_greedy(_reduce(A, areas, groups, redundancy=redundancy), cost))


# --- ordering ---------------------------------------------------------------------------------

def scan_order(chosen, positions: np.ndarray) -> list[int]:
    """``chosen`` reordered into a short open path through ``positions[chosen]``.

    ``positions`` is (n_candidates, d) in any Euclidean space: scanner positions in mm, or joint
    vectors in rad to order by robot motion. Nearest neighbour from every start (the shortest
    kept), then 2-opt until no reversal shortens the path.
    """
    chosen = list(chosen)
    if len(chosen) <= 2:
        return chosen
    P = np.asarray(positions, float)[chosen]
    D = np.linalg.norm(P[:, None] - P[None], axis=-1)
    n = len(chosen)
    best, best_len = None, math.inf
    for s in range(n):
        path, left = [s], set(range(n)) - {s}
        while left:
            nxt = min(left, key=lambda k: D[path[-1], k])
            path.append(nxt)
            left.remove(nxt)
        length = sum(D[a, b] for a, b in zip(path, path[1:]))
        if length < best_len - 1e-12:
            best, best_len = path, length
    path = best
    improved = True
    while improved:
        improved = False
        for i in range(0, n - 1):
            for k in range(i + 1, n):
                # reverse path[i..k]; an open path has no edge before 0 or after n-1
                before = (D[path[i - 1], path[i]] if i > 0 else 0.0) + (D[path[k], path[k + 1]] if k < n - 1 else 0.0)
                after = (D[path[i - 1], path[k]] if i > 0 else 0.0) + (D[path[i], path[k + 1]] if k < n - 1 else 0.0)
                if after < before - 1e-9:
                    path[i:k + 1] = path[i:k + 1][::-1]
                    improved = True
    return [chosen[p] for p in path]


# --- exact ------------------------------------------------------------------------------------

def _objective_weights(cost: np.ndarray | None, n_c: int) -> np.ndarray:
    """(n_c,) each candidate's weight in the objective: 1 (a pose) plus its tie-break cost, scaled so
    that all of them together weigh :data:`TIE_BREAK_TOTAL`, under one pose."""
    w = np.zeros(n_c) if cost is None or cost.max() == 0 else cost / cost.max() * TIE_BREAK_TOTAL / n_c
    return 1.0 + w


def _distinct_rows(B: sp.csr_matrix, cand: np.ndarray, c_x: np.ndarray, copies: int,
                   labels: np.ndarray | None = None) -> np.ndarray:
    """``cand`` less candidates whose coverage rows repeat another's: of each set of identical rows
    the ``copies`` cheapest are kept (one is enough for a plain cover, k for redundancy k), which
    leaves the optimum unchanged. FOV-only coverage ignores the exposure, so a pose's exposures
    are such repeats, and dropping them shrinks the ILP by the number of exposures. With
    ``labels`` (one set per robot pose), rows repeat only within one label: a repeat at another
    pose may be the one a plan needs beside that pose's other sets."""
    groups: dict[tuple, list[int]] = {}
    for j in cand:
        row = B.indices[B.indptr[j]:B.indptr[j + 1]]
        label = int(labels[j]) if labels is not None else -1
        groups.setdefault((label, np.sort(row).tobytes()), []).append(int(j))
    keep = [j for same in groups.values() for j in sorted(same, key=lambda j: (c_x[j], j))[:copies]]
    return np.array(sorted(keep), np.int64)


def solve(A, areas, groups, cost=None, positions=None, time_limit: float = 60.0,
          merge: bool = True, mip_rel_gap: float = 1e-4, redundancy: int = 1, use_core: bool = True,
          search=None, exclusive=None, need=None, margin: bool = False) -> CoverResult:
    """The fewest candidates meeting every satisfiable group's required coverage.

    Args:
        A: (n_candidates, n_triangles) bool, dense or scipy sparse.
        areas: (n_triangles,) mm².
        groups: list of (triangle indices of one face, required fraction in [0, 1]).
        cost: optional (n_candidates,) ≥ 0 tie-break costs (scaled so that all of them together
            weigh less than one pose, :data:`TIE_BREAK_TOTAL`).
        positions: optional (n_candidates, d) for the scanning order (:func:`scan_order`).
        time_limit: seconds for HiGHS.
        merge: merge triangles by coverage signature (turn off only to check the reduction).
        mip_rel_gap: HiGHS's relative gap at which it stops.
        redundancy: poses that must cover each counted triangle (see the module docstring).
        use_core: solve models of more than :data:`CORE_MIN_ELEMENTS` elements on a core of the
            candidates (module docstring); False: always the whole model.
        search: optional (n_candidates,) bool, the candidates the search chooses from; every
            other one must be *dominated* (see :func:`vpp.planning.matrix.dominated_sets`: a
            plan that takes it could take at least ``redundancy`` searched candidates covering
            all it covers instead), so the optimum, the bound and the status hold for all
            candidates. The others are still used by the cost tie-break (a chosen candidate
            swapped for a cheaper one that keeps every requirement met).
        exclusive: optional (n_candidates,) int, a label per candidate (its robot pose), −1 for
            none: at most one candidate of each label ≥ 0 is chosen (module docstring). A group
            that only candidates of one label together could meet is then out of reach, yet is
            not listed in ``unmet`` (which looks at the union of all candidates): the result is
            ``feasible`` False.
        need: optional (n_triangles,) int, the poses each triangle needs when these candidates
            are part of a larger problem's (the core): see :func:`_reduce`.
        margin: among plans of the size found, the one whose weakest face keeps the most of its
            headroom above its requirement (:func:`_margin_swaps`), before the cost; the size,
            the bound and the status are unchanged.
    """
    t0 = time.perf_counter()
    A, areas, groups, cost = _check(A, areas, groups, cost)
    need_t = None if need is None else np.asarray(need, np.int64)
    model = _reduce(A, areas, groups, merge, redundancy, need_t)
    n_c = A.shape[0]
    c_x = _objective_weights(cost, n_c)
    labels = None
    if exclusive is not None:
        labels = np.asarray(exclusive, np.int64)
        if labels.shape != (n_c,):
            raise ValueError(f"set cover: exclusive must have shape ({n_c},), got {labels.shape}")

    def finish(chosen, status, bound):
        chosen = [int(j) for j in chosen]
        if margin and chosen and _feasible(model, _covered_by(model, chosen)):
            chosen = _margin_swaps(model, chosen, c_x, labels,
                                   budget_s=max(1.0, MARGIN_TIME_SHARE * time_limit))
        chosen = sorted(chosen)
        obj = float(c_x[chosen].sum())
        gap = 0.0 if status in ("optimal", "empty") or obj == 0 else max(0.0, (obj - bound) / obj)
        if positions is not None:
            chosen = scan_order(chosen, positions)
        cov = group_coverage(A, areas, groups, chosen, redundancy, need_t)
        feasible = _feasible(model, _covered_by(model, chosen))
        return CoverResult(chosen, status, obj, float(bound), gap, time.perf_counter() - t0,
                           greedy_len, feasible, model.unmet, cov, model.B.shape[1])

    if search is not None and not np.all(search):
        # solved among the searched candidates, then the tie-break swaps over all of them
        search = np.asarray(search, bool)
        if search.shape != (n_c,):
            raise ValueError(f"set cover: search must have shape ({n_c},), got {search.shape}")
        idx = np.flatnonzero(search)
        A_s = A[idx]
        sub = solve(A_s, areas, groups, cost=None if cost is None else cost[idx], time_limit=time_limit,
                    merge=merge, mip_rel_gap=mip_rel_gap, redundancy=redundancy, use_core=use_core,
                    exclusive=None if labels is None else labels[idx], margin=margin,
                    need=None if need_t is None else np.minimum(need_t, np.diff(A_s.indptr)))
        greedy_len = sub.greedy_size
        chosen = [int(idx[j]) for j in sub.chosen]
        # (the sub-problem's plan has the margin already; the cheapest swaps would spend it)
        return finish(chosen if margin else _cheaper_swaps(model, chosen, c_x, labels), sub.status, sub.bound)
    if not model.active.any():
        greedy_len = 0
        return finish([], "empty", 0.0)
    runners_up: set[int] = set()
    greedy = _greedy(model, cost, runners_up, labels)
    greedy_len = len(greedy)
    # restrict to the elements the active groups use and the candidates that cover any of them
    act = np.flatnonzero(model.active)
    W = model.W[act]
    used = np.flatnonzero(np.asarray(abs(W).sum(axis=0)).ravel() > 0)
    W = W[:, used]
    Bt = model.B[:, used].T.tocsr().astype(float)           # (n_e, n_c)
    area_bound = _area_bound(model, Bt, W, act)
    best, best_status = _cheaper_swaps(model, _two_for_one(model, greedy, labels), c_x, labels), "greedy"
    # under `exclusive` the greedy can stall short of a requirement (one set per pose): the
    # searches below then look for any feasible plan, without a cut at the greedy's size
    best_ok = labels is None or _feasible(model, _covered_by(model, best))
    if best_ok and len(best) <= area_bound:
        return finish(best, "optimal", area_bound)
    if best_ok and len(best) > 2 and model.B.shape[1] > DESTROY_MIN_ELEMENTS:
        # re-choosing a few poses in the context of the others, which the greedy cannot: its
        # plan is the incumbent of the exact searches below, and their cut is one pose under it
        found, _ = _destroy_repair(model, best, cost, labels, DESTROY_TIME_SHARE * time_limit, lower=area_bound,
                                   margin=margin)
        if len(found) < len(best):
            found = _two_for_one(model, found, labels)
            best = found if margin else _cheaper_swaps(model, found, c_x, labels)
            if len(best) <= area_bound:
                return finish(best, "optimal", area_bound)
        elif margin and _margin_key(model, found) > _margin_key(model, best):
            best = found
    core = sorted(runners_up | set(greedy) | set(best))
    if use_core and model.B.shape[1] > CORE_FIRST_ELEMENTS and len(core) < n_c:
        chosen, core_status = _solve_core(A, areas, groups, model, np.asarray(core, np.int64), c_x,
                                          max(0.1, time_limit - (time.perf_counter() - t0)), mip_rel_gap, redundancy,
                                          labels, need_t)
        if chosen is not None and (not best_ok or len(chosen) < len(best) or (
                len(chosen) == len(best) and (not margin or _margin_key(model, chosen) >= _margin_key(model, best)))):
            best, best_status, best_ok = chosen, core_status, True
        if best_ok and len(best) <= area_bound:
            return finish(best, "optimal", area_bound)
    cand = np.flatnonzero(np.asarray(Bt.sum(axis=0)).ravel() > 0)
    cand = _distinct_rows(model.B[:, used].tocsr(), cand, c_x, max(1, int(redundancy)), labels)
    if best_ok and redundancy == 1:
        # a small plan is proved optimal (or bettered) by trying every plan one candidate smaller
        # (setcover.exhaustive_blocks), where HiGHS's LP bound is too weak to prove it in time
        while len(best) >= 2:
            k = len(best) - 1
            if k <= 2 and len(cand) > k and _pairs_affordable(model, len(cand)):
                found = _smallest_pair(model, cand, labels, k)
            elif _exhaustive_affordable(model, len(cand), k):
                mask = np.zeros(n_c, bool)
                mask[cand] = True
                found = exhaustive_blocks(A, areas, groups, 1, k, search=mask, exclusive=labels,
                                          model=model, at_least=1)
            else:
                break
            if found is None:                               # none of one candidate fewer: optimal
                return finish(best, "optimal", float(len(best)))
            if not _feasible(model, _covered_by(model, found[0])):
                break                                       # a rounding edge: leave it to the ILP
            best, best_status = _cheaper_swaps(model, found[0], c_x, labels), "exhaustive"
    if use_core and model.B.shape[1] > CORE_FIRST_ELEMENTS and len(core) < n_c:
        if model.B.shape[1] > CORE_MIN_ELEMENTS and n_c > WHOLE_MAX_CANDIDATES:
            return finish(best, best_status, area_bound)
        if best_ok and Bt[:, cand].nnz > WHOLE_MAX_NNZ:
            return finish(best, best_status, area_bound)

    # the whole model: only plans with fewer poses than the best so far are searched
    Bt = Bt[:, cand]
    n_x, n_y = len(cand), len(used)
    link = sp.hstack([-Bt, sp.diags(model.need[used].astype(float), format="csr")], format="csr")  # k_e y − Σx ≤ 0
    need = sp.hstack([sp.csr_matrix((len(act), n_x)), W], format="csr")     # W y ≥ req
    # Only plans with fewer poses than the best known are searched: HiGHS stops as soon as it
    # finds one or proves there is none (then the best known is optimal), instead of running to
    # its time limit to match an incumbent it was never given. (A cut at the greedy size itself,
    # Σx ≤ greedy, tripled presolve on the whole 158k-triangle simulated model, which the core
    # now replaces; the strict cut turns "prove it optimal" into an infeasibility proof, 31 s →
    # 5.5 s on that model's core.)
    # The objective is the pose count alone, integral, which HiGHS detects and uses to prune
    # (a node whose bound exceeds incumbent − 1 is closed); the cost tie-break is applied after
    # (:func:`_cheaper_swaps`). The cut is that same count.
    c = np.concatenate([np.ones(n_x), np.zeros(n_y)])
    constraints = [LinearConstraint(link, -np.inf, 0.0),
                   LinearConstraint(need, model.required[act], np.inf),
                   LinearConstraint(sp.csr_matrix(c[None]), -np.inf, len(best) - 1 if best_ok else n_x)]
    if labels is not None:
        # one set per robot pose: Σ_{j of pose v} x_j ≤ 1 for each pose with several sets here
        lab = labels[cand]
        multi = [v for v, n in zip(*np.unique(lab[lab >= 0], return_counts=True)) if n > 1]
        if multi:
            row_of = {int(v): r for r, v in enumerate(multi)}
            ks = np.flatnonzero(np.isin(lab, multi))
            E = sp.csr_matrix((np.ones(len(ks)), ([row_of[int(lab[k])] for k in ks], ks)),
                              shape=(len(multi), n_x + n_y))
            constraints.append(LinearConstraint(E, -np.inf, 1.0))
    # y_e may stay continuous where k_e = 1 (see the module docstring); with k_e > 1 a continuous
    # y_e = count / k_e would credit a partly covered element, so those y are binary
    integrality = np.concatenate([np.ones(n_x), (model.need[used] > 1).astype(float)])
    remaining = max(0.1, time_limit - (time.perf_counter() - t0))
    # HiGHS's presolve does not look at the clock: on a model of ~9 M link non-zeros (a simulated
    # matrix of a 158k-triangle ROI) it ran 110 s past a 60 s limit. Large models go without it.
    options = {"time_limit": remaining, "disp": False, "mip_rel_gap": mip_rel_gap}
    if Bt.nnz > PRESOLVE_MAX_NNZ:
        options["presolve"] = False
    res = milp(c, constraints=constraints, integrality=integrality, bounds=Bounds(0.0, 1.0), options=options)
    if res.status == 2:                                     # no plan beats the best known
        return finish(best, "optimal" if best_ok else "infeasible", float(len(best)))
    bound = getattr(res, "mip_dual_bound", None)
    bound = float(bound) if bound is not None and np.isfinite(bound) else 0.0
    # HiGHS's bound holds for plans under the cut; the best known plan itself caps the optimum
    bound = min(max(bound, area_bound), float(len(best))) if best_ok else max(bound, area_bound)
    if res.x is not None:
        x_chosen = [int(cand[k]) for k in np.flatnonzero(res.x[:n_x] > 0.5)]
        if _feasible(model, _covered_by(model, x_chosen)) and (not best_ok or len(x_chosen) < len(best)):
            x_chosen = _cheaper_swaps(model, x_chosen, c_x, labels)
            if res.status == 0:
                return finish(x_chosen, "optimal", max(bound, float(len(x_chosen))))
            return finish(x_chosen, "time_limit", bound)
    # nothing better in time (or one that fails the exact check, which would be a numerical slip)
    return finish(best, best_status, bound)


#: Plans that :func:`solve` may enumerate to prove its plan optimal (every plan of one candidate
#: fewer), and the largest (groups × candidates × elements) tensor it may build for that.
EXHAUSTIVE_MAX_PLANS = 2_000_000
EXHAUSTIVE_MAX_TENSOR = 40_000_000
#: the multiply-adds that search may take (about a second or two of numpy on this 2-core machine)
EXHAUSTIVE_MAX_WORK = 2e9


def _exhaustive_affordable(model: _Model, n_pool: int, size: int) -> bool:
    """Whether every plan of ``size`` (1–3) of ``n_pool`` candidates is cheap enough to try (and
    the pool has more than ``size``, so that "none of that size" means "none smaller" too)."""
    if not 1 <= size <= 3 or n_pool <= size or math.comb(n_pool, size) > EXHAUSTIVE_MAX_PLANS:
        return False
    act = np.flatnonzero(model.active)
    W = model.W[act].tocsr()
    cells = len(act) * max(1, int(np.diff(W.indptr).max(initial=0)))      # groups × elements, padded
    # the tensor, and the work: each candidate's gains over the rest (size 2), each pair's (size 3)
    work = cells * n_pool ** size / math.factorial(size)
    return cells * n_pool <= EXHAUSTIVE_MAX_TENSOR and work <= EXHAUSTIVE_MAX_WORK


#: Candidates² × active groups up to which every pair's coverage is computed at once
#: (:func:`_smallest_pair`; 8 bytes each).
PAIRS_MAX_CELLS = 60_000_000


def _pairs_affordable(model: _Model, n_pool: int) -> bool:
    return n_pool * n_pool * max(1, int(model.active.sum())) <= PAIRS_MAX_CELLS


def _smallest_pair(model: _Model, pool: np.ndarray, labels: np.ndarray | None, size: int):
    """A plan of ``size`` (1 or 2) candidates of ``pool`` meeting every active group, as
    ``([chosen], 1)``, or None when there is none. Every pair at once, group by group, from the
    sparse coverage: the pair's area of a group is the two candidates' areas less their overlap,
    one sparse product per group (B_g diag(w_g) B_gᵀ), so that no dense (candidate × element)
    tensor is built. Redundancy 1 only."""
    act = np.flatnonzero(model.active)
    W = model.W[act].tocsr()
    B = model.B[pool].tocsr().astype(np.float64)                      # (n, n_e)
    n = len(pool)
    ok = np.ones((n, n), bool) if size == 2 else np.ones(n, bool)
    for i in range(len(act)):
        e = W.indices[W.indptr[i]:W.indptr[i + 1]]
        w = W.data[W.indptr[i]:W.indptr[i + 1]]
        Bg = B[:, e]
        own = np.asarray(Bg @ w).ravel()                                # (n,) each one's area of group i
        if size == 1:
            ok &= own >= model.required[act[i]]
            continue
        overlap = (Bg.multiply(w[None, :]).tocsr() @ Bg.T).toarray()    # (n, n) the area both cover
        ok &= own[:, None] + own[None, :] - overlap >= model.required[act[i]]
        if not ok.any():
            return None
    if size == 1:
        hit = np.flatnonzero(ok)
        return ([int(pool[hit[0]])], 1) if len(hit) else None
    if labels is not None:                                            # one set per robot pose
        lab = labels[pool]
        ok &= ~((lab[:, None] == lab[None, :]) & (lab[:, None] >= 0))
    np.fill_diagonal(ok, False)
    hit = np.argwhere(np.triu(ok, 1))
    return (sorted(int(pool[j]) for j in hit[0]), 1) if len(hit) else None


def _solve_core(A, areas, groups, model: _Model, core: np.ndarray, c_x: np.ndarray, time_limit: float,
                mip_rel_gap: float, redundancy: int, labels: np.ndarray | None = None,
                need_t: np.ndarray | None = None) -> tuple[list[int] | None, str]:
    """The exact ILP restricted to the ``core`` candidates, its elements merged by their coverage
    over the core alone: (chosen, status) with chosen feasible for the whole problem (None if
    not, which would be a numerical slip) and status "core_optimal" when HiGHS proves it optimal
    among the core's candidates, else that of the core's solve."""
    # under redundancy a triangle needs min(k, its candidates) poses of the whole problem: the
    # core's own count of its candidates would ask less of one the core covers once, and the
    # core's plan would fail the whole problem and be thrown away (the flange's simulated plan
    # with inter-reflection at redundancy 2 kept its greedy plan so)
    need = (np.asarray(need_t, np.int64) if need_t is not None
            else np.minimum(int(redundancy), np.diff(A.indptr)) if redundancy > 1 else None)
    sub = solve(A[core], areas, groups, cost=None if np.ptp(c_x) == 0 else c_x[core] - 1.0,
                time_limit=time_limit, mip_rel_gap=mip_rel_gap, redundancy=redundancy, use_core=False,
                exclusive=None if labels is None else labels[core], need=need)
    chosen = [int(core[j]) for j in sub.chosen]
    if not (sub.feasible and _feasible(model, _covered_by(model, chosen))):
        return None, "greedy"
    return _cheaper_swaps(model, chosen, c_x, labels), "core_optimal" if sub.status == "optimal" else sub.status


def _area_bound(model: _Model, Bt: sp.csr_matrix, W: sp.csr_matrix, act: np.ndarray) -> float:
    """A lower bound on the pose count that needs no solver: each active group needs at least
    ⌈required area / the most any one candidate covers of it⌉ poses (valid under redundancy too,
    since a k-fold cover is also a cover)."""
    per_candidate = W @ Bt                                   # (n_active, n_x) mm²
    per_candidate = per_candidate.toarray() if sp.issparse(per_candidate) else np.asarray(per_candidate)
    if not per_candidate.size:
        return 0.0
    best = per_candidate.max(axis=1)
    ok = best > 0
    k = np.ceil(model.required[act][ok] / best[ok] - 1e-9)
    return float(k.max()) if k.size else 0.0


def _two_for_one(model: _Model, chosen: list[int], labels: np.ndarray | None = None) -> list[int]:
    """Local search below a heuristic plan: while two chosen poses can be replaced by one
    candidate with every requirement still met, do it (one pose fewer each time). For each pair
    left out, one sparse product scores every candidate at once: the area of each active group
    that the candidate would complete (elements one pose short of their k_e that it covers).
    ``labels``: the replacement's label must not be one of the remaining poses' (``exclusive``)."""
    chosen = list(chosen)
    act = np.flatnonzero(model.active)
    if len(chosen) < 2 or not act.size:
        return chosen
    B = model.B.tocsr()
    Bf = B.astype(float)
    W = model.W[act]
    req = model.required[act]
    improved = True
    while improved and len(chosen) >= 2:
        improved = False
        for a in range(len(chosen)):
            for b in range(a + 1, len(chosen)):
                rest = [k for i, k in enumerate(chosen) if i not in (a, b)]
                count = np.asarray(B[rest].sum(axis=0)).ravel() if rest else np.zeros(B.shape[1])
                have = W @ (count >= model.need).astype(float)
                short = (count == model.need - 1).astype(float)          # one pose short
                gain = np.asarray((Bf @ sp.diags(short) @ W.T).todense())  # (n_c, n_active)
                ok = np.flatnonzero(np.all(have[None, :] + gain >= req[None, :] - 1e-9, axis=1))
                taken = _taken(labels, rest)
                ok = [int(j) for j in ok if j not in rest and not (labels is not None and labels[j] in taken)]
                if ok:
                    chosen = rest + [ok[0]]
                    improved = True
                    break
            if improved:
                break
    return chosen


#: The destroy-and-repair search of :func:`solve` (:func:`_destroy_repair`): poses removed per
#: round, rounds at most, rounds without a smaller plan before it stops, and its share of the
#: time limit.
DESTROY_POSES = (2, 3)
DESTROY_ROUNDS = 200
DESTROY_PATIENCE = 60
DESTROY_TIME_SHARE = 0.25
#: Merged elements above which :func:`solve` runs it: on smaller models HiGHS proves the optimum
#: in seconds from the greedy's incumbent, and the rounds would only cost time.
DESTROY_MIN_ELEMENTS = 5_000


def _destroy_repair(model: _Model, best: list[int], cost: np.ndarray | None, labels: np.ndarray | None,
                    budget_s: float, seed: int = 0, rounds: int = DESTROY_ROUNDS,
                    lower: float = 0.0, margin: bool = False) -> tuple[list[int], int]:
    """Iterated greedy below a feasible plan, as large set-covering heuristics do (Jacobs and
    Brusco's local search, 1995; "destroy and repair"): each round takes 2 or 3 poses out of the
    current plan at random and lets the greedy complete what is left (:func:`_greedy` from it,
    reverse deletion included); a plan of fewer poses becomes the best, one of as many the current
    (a walk over the plateau of equal plans). The greedy's capped gains make its first steps good
    and its last ones poor; re-choosing a few poses in the context of the others is what it cannot
    do alone (on the plan found, the caller's 2-for-1 search and exact searches go on). Running
    the 2-for-1 search in every round found the optimum of one more of 8 random instances (14
    candidates) where the greedy missed it, at 5× the time: not done.

    Seeded (``seed``): the same instance gives the same plan. Stops after ``rounds`` rounds,
    :data:`DESTROY_PATIENCE` rounds without a smaller plan, ``budget_s`` seconds, or at a plan of
    ``lower`` poses (a lower bound: nothing smaller exists). ``margin``: of the plans of the best
    size met on the walk, the one with the most :func:`headroom` (its weakest face, then their
    sum); it then also walks on at a plan of ``lower`` poses. Returns (the best plan, the rounds
    run)."""
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    current, best = list(best), list(best)
    best_h = _margin_key(model, best) if margin else None
    done = since = 0
    while (done < rounds and time.perf_counter() - t0 < budget_s and len(current) >= 2
           and (len(best) > lower or margin)):
        done += 1
        d = min(int(rng.choice(DESTROY_POSES)), len(current) - 1)
        out = set(int(k) for k in rng.choice(len(current), size=d, replace=False))
        kept = [j for i, j in enumerate(current) if i not in out]
        plan = _greedy(model, cost, labels=labels, start=kept)
        if not _feasible(model, _covered_by(model, plan)):
            continue                                        # (the greedy stalled under `labels`)
        if len(plan) < len(best):
            best, since = list(plan), done
            best_h = _margin_key(model, best) if margin else None
        elif margin and len(plan) == len(best):
            h = _margin_key(model, plan)
            if h > best_h:
                best, best_h = list(plan), h
        if done - since >= DESTROY_PATIENCE:
            break
        if len(plan) <= len(current):
            current = list(plan)
    return best, done


def _taken(labels: np.ndarray | None, chosen) -> set:
    """The labels ≥ 0 of ``chosen`` (``exclusive`` of :func:`solve`)."""
    return set() if labels is None else {int(labels[j]) for j in chosen if labels[j] >= 0}


def _cheaper_swaps(model: _Model, chosen: list[int], c_x: np.ndarray, labels: np.ndarray | None = None) -> list[int]:
    """The tie-break: each chosen pose (costliest first) replaced by the cheapest candidate that
    keeps every requirement met, if it is cheaper. Same pose count, lower or equal cost; under
    ``labels``, never a second candidate of a remaining one's label."""
    chosen = list(chosen)
    if not chosen or np.ptp(c_x) == 0:
        return chosen
    B = model.B.tocsr()
    order = np.argsort(c_x, kind="stable")
    for j in sorted(chosen, key=lambda j: -c_x[j]):
        rest = [k for k in chosen if k != j]
        count = np.asarray(B[rest].sum(axis=0)).ravel() if rest else np.zeros(B.shape[1])
        taken = _taken(labels, rest)
        for alt in order:
            if c_x[alt] >= c_x[j]:
                break
            if alt in rest or (labels is not None and labels[alt] in taken):
                continue
            row = B.indices[B.indptr[alt]:B.indptr[alt + 1]]
            c2 = count.copy()
            c2[row] += 1
            if _feasible(model, c2 >= model.need):
                chosen = rest + [int(alt)]
                break
    return chosen


def headroom(model: _Model, chosen) -> np.ndarray:
    """(n_active,) the share of each active group's headroom that a plan's poses use: (the area
    they cover, once or more, − the requirement) / (what every candidate together covers − the
    requirement), 1 where the group has no headroom (its requirement is all it can get). The
    plan's margin is the smallest (:func:`_margin_swaps`). Measured on what the poses see at all,
    not on what they see k times under redundancy k: a plan of the fewest poses meets its faces
    k times with next to nothing to spare (the cylinder's r2 plans: 0.1–3 % of the headroom), so
    that count cannot tell its plans apart, while the area seen once can."""
    act = np.flatnonzero(model.active)
    have = model.W[act] @ (_count(model, chosen) > 0).astype(float)
    return _headroom_share(have, model.required[act], np.asarray(model.W[act].sum(axis=1)).ravel())


def group_headroom(A, areas, groups, chosen) -> np.ndarray:
    """(n_groups,) :func:`headroom` on the instance itself rather than its reduced model: each
    group's share of its headroom that ``chosen`` sees (union coverage against every row's), 1
    where the group has none."""
    A, areas, groups, _ = _check(A, areas, groups)
    have = group_coverage(A, areas, groups, chosen)
    reach = group_coverage(A, areas, groups, range(A.shape[0]))
    return _headroom_share(have, np.array([r for _, r in groups], float), reach)


def _margin_of(h: np.ndarray) -> tuple[float, float]:
    """The order of margins between plans of one size: the weakest share of ``h`` (headroom per
    group), then their sum, rounded so that float noise does not order equal plans."""
    return (round(float(h.min(initial=1.0)), 9), round(float(h.sum()), 9))


def _margin_key(model: _Model, chosen) -> tuple[float, float]:
    """A plan's margin (:func:`_margin_of` of its :func:`headroom`)."""
    return _margin_of(headroom(model, chosen))


def _headroom_share(have: np.ndarray, req: np.ndarray, reach: np.ndarray) -> np.ndarray:
    room = reach - req
    ok = room > 1e-9 * np.maximum(reach, 1.0)
    return np.where(ok, (have - req) / np.where(ok, room, 1.0), 1.0)


#: Improving swaps that :func:`_margin_swaps` makes at most, and its share of the time limit.
MARGIN_SWAPS = 40
MARGIN_TIME_SHARE = 0.1


def _margin_swaps(model: _Model, chosen: list[int], c_x: np.ndarray, labels: np.ndarray | None = None,
                  budget_s: float = 30.0) -> list[int]:
    """The margin tie-break: among plans of the same size, the one whose weakest face has the most
    headroom (:func:`headroom`). Swaps one chosen pose for one other candidate while that raises the plan's margin,
    lexicographically (the smallest :func:`headroom` share over the active groups, then their
    sum, then the lower cost), every requirement still met: best improvement first, at most
    :data:`MARGIN_SWAPS` swaps or ``budget_s`` seconds.

    Why: plans of one size that meet the same model every triangle twice were first time right
    on the reality twin in 4 and 8 of 10 draws (the cylinder, benchmarks/RESULTS.md session 28),
    and the better one had more of each face's predicted coverage above its requirement; the set
    cover alone cannot tell them apart. The headroom is measured against what every candidate
    together gives the face, so a face required at 80 % that no pose set covers beyond 90 %
    counts as far from its limit as a 5 % one covered at 40 % of a reachable 80 %. Under
    ``labels`` (one exposure set per robot pose) a swap never takes a second set of a remaining
    pose's; a pose's larger exposure set is a swap like any other, and wins where it adds
    headroom (exposures cost seconds, a short face a re-scan)."""
    chosen = list(chosen)
    act = np.flatnonzero(model.active)
    if not chosen or not act.size:
        return chosen
    t0 = time.perf_counter()
    B = model.B.tocsr()
    Bf = B.astype(float)
    W = model.W[act]
    WT = W.T.tocsr()
    req = model.required[act]
    reach = np.asarray(W.sum(axis=1)).ravel()

    def key(h, cost):                                       # the margin, then the lower cost
        return _margin_of(h) + (-round(float(cost), 12),)

    best_key = key(headroom(model, chosen), c_x[chosen].sum())
    for _ in range(MARGIN_SWAPS):
        if time.perf_counter() - t0 > budget_s:
            break
        move = None
        for a, j in enumerate(chosen):
            rest = chosen[:a] + chosen[a + 1:]
            count = _count(model, rest)
            have = W @ (count >= model.need).astype(float)
            short = (count == model.need - 1).astype(float)             # one pose short
            gain = np.asarray((Bf @ (WT.multiply(short[:, None]))).todense())  # (n_c, n_active)
            ok = np.all(have[None, :] + gain >= req[None, :] - 1e-9, axis=1)
            if np.all(model.need == 1):                     # the area seen at all is the same
                seen = have[None, :] + gain
            else:
                unseen = (count == 0).astype(float)
                seen = W @ (count > 0).astype(float) + np.asarray((Bf @ (WT.multiply(unseen[:, None]))).todense())
            h = _headroom_share(seen, req[None, :], reach[None, :])
            ok[rest] = False
            ok[j] = False
            if labels is not None:
                taken = _taken(labels, rest)
                if taken:
                    ok &= ~np.isin(labels, list(taken))
            lo = np.where(ok, h.min(axis=1), -np.inf)
            # the few best by the weakest face, then the full key among them
            for alt in np.argsort(-lo, kind="stable")[:8]:
                if not ok[alt]:
                    break
                k_alt = key(h[alt], c_x[rest].sum() + c_x[alt])
                if k_alt > best_key and (move is None or k_alt > move[0]):
                    move = (k_alt, a, int(alt))
        if move is None:
            break
        best_key, a, alt = move
        chosen = chosen[:a] + [alt] + chosen[a + 1:]
    return chosen


# --- fewer poses than the optimum: the most blocks met ---------------------------------------

#: States kept per plan size by :func:`most_blocks`. Measured on the stair's sampled-setups
#: instance (40 setups, 155 robot poses of four exposures, 45k elements): widths 30 and 100 find
#: the same counts for sizes 1–6, in 12 s and 61 s (beside a benchmark on the other core).
BEAM = 30
#: Plan sizes up to which :func:`most_blocks` also searches every plan (:func:`exhaustive_blocks`)
#: when the pool's plans of that size number at most :data:`EXHAUSTIVE_PLANS`.
EXHAUSTIVE_SIZE = 3
EXHAUSTIVE_PLANS = 12_000_000
#: Second candidates per batched product in :func:`exhaustive_blocks` (bounds its memory).
CHUNK = 48


def _group_tensor(model: _Model, pool: np.ndarray):
    """(G (n_a, n_pool, L) float64 whether each pool candidate covers each of the active groups'
    elements, Wg (n_a, L) their areas, act (n_a,) the active groups' indices): each active group's
    elements padded to the longest (area 0)."""
    act = np.flatnonzero(model.active)
    W = model.W[act].tocsr()
    L = max(1, int(np.diff(W.indptr).max(initial=0)))
    D = model.B[pool].toarray()                                # (n_pool, n_e) bool
    G = np.zeros((len(act), len(pool), L), np.float64)
    Wg = np.zeros((len(act), L), np.float64)
    for i in range(len(act)):
        e = W.indices[W.indptr[i]:W.indptr[i + 1]]
        G[i, :, :len(e)] = D[:, e]
        Wg[i, :len(e)] = W.data[W.indptr[i]:W.indptr[i + 1]]
    return G, Wg, act


def exhaustive_blocks(A, areas, groups, blocks: int, size: int, cost=None, search=None, exclusive=None,
                      model: _Model | None = None, at_least: int = 0) -> tuple[list[int], int] | None:
    """The plan of ``size`` (1–3) candidates that meets every requirement in the most blocks,
    by evaluating every plan of that size (one per label of ``exclusive``; only ``search``
    candidates when given): the exact answer :func:`most_blocks`'s beam approximates, ranked as
    the beam ranks (blocks met, then the summed relative shortfall, then ``cost``, then the
    candidates' indices). Redundancy 1 only.

    The union of two or three candidates' coverage of a group is computed by inclusion–exclusion,
    its pair terms one batched matrix product per group (every pair at once), so that the stair's
    155 robot poses under 40 sampled setups are searched in seconds (C(155, 3) = 608 685 plans).
    Triples are enumerated by their first candidate ``a``: a first candidate whose bound (its own
    coverage plus the two largest gains any other candidate could add, group by group) meets
    fewer than the best blocks found so far, or than ``at_least``, is skipped, which the bound
    makes safe. Returns ``(chosen ascending, blocks met)``, or None when no plan of that size
    exists or none meets ``at_least`` blocks."""
    if size not in (1, 2, 3):
        raise ValueError(f"exhaustive_blocks: size must be 1, 2 or 3, got {size}")
    A, areas, groups, cost = _check(A, areas, groups, cost)
    if blocks < 1 or len(groups) % blocks:
        raise ValueError(f"exhaustive_blocks: {len(groups)} groups do not make {blocks} equal blocks")
    if model is None:
        model = _reduce(A, areas, groups, True, 1)
    n_c = A.shape[0]
    pool = np.arange(n_c) if search is None else np.flatnonzero(np.asarray(search, bool))
    n = len(pool)
    if n < size:
        return None
    labels = None if exclusive is None else np.asarray(exclusive, np.int64)[pool]
    tie = np.zeros(n) if cost is None else np.asarray(cost, float)[pool] / (float(np.max(cost)) + 1.0) * 1e-6
    n_g = len(groups)
    per = n_g // blocks
    G, Wg, act = _group_tensor(model, pool)
    req = model.required[act]
    scale = 1.0 / np.maximum(req, 1e-300)
    block_of = act // per                                        # nondecreasing: each block's groups in a run
    starts = np.flatnonzero(np.r_[True, np.diff(block_of) > 0]) if len(act) else np.zeros(0, np.int64)
    free = blocks - len(starts)                                  # blocks with no active group: always met
    s1 = np.einsum("gnl,gl->ng", G, Wg)                          # (n, n_a) one candidate's area per group
    best: tuple | None = None                                    # (rank key, chosen, blocks met)

    def offer(score, met, chosen_pool):                         # score: less the plan's tie-break
        nonlocal best
        key = (float(score), tuple(-int(pool[j]) for j in chosen_pool))
        if best is None or key > best[0]:
            best = (key, sorted(int(pool[j]) for j in chosen_pool), int(met))

    def rank(got):                                               # (..., n_a) → met, score
        d = got - req
        if len(starts):
            met = (np.minimum.reduceat(d, starts, axis=-1) >= 0).sum(axis=-1) + free
        else:
            met = np.full(got.shape[:-1], free)
        short = (np.maximum(-d, 0.0) * scale).sum(axis=-1)
        return met, met * (n_g + 1.0) - short

    if size == 1:
        met, score = rank(s1)
        i = int(np.argmax(score - tie))
        offer(score[i] - tie[i], met[i], (i,))
    for a in range(n - size + 1) if size > 1 else ():
        rest = np.arange(a + 1, n)
        if labels is not None and labels[a] >= 0:
            rest = rest[labels[rest] != labels[a]]
        if len(rest) < size - 1:
            continue
        wa = Wg * (1.0 - G[:, a, :])                             # the areas a leaves uncovered
        Gr = G[:, rest, :]
        gain = np.einsum("gnl,gl->ng", Gr, wa)                   # (m, n_a) each one's gain given a
        top = np.sort(gain, axis=0)[::-1][:size - 1].sum(axis=0)
        bound_met, _ = rank(s1[a] + top)
        if bound_met < max(int(at_least), best[2] if best is not None else 0):
            continue                                             # no plan starting with a can tie
        if size == 2:
            met, score = rank(s1[a] + gain)
            score = score - tie[a] - tie[rest]
            i = int(np.argmax(score))
            offer(score[i], met[i], (a, rest[i]))
            continue
        m = len(rest)
        lr = None if labels is None else labels[rest]
        Grw = Gr * wa[:, None, :]
        for lo in range(0, m - 1, CHUNK):
            hi = min(m, lo + CHUNK)
            # the area both of a pair cover among what a leaves, per group, every pair at once
            both = np.matmul(Grw[:, lo:hi, :], np.swapaxes(Gr, 1, 2))       # (n_a, h, m)
            got = (s1[a][None, None, :] + gain[lo:hi, None, :] + gain[None, :, :]
                   - np.moveaxis(both, 0, -1))
            met, score = rank(got)
            valid = np.arange(lo, hi)[:, None] < np.arange(m)[None, :]
            if lr is not None:
                valid &= ~((lr[lo:hi, None] == lr[None, :]) & (lr[lo:hi, None] >= 0))
            score = np.where(valid, score - tie[a] - tie[rest][lo:hi, None] - tie[rest][None, :], -np.inf)
            i, j = np.unravel_index(int(np.argmax(score)), score.shape)
            if np.isfinite(score[i, j]):
                offer(score[i, j], met[i, j], (a, rest[lo + i], rest[j]))
    if best is None or best[2] < at_least:
        return None
    return best[1], best[2]


def most_blocks(A, areas, groups, blocks: int, max_size: int, cost=None, search=None, exclusive=None,
                redundancy: int = 1, beam: int = BEAM, exhaustive: bool = True) -> list[tuple[list[int], int, bool]]:
    """For each plan size k = 1..``max_size``, a plan of k candidates that meets every
    requirement in as many *blocks* as it can: the trade-off between poses and first-time-right
    of a set cover over scenarios (the what-if setups of :mod:`vpp.planning.robust`, the sampled
    setups of :mod:`vpp.planning.expected`), whose ``groups`` are ``blocks`` equal runs, block
    after block. A block is met when each of its groups that the set cover would count (required,
    and satisfiable by all candidates together) reaches its requirement.

    Beam search: the ``beam`` best plans of each size are each extended by every candidate they
    can take (one per label of ``exclusive``; only ``search`` candidates when given), the best
    ``beam`` distinct plans of the next size kept. Plans rank by blocks met, then by the summed
    shortfall of every counted group relative to its requirement, then by ``cost``, then by the
    candidates' indices. With ``beam`` at least the number of plans of every size it is exhaustive
    (the tests check it against brute force); narrower, a heuristic whose answer is a lower bound
    on what the best plan of that size meets.

    Sizes up to :data:`EXHAUSTIVE_SIZE` whose plans number at most :data:`EXHAUSTIVE_PLANS` are
    searched exhaustively instead (:func:`exhaustive_blocks`, redundancy 1; ``exhaustive=False``:
    the beam alone): their answer is the best, and a size whose best meets fewer than every block
    proves that the set cover needs more.

    Returns one ``(chosen, blocks_met, exact)`` per size, chosen ascending, ``exact`` whether that
    size was searched exhaustively; it stops early at the first size that meets every block (or
    when no candidate can be added).
    """
    A, areas, groups, cost = _check(A, areas, groups, cost)
    if blocks < 1 or len(groups) % blocks:
        raise ValueError(f"most_blocks: {len(groups)} groups do not make {blocks} equal blocks")
    model = _reduce(A, areas, groups, True, redundancy)
    n_c = A.shape[0]
    pool = np.arange(n_c) if search is None else np.flatnonzero(np.asarray(search, bool))
    labels = None if exclusive is None else np.asarray(exclusive, np.int64)
    tie = np.zeros(n_c) if cost is None else np.asarray(cost, float) / (float(np.max(cost)) + 1.0) * 1e-6
    rows = model.B[pool, :].tocsr()                            # (n_pool, n_e): the pool's rows only
    B = rows.astype(float)
    Wt = model.W.T.tocsr()                                     # (n_e, n_g)
    req = np.where(model.active, model.required, 0.0)
    scale = np.where(model.active, 1.0 / np.maximum(model.required, 1e-300), 0.0)
    n_g = len(groups)
    per = n_g // blocks

    def rank(got):                                             # (n, n_g) mm² → (n,) higher is better
        ok = (got >= req[None, :]) | ~model.active[None, :]
        met = ok.reshape(len(got), blocks, per).all(axis=2).sum(axis=1)
        short = (np.maximum(req[None, :] - got, 0.0) * scale[None, :]).sum(axis=1)
        return met, met * (n_g + 1.0) - short

    states = [((), np.zeros(model.B.shape[1], np.int64))]
    out: list[tuple[list[int], int]] = []
    for _ in range(int(max_size)):
        children: dict[tuple, tuple] = {}
        for chosen, count in states:
            # each candidate's gain: the elements it completes (one pose short of their k_e)
            last = (count == model.need - 1).astype(float)
            gain = np.asarray((B @ sp.diags(last) @ Wt).todense())
            got = (Wt.T @ (count >= model.need).astype(float))[None, :] + gain   # (n_pool, n_g)
            met, score = rank(got)
            taken = _taken(labels, chosen)
            ok = np.array([j not in chosen and not (labels is not None and labels[j] in taken) for j in pool])
            for k in np.flatnonzero(ok)[np.argsort(-(score[ok] - tie[pool[ok]]), kind="stable")][:beam]:
                key = tuple(sorted(chosen + (int(pool[k]),)))
                if key not in children:
                    c2 = count.copy()
                    c2[rows[int(k)].indices] += 1
                    children[key] = (float(score[k] - tie[pool[k]]), int(met[k]), c2)
        if not children:
            break
        best = sorted(children.items(), key=lambda kv: (-kv[1][0], kv[0]))[:beam]
        states = [(key, v[2]) for key, v in best]
        size = len(out) + 1
        exact = (exhaustive and model.need.max(initial=1) <= 1 and size <= EXHAUSTIVE_SIZE
                 and math.comb(len(pool), size) <= EXHAUSTIVE_PLANS)
        if exact:
            found = exhaustive_blocks(A, areas, groups, blocks, size, cost=cost, search=search, exclusive=exclusive,
                                      model=model, at_least=best[0][1][1])
            if found is None:                                   # (the beam's own plan meets its count)
                out.append((list(best[0][0]), best[0][1][1], False))
            elif found[0] != list(best[0][0]):
                key = tuple(found[0])
                if key not in dict(states):
                    c2 = _row_counts(model.B, key)
                    states = [(key, c2)] + states[:beam - 1]
                out.append((list(key), int(found[1]), True))
            else:
                out.append((list(best[0][0]), best[0][1][1], True))
        else:
            out.append((list(best[0][0]), best[0][1][1], False))
        if out[-1][1] == blocks:
            break
    return out


# --- reference --------------------------------------------------------------------------------

def brute_force(A, areas, groups, redundancy: int = 1, exclusive=None) -> list[int] | None:
    """A smallest candidate set meeting every satisfiable group, by enumeration (tests only).

    Groups that the union of all candidates cannot satisfy are ignored, as in :func:`solve`;
    ``exclusive`` labels: subsets with two candidates of one label ≥ 0 are skipped.
    Subsets are tried by size, then lexicographically; exponential: keep n_candidates ≲ 15.
    """
    A, areas, groups, _ = _check(A, areas, groups)
    D = A.toarray()
    k_e = np.minimum(int(redundancy), D.sum(axis=0))
    need = []
    for idx, req in groups:
        total = areas[idx].sum()
        required = req * total - REQ_TOL * total
        if required > 0 and areas[idx][D[:, idx].any(axis=0)].sum() >= required:
            need.append((idx, required))
    largest = D.shape[0]
    if exclusive is not None:                # one per label: no more than the labels (and the unlabelled)
        lab = np.asarray(exclusive)
        largest = len(np.unique(lab[lab >= 0])) + int((lab < 0).sum())
    for k in range(largest + 1):
        for combo in itertools.combinations(range(D.shape[0]), k):
            if exclusive is not None:
                lab = [int(exclusive[j]) for j in combo if exclusive[j] >= 0]
                if len(lab) != len(set(lab)):
                    continue
            count = D[list(combo)].sum(axis=0) if combo else np.zeros(D.shape[1], int)
            covered = (count >= k_e) & (count > 0)
            if all(areas[idx][covered[idx]].sum() >= r for idx, r in need):
                return list(combo)
    return None
