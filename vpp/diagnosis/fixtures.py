"""Where the fixtures stand: the unmodelled-geometry layouts that the recorded points point at.

The ``unmodelled_geometry`` term places its clamps at random unless its parameters fix them
(``clamp_start_side``, ``clamp_at_k``), and where they stand decides what they hide and which
points they add, so the diagnosis measures the layout on the recordings before any simulation:
the fixtures show as recorded points further than 3 mm from the part.

1. **Measure.** The off-part points above the table's top (z > z₀ + :data:`ABOVE_TABLE_MM`, the
   part frame's +z up, as the term builds it) that lie beside one side of the part's box
   (+x, +y, −x, −y; outside it by at most the clamp depth + :data:`NEAR_MM`, and within the side's
   extent) are that side's clamp points. A side with at least :data:`MIN_SIDE_POINTS` of them has a
   clamp there: its centre along the side is the middle of the points' 10th and 90th
   percentiles, its height the 95th percentile of their z above z₀.
2. **Complete.** The term puts clamp k on side (k₀ + k) mod 4, so every (count, k₀) whose sides
   include the measured ones is a layout: measured clamps where measured, the others (clamps no
   recording shows) where they match the points best (step 3, on a grid of places along their
   side), the height the measured one (the largest).
3. **Score.** Each layout's clamp meshes (no rendering: the term's own geometry, a millisecond)
   are matched with the points — recall: the fraction of the off-part points within
   :data:`NEAR_MM` of a clamp; precision: the fraction of clamp surface that some recording's
   projector faces inside the measurement volume and that has a recorded point within
   :data:`NEAR_MM` (surface sampled uniformly by area); the score is their harmonic mean (F1).

The :data:`KEEP` layouts with the fewest clamps, best match first, that explain at least
:data:`MIN_RECALL` of the off-part points become the term's screening points; the fitted
re-simulation then decides as for every other term. (Precision is only a ranking: a glossy
clamp's walls and the parts of its top that the part shadows return no points, and the match
does not trace occlusion.) The points on the table's plane are left out of the match: the
default anodised-black table returns almost none, and where they are many
(:data:`MIN_TABLE_POINTS`, :data:`TABLE_SHARE`) the table is a bright one, and the layouts have it
matte white (``table_material`` 0).
"""

from __future__ import annotations

import numpy as np

from vpp.simulation.geometry import closest_point_on_triangles
from vpp.simulation.terms import make_term
from vpp.simulation.terms.unmodelled_geometry import part_box

MAX_COUNT = 4
#: A recorded point within this distance of a clamp is explained by it (mm).
NEAR_MM = 1.5
#: Clamp points lie at least this far above the table's top (mm): the rest may be the table.
ABOVE_TABLE_MM = 1.0
#: Points a side needs to be measured as holding a clamp.
MIN_SIDE_POINTS = 10
#: Layouts kept for simulation, and the share of the off-part points they must explain.
KEEP = 4
MIN_RECALL = 0.5
#: Fewer recorded off-part points than this: nothing for fixtures to explain.
MIN_POINTS = 20
#: Off-part points on the table's plane that make it a bright table (matte white, preset 0):
#: at least this many, and this share of the off-part points.
MIN_TABLE_POINTS = 100
TABLE_SHARE = 0.3
BRIGHT_TABLE = 0
MAX_POINTS = 3000
SAMPLES = 600
HEIGHT_RANGE_MM = (5.0, 60.0)


def off_part_points(sim, max_points: int = MAX_POINTS) -> np.ndarray:
    """(N, 3) recorded points further than 3 mm from the part, all recordings, part frame."""
    pts = np.concatenate([o.points[o.off_part] for o in sim.recorded]) if sim.recorded else np.zeros((0, 3))
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(0).choice(len(pts), max_points, replace=False)]
    return pts


