"""3DSCP-Net (paper §3.6) and its U-Net baseline, on :mod:`vpp.coverage.sparse` convolutions.

Both are one sparse U-Net (:class:`SparseUNet`) with ``depth`` D levels of widths
``m · [1, 2, 4, …, 2^(D-1)]`` (the paper: D = 5, m = 80; the CPU default here is **m = 16**):

- a stem: 3×3×3 submanifold conv (in → m) + BN + ReLU;
- encoder level d: ``reps`` blocks of 3×3×3 submanifold conv + BN + ReLU, then (3DSCP-Net only)
  a channel-attention block; a 2×2×2 stride-2 conv + BN + ReLU goes down to level d + 1;
- decoder level d (from D − 2 up to 0): 2×2×2 stride-2 transposed conv + BN + ReLU back onto level
  d's sites, concatenation with the encoder's level-d output (skip), a 3×3×3 conv (2w → w) + BN +
  ReLU, ``reps − 1`` further blocks, and (3DSCP-Net only) channel attention;
- a linear head to ``num_classes`` logits per voxel (class 1 = covered).

**Channel attention, as read here** (the paper's CA: "a ResBlock of a 1×1×1 MLP, concatenation
with the input, and a 3×3×3 sparse conv"). For a level's features f (M, w):

    a = σ(W₂ · ReLU(W₁ · f))            1×1×1 MLP per voxel, w → w/2 → w: channel weights in (0, 1)
    r = f + a ⊙ f                        the residual block: identity plus the re-weighted channels
    y = ReLU(BN(conv₃ₓ₃ₓ₃([f, r])))      concatenation with the input (2w), back to w channels

The weights are computed per voxel (not pooled over the part as in squeeze-and-excitation), so that
a voxel can stress, e.g., the light features where they decide its coverage; the 3×3×3 convolution
then mixes the attended channels with the neighbourhood.

**U-Net baseline** (:class:`UNetCoords`): the same backbone without attention whose input is only
the voxel coordinates (3 channels), normalised per sample to [0, 1] by the sample's largest extent;
the features in the input tensor are ignored.

Models carry their ``config`` (a JSON-able dict, the argument of :func:`build_model`);
:func:`save_checkpoint` stores it with the weights, the feature :class:`Normalizer` and free
metadata.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from vpp.coverage.sparse import (SparseBatchNorm, SparseConv3dDown, SparseConvTranspose3dUp,
                                 SparseReLU, SparseTensor, SubmanifoldConv3d, cat)
from vpp.coverage.voxels import Normalizer

CHECKPOINT_FORMAT = "vpp-coverage-net/1"

#: defaults of :func:`build_model`, per model type
DEFAULTS = {
    "scpnet": {"in_channels": 54, "m": 16, "depth": 5, "num_classes": 2, "reps": 1},
    "unet_coords": {"m": 16, "depth": 5, "num_classes": 2, "reps": 1},
}


class ConvBNReLU(nn.Sequential):
    """Submanifold conv (k³) + batch norm + ReLU."""

    def __init__(self, cin: int, cout: int, k: int = 3):
        super().__init__(SubmanifoldConv3d(cin, cout, k), SparseBatchNorm(cout), SparseReLU())


class ChannelAttention(nn.Module):
    """Per-voxel channel attention (see the module docstring): w → w channels, same sites."""

    def __init__(self, channels: int, reduction: int = 2):
        super().__init__()
        hidden = max(1, channels // reduction)
        self.mlp = nn.Sequential(nn.Linear(channels, hidden), nn.ReLU(), nn.Linear(hidden, channels))
        self.fuse = ConvBNReLU(2 * channels, channels)

    def forward(self, x: SparseTensor) -> SparseTensor:
        f = x.feats
        r = f + torch.sigmoid(self.mlp(f)) * f
        return self.fuse(x.replace(torch.cat([f, r], -1)))


class Down(nn.Module):
    """2×2×2 stride-2 conv + BN + ReLU."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv, self.bn, self.relu = SparseConv3dDown(cin, cout), SparseBatchNorm(cout), SparseReLU()

    def forward(self, x: SparseTensor) -> SparseTensor:
        return self.relu(self.bn(self.conv(x)))


