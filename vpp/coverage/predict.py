"""The coverage predictor: a trained 3DSCP-Net applied to one part and scan configuration.

``predict(part, scanner, config, checkpoint)`` computes the nominal features of the theoretically
visible triangles, voxelises them as in training, runs the network and maps the voxel
probabilities back to triangles. Triangles that are not theoretically visible are never covered.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from vpp.errors import VppError

#: The model shipped in the package (used when no --model is given).
SHIPPED_MODEL = "scpnet_cpu.pt"


def shipped_model_path() -> Path | None:
    ref = resources.files("vpp") / "data" / "models" / SHIPPED_MODEL
    path = Path(str(ref))
    return path if path.is_file() else None


def _load(path):
    from vpp.coverage.net import load_checkpoint

    path = path or shipped_model_path()
    if path is None:
        raise VppError("no coverage model: none is shipped in this installation; train one with "
                       "`vpp train` and pass it with --model")
    if not Path(path).is_file():
        raise VppError(f"{path}: model file not found")
    try:
        return load_checkpoint(path)
    except Exception as exc:  # a file that is not a checkpoint
        raise VppError(f"{path}: not a vpp model checkpoint ({type(exc).__name__}: {exc})") from None


def predict(part, scanner, config, checkpoint, seed: int = 0):
    """(visible (T,) bool, probability (T,) float, covered (T,) bool); covered = probability at or
    above the checkpoint's decision threshold (chosen on validation scans; 0.5 when absent)."""
    return predict_exposures(part, scanner, config, [config.exposure_us], checkpoint, seed)[0]


def predict_exposures(part, scanner, config, exposures_us, checkpoint, seed: int = 0):
    """:func:`predict` of one pose at each of ``exposures_us``; the pose is traced once
    (:func:`vpp.coverage.features.features_exposures`) and the voxel grid built once."""
    import torch

    from vpp.coverage.features import features_exposures
    from vpp.coverage.sparse import SparseTensor
    from vpp.coverage.train import GROUPS
    from vpp.coverage.voxels import voxelize

    fs = features_exposures(part, scanner, config, exposures_us, seed=seed)
    out = []
    for f in fs:
        visible = np.zeros(part.n_triangles, bool)
        visible[f.triangles] = True
        prob = np.zeros(part.n_triangles)
        if len(f.triangles):
            vs = checkpoint.meta.get("voxel_size", 0.28)
            group = checkpoint.meta.get("group", 5)
            v = voxelize(f.values[:, :3], f.values, None, vs)
            x = SparseTensor.from_batch([v.coords], [checkpoint.normalizer.transform(v.features)[:, GROUPS[group]]])
            checkpoint.model.eval()
            with torch.no_grad():
                p = torch.softmax(checkpoint.model(x), dim=1)[:, 1].numpy()
            prob[f.triangles] = p[v.tri_to_voxel]
        out.append((visible, prob, prob >= float(checkpoint.meta.get("threshold", 0.5))))
    return out


def load_predictor(path=None, seed: int = 0):
    """A function (part, scanner, config) → (T,) bool covered, for the planner."""
    import os

    import torch

    ck = _load(path)
    # Inference on one configuration is small: with every core busy, torch's threads only fight
    # (measured 0.56 s with one thread against 1.46 s with two for the 4 exposures of a view).
    torch.set_num_threads(max(1, (os.cpu_count() or 2) - 1))

    def predictor(part, scanner, config):
        return predict(part, scanner, config, ck, seed)[2]

    def exposures(part, scanner, config, exposures_us):
        """The covered masks of one pose at several exposures, traced once."""
        return [r[2] for r in predict_exposures(part, scanner, config, exposures_us, ck, seed)]

    predictor.exposures = exposures

    predictor.checkpoint = ck
    return predictor