def clamp_triangles(entry: dict, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(K, 3, 3) corners of the clamps (table left out) that ``entry`` puts around the box."""
    term = make_term({**entry, "table": 0}, "<diagnosis>")
    pieces = term.fixtures(lo, hi, np.random.default_rng(0))
    if not pieces:
        return np.zeros((0, 3, 3))
    return np.concatenate([v[t] for _, v, t, _ in pieces])


def measure_sides(pts: np.ndarray, lo: np.ndarray, hi: np.ndarray, defaults: dict) -> dict[int, tuple[float, float]]:
    """Per side holding a clamp (0 +x, 1 +y, 2 −x, 3 −y): (place in the side in [0, 1], height mm)."""
    gap, depth = defaults["clamp_gap_mm"], defaults["clamp_depth_mm"]
    z0 = lo[2] - defaults["table_gap_mm"]
    up = pts[pts[:, 2] > z0 + ABOVE_TABLE_MM]
    reach = gap + depth + NEAR_MM
    out = {}
    for side in range(4):
        axis = 1 if side in (0, 2) else 0  # the coordinate along the side
        normal = 1 - axis
        outside = up[:, normal] - hi[normal] if side in (0, 1) else lo[normal] - up[:, normal]
        along = up[:, axis]
        on = (outside > -NEAR_MM) & (outside < reach) & (along > lo[axis] - NEAR_MM) & (along < hi[axis] + NEAR_MM)
        if np.count_nonzero(on) < MIN_SIDE_POINTS:
            continue
        c = 0.5 * (np.percentile(along[on], 10) + np.percentile(along[on], 90))
        span = hi[axis] - lo[axis]
        at = float(np.clip((c - lo[axis]) / span, 0.0, 1.0)) if span > 0 else 0.5
        height = float(np.clip(np.percentile(up[on, 2], 95) - z0, *HEIGHT_RANGE_MM))
        out[side] = (at, height)
    return out


#: Places tried along its side for a clamp that no recording shows.
PLACES = np.linspace(0.0, 1.0, 9)


def layouts(sides: dict[int, tuple[float, float]]) -> list[dict]:
    """Every (count, start side) layout that puts a clamp on each measured side (module doc, 2);
    the places of the clamps on unmeasured sides are None."""
    if not sides:
        return []
    height = max(h for _, h in sides.values())
    out = []
    for count in range(len(sides), MAX_COUNT + 1):
        for start in range(4):
            chain = [(start + k) % 4 for k in range(count)]
            if not set(sides) <= set(chain):
                continue
            entry = {"clamp_count": float(count), "clamp_height_mm": height, "clamp_start_side": float(start)}
            for k, s in enumerate(chain):
                entry[f"clamp_at_{k + 1}"] = sides[s][0] if s in sides else None
            out.append(entry)
    return out


def match(sim, corners: np.ndarray, pts: np.ndarray, tree, rng) -> tuple[float, float]:
    """(recall, F1 of recall and precision) of one layout's clamp triangles (module docstring)."""
    if len(corners) == 0:
        return 0.0, 0.0
    n = len(pts)
    a, b, c = (np.repeat(corners[:, k][None], n, axis=0).reshape(-1, 3) for k in range(3))
    p = np.repeat(pts, len(corners), axis=0)
    q = closest_point_on_triangles(p, a, b, c)
    d = np.linalg.norm(q - p, axis=1).reshape(n, len(corners)).min(axis=1)
    recall = float(np.mean(d <= NEAR_MM))
    # precision: area-uniform samples on the clamps, those some projector faces in its volume
    e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    k = rng.choice(len(corners), SAMPLES, p=area / area.sum())
    r1, r2 = rng.random(SAMPLES), rng.random(SAMPLES)
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    s = corners[k, 0] + r1[:, None] * e1[k] + r2[:, None] * e2[k]
    normal = np.cross(e1[k], e2[k])
    seen = np.zeros(SAMPLES, bool)
    for cfg in sim.configs:
        centre = cfg.T_part_scanner[:3, 3]
        facing = np.einsum("ij,ij->i", normal, centre - s) > 0
        inside = sim.scanner.measurement_volume.contains(cfg.to_scanner(s), scale=1.0)
        seen |= facing & inside
    if not seen.any():
        return recall, 0.0
    near = np.isfinite(tree.query(s[seen], k=1, distance_upper_bound=NEAR_MM)[0])
    precision = float(np.mean(near))
    return recall, 0.0 if recall + precision == 0 else 2 * recall * precision / (recall + precision)


def layout_candidates(sim, spec, keep: int = KEEP) -> list[tuple]:
    """The ``keep`` best layouts as values of ``spec`` (unmodelled_geometry) by their match with
    the recorded off-part points; [] when the recordings show too few such points or no layout
    matches them."""
    from scipy.spatial import cKDTree

    pts = off_part_points(sim)
    if len(pts) < MIN_POINTS:
        return []
    term_defaults = make_term({"type": spec.term}, "<diagnosis>").params
    defaults = {**term_defaults, **spec.fixed}
    lo, hi = part_box(sim.part)
    # the points on the table's plane are the table: many of them, a bright table (the default
    # anodised-black one returns almost none); the clamps are matched with the others
    on_table = pts[:, 2] <= lo[2] - defaults["table_gap_mm"] + ABOVE_TABLE_MM
    table_material = (BRIGHT_TABLE if np.count_nonzero(on_table) >= max(MIN_TABLE_POINTS, TABLE_SHARE * len(pts))
                      else defaults["table_material"])
    pts = pts[~on_table]
    if len(pts) < MIN_POINTS:
        return []
    tree = cKDTree(pts)
    scored = []
    for layout in layouts(measure_sides(pts, lo, hi, defaults)):

        def score(lay: dict) -> tuple[float, float]:
            chosen = {k: (0.5 if v is None else v) for k, v in lay.items()}
            return match(sim, clamp_triangles({"type": spec.term, **spec.fixed, **chosen}, lo, hi), pts, tree,
                         np.random.default_rng(0))

        for key in [k for k, v in layout.items() if v is None]:  # unmeasured clamps, one at a time
            layout[key] = max(PLACES, key=lambda at: score({**layout, key: float(at)})[1])
        recall, f1 = score(layout)
        layout["table_material"] = float(table_material)
        if recall >= MIN_RECALL:
            scored.append((layout["clamp_count"], -f1, spec.values_of(layout)))
    scored.sort(key=lambda s: s[:2])
    return [v for *_, v in scored[:keep]]
