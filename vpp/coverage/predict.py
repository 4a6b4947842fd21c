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


def shipped_model_path(name: str = SHIPPED_MODEL) -> Path | None:
    """The file of a model shipped in the package (``name``: its file name, with or without
    ``.pt``), or None where this installation has none of that name."""
    name = name if name.endswith(".pt") else name + ".pt"
    ref = resources.files("vpp") / "data" / "models" / name
    path = Path(str(ref))
    return path if path.is_file() else None


def shipped_model_names() -> list[str]:
    """The names of the models shipped in the package (``--model NAME``)."""
    folder = Path(str(resources.files("vpp") / "data" / "models"))
    return sorted(p.stem for p in folder.glob("*.pt")) if folder.is_dir() else []


def model_file(path) -> Path | None:
    """``--model``'s file: a path, or the name of a shipped model (``scpnet_cpu_ir``) where no
    file of that name is here; None: the default shipped model."""
    if not path:
        return shipped_model_path()
    shipped = None if Path(path).is_file() or "/" in str(path) else shipped_model_path(str(path))
    return shipped or Path(path)


def _load(path):
    from vpp.coverage.net import load_checkpoint

    path = model_file(path)
    if path is None:
        raise VppError("no coverage model: none is shipped in this installation; train one with "
                       "`vpp train` and pass it with --model")
    if not Path(path).is_file():
        raise VppError(f"{path}: model file not found (the shipped models: {', '.join(shipped_model_names()) or 'none'})")
    try:
        return load_checkpoint(path)
    except Exception as exc:  # a file that is not a checkpoint
        raise VppError(f"{path}: not a vpp model checkpoint ({type(exc).__name__}: {exc})") from None


def predict(part, scanner, config, checkpoint, seed: int = 0):
    """(visible (T,) bool, probability (T,) float, covered (T,) bool); covered = probability at or
    above the checkpoint's decision threshold (chosen on validation scans; 0.5 when absent)."""
    return predict_exposures(part, scanner, config, [config.exposure_us], checkpoint, seed)[0]


def predict_exposures(part, scanner, config, exposures_us, checkpoint, seed: int = 0, visible=None):
    """:func:`predict` of one pose at each of ``exposures_us``; the pose is traced once
    (:func:`vpp.coverage.features.features_exposures`), and the exposures share one voxel grid and
    one network pass (E feature sets on the same sites, :class:`vpp.coverage.sparse.SparseTensor`):
    the same probabilities as one pass per exposure, up to float rounding. ``visible``: the
    configuration's theoretically visible triangles when the caller has them already.

    A checkpoint of feature group 6 also reads what the nominal virtual scanner (with the
    checkpoint's ``decode_terms``, when it was trained on a simulated decoding) decodes at each
    exposure (:func:`nominal_decoded`): one more simulation of the pose, all exposures from one
    rendering."""
    from vpp.coverage.features import feature_blocks

    tri, geo, lights = feature_blocks(part, scanner, config, exposures_us, seed=seed, mask=visible)
    nominal = None
    if checkpoint.meta.get("group", 5) == 6 and len(tri):
        nominal = nominal_decoded(part, scanner, config, exposures_us, tri, seed, checkpoint.meta.get("nominal_scale"),
                                  checkpoint.meta.get("decode_terms"))
    return predict_blocks(tri, geo, lights, checkpoint, part.n_triangles, nominal)


def nominal_decoded(part, scanner, config, exposures_us, triangles, seed: int = 0, scale: float | None = None,
                    terms=None):
    """(E, N) float: 1 where the nominal virtual scanner (nominal materials, no physics term, the
    sensor on, images at ``scale``) decodes and triangulates a point on triangle ``triangles[n]``
    at exposure ``exposures_us[e]``, as ``vpp dataset`` records it for the baseline and group 6;
    with ``terms`` (dicts, a checkpoint's ``decode_terms``) those physics terms switched on, as
    ``vpp dataset --terms`` records its ``simulated``."""
    from vpp.coverage.label import covered_triangles_sets
    from vpp.coverage.train import NOMINAL_SCALE
    from vpp.simulation.terms import make_term
    from vpp.simulation.virtual import VirtualScanner

    mask = np.zeros(part.n_triangles, bool)
    mask[triangles] = True
    built = [make_term(t, "<checkpoint decode_terms>") for t in terms or ()]
    scans = VirtualScanner(scanner, built, seed=seed, scale=scale or NOMINAL_SCALE).scan_exposures(
        part, config, list(exposures_us))
    sets = covered_triangles_sets(part, [config.to_part(s.points) for s in scans], mask=mask)
    return np.stack([np.asarray(c, bool)[triangles] for c in sets]).astype(np.float64)


