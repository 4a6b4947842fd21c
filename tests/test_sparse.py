"""Sparse convolutions against dense torch.nn.functional on random sparse grids: values and grads."""

import pytest
import torch
import torch.nn.functional as F

from conftest import assert_close
from vpp.coverage.sparse import (CoordHash, SparseConv3dDown, SparseConvTranspose3dUp, SparseTensor,
                                 SubmanifoldConv3d, down_map, submanifold_map)

SHAPE = (2, 7, 6, 5)  # batch, X, Y, Z


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Small ops on a shared machine: one thread avoids oversubscription stalls."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _random_sparse(seed, cin, density=0.3, shape=SHAPE):
    g = torch.Generator().manual_seed(seed)
    active = torch.rand(shape, generator=g) < density
    coords = torch.nonzero(active)
    coords = coords[torch.randperm(len(coords), generator=g)]  # rows in no particular order
    feats = torch.randn(len(coords), cin, generator=g, dtype=torch.float64)
    return SparseTensor(coords, feats.requires_grad_())


def _dense(x, shape=SHAPE):
    return x.to_dense(shape)


def _compare(sparse_out, dense_out, x, module, seed):
    """Same values at the output sites, same grads for input feats and weights."""
    b, i, j, k = sparse_out.coords.T
    ref = dense_out[b, :, i, j, k]
    assert_close(sparse_out.feats.detach(), ref.detach(), atol=1e-5, what="values")
    g = torch.randn(sparse_out.feats.shape, generator=torch.Generator().manual_seed(seed),
                    dtype=torch.float64)
    gx_s, gw_s = torch.autograd.grad((sparse_out.feats * g).sum(), [x.feats, module.weight])
    return ref, g, gx_s, gw_s


