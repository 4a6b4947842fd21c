"""Training and evaluation of 3DSCP-Net on a dataset of scans (:mod:`vpp.coverage.dataset`).

Each scan becomes one sparse sample: the visible triangles' barycentres (F_point's x, y, z)
voxelised at ``voxel_size`` with their 54 features averaged and their labels voted per voxel
(:func:`vpp.coverage.voxels.voxelize`), features normalised to [0, 1] with statistics fitted on
the training scans and saved in the model. Training: Adam (paper: 1e-4), batch 8, cross-entropy,
early stopping on the validation Fβ (β = 1/√2, pooled over the validation triangles), seeded,
checkpoint of the best epoch. The loss is weighted by inverse class frequency (``balanced``). Metrics are computed per triangle (voxel predictions mapped back)
and averaged per configuration, as in the paper's Tables 3 and 4. The checkpoint also carries the
map from the network's covered probability to the covered share on the validation scans
(:func:`calibrate_probabilities`), which the planner's expected coverage uses, and the spread of
a face's coverage over setups (:func:`fit_setup_spread`; κ, :func:`fit_setup_sharing`, needs scans
of one setup: ``vpp calibrate --one-setup``), which its sampled-setups objective uses.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

BETA = 1 / np.sqrt(2)
#: The feature groups of the ablation (columns of the 54 features, see FEATURE_NAMES):
#: 1 geometry (F_point), 2 + scan configuration (F_scan), 3 + pattern intensities,
#: 4 + phases, 5 + flat-light intensities (all 54, the paper's network).
#: 6 (ours, beyond the paper): the 54 and a 55th, the share of the voxel's triangles that the
#: nominal virtual scanner itself decodes and triangulates (the dataset's ``nominal``, 0 or 1 per
#: triangle). The network then learns where reality departs from the nominal simulation instead of
#: rediscovering the simulation from its raw fringe intensities. With ``decode="simulated"`` the
#: 55th is what the simulation with the dataset's physics terms decodes (its ``simulated``, e.g.
#: with inter-reflection; ``vpp dataset --terms``), and prediction simulates with those terms.
GROUPS = {1: slice(0, 6), 2: slice(0, 21), 3: slice(0, 47), 4: slice(0, 50), 5: slice(0, 54), 6: slice(0, 55)}
#: The nominal simulation's image scale for group 6 when a checkpoint does not say (the datasets'
#: ``vpp dataset --scale`` of every shipped recipe).
NOMINAL_SCALE = 0.25


def metrics(pred: np.ndarray, label: np.ndarray) -> dict[str, float]:
    """Recall, precision, accuracy and Fβ (β = 1/√2) of boolean predictions against labels."""
    pred, label = np.asarray(pred, bool), np.asarray(label, bool)
    tp = float(np.count_nonzero(pred & label))
    fp = float(np.count_nonzero(pred & ~label))
    fn = float(np.count_nonzero(~pred & label))
    tn = float(np.count_nonzero(~pred & ~label))
    recall = tp / (tp + fn) if tp + fn else 1.0
    # nothing predicted covered: right (1) only where nothing was covered, else 0 (scikit-learn's
    # zero_division), so that a model that gives up on a scan does not gain precision by it
    precision = tp / (tp + fp) if tp + fp else (1.0 if not tp + fn else 0.0)
    b2 = BETA ** 2
    f = (1 + b2) * precision * recall / (b2 * precision + recall) if precision + recall else 0.0
    return {"recall": recall, "precision": precision, "accuracy": (tp + tn) / max(tp + tn + fp + fn, 1),
            "fbeta": f}


def mean_metrics(rows: list[dict]) -> dict[str, float]:
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]} if rows else {}


@dataclass
class Sample:
    """One scan as a sparse sample."""

    coords: np.ndarray      # (M, 3) voxel coordinates
    feats: np.ndarray       # (M, 55) mean raw features per voxel: the 54, then the nominal decoding
    vlabels: np.ndarray     # (M,) voxel labels
    tri_to_voxel: np.ndarray
    labels: np.ndarray      # (N,) per visible triangle
    baselines: dict         # name → (N,) bool
    raw: np.ndarray         # (N, 54) per-triangle features (for per-triangle baselines)
    name: str
    simulated_terms: str | None = None   # the terms of its simulated decoding (JSON), if it has one


#: The two decodings group 6 can read: the nominal simulation's, or the one with the dataset's terms.
DECODES = ("nominal", "simulated")


def decode_of(meta: dict) -> str:
    """Which decoding a checkpoint's group 6 reads (its ``decode_terms`` say "simulated")."""
    return "simulated" if meta.get("decode_terms") else "nominal"