def predict_features(fs, checkpoint, n_triangles: int, nominal=None):
    """:func:`predict_exposures` from the features of one pose at its exposures (a list of
    :class:`vpp.coverage.features.Features` with the same triangles); ``nominal`` (E, N), group 6's
    input (:func:`nominal_decoded`), needed by such a checkpoint and ignored by the others."""
    from vpp.coverage.features import LIGHT_NAMES

    tri = fs[0].triangles if fs else np.zeros(0, np.int64)
    k = fs[0].values.shape[1] - len(LIGHT_NAMES) if fs else 0
    return predict_blocks(tri, fs[0].values[:, :k] if fs else None, [f.values[:, k:] for f in fs], checkpoint,
                          n_triangles, nominal)


def predict_blocks(tri, geo, lights, checkpoint, n_triangles: int, nominal=None):
    """:func:`predict_features` from :func:`vpp.coverage.features.feature_blocks`: the geometric
    features (N, 21) binned once, each exposure's F_light (N, 33) averaged on the same voxels,
    and the exposures run as E feature sets on shared sites in one network pass."""
    import torch

    from vpp.coverage.sparse import SparseTensor
    from vpp.coverage.train import GROUPS
    from vpp.coverage.voxels import voxelize

    visible = np.zeros(n_triangles, bool)
    visible[tri] = True
    prob = np.zeros((len(lights), n_triangles))
    if len(tri):
        vs = checkpoint.meta.get("voxel_size", 0.28)
        group = checkpoint.meta.get("group", 5)
        if group == 6 and nominal is None:
            raise ValueError("a feature-group-6 model needs the nominal simulation's decoding (nominal=)")
        v = voxelize(geo[:, :3], geo, None, vs)
        cols = GROUPS[group]
        feats = np.empty((len(v.coords), len(lights), cols.stop - cols.start))
        decoded = v.means(np.asarray(nominal, np.float64).T) if group == 6 else None     # (V, E)
        for e, light in enumerate(lights):
            parts = [v.features, v.means(light)] + ([decoded[:, e:e + 1]] if group == 6 else [])
            feats[:, e] = checkpoint.normalizer.transform(np.concatenate(parts, axis=1))[:, cols]
        x = SparseTensor(torch.cat([torch.zeros((len(v.coords), 1), dtype=torch.long),
                                    torch.as_tensor(v.coords, dtype=torch.long)], 1),
                         torch.as_tensor(feats, dtype=torch.float32))
        checkpoint.model.eval()
        with torch.no_grad():
            p = torch.softmax(checkpoint.model(x), dim=-1)[..., 1].numpy()      # (V, E)
        prob[:, tri] = p[v.tri_to_voxel].T
    threshold = float(checkpoint.meta.get("threshold", 0.5))
    return [(visible.copy(), prob[k], prob[k] >= threshold) for k in range(len(lights))]


#: ``vpp predict`` notes the measured weakness of the shipped model where at least this share of the
#: visible area saturates a camera in the nominal simulation and the model calls most of it covered.
SATURATION_NOTE_SHARE = 0.10
#: ``vpp predict`` notes a face of at least this share of the visible area whose predicted covered
#: share passes the nominal simulation's by at least :data:`NOMINAL_NOTE_GAP`.
NOMINAL_NOTE_AREA = 0.10
NOMINAL_NOTE_GAP = 0.30


def saturated_triangles(part, scanner, config, triangles, seed: int = 0) -> np.ndarray:
    """(N,) bool: where the nominal virtual scanner records some fringe pattern at the sensor's
    maximum at the barycentre of ``triangles[n]``, in either camera, at the configured exposure: the
    pixels the decoder rejects as overexposed (DESIGN "Decoding": no pattern at 255)."""
    from vpp.coverage.features import LIGHT_NAMES, light_features

    light = light_features(part, scanner, config, np.asarray(triangles), seed)
    cols = [i for i, name in enumerate(LIGHT_NAMES) if name[:-2].endswith("_I")]
    return (light[:, cols] >= scanner.sensor.max_dn).any(axis=1)


