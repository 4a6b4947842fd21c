"""Exact point–triangle distances and nearest triangles of a mesh.

:func:`closest_point_on_triangles` is Ericson's region test ("Real-Time Collision Detection",
5.1.5), vectorised over pairs. :class:`MeshDistance` finds, for many points, the nearest triangle
of a mesh within a search radius: candidates come from a k-d tree over triangle barycentres, the
few nearest first; every triangle within r of a point has its barycentre within r + the largest
barycentre-to-corner distance, which bounds what else must be examined, and the exact distance
decides.
"""

from __future__ import annotations

import numpy as np


def closest_point_on_segments(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 3) closest points on segments a–b (N, 3 each; a segment whose ends coincide is a
    point) to points p (N, 3)."""
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("ij,ij->i", p - a, d) / np.einsum("ij,ij->i", d, d)
    t = np.clip(np.nan_to_num(t, nan=0.0, posinf=0.0, neginf=0.0), 0.0, 1.0)
    return a + t[:, None] * d


def closest_point_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(N, 3) closest points on triangles (a, b, c) (N, 3 each) to points p (N, 3).

    A degenerate triangle (collinear corners, two or three of them equal: its area under 1e-6 of
    |ab|·|ac|) is the union of its edges, and the nearest point of its three edges is returned;
    the region test would divide by its zero area."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v_in = vb * denom
        w_in = vc * denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        out = a + v_in[:, None] * ab + w_in[:, None] * ac  # interior
        # Regions, applied from the least to the most specific so that later ones win.
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        out[m] = b[m] + t_bc[m, None] * (c[m] - b[m])
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out[m] = a[m] + t_ac[m, None] * ac[m]
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out[m] = a[m] + t_ab[m, None] * ab[m]
        m = (d6 >= 0) & (d5 <= d6)
        out[m] = c[m]
        m = (d3 >= 0) & (d4 <= d3)
        out[m] = b[m]
        m = (d1 <= 0) & (d2 <= 0)
        out[m] = a[m]
    # va + vb + vc = |ab|²|ac|² − (ab·ac)² = |ab × ac|², the squared double area
    area2 = va + vb + vc
    deg = ~(area2 > 1e-12 * np.einsum("ij,ij->i", ab, ab) * np.einsum("ij,ij->i", ac, ac)) \
        | ~np.isfinite(out).all(axis=1)
    if deg.any():
        pd, ad, bd, cd = p[deg], a[deg], b[deg], c[deg]
        q = np.stack([closest_point_on_segments(pd, ad, bd), closest_point_on_segments(pd, bd, cd),
                      closest_point_on_segments(pd, cd, ad)])
        k = np.argmin(np.linalg.norm(q - pd[None], axis=2), axis=0)
        out[deg] = q[k, np.arange(len(k))]
    return out


def nearest_of_pairs(points: np.ndarray, owner: np.ndarray, cand: np.ndarray, corners: np.ndarray,
                     n: int) -> tuple[np.ndarray, np.ndarray]:
    """(dist (n,), tri (n,)): for each point, the nearest of its candidate triangles, the pairs
    (``owner[j]``, ``cand[j]``) of point and triangle index (``corners`` (T, 3, 3)); inf and -1
    for a point with none."""
    best = np.full(n, np.inf)
    tri = np.full(n, -1, np.int64)
    if len(cand) == 0:
        return best, tri
    c = corners[cand]
    q = closest_point_on_triangles(points[owner], c[:, 0], c[:, 1], c[:, 2])
    d = np.linalg.norm(q - points[owner], axis=1)
    order = np.lexsort((d, owner))
    first = np.ones(len(order), bool)
    first[1:] = owner[order][1:] != owner[order][:-1]
    sel = order[first]
    best[owner[sel]] = d[sel]
    tri[owner[sel]] = cand[sel]
    return best, tri


class MeshDistance:
    """Nearest-triangle queries against one triangle mesh (vertices (V, 3), triangles (T, 3))."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray):
        from scipy.spatial import cKDTree

        self.corners = np.asarray(vertices, float)[np.asarray(triangles)]
        self.centres = self.corners.mean(axis=1)
        self.reach = float(np.linalg.norm(self.corners - self.centres[:, None], axis=2).max())
        self.tree = cKDTree(self.centres)

    #: triangles whose barycentres are nearest, examined first (:meth:`nearest`)
    K_NEAREST = 8

    def nearest(self, points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """(dist (N,), tri (N,)) of each point's nearest triangle within ``radius`` mm;
        inf and -1 where none is that close. Exact: the :data:`K_NEAREST` triangles whose
        barycentres are nearest are examined first; a triangle whose barycentre lies further than
        the best distance found plus the mesh's largest barycentre-to-corner distance cannot be
        nearer, so a point whose k-th barycentre lies that far (or beyond the search) is decided,
        and only the others examine every triangle within reach (:meth:`_nearest_in_balls`)."""
        points = np.asarray(points, float)
        n = len(points)
        best = np.full(n, np.inf)
        tri = np.full(n, -1, np.int64)
        if n == 0:
            return best, tri
        k = min(self.K_NEAREST, len(self.centres))
        dc, cand = self.tree.query(points, k=k, distance_upper_bound=radius + self.reach)
        dc, cand = np.asarray(dc).reshape(n, k), np.asarray(cand).reshape(n, k)
        ok = cand < len(self.centres)
        owner = np.repeat(np.arange(n), ok.sum(axis=1))
        cand = cand[ok]
        best, tri = nearest_of_pairs(points, owner, cand, self.corners, n)
        # undecided: all k found (more may lie within reach) and the k-th not beyond best + reach
        unsure = np.flatnonzero(ok[:, -1] & (dc[:, -1] < np.minimum(best, radius) + self.reach))
        if len(unsure):
            # the nearest lies no further than the best found: each ball that far plus reach
            b, t = self._nearest_in_balls(points[unsure], np.minimum(best[unsure], radius))
            best[unsure], tri[unsure] = b, t
        far = best > radius
        best[far], tri[far] = np.inf, -1
        return best, tri

    def _nearest_in_balls(self, points: np.ndarray, radius) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`nearest` by examining every triangle whose barycentre lies within
        ``radius`` (a number, or one per point) + reach of each point."""
        n = len(points)
        best = np.full(n, np.inf)
        tri = np.full(n, -1, np.int64)
        lists = self.tree.query_ball_point(points, radius + self.reach)
        counts = np.fromiter((len(x) for x in lists), np.int64, n)
        if counts.sum() == 0:
            return best, tri
        owner = np.repeat(np.arange(n), counts)
        cand = np.fromiter((i for x in lists for i in x), np.int64, counts.sum())
        best, tri = nearest_of_pairs(points, owner, cand, self.corners, n)
        far = best > np.broadcast_to(np.asarray(radius, float), (n,))
        best[far], tri[far] = np.inf, -1
        return best, tri

    def distance(self, points: np.ndarray, radius: float = 5.0) -> np.ndarray:
        """(N,) distance of each point to the mesh (inf beyond ``radius``)."""
        return self.nearest(points, radius)[0]


class PointBlocks:
    """Points grouped by the cells of a uniform grid, each cell's bounding sphere kept, so that
    the points inside a convex region (a scanner's measurement volume, its body box) are found
    without testing all of them: a cell whose sphere lies wholly outside one of the region's
    planes holds none of them, and the points of the other cells are the candidates (a superset,
    which the caller tests exactly). The view-frustum culling of rendering, on one level of cells
    instead of a hierarchy."""

    def __init__(self, points: np.ndarray, cell_mm: float | None = None, per_cell: int = 64):
        p = np.asarray(points, float).reshape(-1, 3)
        if cell_mm is None:             # about ``per_cell`` points a cell on a surface
            lo, hi = (p.min(axis=0), p.max(axis=0)) if len(p) else (np.zeros(3), np.ones(3))
            ext = np.sort(np.maximum(hi - lo, 1e-9))
            area = ext[2] * ext[1] + ext[2] * ext[0] + ext[1] * ext[0]      # a box's half surface
            cell_mm = float(np.sqrt(2 * area * per_cell / max(len(p), 1)))
        self.cell_mm = max(float(cell_mm), 1e-6)
        if len(p) == 0:
            self.order = np.zeros(0, np.int64)
            self.starts = self.counts = np.zeros(0, np.int64)
            self.centres, self.radii = np.zeros((0, 3)), np.zeros(0)
            return
        keys = np.floor((p - p.min(axis=0)) / self.cell_mm).astype(np.int64)
        dims = keys.max(axis=0) + 1
        flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]     # one integer a cell
        self.order = np.argsort(flat, kind="stable")
        ordered = flat[self.order]
        self.starts = np.flatnonzero(np.concatenate([[True], ordered[1:] != ordered[:-1]]))
        self.counts = np.diff(np.append(self.starts, len(p)))
        inverse = np.empty(len(p), np.int64)
        inverse[self.order] = np.repeat(np.arange(len(self.starts)), self.counts)
        cells = len(self.starts)
        self.centres = (np.column_stack([np.bincount(inverse, p[:, k], cells) for k in range(3)])
                        / self.counts[:, None])
        d = np.linalg.norm(p - self.centres[inverse], axis=1)
        self.radii = np.maximum.reduceat(d[self.order], self.starts) * (1 + 1e-9) + 1e-9

    def inside(self, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """Indices (unsorted) of the points of every cell not wholly outside one of the half
        spaces ``normals[k] · x <= offsets[k]`` (normals (K, 3) of unit length, offsets (K,)):
        every point inside their intersection, and some near it."""
        n = np.asarray(normals, float)
        keep = np.all(self.centres @ n.T - np.asarray(offsets, float)[None] <= self.radii[:, None], axis=1)
        starts, counts = self.starts[keep], self.counts[keep]
        total = int(counts.sum())
        if total == 0:
            return np.zeros(0, np.int64)
        first = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
        return self.order[np.arange(total) + first]