def samples_terms(samples) -> list:
    """The physics terms of the samples' ``simulated`` decoding (``vpp dataset --terms``), one set
    for all of them. Raises VppError naming a scan that lacks it or has other terms."""
    from vpp.errors import VppError

    for s in samples:
        if s.simulated_terms is None:
            raise VppError(f"{s.name}: {NO_SIMULATED}")
        if s.simulated_terms != samples[0].simulated_terms:
            raise VppError(f"{s.name}: its simulated decoding has other physics terms than {samples[0].name}'s "
                           f"({s.simulated_terms} against {samples[0].simulated_terms}); give scans of one set of terms")
    return json.loads(samples[0].simulated_terms) if samples else []


#: What a scan without the simulated decoding is told.
NO_SIMULATED = ("this scan has no simulated decoding (make its dataset with vpp dataset --terms F, which adds it "
                "to finished scans)")

#: The evaluation's name for the simulation with the dataset's terms.
SIMULATED = "simulated with terms"


def load_samples(files, voxel_size: float, decode: str = "nominal") -> list[Sample]:
    """The scans as sparse samples; the 55th column (group 6) is the ``decode`` decoding
    (:data:`DECODES`). A scan that carries the simulated decoding also has it as a baseline."""
    from vpp.coverage.dataset import load_scan
    from vpp.coverage.voxels import voxelize
    from vpp.errors import VppError

    if decode not in DECODES:
        raise ValueError(f"decode must be one of {DECODES}, got {decode!r}")
    out = []
    for f in files:
        d = load_scan(f)
        if decode == "simulated" and "simulated" not in d:
            raise VppError(f"{f}: {NO_SIMULATED}")
        if len(d["triangles"]) == 0:
            continue
        feats = d["features"].astype(np.float64)
        # the 54 features and a simulation's own decoding (group 6's 55th input)
        full = np.concatenate([feats, d[decode].astype(np.float64)[:, None]], axis=1)
        v = voxelize(feats[:, :3], full, d["labels"], voxel_size)
        n = len(d["labels"])
        baselines = {"fov": np.ones(n, bool), "hpr": d["hpr"].astype(bool),
                     "nominal simulation": d["nominal"].astype(bool)}
        if "simulated" in d:
            baselines[SIMULATED] = d["simulated"].astype(bool)
        out.append(Sample(v.coords, v.features, v.labels, v.tri_to_voxel, d["labels"].astype(bool),
                          baselines, feats, str(f),
                          str(d["simulated_terms"]) if "simulated_terms" in d else None))
    return out


def _batch(samples, normalizer, group, device="cpu"):
    import torch

    from vpp.coverage.sparse import SparseTensor

    # a normaliser maps the columns its group reads (54 for groups 1-5, as every older checkpoint)
    feats = [normalizer.transform(s.feats[:, :len(normalizer.lo)])[:, GROUPS[group]] for s in samples]
    x = SparseTensor.from_batch([s.coords for s in samples], feats, device=device)
    y = torch.as_tensor(np.concatenate([s.vlabels for s in samples]).astype(np.int64), device=device)
    return x, y


def probability_samples(model, normalizer, samples, group: int = 5) -> list[np.ndarray]:
    """Per-triangle covered probabilities of each sample."""
    import torch

    model.eval()
    out = []
    with torch.no_grad():
        for s in samples:
            x, _ = _batch([s], normalizer, group)
            p = torch.softmax(model(x), dim=1)[:, 1].numpy()
            out.append(p[s.tri_to_voxel])
    return out


#: Decision thresholds tried by :func:`calibrate_threshold`.
THRESHOLDS = tuple(np.round(np.arange(0.05, 0.96, 0.05), 2))


def calibrate_threshold(probabilities: list[np.ndarray], samples) -> tuple[float, float]:
    """The decision threshold on the covered probability that maximises the validation Fβ
    averaged per configuration (the metric of the tables), and that Fβ. The balanced loss makes
    the network's 0.5 a prior-free boundary, not the best one for Fβ with β < 1 (precision
    weighs more)."""
    best = (0.5, -1.0)
    for t in THRESHOLDS:
        f = mean_metrics([metrics(p >= t, s.labels) for p, s in zip(probabilities, samples)])["fbeta"]
        if f > best[1] + 1e-12:
            best = (float(t), float(f))
    return best


#: Bins of the probability calibration (:func:`calibrate_probabilities`).
CALIBRATION_BINS = 50