def prediction_summary(part, config, visible, probability, covered, saturated=None, model: str = "",
                       threshold: float = 0.5, nominal=None) -> dict:
    """What ``vpp predict`` writes to prediction.json: the predicted covered share of the visible
    area, per face too, and (``saturated``, (T,) bool over the part's triangles) how much of the
    visible area overexposes the cameras in the nominal simulation, and how much of that the model
    calls covered; ``nominal`` ((T,) bool, what the nominal simulation of the pose decodes):
    its share beside the model's, per face too, with a note where the model calls a face covered
    that the simulation mostly does not acquire."""
    area = part.areas
    vis_area = float(area[visible].sum())
    fid = part.face_ids[visible]
    n = int(part.face_ids.max()) + 1 if part.n_triangles else 1
    face_area = np.bincount(fid, area[visible], n)
    face_cov = np.bincount(fid, area[visible] * covered[visible], n)
    face_prob = np.bincount(fid, probability[visible], n) / np.maximum(np.bincount(fid, minlength=n), 1)
    faces = {str(int(f)): {"visible_area_mm2": round(float(face_area[f]), 3),
                           "predicted_covered_share": round(float(face_cov[f] / face_area[f]), 4),
                           "mean_probability": round(float(face_prob[f]), 4)}
             for f in np.unique(fid)}
    out = {"model": model, "threshold": float(threshold), "exposure_us": float(config.exposure_us),
           "visible_triangles": int(visible.sum()), "covered_triangles": int(covered.sum()),
           "visible_area_mm2": round(vis_area, 3),
           "predicted_covered_share": round(float(area[covered].sum()) / vis_area, 4) if vis_area else 0.0,
           "faces": faces, "notes": []}
    if nominal is not None and vis_area:
        nom = np.asarray(nominal, bool) & visible
        out["nominal_covered_share"] = round(float(area[nom].sum()) / vis_area, 4)
        face_nom = np.bincount(fid, area[visible] * nom[visible], n)
        for f in np.unique(fid):
            faces[str(int(f))]["nominal_covered_share"] = round(float(face_nom[f] / face_area[f]), 4)
        # faces of at least a tenth of the visible area the model calls covered by 30 points more
        # than the simulation acquires: the model's training, not physics, is then the likelier
        # source (a view or an exposure its training scans held few of)
        over = [(f, v) for f, v in faces.items() if v["visible_area_mm2"] >= NOMINAL_NOTE_AREA * vis_area
                and v["predicted_covered_share"] - v["nominal_covered_share"] >= NOMINAL_NOTE_GAP]
        if over:
            out["notes"].append(
                "the model predicts much more than the nominal simulation of this pose acquires on "
                + ", ".join(f"face {f} ({v['predicted_covered_share']:.0%} against {v['nominal_covered_share']:.0%})"
                            for f, v in over[:6])
                + ": the simulation is the dark-room nominal scanner, and the model learnt the twin's spread, yet a "
                "gap this wide is more often a view or exposure the model's training scans held few of (grazing, "
                "head-on): check it with `vpp simulate` or a scan")
    if saturated is not None and vis_area:
        sat = saturated & visible
        sat_area = float(area[sat].sum())
        out["saturated_share"] = round(sat_area / vis_area, 4)
        out["saturated_predicted_covered_share"] = (round(float(area[sat & covered].sum()) / sat_area, 4)
                                                    if sat_area else 0.0)
        if out["saturated_share"] >= SATURATION_NOTE_SHARE and out["saturated_predicted_covered_share"] >= 0.5:
            out["notes"].append(
                f"{out['saturated_share']:.0%} of the visible area overexposes the cameras at "
                f"{config.exposure_us:g} µs in the nominal simulation, and the model calls "
                f"{out['saturated_predicted_covered_share']:.0%} of that covered; a model trained as the shipped one "
                f"over-predicts there (the shipped one on the Pocket's top, facing the scanner at 1000 µs: 95 % "
                f"predicted, 0–21 % acquired by three reality-twin scans): try a shorter exposure, or compare "
                f"with `vpp simulate`")
    return out


def load_predictor(path=None, seed: int = 0):
    """A function (part, scanner, config) → (T,) bool covered, for the planner, with
    ``.exposures`` (the covered masks of one pose at several exposures, traced once) and
    ``.expected`` (their calibrated probabilities)."""
    import os

    import torch

    ck = _load(path)
    # Inference on one configuration is small: with every core busy, torch's threads only fight
    # (measured 0.56 s with one thread against 1.46 s with two for the 4 exposures of a view).
    torch.set_num_threads(max(1, (os.cpu_count() or 2) - 1))

    def predictor(part, scanner, config):
        return predict(part, scanner, config, ck, seed)[2]

    def exposures(part, scanner, config, exposures_us, visible=None):
        """The covered masks of one pose at several exposures, traced once (``visible``: its
        theoretically visible triangles, when known)."""
        return [r[2] for r in predict_exposures(part, scanner, config, exposures_us, ck, seed, visible)]

    def expected(part, scanner, config, exposures_us, visible=None):
        """The calibrated covered probabilities (:func:`vpp.coverage.train.calibrated`; the
        network's own without a calibration in the checkpoint) of one pose at several exposures,
        0 where not theoretically visible: the expected covered share of each triangle."""
        from vpp.coverage.train import calibrated

        cal = ck.meta.get("calibration")
        return [calibrated(r[1], cal) * r[0] for r in predict_exposures(part, scanner, config, exposures_us, ck, seed,
                                                                       visible)]

    predictor.exposures = exposures
    predictor.expected = expected

    predictor.checkpoint = ck
    # the file it came from: a worker process of the planner loads the same model from it
    predictor.path, predictor.seed = str(model_file(path)), int(seed)
    return predictor
