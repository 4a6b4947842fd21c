"""Voxelisation on a hand-made example, and the feature normaliser."""

import numpy as np
import pytest

from conftest import assert_close
from vpp.coverage.voxels import Normalizer, voxelize


def _example():
    v = 1.0
    # voxel cells (floor(p / v)): A = (-1, 2, 0) ×3, B = (0, 0, 0) ×2, C = (-1, 0, 5) ×1
    points = np.array([[-0.5, 2.1, 0.2],   # A
                       [0.3, 0.3, 0.3],    # B
                       [-0.9, 2.9, 0.9],   # A
                       [0.7, 0.1, 0.99],   # B
                       [-0.1, 0.5, 5.5],   # C
                       [-0.2, 2.5, 0.5]])  # A
    feats = np.array([[1.0, 10.0], [2.0, 20.0], [4.0, 40.0], [6.0, 60.0], [5.0, 50.0], [7.0, 70.0]])
    labels = np.array([True, True, False, False, False, True])
    return points, feats, labels, v


def test_voxelize_hand_made_example():
    points, feats, labels, v = _example()
    vox = voxelize(points, feats, labels, voxel_size=v)
    assert vox.origin.tolist() == [-1, 0, 0]
    # shifted to start at 0 and sorted by linearised coordinate: C (0,0,5), A (0,2,0), B (1,0,0)
    assert vox.coords.tolist() == [[0, 0, 5], [0, 2, 0], [1, 0, 0]]
    assert vox.counts.tolist() == [1, 3, 2]
    assert_close(vox.features, [[5, 50], [4, 40], [4, 40]], atol=1e-12, what="mean features")
    # A: 2 of 3 covered → covered; B: 1 of 2 (tie) → covered; C: 0 of 1 → not
    assert vox.labels.tolist() == [False, True, True]
    assert vox.tri_to_voxel.tolist() == [1, 2, 1, 2, 0, 1]
    assert vox.to_points(np.array([10, 20, 30])).tolist() == [20, 30, 20, 30, 10, 20]
    assert_close(vox.centres[1], [-0.5, 2.5, 0.5], atol=1e-12, what="centre of A")


def test_voxelize_default_size_is_deterministic_and_has_no_labels_without_labels(rng):
    p = rng.uniform(-3, 3, (500, 3))
    f = rng.normal(size=(500, 4))
    a = voxelize(p, f)
    perm = rng.permutation(500)
    b = voxelize(p[perm], f[perm])
    assert a.voxel_size == 0.28 and a.labels is None
    assert np.array_equal(a.coords, b.coords)
    assert_close(a.features, b.features, atol=1e-12, what="permutation-invariant means")
    assert np.array_equal(a.tri_to_voxel[perm], b.tri_to_voxel)
    cell = np.floor(p / 0.28).astype(int) - a.origin
    assert np.array_equal(a.coords[a.tri_to_voxel], cell)
    # other values on the same binning: what voxelising them with the points would give, and the
    # plain mean of each voxel's members
    g = rng.normal(size=(500, 3))
    assert_close(a.means(g), voxelize(p, np.concatenate([f, g], 1)).features[:, 4:], atol=1e-12, what="means")
    k = a.tri_to_voxel[0]
    assert_close(a.means(g)[k], g[a.tri_to_voxel == k].mean(0), atol=1e-12, what="one voxel's mean")
    with pytest.raises(ValueError, match="shape"):
        a.means(g[:-1])


def test_voxelize_rejects_bad_input():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        voxelize(np.zeros((3, 2)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="bool"):
        voxelize(np.zeros((3, 3)), np.zeros((3, 1)), np.zeros(3))


def test_normalizer_fit_transform_and_round_trip(rng):
    x = np.column_stack([np.arange(1001.0), np.full(1001, 3.0), rng.normal(size=1001)])
    n = Normalizer.fit([x[:500], x[500:]], percentiles=(0, 100))
    assert_close(n.lo[:2], [0, 3], atol=0, what="lo")
    assert_close(n.hi[:2], [1000, 3], atol=0, what="hi")
    t = n.transform(np.array([[500.0, 3.0, 0.0], [-5.0, 7.0, 1e9]]))
    assert_close(t[:, :2], [[0.5, 0.0], [0.0, 0.0]], atol=1e-12, what="scaled, constant → 0")
    assert t[1, 2] == 1.0 and 0 <= t[0, 2] <= 1
    robust = Normalizer.fit(x)
    assert_close([robust.lo[0], robust.hi[0]], [5.0, 995.0], atol=1e-9, what="0.5 / 99.5 percentiles")
    back = Normalizer.from_dict(robust.to_dict())
    assert_close(back.transform(x), robust.transform(x), atol=0, what="round trip")
    with pytest.raises(ValueError, match="keys"):
        Normalizer.from_dict({"lo": [0.0]})


def test_centred_points_do_not_depend_on_where_the_part_frame_puts_the_part(rng):
    """With centre_points, a sample moved by any translation (another CAD origin) gives the same
    normalised features; the other features are untouched, and without it the move shows."""
    samples = [rng.normal(size=(300, 8)) * [40, 30, 20, 1, 1, 1, 5, 5] for _ in range(4)]
    n = Normalizer.fit(samples, percentiles=(0, 100), centre_points=True)
    moved = samples[0] + np.array([250.0, -80.0, 30.0, 0, 0, 0, 0, 0])
    assert np.allclose(n.transform(moved), n.transform(samples[0]), atol=1e-12)
    plain = Normalizer.fit(samples, percentiles=(0, 100))
    assert not np.allclose(plain.transform(moved), plain.transform(samples[0]))
    # the fit saw each sample centred: its xyz bounds are those of the centred samples
    c = np.concatenate([s[:, :3] - s[:, :3].mean(0) for s in samples])
    assert np.allclose(n.lo[:3], c.min(0)) and np.allclose(n.hi[3:], plain.hi[3:])
    back = Normalizer.from_dict(n.to_dict())
    assert back.centre_points and np.allclose(back.transform(moved), n.transform(moved))
    assert not Normalizer.from_dict(plain.to_dict()).centre_points