def calibrate_probabilities(probabilities: list[np.ndarray], samples, bins: int = CALIBRATION_BINS) -> dict:
    """The map from the network's covered probability to the covered frequency observed on
    ``samples`` (validation scans), for the planner's expected coverage.

    The balanced loss (inverse class frequency) trains a decision boundary, not a probability:
    its outputs overstate coverage where the covered class is rare and understate it where it is
    common. The map is fitted as isotonic regression (``scipy.optimize.isotonic_regression``,
    non-decreasing) of the labels' mean on the probability's mean in ``bins`` equal bins, weighted
    by the triangles in each bin. Returns the knots ``{"p": [...], "q": [...]}`` (interpolated
    linearly by :func:`calibrated`, constant beyond the end knots), the triangles in each knot's bin
    (``"n"``), and the triangles and scans it was fitted on."""
    from scipy.optimize import isotonic_regression

    p = np.concatenate(probabilities) if probabilities else np.zeros(0)
    y = np.concatenate([s.labels for s in samples]).astype(float) if samples else np.zeros(0)
    if p.size == 0:
        return {"p": [], "q": [], "n": [], "triangles": 0, "scans": 0}
    b = np.minimum((p * bins).astype(np.int64), bins - 1)
    n = np.bincount(b, minlength=bins).astype(float)
    keep = n > 0
    mp = np.bincount(b, p, bins)[keep] / n[keep]
    my = np.bincount(b, y, bins)[keep] / n[keep]
    q = isotonic_regression(my, weights=n[keep], increasing=True).x
    return {"p": mp.tolist(), "q": np.asarray(q).tolist(), "n": n[keep].astype(int).tolist(), "triangles": int(p.size),
            "scans": len(samples)}


def calibrated(probability: np.ndarray, calibration: dict | None) -> np.ndarray:
    """``probability`` through the map of :func:`calibrate_probabilities` (unchanged without one)."""
    if not calibration or not calibration.get("p"):
        return np.asarray(probability, float)
    return np.interp(probability, calibration["p"], calibration["q"])


#: Quantiles of a face's setup at which :func:`fit_setup_spread` compares the covered shares.
SPREAD_LEVELS = (0.5, 0.75, 0.9, 0.95)
#: A face of a scan enters the fit when the scan sees at least this many of its triangles ...
SPREAD_MIN_TRIANGLES = 30
#: ... and stands on at most this many of them (a fixed random subset, for speed).
SPREAD_MAX_TRIANGLES = 400


def face_pairs(probabilities: list[np.ndarray], samples, calibration: dict | None = None,
               min_triangles: int = SPREAD_MIN_TRIANGLES, max_triangles: int = SPREAD_MAX_TRIANGLES,
               seed: int = 0) -> list[tuple]:
    """(calibrated probabilities, labels, areas, key) of each face of each scan in ``samples``
    that the scan sees at least ``min_triangles`` triangles of, at most ``max_triangles`` of them;
    key = (dataset folder, face id, scanner position rounded to 0.1 mm, exposure in µs). The faces
    and areas come from the ``mesh.ply`` beside each scan file (:mod:`vpp.coverage.dataset`)."""
    from vpp.coverage.dataset import load_scan
    from vpp.simulation.part import load_part

    meshes: dict[Path, tuple[np.ndarray, np.ndarray]] = {}
    rng = np.random.default_rng(seed)
    out = []
    for p, s in zip(probabilities, samples):
        folder = Path(s.name).parent
        if folder not in meshes:
            mesh = load_part(folder / "mesh.ply", edge_length=None)
            meshes[folder] = (np.asarray(mesh.face_ids), np.asarray(mesh.areas))
        faces, areas = meshes[folder]
        d = load_scan(s.name)
        tri = d["triangles"].astype(np.int64)
        where = tuple(np.round(np.asarray(d["T_part_scanner"], float)[:3, 3], 1).tolist())
        expo = int(round(float(d["exposure_us"])))
        q = calibrated(p, calibration)
        f = faces[tri]
        for face in np.unique(f):
            idx = np.flatnonzero(f == face)
            if len(idx) < min_triangles:
                continue
            if len(idx) > max_triangles:
                idx = np.sort(rng.choice(idx, max_triangles, replace=False))
            out.append((q[idx], s.labels[idx].astype(float), areas[tri[idx]], (str(folder), int(face), where, expo)))
    return out


def _quantile_shares(pairs, rho: float, levels) -> np.ndarray:
    """(len(levels), len(pairs)): each face's covered share at each quantile of its setup
    (:func:`vpp.planning.expected.conditional` at z = Φ⁻¹(L), area-weighted over its triangles)."""
    from vpp.planning.expected import conditional

    from scipy.special import ndtri

    return np.array([[float(np.dot(conditional(q, rho, ndtri(lv)), a) / a.sum()) for q, _, a, *_ in pairs]
                     for lv in levels])