@pytest.mark.parametrize("k", [3, 5])
def test_submanifold_equals_dense_conv3d(k):
    conv = SubmanifoldConv3d(3, 4, k=k).double()
    x = _random_sparse(1, 3)
    out = conv(x)
    assert torch.equal(out.coords, x.coords)
    wd = conv.dense_weight().detach().clone().requires_grad_()
    xd = _dense(x).detach().clone().requires_grad_()
    dense = F.conv3d(xd, wd, padding=k // 2)
    ref, g, gx_s, gw_s = _compare(out, dense, x, conv, 2)
    gx_d, gw_d = torch.autograd.grad((ref * g).sum(), [xd, wd])
    b, i, j, kk = x.coords.T
    assert_close(gx_s, gx_d[b, :, i, j, kk], atol=1e-5, what="input grads")
    gw_sd = torch.autograd.grad(conv.dense_weight(), conv.weight, gw_d)[0]
    assert_close(gw_s, gw_sd, atol=1e-5, what="weight grads")


def test_strided_down_equals_dense_conv3d():
    conv = SparseConv3dDown(3, 5).double()
    x = _random_sparse(3, 3)
    out = conv(x)
    expected_sites = torch.unique(torch.cat([x.coords[:, :1], x.coords[:, 1:] // 2], 1), dim=0)
    assert torch.equal(out.coords, expected_sites)  # sorted, deterministic
    assert out.stride == 2
    wd = conv.dense_weight().detach().clone().requires_grad_()
    xd = _dense(x, (2, 8, 6, 6)).detach().clone().requires_grad_()  # even sizes: no cut-off
    dense = F.conv3d(xd, wd, stride=2)
    ref, g, gx_s, gw_s = _compare(out, dense, x, conv, 4)
    # the dense output is zero wherever the sparse one has no site
    mask = torch.zeros(dense.shape[0], *dense.shape[2:], dtype=torch.bool)
    mask[tuple(out.coords.T)] = True
    assert_close(dense.detach().permute(0, 2, 3, 4, 1)[~mask], 0.0, atol=1e-12, what="dense off-site")
    gx_d, gw_d = torch.autograd.grad((ref * g).sum(), [xd, wd])
    b, i, j, k = x.coords.T
    assert_close(gx_s, gx_d[b, :, i, j, k], atol=1e-5, what="input grads")
    assert_close(gw_s, torch.autograd.grad(conv.dense_weight(), conv.weight, gw_d)[0], atol=1e-5,
                 what="weight grads")


def test_transposed_up_equals_dense_conv_transpose3d():
    down = SparseConv3dDown(3, 5).double()
    up = SparseConvTranspose3dUp(5, 2).double()
    fine = _random_sparse(5, 3)
    coarse = down(fine)
    coarse = coarse.replace(coarse.feats.detach().clone().requires_grad_())
    out = up(coarse, fine)
    assert torch.equal(out.coords, fine.coords)
    wd = up.dense_weight().detach().clone().requires_grad_()
    cd = coarse.to_dense((2, 4, 3, 3)).detach().clone().requires_grad_()
    dense = F.conv_transpose3d(cd, wd, stride=2)
    ref, g, gx_s, gw_s = _compare(out, dense, coarse, up, 6)
    gx_d, gw_d = torch.autograd.grad((ref * g).sum(), [cd, wd])
    b, i, j, k = coarse.coords.T
    assert_close(gx_s, gx_d[b, :, i, j, k], atol=1e-5, what="input grads")
    assert_close(gw_s, torch.autograd.grad(up.dense_weight(), up.weight, gw_d)[0], atol=1e-5,
                 what="weight grads")


def test_kernel_maps_are_cached_and_shared_by_a_level():
    x = _random_sparse(7, 2)
    a, b = SubmanifoldConv3d(2, 3).double(), SubmanifoldConv3d(3, 3).double()
    y = a(x)
    assert y.cache is x.cache
    m1 = submanifold_map(x, 3)
    b(y)
    assert submanifold_map(y, 3) is m1
    d = SparseConv3dDown(3, 4).double()(y)
    assert down_map(x)[0] is d.coords


def test_hash_finds_rows_and_rejects_outside_queries():
    coords = torch.tensor([[0, 0, 0, 0], [0, 2, 1, 3], [1, 0, 0, 1], [1, 4, 4, 4]])
    table = CoordHash(coords)
    q = torch.tensor([[1, 0, 0, 1], [0, 2, 1, 3], [0, 0, 0, 1], [2, 0, 0, 0], [0, -1, 0, 0],
                      [0, 5, 1, 3]])
    assert table.find(q).tolist() == [2, 1, -1, -1, -1, -1]


def test_bad_shapes_say_what_was_expected():
    with pytest.raises(ValueError, match=r"\(M, 4\)"):
        SparseTensor(torch.zeros((3, 3), dtype=torch.long), torch.zeros((3, 1)))
    with pytest.raises(ValueError, match="M = 3"):
        SparseTensor(torch.zeros((3, 4), dtype=torch.long), torch.zeros((2, 1)))


@pytest.mark.parametrize("cout", [4, 16])
def test_padded_products_equal_unpadded_ones(cout, monkeypatch):
    """The CPU's zero-padded GEMMs (CPU_MIN_COLUMNS) give the unpadded values and grads, for the
    three convolutions, on E feature sets per site as the planner runs them."""
    import vpp.coverage.sparse as sparse

    torch.manual_seed(0)
    fine = _random_sparse(7, 3)
    fine = fine.replace(torch.randn(len(fine.coords), 3, 3, dtype=torch.float64).requires_grad_())
    modules = [SubmanifoldConv3d(3, cout).double(), SparseConv3dDown(3, cout).double(),
               SparseConvTranspose3dUp(cout, cout).double()]

    def run():
        a = modules[0](fine)
        b = modules[1](fine)
        c = modules[2](b, fine)
        outs = [a.feats, b.feats, c.feats]
        assert all(o.is_contiguous() and o.shape[-1] == cout for o in outs)
        loss = sum((o * torch.linspace(-1, 1, o.numel(), dtype=o.dtype).reshape(o.shape)).sum() for o in outs)
        grads = torch.autograd.grad(loss, [fine.feats] + [m.weight for m in modules])
        return [o.detach() for o in outs], grads

    padded = run()
    monkeypatch.setattr(sparse, "CPU_MIN_COLUMNS", 0)
    plain = run()
    for p, q in zip(padded[0] + list(padded[1]), plain[0] + list(plain[1])):
        assert_close(p, q, atol=1e-10, what="padded against unpadded")
