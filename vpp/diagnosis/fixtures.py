"""Where the fixtures stand: the unmodelled-geometry layouts that the recorded points point at.

The ``unmodelled_geometry`` term places its clamps at random (a seeded draw, not parameters), and
where they stand decides what they hide and which points they add, so the diagnosis cannot fit
the term by its parameters alone. The recordings show the fixtures, though: their points lie
further than 3 mm from the part. Before any simulation, :func:`layout_candidates` therefore builds
the fixture meshes of many (clamp count, clamp height, draw) triples — only the scene, no
rendering, a few milliseconds each — and scores each by how well it matches those points:

* recall: the fraction of the recorded off-part points within :data:`NEAR_MM` of a clamp;
* precision: the fraction of clamp surface that some recording's projector faces inside the
  measurement volume and that has a recorded off-part point within :data:`NEAR_MM` (surface
  sampled uniformly by area);

score = their harmonic mean (F1). The best :data:`KEEP` layouts become the term's screening grid;
the fitted re-simulation then decides as for every other term. The table is left out of the
match (the default anodised-black table returns almost no points).
"""

from __future__ import annotations

import numpy as np

from vpp.simulation.geometry import closest_point_on_triangles
from vpp.simulation.terms import make_term
from vpp.simulation.virtual import VirtualScanner

COUNTS = (1, 2, 3, 4)
HEIGHTS_MM = (10.0, 20.0, 30.0)
#: Draws (seeds) tried per count and height.
DRAWS = 32
#: A recorded point within this distance of a clamp is explained by it (mm).
NEAR_MM = 1.5
#: Layouts kept for simulation.
KEEP = 4
#: Fewer recorded off-part points than this: nothing for fixtures to explain.
MIN_POINTS = 20
MAX_POINTS = 3000
SAMPLES = 600


def off_part_points(sim, max_points: int = MAX_POINTS) -> np.ndarray:
    """(N, 3) recorded points further than 3 mm from the part, all recordings, part frame."""
    pts = np.concatenate([o.points[o.off_part] for o in sim.recorded]) if sim.recorded else np.zeros((0, 3))
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(0).choice(len(pts), max_points, replace=False)]
    return pts


def clamp_triangles(sim, entry: dict, draw: int) -> np.ndarray:
    """(K, 3, 3) corners of the clamps (table left out) that ``entry`` puts around the part."""
    vs = VirtualScanner(sim.scanner, terms=[make_term(entry, "<diagnosis>")], seed=sim.seed_of(draw),
                        scale=sim.scale)
    scene = vs.build_scene(sim.part, sim.configs[0])
    part = scene.part
    tri = np.arange(scene.n_part, part.n_triangles)
    names = part.face_names
    keep = np.array([names.get(int(f), "") != "fixture:table" for f in part.face_ids[tri]], bool)
    return part.corners[tri[keep]]


def match(sim, corners: np.ndarray, pts: np.ndarray, tree, rng) -> float:
    """F1 of recall and precision (module docstring) of one layout's clamp triangles."""
    if len(corners) == 0:
        return 0.0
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
        return 0.0
    near = np.isfinite(tree.query(s[seen], k=1, distance_upper_bound=NEAR_MM)[0])
    precision = float(np.mean(near))
    return 0.0 if recall + precision == 0 else 2 * recall * precision / (recall + precision)


def layout_candidates(sim, spec, keep: int = KEEP) -> list[tuple]:
    """The ``keep`` best (count, height, draw) values of ``spec`` (unmodelled_geometry) by their
    match with the recorded off-part points; [] when the recordings show too few such points."""
    from scipy.spatial import cKDTree

    pts = off_part_points(sim)
    if len(pts) < MIN_POINTS:
        return []
    tree = cKDTree(pts)
    rng = np.random.default_rng(0)
    scored = []
    for count in COUNTS:
        for height in HEIGHTS_MM:
            for draw in range(DRAWS):
                values = (float(count), height, float(draw))
                corners = clamp_triangles(sim, spec.entry(values), draw)
                scored.append((match(sim, corners, pts, tree, rng), values))
    scored.sort(key=lambda sv: -sv[0])
    return [v for _, v in scored[:keep]]