def fit_setup_spread(pairs, levels=SPREAD_LEVELS, step: float = 0.01, rho_max: float = 0.95) -> dict:
    """ρ of the planner's setup spread (:mod:`vpp.planning.expected`) from ``pairs`` of
    :func:`face_pairs`, each face of a scan with its own setup: the ρ for which the observed
    covered shares fall below the model's share at quantile L of the setup in a fraction 1 − L of
    the faces, least squares over ``levels`` (a 0.05 grid, then ``step`` around its best).
    The median (L = 0.5) does not depend on ρ (it is the calibration's own check).
    Returns ρ and, at ρ and at ρ = 0 (no spread), the fraction of faces below each level's
    share (``"below"``, ``"below_without_spread"``; the target is 1 − L)."""
    levels = tuple(float(lv) for lv in levels)
    if not pairs:
        raise ValueError("no face of any scan has enough visible triangles to fit the setup's spread")
    obs = np.array([float(np.dot(y, a) / a.sum()) for _, y, a, *_ in pairs])
    target = 1.0 - np.array(levels)

    def below(rho):
        return (obs[None, :] < _quantile_shares(pairs, rho, levels) - 1e-12).mean(axis=1)

    def loss(rho):
        return float(np.sum((below(rho) - target) ** 2))

    coarse = np.round(np.arange(0.0, rho_max + 1e-9, 0.05), 4)
    best = min(coarse, key=loss)
    fine = np.round(np.arange(max(0.0, best - 0.05), min(rho_max, best + 0.05) + 1e-9, step), 4)
    rho = float(min(fine, key=lambda r: (loss(r), r)))
    return {"rho": rho, "levels": list(levels), "below": below(rho).tolist(),
            "below_without_spread": below(0.0).tolist(), "faces": len(pairs), "loss": loss(rho)}


def fit_setup_sharing(pairs, rho: float, between: str = "poses") -> dict:
    """κ of the planner's setup spread (:mod:`vpp.planning.expected`): the correlation of a
    face's latent between two scans of it at one exposure from two poses *in one setup*, from
    ``pairs`` of :func:`face_pairs` of scans that share their setup within each dataset folder
    (``vpp dataset --one-setup``). A face's share is below its median (the share at latent 0)
    exactly when its latent is above 0, so the two scans fall on the same side of their medians
    with probability 1/2 + arcsin(κ)/π (the bivariate normal's quadrant probability): κ =
    sin(π·(concordant share − 1/2)), clipped to [0, 1]. Faces whose share equals its median
    (none of them covered where the median is 0 too) are left out. ``between="exposures"``: the
    same for two scans of a face from one pose at two exposures, with ``by_stops`` the same fit
    for each distance between the two exposures in stops (|log2| of their ratio, rounded), and
    ``correlation`` the unclipped sin(π·(share − 1/2)) (below 0 where a setup that darkens a face
    at one exposure saves it from saturating at the other)."""
    from vpp.planning.expected import conditional

    side = {}
    for q, y, a, key in pairs:
        med = float(np.dot(conditional(q, rho, 0.0), a) / a.sum())
        obs = float(np.dot(y, a) / a.sum())
        if abs(obs - med) > 1e-9:
            if between == "poses":      # one exposure, two poses
                group, other = (key[0], key[1], key[3]), key[2]
            else:                       # one pose, two exposures
                group, other = (key[0], key[1], key[2]), key[3]
            side.setdefault(group, []).append((other, obs < med))
    agree = total = 0
    stops: dict[int, list[int]] = {}
    for members in side.values():
        for i in range(len(members)):
            for j in range(i + 1, len(members)):
                if members[i][0] != members[j][0]:
                    total += 1
                    same = members[i][1] == members[j][1]
                    agree += same
                    if between != "poses":
                        d = int(round(abs(np.log2(members[i][0] / members[j][0]))))
                        stops.setdefault(d, [0, 0])
                        stops[d][0] += same
                        stops[d][1] += 1
    if total == 0:
        what = "at one exposure from two poses" if between == "poses" else "from one pose at two exposures"
        raise ValueError(f"no face seen by two scans of one setup {what}: "
                         "κ needs scans of one setup (vpp dataset --one-setup)")

    def fit(a, n):
        share = a / n
        r = float(np.sin(np.pi * (share - 0.5)))
        return {"kappa": float(np.clip(r, 0.0, 1.0)), "correlation": r, "concordant": float(share), "pairs": int(n)}

    out = fit(agree, total)
    if between != "poses":
        out["by_stops"] = {d: fit(a, n) for d, (a, n) in sorted(stops.items())}
    return out


#: A distance between two exposures (in stops) enters the fitted exposure correlation with at
#: least this many pairs of scans of a face.
EXPOSURE_MIN_PAIRS = 30


