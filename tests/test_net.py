"""3DSCP-Net and the U-Net baseline: every config trains, forward is deterministic and batch-invariant."""

import numpy as np
import pytest
import torch

from conftest import assert_close
from vpp.coverage.net import (ScpNet, UNetCoords, build_model, coord_features, load_checkpoint,
                              save_checkpoint)
from vpp.coverage.sparse import SparseTensor
from vpp.coverage.voxels import Normalizer

CONFIGS = [
    {"type": "scpnet", "in_channels": 6, "m": 4, "depth": 3},
    {"type": "scpnet", "in_channels": 6, "m": 4, "depth": 5},
    {"type": "scpnet", "in_channels": 6, "m": 4, "depth": 3, "reps": 2},
    {"type": "unet_coords", "m": 4, "depth": 5},
]


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Small ops on a shared machine: one thread avoids oversubscription stalls."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _shell(radius, centre, channels, seed):
    """Voxels of a spherical shell (a closed surface, like a part's), random features and labels."""
    g = np.indices((24, 24, 24)).reshape(3, -1).T
    r = np.linalg.norm(g - centre, axis=1)
    coords = g[np.abs(r - radius) < 0.8]
    rng = np.random.default_rng(seed)
    return coords, rng.random((len(coords), channels)), rng.random(len(coords)) < 0.6


def _batch(channels=6, dtype=torch.float32):
    samples = [_shell(8.0, [11, 11, 11], channels, 1), _shell(6.5, [9, 12, 10], channels, 2)]
    x = SparseTensor.from_batch([s[0] for s in samples], [s[1] for s in samples], dtype=dtype)
    labels = torch.as_tensor(np.concatenate([s[2] for s in samples])).long()
    return samples, x, labels


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: f"{c['type']}-d{c['depth']}-r{c.get('reps', 1)}")
def test_every_config_trains_two_steps(config):
    torch.manual_seed(0)
    model = build_model(config)
    _, x, labels = _batch()
    before = {k: v.detach().clone() for k, v in model.named_parameters()}
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    for _ in range(2):
        opt.zero_grad()
        logits = model(SparseTensor(x.coords, x.feats))
        assert logits.shape == (len(x.coords), 2)
        loss = torch.nn.functional.cross_entropy(logits, labels)
        assert torch.isfinite(loss)
        loss.backward()
        opt.step()
    unchanged = [k for k, v in model.named_parameters() if torch.equal(v, before[k])]
    assert not unchanged, f"parameters that did not change: {unchanged}"


def test_forward_is_deterministic_under_a_fixed_seed():
    _, x, _ = _batch()
    out = []
    for _ in range(2):
        torch.manual_seed(7)
        model = ScpNet(in_channels=6, m=4, depth=4)
        out.append(model(SparseTensor(x.coords, x.feats)).detach())
    assert torch.equal(out[0], out[1])
    assert torch.equal(model(SparseTensor(x.coords, x.feats)).detach(), out[1])


@pytest.mark.parametrize("kind", ["scpnet", "unet_coords"])
def test_batching_equals_one_by_one_in_eval_mode(kind):
    torch.manual_seed(3)
    config = {"type": kind, "m": 4, "depth": 4, **({"in_channels": 6} if kind == "scpnet" else {})}
    model = build_model(config).double()
    samples, x, _ = _batch(dtype=torch.float64)
    with torch.no_grad():
        for _ in range(2):  # running statistics that are not the identity
            model(SparseTensor(x.coords, x.feats))
        model.eval()
        batched = model(SparseTensor(x.coords, x.feats))
        alone = torch.cat([model(SparseTensor.from_batch([c], [f], dtype=torch.float64))
                           for c, f, _ in samples])
    assert_close(batched.numpy(), alone.numpy(), atol=1e-10, what="batched vs one by one")


@pytest.mark.parametrize("kind", ["scpnet", "unet_coords"])
def test_feature_sets_on_shared_sites_equal_a_batch_of_copies(kind):
    """(M, E, C) features (one pose at E exposures) = E samples with the same coordinates, in
    eval mode and in training mode (batch statistics over every site of every set), gradients too."""
    torch.manual_seed(5)
    config = {"type": kind, "m": 4, "depth": 4, **({"in_channels": 6} if kind == "scpnet" else {})}
    coords, _, _ = _shell(8.0, [11, 11, 11], 6, 1)
    f = torch.as_tensor(np.random.default_rng(4).random((len(coords), 3, 6)))          # E = 3
    c4 = torch.cat([torch.zeros((len(coords), 1), dtype=torch.long), torch.as_tensor(coords)], 1)
    for train in (True, False):
        model = build_model(config).double()
        model.train(train)
        shared = SparseTensor(c4, f.clone().requires_grad_(True))
        copies = SparseTensor.from_batch([coords] * 3, [f[:, k] for k in range(3)], dtype=torch.float64)
        copies.feats.requires_grad_(True)
        a = model(shared)
        b = model(copies)
        assert a.shape == (len(coords), 3, 2)
        assert_close(a.transpose(0, 1).reshape(-1, 2).detach().numpy(), b.detach().numpy(), atol=1e-10,
                     what=f"shared sites vs copies (train={train})")
        if train and kind == "scpnet":      # the coordinates-only baseline ignores the features
            (a[..., 1] ** 2).sum().backward()
            (b[:, 1] ** 2).sum().backward()
            gb = copies.feats.grad.reshape(3, len(coords), 6).transpose(0, 1)
            assert_close(shared.feats.grad.numpy(), gb.numpy(), atol=1e-9, what="input gradients")


def test_unet_coords_reads_only_normalised_coordinates():
    torch.manual_seed(0)
    model = UNetCoords(m=4, depth=3).eval()
    _, x, _ = _batch(channels=3)
    a = model(SparseTensor(x.coords, x.feats))
    b = model(SparseTensor(x.coords, torch.zeros_like(x.feats)))
    assert torch.equal(a, b)
    c = coord_features(x.coords)
    for s in range(2):
        cs = c[x.coords[:, 0] == s]
        assert cs.min() == 0 and cs.max() == 1


def test_build_model_rejects_unknown_type_and_keys():
    with pytest.raises(ValueError, match="'type' must be one of"):
        build_model({"type": "resnet"})
    with pytest.raises(ValueError, match="unknown keys \\['width'\\]"):
        build_model({"type": "scpnet", "width": 3})
    assert build_model({"type": "scpnet", "m": 2, "depth": 2}).config == {
        "type": "scpnet", "in_channels": 54, "m": 2, "depth": 2, "num_classes": 2, "reps": 1}


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    config = {"type": "scpnet", "in_channels": 6, "m": 4, "depth": 3}
    model = build_model(config).eval()
    norm = Normalizer.fit(np.random.default_rng(0).random((50, 6)))
    save_checkpoint(tmp_path / "model.pt", model, norm, config, {"epoch": 3, "f_beta": 0.5})
    ck = load_checkpoint(tmp_path / "model.pt")
    assert ck.config == config and ck.meta == {"epoch": 3, "f_beta": 0.5}
    assert_close(ck.normalizer.lo, norm.lo, atol=0, what="normalizer lo")
    _, x, _ = _batch()
    assert torch.equal(ck.model(SparseTensor(x.coords, x.feats)), model(SparseTensor(x.coords, x.feats)))
