"""Small dense transforms of many 3-vectors.

``points @ R.T`` on (N, 3) arrays goes through BLAS with an inner dimension of 3, which on this
class of machine is ten times slower than three broadcast multiply-adds (measured: 0.30 s against
0.03 s for 524k points). Every frame change of many points goes through these two functions.
"""

from __future__ import annotations

import numpy as np


def rotate(vectors: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(N, 3) vectors rotated by R (3, 3): R v for each row v."""
    v = np.asarray(vectors, float)
    return v[:, 0:1] * R[:, 0] + v[:, 1:2] * R[:, 1] + v[:, 2:3] * R[:, 2]


def transform(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(N, 3) points mapped by the 4x4 rigid transform T."""
    return rotate(points, T[:3, :3]) + T[:3, 3]


def transform_planes(normals: np.ndarray, offsets: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half spaces ``n · p <= d`` (normals (K, 3), offsets (K,)) mapped by the rigid transform
    T: those that hold ``T p`` exactly where the originals hold ``p``."""
    n = rotate(normals, T[:3, :3])
    return n, np.asarray(offsets, float) + n @ T[:3, 3]