def exposure_correlation_fit(pairs, rho: float, planner_exposures=None) -> dict | None:
    """The planner's correlation of a face's latent between two exposures of one robot pose in one
    setup (:mod:`vpp.planning.expected`, ``setup_spread["exposure_correlation"]``), from ``pairs``
    of :func:`face_pairs` of scans of one setup: ``{"stops": {stops apart: correlation}, "pairs":
    {stops apart: pairs}, "grid_us": [...]}``, each distance with at least
    :data:`EXPOSURE_MIN_PAIRS` pairs (:func:`fit_setup_sharing`, ``by_stops``), the grid one stop a
    step over the exposures measured and ``planner_exposures`` (default the planner's candidate
    exposures); None when no two exposures of one pose were scanned."""
    if planner_exposures is None:
        from vpp.planning.candidates import EXPOSURES_US as planner_exposures
    try:
        fit = fit_setup_sharing(pairs, rho, between="exposures")
    except ValueError:
        return None
    stops = {d: f for d, f in fit["by_stops"].items() if f["pairs"] >= EXPOSURE_MIN_PAIRS and d > 0}
    if not stops:
        return None
    measured = [float(k[3]) for *_, k in pairs] + [float(e) for e in planner_exposures]
    lo, hi = min(measured), max(measured)
    grid = [lo * 2.0 ** i for i in range(int(np.ceil(np.log2(hi / lo) - 1e-9)) + 1)]
    return {"stops": {str(d): round(f["correlation"], 4) for d, f in stops.items()},
            "pairs": {str(d): f["pairs"] for d, f in stops.items()}, "grid_us": grid}


def calibrate_checkpoint(model_path, scan_files, out_path, keep_map: bool = False, one_setup_files=None,
                         progress: Callable[[str], None] | None = None, keep_spread: bool = False) -> dict:
    """Fit a checkpoint's probability map (:func:`calibrate_probabilities`; kept with
    ``keep_map``) and its setup spread (ρ, :func:`fit_setup_spread`) on ``scan_files`` (scans that
    each have their own setup, not trained on), κ (:func:`fit_setup_sharing`) and the correlation
    between exposures (:func:`exposure_correlation_fit`) on ``one_setup_files`` (scans sharing a
    setup per dataset folder), and write it to ``out_path``; returns the new ``meta`` entries.
    With ``keep_spread`` (and ``keep_map``) ρ and κ are the checkpoint's and no ``scan_files``
    are needed: the ``one_setup_files`` fit the correlation between exposures only."""
    from vpp.coverage.net import load_checkpoint, save_checkpoint

    say = progress or (lambda m_: None)
    ck = load_checkpoint(model_path)
    old = dict(ck.meta.get("setup_spread") or {})
    if keep_spread:
        if not keep_map or "rho" not in old or "kappa" not in old or not one_setup_files:
            raise ValueError("keep_spread keeps the checkpoint's map, ρ and κ (keep_map, a checkpoint fitted "
                             "before) and fits the correlation between exposures on scans of one setup")
        cal, spread = ck.meta.get("calibration"), old
        if not cal or not cal.get("p"):
            raise ValueError(f"{model_path}: no probability map to keep")
    else:
        samples = load_samples(sorted(map(str, scan_files)), ck.meta.get("voxel_size", 0.28), decode_of(ck.meta))
        if not samples:
            raise ValueError("no scan with a visible triangle to calibrate on")
        say(f"{len(samples)} scans: the network's probabilities")
        prob = probability_samples(ck.model, ck.normalizer, samples, ck.meta.get("group", 5))
        cal = ck.meta.get("calibration") if keep_map else calibrate_probabilities(prob, samples)
        if not cal or not cal.get("p"):
            raise ValueError(f"{model_path}: no probability map to keep (calibrate without keep_map)")
        spread = fit_setup_spread(face_pairs(prob, samples, cal))
        spread["scans"] = len(samples)
        say(f"setup spread ρ = {spread['rho']:.2f} from {spread['faces']} faces of {len(samples)} scans")
    if one_setup_files:
        one = load_samples(sorted(map(str, one_setup_files)), ck.meta.get("voxel_size", 0.28), decode_of(ck.meta))
        p1 = probability_samples(ck.model, ck.normalizer, one, ck.meta.get("group", 5))
        pairs = face_pairs(p1, one, cal)
        if not keep_spread:
            sharing = fit_setup_sharing(pairs, spread["rho"])
            spread.update(kappa=sharing["kappa"], kappa_fit={**sharing, "scans": len(one)})
            say(f"setup sharing κ = {sharing['kappa']:.2f} from {sharing['pairs']} pairs of scans of one setup")
        corr = exposure_correlation_fit(pairs, spread["rho"])
        spread.pop("exposure_correlation", None)
        if corr is not None:
            spread["exposure_correlation"] = {**corr, "scans": len(one)}
            say("between exposures of one pose: correlation " +
                ", ".join(f"{v:.2f} at {d} stop(s)" for d, v in corr["stops"].items()))
    elif "kappa" in old:
        spread.update({k: old[k] for k in ("kappa", "kappa_fit", "exposure_correlation") if k in old})
    meta = {**ck.meta, "calibration": cal, "setup_spread": spread}
    import os

    tmp = Path(str(out_path) + ".partial")     # written whole, then renamed: no half checkpoint
    save_checkpoint(tmp, ck.model, ck.normalizer, dict(ck.model.config), meta)
    os.replace(tmp, out_path)
    return {"calibration": cal, "setup_spread": spread}


