"""Sparse 3D convolution in plain PyTorch: one code path for CPU and CUDA.

A :class:`SparseTensor` is a set of active voxels ``coords`` (M, 4) int64, each row
``(batch, x, y, z)``, with features ``feats`` (M, C). Coordinates are integers at the tensor's own
resolution: the level below a stride-2 convolution has coordinates ``fine // 2``, not multiples of 2.

Every convolution is *gather – GEMM – scatter* over a **kernel map**: for each kernel offset o, the
pairs (input row j, output row i) whose coordinates differ by o. The maps are found by hashing the
linearised coordinates (sort, then ``searchsorted``), so the only Python loop is over the 27 (or 8)
offsets, never over sites. Within one offset every output row receives at most one input row, so
each ``index_add_`` has distinct targets: the result does not depend on the order of atomics, on
CUDA as on CPU.

The maps depend only on coordinates, so they are cached in a dictionary that every tensor derived
from the same input shares (``SparseTensor.cache``): all convolutions of one network level, and the
transposed convolution that comes back to it, reuse them.

Conventions, matching dense ``torch.nn.functional`` on a grid (B, C, X, Y, Z) with ``coords[:, 1:]``
indexing (X, Y, Z):

- :class:`SubmanifoldConv3d` (k odd) is ``conv3d(padding=k // 2)`` read at the active sites only;
  ``weight[o]`` (cin, cout) is the dense ``w[:, :, a, b, c].T`` with ``o`` the row-major index of
  ``(a, b, c)``.
- :class:`SparseConv3dDown` is ``conv3d(kernel 2, stride 2)``; its output sites are
  ``unique(coords // 2)``.
- :class:`SparseConvTranspose3dUp` is ``conv_transpose3d(kernel 2, stride 2)`` read at the finer
  level's known sites (passed in), so it never invents sites.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import torch
from torch import nn


# --------------------------------------------------------------------------------------- hashing
class CoordHash:
    """Look-up table from coordinates (M, 4) int64 to their row, by sorted linearised keys.

    The key of ``(b, x, y, z)`` is its row-major index in the bounding box of the table's
    coordinates widened by ``pad`` on each side of x, y, z. Inside that box a spatial shift is a
    constant shift of the key (``key(c + o) = key(c) + offset_key(o)`` for ``|o| <= pad``), so a
    neighbour query is an addition and a ``searchsorted``; a general query outside the box is
    absent without being hashed, so no key can alias.
    """

    def __init__(self, coords: torch.Tensor, pad: int = 0):
        dev = coords.device
        margin = torch.tensor([0, pad, pad, pad], dtype=torch.long, device=dev)
        if len(coords):
            self.lo, self.hi = coords.min(0).values - margin, coords.max(0).values + margin
        else:
            self.lo, self.hi = torch.zeros(4, dtype=torch.long, device=dev), -torch.ones(4, dtype=torch.long, device=dev)
        size = (self.hi - self.lo + 1).clamp(min=1)
        if math.prod(int(s) for s in size) >= 2 ** 62:
            raise ValueError(f"coordinate box {size.tolist()} too large to linearise in int64")
        # strides of the row-major linearisation (b slowest, z fastest)
        self.mult = torch.stack([size[1] * size[2] * size[3], size[2] * size[3], size[3],
                                 torch.ones_like(size[3])])
        self.keys, self.perm = torch.sort(self.key(coords))

    def key(self, coords: torch.Tensor) -> torch.Tensor:
        """(Q,) int64 linearised keys of coordinates inside the box."""
        return ((coords - self.lo) * self.mult).sum(1)

    def offset_key(self, offset: torch.Tensor) -> int:
        """Key shift of the spatial offset (3,)."""
        return int((offset * self.mult[1:]).sum())

    def lookup(self, q: torch.Tensor) -> torch.Tensor:
        """(Q,) row of each key, -1 where absent."""
        if len(self.keys) == 0:
            return torch.full_like(q, -1)
        pos = torch.searchsorted(self.keys, q).clamp(max=len(self.keys) - 1)
        return torch.where(self.keys[pos] == q, self.perm[pos], torch.full_like(pos, -1))

    def find(self, coords: torch.Tensor) -> torch.Tensor:
        """(Q,) int64 row of each query coordinate in the table, -1 where absent."""
        inside = ((coords >= self.lo) & (coords <= self.hi)).all(1)
        out = torch.full((len(coords),), -1, dtype=torch.long, device=coords.device)
        if bool(inside.any()):
            out[inside] = self.lookup(self.key(coords[inside]))
        return out


def kernel_offsets(k: int, centred: bool, device=None) -> torch.Tensor:
    """(k³, 3) int64 kernel offsets in row-major order of the dense kernel index (a, b, c).

    ``centred``: offsets ``-(k//2) .. k//2`` (submanifold, odd k); otherwise ``0 .. k-1`` (strided).
    """
    r = range(-(k // 2), k // 2 + 1) if centred else range(k)
    return torch.tensor(list(itertools.product(r, r, r)), dtype=torch.long, device=device)


# --------------------------------------------------------------------------------------- tensor
@dataclass(eq=False)
class SparseTensor:
    """Active voxels of a batch and their features.

    ``coords`` (M, 4) int64 ``(batch, x, y, z)``, unique rows; ``feats`` (M, C), or (M, E, C) for
    E feature sets on the same sites (one pose at E exposures: a batch of E samples with equal
    coordinates, whose kernel maps are found once and whose GEMMs are E times taller); ``stride``
    the tensor stride relative to the input level (1, 2, 4, …), a key of the map cache; ``cache``
    the kernel-map dictionary shared by every tensor derived from the same input.
    """

    coords: torch.Tensor
    feats: torch.Tensor
    stride: int = 1
    cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        if self.coords.ndim != 2 or self.coords.shape[1] != 4:
            raise ValueError(f"coords need to be of shape (M, 4), got {tuple(self.coords.shape)}")
        if self.feats.ndim not in (2, 3) or self.feats.shape[0] != self.coords.shape[0]:
            raise ValueError(f"feats need to be of shape (M, C) or (M, E, C) with M = {self.coords.shape[0]}, "
                             f"got {tuple(self.feats.shape)}")
        if self.coords.dtype != torch.long:
            raise ValueError(f"coords need dtype int64, got {self.coords.dtype}")

    def replace(self, feats: torch.Tensor) -> "SparseTensor":
        """Same sites (and cache), new features."""
        return SparseTensor(self.coords, feats, self.stride, self.cache)

    @property
    def batch_size(self) -> int:
        return int(self.coords[:, 0].max()) + 1 if len(self.coords) else 0

    @staticmethod
    def from_batch(coords: list, feats: list, dtype=torch.float32, device=None) -> "SparseTensor":
        """Stack samples: ``coords[i]`` (M_i, 3) integer, ``feats[i]`` (M_i, C); batch index = i.

        Rows keep the samples' order, sample after sample, so per-sample outputs are contiguous.
        """
        if len(coords) != len(feats):
            raise ValueError(f"{len(coords)} coordinate arrays but {len(feats)} feature arrays")
        cs, fs = [], []
        for i, (c, f) in enumerate(zip(coords, feats)):
            c = torch.as_tensor(c, dtype=torch.long, device=device)
            f = torch.as_tensor(f, dtype=dtype, device=device)
            if c.ndim != 2 or c.shape[1] != 3 or f.shape[0] != c.shape[0]:
                raise ValueError(f"sample {i}: coords need shape (M, 3) and feats (M, C), "
                                 f"got {tuple(c.shape)} and {tuple(f.shape)}")
            cs.append(torch.cat([torch.full((len(c), 1), i, dtype=torch.long, device=device), c], 1))
            fs.append(f)
        return SparseTensor(torch.cat(cs), torch.cat(fs))

    def to_dense(self, shape: tuple | None = None) -> torch.Tensor:
        """(B, C, X, Y, Z) dense grid with zeros at inactive sites (for tests and small grids)."""
        if self.feats.ndim != 2:
            raise ValueError("to_dense needs one feature set per site, (M, C)")
        if shape is None:
            shape = tuple(int(v) + 1 for v in self.coords.max(0).values)
        out = self.feats.new_zeros((shape[0], self.feats.shape[1]) + tuple(shape[1:]))
        b, x, y, z = self.coords.T
        out[b, :, x, y, z] = self.feats
        return out


# --------------------------------------------------------------------------------------- maps
def submanifold_map(x: SparseTensor, k: int) -> list:
    """Per offset, ``(in_rows, out_rows)`` with ``coords[in] = coords[out] + offset``; cached.

    The centre offset maps every row to itself and is returned as ``None``. Offset −o is offset o
    with the roles swapped, so only half of the offsets are looked up.
    """
    key = ("subm", x.stride, k)
    if key not in x.cache:
        table = CoordHash(x.coords, pad=k // 2)
        offsets = kernel_offsets(k, True, x.coords.device)
        n = len(offsets)
        pairs: list = [None] * n
        for o in range(n // 2 + 1, n):
            j = table.lookup(table.keys + table.offset_key(offsets[o]))
            hit = j >= 0
            i, j = table.perm[hit], j[hit]
            pairs[o] = (j, i)
            pairs[n - 1 - o] = (i, j)
        x.cache[key] = pairs
    return x.cache[key]


def down_map(x: SparseTensor) -> tuple:
    """Coarse level of ``x`` under stride 2; cached.

    Returns ``(coarse_coords (U, 4), rows)`` with ``rows[o] = (fine_rows, coarse_rows)`` for the 8
    child offsets o in row-major order: ``fine = 2 * coarse + o``. Coarse sites are sorted by their
    linearised coordinate (``torch.unique``), so the level is deterministic.
    """
    key = ("down", x.stride)
    if key not in x.cache:
        c = x.coords
        parent = c.clone()
        parent[:, 1:] = torch.div(c[:, 1:], 2, rounding_mode="floor")
        r = c[:, 1:] - 2 * parent[:, 1:]
        child = 4 * r[:, 0] + 2 * r[:, 1] + r[:, 2]  # row-major index of the offset in {0,1}³
        keys = CoordHash(parent).key(parent)
        uniq, inverse = torch.unique(keys, return_inverse=True)
        coarse = parent.new_empty((len(uniq), 4))
        coarse[inverse] = parent
        rows = []
        for o in range(8):
            sel = torch.nonzero(child == o).squeeze(1)
            rows.append((sel, inverse[sel]))
        x.cache[key] = (coarse, rows)
    return x.cache[key]


# --------------------------------------------------------------------------------------- modules
#: On the CPU a product with fewer output channels than this is computed with the weight's columns
#: zero-padded to this width, and the result sliced back: the CPU GEMM kernels are 3× slower on
#: 8 output columns than on 16 (this 2-core EPYC, one thread: (80 000, 8) @ (8, 8) 1.54 ms,
#: padded to 16 0.51 ms; ``benchmarks/sparse_conv_forms.py``). The extra columns are exact zeros,
#: so the values are those of the unpadded product up to the kernels' summation order.
CPU_MIN_COLUMNS = 16


def _padded(weight: torch.Tensor, device: torch.device) -> tuple[torch.Tensor, int]:
    """(weight with its last axis zero-padded to :data:`CPU_MIN_COLUMNS` on the CPU, cout)."""
    cout = weight.shape[-1]
    if device.type == "cpu" and cout < CPU_MIN_COLUMNS:
        weight = nn.functional.pad(weight, (0, CPU_MIN_COLUMNS - cout))
    return weight, cout


def _narrowed(out: torch.Tensor, cout: int) -> torch.Tensor:
    """``out`` without the padding columns of :func:`_padded`."""
    return out if out.shape[-1] == cout else out[..., :cout].contiguous()


def _init(weight: torch.Tensor, fan_in: int):
    """Kaiming-uniform as ``nn.Conv3d`` does (a = √5), fan-in = cin · kernel volume."""
    bound = 1.0 / math.sqrt(fan_in)
    nn.init.uniform_(weight, -bound, bound)


class SubmanifoldConv3d(nn.Module):
    """Submanifold sparse convolution: output sites = input sites, kernel ``k`` (odd).

    ``weight`` (k³, cin, cout); dense equivalent ``conv3d(padding=k // 2)`` at the active sites.
    """

    def __init__(self, cin: int, cout: int, k: int = 3, bias: bool = False):
        super().__init__()
        if k % 2 != 1:
            raise ValueError(f"submanifold kernel size must be odd, got {k}")
        self.cin, self.cout, self.k = cin, cout, k
        self.weight = nn.Parameter(torch.empty(k ** 3, cin, cout))
        self.bias = nn.Parameter(torch.zeros(cout)) if bias else None
        _init(self.weight, cin * k ** 3)

    def forward(self, x: SparseTensor) -> SparseTensor:
        f = x.feats
        weight, cout = _padded(self.weight, f.device)
        if self.k == 1:
            out = f @ weight[0]
        else:
            pairs = submanifold_map(x, self.k)
            out = f @ weight[len(pairs) // 2]
            for w, p in zip(weight, pairs):
                if p is None or len(p[0]) == 0:
                    continue
                out.index_add_(0, p[1], f.index_select(0, p[0]) @ w)
        out = _narrowed(out, cout)
        if self.bias is not None:
            out = out + self.bias
        return x.replace(out)

    def dense_weight(self) -> torch.Tensor:
        """(cout, cin, k, k, k) weight of the equivalent dense ``conv3d``."""
        k = self.k
        return self.weight.permute(2, 1, 0).reshape(self.cout, self.cin, k, k, k)


class SparseConv3dDown(nn.Module):
    """Strided sparse convolution, kernel 2, stride 2: output sites = ``unique(coords // 2)``.

    ``weight`` (8, cin, cout); dense equivalent ``conv3d(kernel_size=2, stride=2)``.
    """

    def __init__(self, cin: int, cout: int, k: int = 2, stride: int = 2, bias: bool = False):
        super().__init__()
        if (k, stride) != (2, 2):
            raise ValueError(f"only kernel 2 with stride 2 is implemented, got k={k}, stride={stride}")
        self.cin, self.cout = cin, cout
        self.weight = nn.Parameter(torch.empty(8, cin, cout))
        self.bias = nn.Parameter(torch.zeros(cout)) if bias else None
        _init(self.weight, cin * 8)

    def forward(self, x: SparseTensor) -> SparseTensor:
        coarse, rows = down_map(x)
        weight, cout = _padded(self.weight, x.feats.device)
        out = x.feats.new_zeros((len(coarse),) + x.feats.shape[1:-1] + (weight.shape[-1],))
        for w, (fine, cr) in zip(weight, rows):
            if len(fine):
                out.index_add_(0, cr, x.feats.index_select(0, fine) @ w)
        out = _narrowed(out, cout)
        if self.bias is not None:
            out = out + self.bias
        return SparseTensor(coarse, out, x.stride * 2, x.cache)

    def dense_weight(self) -> torch.Tensor:
        """(cout, cin, 2, 2, 2) weight of the equivalent dense ``conv3d``."""
        return self.weight.permute(2, 1, 0).reshape(self.cout, self.cin, 2, 2, 2)


class SparseConvTranspose3dUp(nn.Module):
    """Transposed sparse convolution, kernel 2, stride 2, onto the finer level's known sites.

    ``forward(x, fine)``: ``x`` must be the level ``SparseConv3dDown`` made from ``fine`` (same
    cache); the output has ``fine``'s sites. ``weight`` (8, cin, cout); dense equivalent
    ``conv_transpose3d(kernel_size=2, stride=2)`` with weight (cin, cout, 2, 2, 2).
    """

    def __init__(self, cin: int, cout: int, k: int = 2, stride: int = 2, bias: bool = False):
        super().__init__()
        if (k, stride) != (2, 2):
            raise ValueError(f"only kernel 2 with stride 2 is implemented, got k={k}, stride={stride}")
        self.cin, self.cout = cin, cout
        self.weight = nn.Parameter(torch.empty(8, cin, cout))
        self.bias = nn.Parameter(torch.zeros(cout)) if bias else None
        _init(self.weight, cin * 8)

    def forward(self, x: SparseTensor, fine: SparseTensor) -> SparseTensor:
        coarse, rows = down_map(fine)
        if len(coarse) != len(x.coords) or x.stride != 2 * fine.stride:
            raise ValueError("the coarse tensor is not the stride-2 level of the given fine tensor")
        weight, cout = _padded(self.weight, x.feats.device)
        out = x.feats.new_zeros((len(fine.coords),) + x.feats.shape[1:-1] + (weight.shape[-1],))
        for w, (fr, cr) in zip(weight, rows):
            if len(fr):
                out.index_add_(0, fr, x.feats.index_select(0, cr) @ w)
        out = _narrowed(out, cout)
        if self.bias is not None:
            out = out + self.bias
        return fine.replace(out)

    def dense_weight(self) -> torch.Tensor:
        """(cin, cout, 2, 2, 2) weight of the equivalent dense ``conv_transpose3d``."""
        return self.weight.permute(1, 2, 0).reshape(self.cin, self.cout, 2, 2, 2)


class SparseBatchNorm(nn.BatchNorm1d):
    """Batch normalisation over the active sites (every voxel of the batch, and of each of its
    feature sets, is one sample)."""

    def forward(self, x: SparseTensor) -> SparseTensor:  # type: ignore[override]
        f = x.feats
        return x.replace(super().forward(f.reshape(-1, f.shape[-1])).reshape(f.shape))


class SparseReLU(nn.Module):
    """ReLU on the features."""

    def forward(self, x: SparseTensor) -> SparseTensor:
        return x.replace(torch.relu(x.feats))


class SparseLinear(nn.Linear):
    """A 1×1×1 convolution: a linear map of each site's features."""

    def forward(self, x: SparseTensor) -> SparseTensor:  # type: ignore[override]
        return x.replace(super().forward(x.feats))


def cat(*xs: SparseTensor) -> SparseTensor:
    """Concatenate the features of tensors on the same sites."""
    for x in xs[1:]:
        if x.coords is not xs[0].coords and not torch.equal(x.coords, xs[0].coords):
            raise ValueError("cat needs tensors on the same sites")
    return xs[0].replace(torch.cat([x.feats for x in xs], -1))
