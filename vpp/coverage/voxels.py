"""Voxelisation of per-triangle features and labels (paper §3.5), and feature normalisation.

A configuration's visible triangles are points (their barycentres, mm) with 54 features and,
for training, a covered / not-covered label. :func:`voxelize` bins them into cubes of side
``voxel_size`` (V_s = 0.28 mm by default, the paper's value): a voxel's features are the mean of its
triangles' features, its label the majority of their labels (a tie counts as covered), and
``tri_to_voxel`` sends each triangle to its voxel, so that per-triangle predictions are
``voxel_predictions[tri_to_voxel]``.

Voxel ``i`` covers the cube ``[(coords[i] + origin) · V_s, (coords[i] + origin + 1) · V_s)`` in the
part frame: ``origin`` is the integer offset (in voxels) that makes the smallest coordinate 0.
Voxels are sorted by their linearised coordinate ``(x · Y + y) · Z + z``, so the same points always
give the same rows.

:class:`Normalizer` maps features to [0, 1] per feature with bounds fitted on a training set (robust
percentiles by default, see there) and is saved inside the model checkpoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse

VOXEL_SIZE_MM = 0.28


@dataclass(frozen=True)
class Voxels:
    """Voxels of one configuration.

    ``coords`` (M, 3) int64 voxel indices from 0; ``origin`` (3,) int64 offset in voxels;
    ``voxel_size`` mm; ``features`` (M, F) float64 means; ``labels`` (M,) bool majority or None;
    ``counts`` (M,) int64 triangles per voxel; ``tri_to_voxel`` (N,) int64 voxel of each input point.
    """

    coords: np.ndarray
    origin: np.ndarray
    voxel_size: float
    features: np.ndarray
    labels: np.ndarray | None
    counts: np.ndarray
    tri_to_voxel: np.ndarray

    def __len__(self) -> int:
        return len(self.coords)

    @property
    def centres(self) -> np.ndarray:
        """(M, 3) float64 voxel centres in the part frame, mm."""
        return (self.coords + self.origin + 0.5) * self.voxel_size

    def means(self, values: np.ndarray) -> np.ndarray:
        """(M, F) per-voxel means of other per-point values (N, F) on this binning: what
        :func:`voxelize` would give for them, without binning again."""
        values = np.asarray(values, dtype=np.float64)
        n = len(self.tri_to_voxel)
        if values.ndim != 2 or len(values) != n:
            raise ValueError(f"values need to be of shape ({n}, F), got {values.shape}")
        member = scipy.sparse.csc_matrix((np.ones(n), self.tri_to_voxel, np.arange(n + 1)), shape=(len(self), n))
        return np.asarray(member @ values) / self.counts[:, None]

    def to_points(self, voxel_values: np.ndarray) -> np.ndarray:
        """Per-voxel values (M, ...) → per input point (N, ...)."""
        voxel_values = np.asarray(voxel_values)
        if len(voxel_values) != len(self.coords):
            raise ValueError(f"expected {len(self.coords)} voxel values, got {len(voxel_values)}")
        return voxel_values[self.tri_to_voxel]


def voxelize(points: np.ndarray, features: np.ndarray, labels: np.ndarray | None = None,
             voxel_size: float = VOXEL_SIZE_MM) -> Voxels:
    """Bin points (N, 3) mm with features (N, F) and optional labels (N,) bool into voxels.

    Features are averaged per voxel; the label of a voxel is covered when at least half of its
    points are covered (ties → covered).
    """
    points = np.asarray(points, dtype=np.float64)
    features = np.asarray(features, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points need to be of shape (N, 3), got {points.shape}")
    n = len(points)
    if n == 0:
        raise ValueError("no points to voxelise")
    if features.ndim != 2 or len(features) != n:
        raise ValueError(f"features need to be of shape ({n}, F), got {features.shape}")
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != (n,) or labels.dtype != bool:
            raise ValueError(f"labels need to be a bool array of shape ({n},), "
                             f"got {labels.dtype} {labels.shape}")
    if not voxel_size > 0:
        raise ValueError(f"voxel_size must be > 0 mm, got {voxel_size}")
    if not np.isfinite(points).all():
        raise ValueError("points contain non-finite values")

    cell = np.floor(points / voxel_size).astype(np.int64)
    origin = cell.min(0)
    cell -= origin
    size = cell.max(0) + 1
    key = (cell[:, 0] * size[1] + cell[:, 1]) * size[2] + cell[:, 2]
    # one stable sort gives the sorted voxels, each point's voxel and the runs to average over
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    first = np.concatenate([[True], sorted_key[1:] != sorted_key[:-1]])
    starts = np.flatnonzero(first)
    uniq = sorted_key[starts]
    m = len(uniq)
    tri_to_voxel = np.empty(n, dtype=np.int64)
    tri_to_voxel[order] = np.cumsum(first) - 1
    counts = np.diff(np.append(starts, n))
    coords = np.stack([uniq // (size[1] * size[2]), (uniq // size[2]) % size[1], uniq % size[2]], 1)
    # sum by a (M, N) 0/1 matrix in CSC form (one entry per point): it streams the features in
    # their own order instead of gathering a sorted copy of them
    member = scipy.sparse.csc_matrix((np.ones(n), tri_to_voxel, np.arange(n + 1)), shape=(m, n))
    means = np.asarray(member @ features) / counts[:, None]
    vox_labels = None
    if labels is not None:
        covered = np.bincount(tri_to_voxel, weights=labels.astype(np.float64), minlength=m)
        vox_labels = 2 * covered >= counts
    return Voxels(coords.astype(np.int64), origin, float(voxel_size), means, vox_labels,
                  counts.astype(np.int64), tri_to_voxel.astype(np.int64))


@dataclass(frozen=True)
class Normalizer:
    """Per-feature affine map to [0, 1], clipped: ``clip((v - lo) / (hi - lo), 0, 1)``.

    Fitted by :meth:`fit` on a training set. A feature with ``hi == lo`` (constant in training) maps
    to 0. ``lo`` / ``hi`` (F,) float64; ``percentiles`` the (low, high) percentiles they came from.

    ``centre_points``: the first three features (F_point's barycentre x, y, z, in the part frame)
    are taken relative to the sample's mean position before the map (each call of
    :meth:`transform` is one sample: one scan's voxels). A part's frame is wherever its CAD put
    the origin, so absolute coordinates only tell a network where on the *training* part it is;
    relative ones carry the shape around the voxel to any part. Off by default (the paper's
    features, and every checkpoint before it).
    """

    lo: np.ndarray
    hi: np.ndarray
    percentiles: tuple = (0.5, 99.5)
    centre_points: bool = False

    @staticmethod
    def fit(values, percentiles: tuple = (0.5, 99.5), centre_points: bool = False) -> "Normalizer":
        """Fit on (N, F) values or a list of such arrays (e.g. each training sample's voxels).

        Default: *robust* bounds, the 0.5th and 99.5th percentiles of each feature, so that a few
        saturated pixels or stray phases do not squash the rest of the range; ``(0, 100)`` gives
        plain min / max. With ``centre_points`` each array of the list is one sample, centred on
        its own (see the class docstring).
        """
        if isinstance(values, (list, tuple)):
            values = np.concatenate([_centred(np.asarray(v, dtype=np.float64), centre_points) for v in values])
        elif centre_points:
            values = _centred(np.asarray(values, dtype=np.float64), True)
        values = np.asarray(values, dtype=np.float64)
        if values.ndim != 2 or len(values) == 0:
            raise ValueError(f"need (N, F) values with N > 0 to fit, got {values.shape}")
        p_lo, p_hi = (float(p) for p in percentiles)
        if not 0 <= p_lo < p_hi <= 100:
            raise ValueError(f"percentiles need 0 <= low < high <= 100, got {percentiles}")
        lo, hi = np.percentile(values, [p_lo, p_hi], axis=0)
        return Normalizer(lo, hi, (p_lo, p_hi), bool(centre_points))

    def transform(self, values: np.ndarray) -> np.ndarray:
        """(N, F) → (N, F) float64 in [0, 1] (one sample's values with ``centre_points``)."""
        values = np.asarray(values, dtype=np.float64)
        if values.ndim != 2 or values.shape[1] != len(self.lo):
            raise ValueError(f"expected (N, {len(self.lo)}) values, got {values.shape}")
        values = _centred(values, self.centre_points)
        span = self.hi - self.lo
        safe = np.where(span > 0, span, 1.0)
        out = np.where(span > 0, (values - self.lo) / safe, 0.0)
        return np.clip(out, 0.0, 1.0)

    def to_dict(self) -> dict:
        """JSON-able form (stored in the checkpoint)."""
        out = {"lo": [float(v) for v in self.lo], "hi": [float(v) for v in self.hi],
               "percentiles": list(self.percentiles)}
        if self.centre_points:
            out["centre_points"] = True
        return out

    @staticmethod
    def from_dict(d: dict) -> "Normalizer":
        unknown = set(d) - {"lo", "hi", "percentiles", "centre_points"}
        if unknown or not {"lo", "hi"} <= set(d):
            raise ValueError(f"normalizer needs keys lo, hi (and percentiles), got {sorted(d)}")
        lo, hi = np.asarray(d["lo"], dtype=np.float64), np.asarray(d["hi"], dtype=np.float64)
        if lo.shape != hi.shape or lo.ndim != 1:
            raise ValueError(f"normalizer lo and hi need equal 1-D shapes, got {lo.shape}, {hi.shape}")
        return Normalizer(lo, hi, tuple(d.get("percentiles", (0.5, 99.5))), bool(d.get("centre_points", False)))


def _centred(values: np.ndarray, centre: bool) -> np.ndarray:
    """``values`` with its first three columns less their mean (a copy), or as it is."""
    if not centre or not len(values):
        return values
    out = values.copy()
    out[:, :3] -= out[:, :3].mean(axis=0)
    return out