def predict_samples(model, normalizer, samples, group: int = 5, threshold: float = 0.5) -> list[np.ndarray]:
    """Per-triangle covered predictions (bool) of each sample."""
    return [p >= threshold for p in probability_samples(model, normalizer, samples, group)]


def train(train_files, out_path: str | Path, val_files=None, *, model_type: str = "scpnet", m: int = 8,
          depth: int = 4, voxel_size: float = 0.28, group: int = 5, epochs: int = 30, lr: float = 1e-4,
          batch: int = 8, patience: int = 5, seed: int = 0, val_fraction: float = 0.2, threads: int | None = None,
          balanced: bool = True, calibrate: bool = False, centre_points: bool = False,
          nominal_scale: float = NOMINAL_SCALE, decode: str = "nominal",
          progress: Callable[[str], None] | None = None) -> dict:
    """Train a model; write the best checkpoint to ``out_path`` with its probability calibration
    on the validation scans (and, with ``calibrate``, its decision threshold); returns the history.
    ``centre_points``: barycentres relative to each scan's mean position
    (:class:`vpp.coverage.voxels.Normalizer`), not in the part's own frame. ``nominal_scale``
    (group 6): the image scale at which the training scans' nominal simulation ran (their
    ``vpp dataset --scale``); prediction runs the nominal simulation at it. ``decode`` (group
    6): the decoding it reads, "nominal" or "simulated" (the scans' ``simulated``, made with
    physics terms by ``vpp dataset --terms``; the checkpoint keeps the terms and prediction
    simulates with them)."""
    import torch

    from vpp.coverage.net import build_model, save_checkpoint
    from vpp.coverage.voxels import Normalizer

    if group not in GROUPS:
        raise ValueError(f"feature group must be one of {sorted(GROUPS)}, got {group}")
    if not nominal_scale > 0:
        raise ValueError(f"nominal_scale must be > 0, got {nominal_scale}")
    if decode not in DECODES:
        raise ValueError(f"decode must be one of {DECODES}, got {decode!r}")
    if decode != "nominal" and group != 6:
        raise ValueError(f"decode={decode!r} is what feature group 6 reads; group {group} reads no decoding")
    say = progress or (lambda m_: None)
    # Sparse gather/scatter with several threads on a small, loaded machine was measured 10–100×
    # slower than one thread: leave one core to the rest of the machine.
    import os

    torch.set_num_threads(threads or max(1, (os.cpu_count() or 2) - 1))
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    files = sorted(map(str, train_files))
    if val_files is None:
        order = rng.permutation(len(files))
        n_val = max(1, int(round(val_fraction * len(files))))
        val_files = [files[i] for i in order[:n_val]]
        files = [files[i] for i in order[n_val:]]
        say("validation scans (drawn with --seed): " + ", ".join(Path(f).name for f in sorted(val_files)))
    else:
        # a validation scan that is also a training one would make the early stop judge the model
        # on what it learnt: left out of training
        held = {str(Path(f).resolve()) for f in val_files}
        both = [f for f in files if str(Path(f).resolve()) in held]
        if both:
            files = [f for f in files if str(Path(f).resolve()) not in held]
            say(f"{len(both)} of the validation scans are also in the training datasets: left out of training")
    tr = load_samples(files, voxel_size, decode)
    va = load_samples(sorted(map(str, val_files)), voxel_size, decode)
    if not tr or not va:
        from vpp.errors import VppError

        raise VppError(f"training needs scans with visible triangles for both training and validation: got "
                       f"{len(tr)} and {len(va)} (of {len(files)} + {len(val_files)} files; give more scans, "
                       "or --val DATASET)")
    decode_terms = samples_terms(tr + va) if decode == "simulated" else None
    say(f"{len(tr)} training and {len(va)} validation scans, "
        f"{sum(len(s.coords) for s in tr)} training voxels")
    # the normaliser maps the 54 features for groups 1-5 (as every older checkpoint), 55 for group 6
    width = GROUPS[max(group, 5)].stop
    normalizer = Normalizer.fit([s.feats[:, :width] for s in tr], centre_points=centre_points)
    in_ch = GROUPS[group].stop - GROUPS[group].start
    config = {"type": model_type, "m": m, "depth": depth}
    if model_type != "unet_coords":  # the U-Net baseline reads the voxel coordinates only
        config["in_channels"] = in_ch
    model = build_model(config)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    # Cross-entropy weighted by inverse class frequency: on glossy parts most visible triangles
    # are not acquired, and an unweighted loss settles on "nothing is covered" (Fβ 0).
    pos = float(np.mean(np.concatenate([s_.vlabels for s_ in tr])))
    weight = torch.tensor([0.5 / max(1 - pos, 1e-3), 0.5 / max(pos, 1e-3)], dtype=torch.float32)
    lossf = torch.nn.CrossEntropyLoss(weight=weight if balanced else None)
    best, best_epoch, history = -1.0, -1, []
    start = time.perf_counter()
    for epoch in range(1, epochs + 1):
        model.train()
        order = rng.permutation(len(tr))
        losses = []
        for k in range(0, len(order), batch):
            x, y = _batch([tr[i] for i in order[k:k + batch]], normalizer, group)
            opt.zero_grad()
            loss = lossf(model(x), y)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        preds = predict_samples(model, normalizer, va, group)
        # Early stopping on the Fβ pooled over all validation triangles: a validation set of a
        # few scans often holds scans that acquired almost nothing, whose per-scan Fβ is 0 or 1
        # whatever the model does; the pooled figure moves with the model. Reports average per
        # configuration, as the paper's tables do.
        val = metrics(np.concatenate(preds), np.concatenate([s.labels for s in va]))
        val["fbeta_per_config"] = mean_metrics([metrics(p, s.labels) for p, s in zip(preds, va)])["fbeta"]
        history.append({"epoch": epoch, "loss": float(np.mean(losses)), **{f"val_{k}": v for k, v in val.items()}})
        say(f"epoch {epoch}: loss {np.mean(losses):.4f}, validation Fβ {val['fbeta']:.3f} "
            f"({time.perf_counter() - start:.0f} s)")
        if val["fbeta"] > best:
            best, best_epoch = val["fbeta"], epoch
            save_checkpoint(out_path, model, normalizer, dict(model.config),
                            {"voxel_size": float(voxel_size), "group": int(group), "epoch": int(epoch), "val_fbeta": float(best),
                             **({"nominal_scale": float(nominal_scale)} if group == 6 else {}),
                             **({"decode_terms": decode_terms} if decode_terms else {}),
                             "train_files": len(tr), "seed": seed, "lr": lr, "batch": batch})
        elif epoch - best_epoch >= patience:
            say(f"early stop: no better validation Fβ for {patience} epochs (best {best:.3f} at {best_epoch})")
            break
    # with the best weights: the map from probability to covered frequency on the validation
    # scans (the planner's expected coverage), and, opt-in, the decision threshold (on a
    # validation set of 8 scans it was measured to overfit, benchmarks/RESULTS.md)
    from vpp.coverage.net import load_checkpoint

    ck = load_checkpoint(out_path)
    prob = probability_samples(ck.model, normalizer, va, group)
    meta = {**ck.meta, "calibration": calibrate_probabilities(prob, va)}
    # and the spread of each face's coverage over setups (the planner's setups objective; κ needs
    # scans of one setup: vpp calibrate --one-setup)
    pairs = face_pairs(prob, va, meta["calibration"])
    if pairs:
        meta["setup_spread"] = {**fit_setup_spread(pairs), "scans": len(va)}
    threshold = 0.5
    if calibrate:
        threshold, fb = calibrate_threshold(prob, va)
        meta.update(threshold=threshold, val_fbeta_at_threshold=fb)
        say(f"decision threshold {threshold:.2f} (validation Fβ per configuration {fb:.3f})")
    save_checkpoint(out_path, ck.model, normalizer, dict(ck.model.config), meta)
    return {"best_epoch": best_epoch, "best_val_fbeta": best, "history": history, "threshold": threshold}