class Up(nn.Module):
    """2×2×2 stride-2 transposed conv onto the finer level's sites + BN + ReLU."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv, self.bn, self.relu = SparseConvTranspose3dUp(cin, cout), SparseBatchNorm(cout), SparseReLU()

    def forward(self, x: SparseTensor, fine: SparseTensor) -> SparseTensor:
        return self.relu(self.bn(self.conv(x, fine)))


def coord_features(coords: torch.Tensor, dtype=torch.float32) -> torch.Tensor:
    """(M, 3) voxel coordinates of each sample, shifted to 0 and divided by its largest extent."""
    b, xyz = coords[:, 0], coords[:, 1:]
    nb = int(b.max()) + 1 if len(b) else 0
    idx = b[:, None].expand(-1, 3)
    lo = torch.full((nb, 3), torch.iinfo(torch.long).max, dtype=torch.long, device=coords.device)
    hi = torch.full((nb, 3), torch.iinfo(torch.long).min, dtype=torch.long, device=coords.device)
    lo = lo.scatter_reduce(0, idx, xyz, "amin")
    hi = hi.scatter_reduce(0, idx, xyz, "amax")
    extent = (hi - lo).amax(1).clamp(min=1).to(dtype)
    return (xyz - lo[b]).to(dtype) / extent[b, None]


class SparseUNet(nn.Module):
    """Sparse U-Net backbone; ``attention`` adds channel attention at every level (3DSCP-Net).

    ``forward(x) -> (M, num_classes)`` logits, one row per site of ``x``, in ``x``'s row order
    ((M, E, num_classes) for E feature sets on the same sites).
    """

    def __init__(self, in_channels: int, m: int, depth: int, num_classes: int, attention: bool,
                 reps: int = 1):
        super().__init__()
        if depth < 1 or m < 1 or reps < 1 or num_classes < 1 or in_channels < 1:
            raise ValueError(f"need depth, m, reps, num_classes, in_channels >= 1, got depth={depth}, "
                             f"m={m}, reps={reps}, num_classes={num_classes}, in_channels={in_channels}")
        self.in_channels, self.depth = in_channels, depth
        w = [m * 2 ** d for d in range(depth)]
        self.stem = ConvBNReLU(in_channels, m)

        def level(cin, c, n):
            blocks = [ConvBNReLU(cin, c)] + [ConvBNReLU(c, c) for _ in range(n - 1)]
            return nn.Sequential(*blocks, *([ChannelAttention(c)] if attention else []))

        self.encoder = nn.ModuleList(level(w[d], w[d], reps) for d in range(depth))
        self.down = nn.ModuleList(Down(w[d], w[d + 1]) for d in range(depth - 1))
        self.up = nn.ModuleList(Up(w[d + 1], w[d]) for d in range(depth - 1))
        self.decoder = nn.ModuleList(level(2 * w[d], w[d], reps) for d in range(depth - 1))
        self.head = nn.Linear(m, num_classes)

    def inputs(self, x: SparseTensor) -> SparseTensor:
        """The features the network reads (hook for the coordinates-only baseline)."""
        if x.feats.shape[-1] != self.in_channels:
            raise ValueError(f"expected {self.in_channels} input channels, got {x.feats.shape[-1]}")
        return x

    def forward(self, x: SparseTensor) -> torch.Tensor:
        h = self.stem(self.inputs(x))
        skips = []
        for d in range(self.depth):
            h = self.encoder[d](h)
            if d < self.depth - 1:
                skips.append(h)
                h = self.down[d](h)
        for d in reversed(range(self.depth - 1)):
            h = self.up[d](h, skips[d])
            h = self.decoder[d](cat(h, skips[d]))
        return self.head(h.feats)


class ScpNet(SparseUNet):
    """3DSCP-Net: the sparse U-Net with channel attention on the 54 voxel features."""

    def __init__(self, in_channels: int = 54, m: int = 16, depth: int = 5, num_classes: int = 2,
                 reps: int = 1):
        super().__init__(in_channels, m, depth, num_classes, attention=True, reps=reps)
        self.config = {"type": "scpnet", "in_channels": in_channels, "m": m, "depth": depth,
                       "num_classes": num_classes, "reps": reps}


class UNetCoords(SparseUNet):
    """The paper's U-Net baseline: no attention, input = normalised voxel coordinates only."""

    def __init__(self, m: int = 16, depth: int = 5, num_classes: int = 2, reps: int = 1):
        super().__init__(3, m, depth, num_classes, attention=False, reps=reps)
        self.config = {"type": "unet_coords", "m": m, "depth": depth, "num_classes": num_classes,
                       "reps": reps}

    def inputs(self, x: SparseTensor) -> SparseTensor:
        c = coord_features(x.coords, self.head.weight.dtype)
        return x.replace(c if x.feats.ndim == 2 else c[:, None, :].expand(-1, x.feats.shape[1], -1))


MODELS = {"scpnet": ScpNet, "unet_coords": UNetCoords}


def build_model(config: dict) -> SparseUNet:
    """Model from ``{"type": "scpnet" | "unet_coords", ...}``; missing keys take :data:`DEFAULTS`.

    Unknown types or keys raise ``ValueError`` naming what was expected. ``model.config`` is the
    completed dict.
    """
    config = dict(config)
    kind = config.pop("type", None)
    if kind not in MODELS:
        raise ValueError(f"model config: 'type' must be one of {sorted(MODELS)}, got {kind!r}")
    unknown = set(config) - set(DEFAULTS[kind])
    if unknown:
        raise ValueError(f"model config for {kind!r}: unknown keys {sorted(unknown)}; "
                         f"expected some of {sorted(DEFAULTS[kind])}")
    return MODELS[kind](**{**DEFAULTS[kind], **config})


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint: the model (eval mode), its normalizer (or None), config and metadata."""

    model: SparseUNet
    normalizer: Normalizer | None
    config: dict
    meta: dict


def save_checkpoint(path, model: SparseUNet, normalizer: Normalizer | None, config: dict | None = None,
                    meta: dict | None = None) -> None:
    """``torch.save`` of the state dict with the JSON-able config, normalizer and metadata."""
    config = copy.deepcopy(config if config is not None else model.config)
    Path(path).parent.mkdir(parents=True, exist_ok=True)     # (made here: a failed training leaves none)
    torch.save({"format": CHECKPOINT_FORMAT, "config": config,
                "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
                "normalizer": normalizer.to_dict() if normalizer is not None else None,
                "meta": copy.deepcopy(meta or {})}, Path(path))


def load_checkpoint(path, map_location="cpu") -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`; the model is in eval mode."""
    data = torch.load(Path(path), map_location=map_location, weights_only=True)
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint (format {got!r})")
    model = build_model(data["config"])
    model.load_state_dict(data["state_dict"])
    model.eval()
    norm = Normalizer.from_dict(data["normalizer"]) if data["normalizer"] is not None else None
    return Checkpoint(model, norm, data["config"], data["meta"])
