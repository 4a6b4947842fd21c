"""Features: shapes, closed-form parts, and the per-point path equal to the image path."""

import numpy as np

from conftest import EXAMPLES, assert_close
from scenes import small_scanner
from vpp.coverage.features import FEATURE_NAMES, feature_pixels, features, scan_features
from vpp.simulation.config import ScanConfig
from vpp.simulation.decode import decode
from vpp.simulation.part import load_part
from vpp.simulation.render import DEVICES, Scene, camera_signal, fringe_spec
from vpp.simulation.sensor import expose


def _setup():
    part = load_part(EXAMPLES / "stair" / "part.step", edge_length=4.0)
    return part, small_scanner(), ScanConfig.load(EXAMPLES / "stair" / "config.json")


def test_feature_layout_and_closed_form_scan_features():
    part, scanner, cfg = _setup()
    f = features(part, scanner, cfg, seed=4)
    assert len(FEATURE_NAMES) == 54 and f.values.shape == (len(f.triangles), 54)
    assert len(f.triangles) > 50 and np.isfinite(f.values).all()
    tri = f.triangles[:5]
    fs = scan_features(part, scanner, cfg, tri)
    proj = cfg.to_part(np.zeros((1, 3)))[0]
    d = np.linalg.norm(proj - part.barycentres[tri], axis=1)
    assert_close(fs[:, 0], d, atol=1e-9)
    # the direction to the projector in the scanner frame is minus the barycentre's direction there
    q = cfg.to_scanner(part.barycentres[tri])
    assert_close(fs[:, 2:5], -q / np.linalg.norm(q, axis=1, keepdims=True), atol=1e-9)
    # visible triangles face the projector
    assert (f.values[:, 6 + 1] > 0).all()


def test_per_point_path_equals_the_image_path():
    """Render whole images (every pixel), read the pixels where the barycentres fall: same values."""
    part, scanner, cfg = _setup()
    seed = 11
    f = features(part, scanner, cfg, seed=seed)
    spec = fringe_spec(scanner)
    light = f.values[:, 21:]
    for ci, camera in enumerate(DEVICES):
        cam = scanner.cameras[camera]
        uv, shape = cam.pixel_grid(1.0)
        ids = np.arange(len(uv))
        scene = Scene.build(part, scanner, cfg, seed=seed)
        signal, _ = camera_signal(scene, camera, uv, ids)
        images = expose(signal, scanner.sensor, ids, seed, ci)
        _, pix = feature_pixels(part, scanner, cfg, f.triangles, camera)
        assert_close(light[:, 13 * ci:13 * ci + 13], images[:-1, pix].T, atol=0, what=f"{camera} intensities")
        dec = decode(images, spec, 0.0, 256)
        assert_close(light[:, 26 + ci], dec.phi123[pix], atol=1e-12, what=f"{camera} phase")
        assert_close(light[:, 29 + ci], images[-1, pix], atol=0, what=f"{camera} flat PBR")
        hr = Scene.build(part, scanner, cfg, seed=seed, hr=True)
        sig_hr, _ = camera_signal(hr, camera, uv, ids)
        img_hr = expose(sig_hr, scanner.sensor, ids, seed + 1000, ci)
        assert_close(light[:, 31 + ci], img_hr[-1, pix], atol=0, what=f"{camera} flat HR")
    # the decoded phase agrees with the ground truth where the triangle is decodable
    good = np.abs(np.angle(np.exp(1j * (light[:, 26] - light[:, 28])))) < 0.05
    assert good.mean() > 0.3


def test_several_exposures_from_one_trace_equal_separate_features():
    """features_exposures scales one trace's signals: the same DN as rendering each exposure
    (rounding aside), and a clearly different image at another exposure."""
    from vpp.coverage.features import features_exposures

    part, scanner, cfg = _setup()
    exps = [cfg.exposure_us, 3.0 * cfg.exposure_us, 0.25 * cfg.exposure_us]
    many = features_exposures(part, scanner, cfg, exps, seed=5)
    for e, f in zip(exps, many):
        one = features(part, scanner, ScanConfig(cfg.T_part_scanner, e), seed=5)
        assert np.array_equal(one.triangles, f.triangles)
        d = np.abs(one.values[:, 21:47] - f.values[:, 21:47])
        assert d.max() <= 1.0 and (d > 0).mean() < 1e-3, e
        assert_close(f.values[:, :21], one.values[:, :21], atol=1e-12)
    assert np.abs(many[1].values[:, 21:47] - many[0].values[:, 21:47]).mean() > 1.0


def test_predicting_several_exposures_at_once_equals_one_pass_each():
    """predict_exposures bins the exposures once and runs them through the network as feature
    sets on shared sites: the same probabilities as voxelising and running each exposure alone."""
    import torch

    from vpp.coverage.features import features_exposures
    from vpp.coverage.predict import _load, predict_exposures
    from vpp.coverage.sparse import SparseTensor
    from vpp.coverage.train import GROUPS
    from vpp.coverage.voxels import voxelize

    part, scanner, cfg = _setup()
    ck = _load(None)                                                    # the shipped model
    exps = [cfg.exposure_us, 4.0 * cfg.exposure_us, 0.25 * cfg.exposure_us]
    got = predict_exposures(part, scanner, cfg, exps, ck, seed=3)
    vs, group = ck.meta.get("voxel_size", 0.28), ck.meta.get("group", 5)
    probs = []
    for f, (vis, prob, cov) in zip(features_exposures(part, scanner, cfg, exps, seed=3), got):
        v = voxelize(f.values[:, :3], f.values, None, vs)
        x = SparseTensor.from_batch([v.coords], [ck.normalizer.transform(v.features)[:, GROUPS[group]]])
        with torch.no_grad():
            p = torch.softmax(ck.model(x), dim=1)[:, 1].numpy()[v.tri_to_voxel]
        assert np.array_equal(np.flatnonzero(vis), f.triangles)
        assert_close(prob[f.triangles], p, atol=1e-5, what="shared pass vs one pass")
        assert not prob[~vis].any() and np.array_equal(cov, prob >= ck.meta.get("threshold", 0.5))
        probs.append(p)
    assert np.abs(probs[1] - probs[2]).max() > 0.05                      # exposures do differ