def evaluate(model_path: str | Path | None, test_files, *, gbt_train_files=None, progress=None) -> dict:
    """Table 3/4-style report: each method's metrics averaged per configuration.

    Methods: 3DSCP-Net (``model_path``), FOV-only, HPR, the nominal simulation's coverage, and a
    per-triangle gradient-boosted classifier on the same 54 features when ``gbt_train_files`` is
    given (scikit-learn, if installed).
    """
    from vpp.coverage.net import load_checkpoint

    import os

    import torch

    torch.set_num_threads(max(1, (os.cpu_count() or 2) - 1))
    say = progress or (lambda m_: None)
    ck = load_checkpoint(model_path) if model_path else None
    vs = ck.meta.get("voxel_size", 0.28) if ck else 0.28
    samples = load_samples(sorted(map(str, test_files)), vs, decode_of(ck.meta) if ck else "nominal")
    rows: dict[str, list] = {"fov": [], "hpr": [], "nominal simulation": []}
    sim_terms = None
    if samples and all(SIMULATED in s.baselines for s in samples):
        from vpp.errors import VppError

        try:
            sim_terms = samples_terms(samples)
            rows[SIMULATED] = []
        except VppError as exc:   # scans simulated with other terms: no one baseline
            say(f"no simulated-with-terms baseline: {exc}")
    for s in samples:
        for name in rows:
            rows[name].append(_scored(s.baselines[name], s.labels))
    if ck is not None:
        t0 = time.perf_counter()
        prob = probability_samples(ck.model, ck.normalizer, samples, ck.meta.get("group", 5))
        preds = [p >= ck.meta.get("threshold", 0.5) for p in prob]
        seconds = (time.perf_counter() - t0) / max(len(samples), 1)
        rows["3DSCP-Net"] = [_scored(p, s.labels) for p, s in zip(preds, samples)]
        # the planner's expected coverage: the calibrated probabilities' mean against the share covered
        cal = ck.meta.get("calibration")
        for r, p, s in zip(rows["3DSCP-Net"], prob, samples):
            r["expected_coverage_error"] = abs(float(np.mean(calibrated(p, cal))) - float(np.mean(s.labels)))
            r["raw_expected_coverage_error"] = abs(float(np.mean(p)) - float(np.mean(s.labels)))
        say(f"3DSCP-Net inference {seconds:.3f} s per configuration")
    if gbt_train_files:
        try:
            from sklearn.ensemble import HistGradientBoostingClassifier
        except ImportError:
            say("scikit-learn not installed: no gradient-boosted baseline")
        else:
            tr = load_samples(sorted(map(str, gbt_train_files)), vs)
            X = np.concatenate([s.raw for s in tr])
            y = np.concatenate([s.labels for s in tr])
            clf = HistGradientBoostingClassifier(max_iter=200, random_state=0).fit(X, y)
            rows["gradient boosting"] = [_scored(clf.predict(s.raw).astype(bool), s.labels) for s in samples]
    per = [{"scan": s.name, **{name: r[k] for name, r in rows.items()}} for k, s in enumerate(samples)]
    return ({name: mean_metrics(r) for name, r in rows.items()} | {"configurations": len(samples)}
            | ({"simulated_terms": sim_terms} if sim_terms else {}) | {"per_configuration": per})


def _scored(pred: np.ndarray, label: np.ndarray) -> dict[str, float]:
    """:func:`metrics` and the error of the covered share: |predicted share − recorded share| of
    the visible triangles, what a planner counting on the prediction is off by on this scan."""
    return metrics(pred, label) | {"coverage_error": abs(float(np.mean(pred)) - float(np.mean(label)))}


def format_table(report: dict) -> str:
    lines = [f"{'method':24}{'recall':>9}{'precision':>11}{'accuracy':>10}{'Fβ':>8}{'|Δcov|':>9}"]
    for name, m in report.items():
        if isinstance(m, dict) and m:
            lines.append(f"{name:24}{m['recall']:>9.3f}{m['precision']:>11.3f}{m['accuracy']:>10.3f}{m['fbeta']:>8.3f}"
                         + (f"{m['coverage_error']:>9.3f}" if "coverage_error" in m else ""))
    net = report.get("3DSCP-Net") or {}
    if "expected_coverage_error" in net:
        lines.append(f"3DSCP-Net expected coverage (mean of its calibrated probabilities): |Δcov| "
                     f"{net['expected_coverage_error']:.3f} (uncalibrated {net['raw_expected_coverage_error']:.3f})")
    lost = [Path(r["scan"]).name for r in report.get("per_configuration", [])
            if "3DSCP-Net" in r and r["3DSCP-Net"]["recall"] == 0.0]
    if lost:
        lines.append(f"3DSCP-Net finds none of the covered triangles on {len(lost)} of {report['configurations']} "
                     f"configurations: {', '.join(lost[:6])}{' …' if len(lost) > 6 else ''} (each configuration's "
                     "scores: per_configuration in --out)")
    lines.append(f"({report.get('configurations', 0)} configurations; Fβ with β = 1/√2, |Δcov| the error of the "
                 "covered share of the visible triangles; averaged per configuration)")
    return "\n".join(lines)


def save_report(report: dict, path: str | Path) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(report, indent=2) + "\n")
