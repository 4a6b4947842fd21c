"""The learned-coverage pipeline end to end on a tiny dataset: dataset → train → evaluate → predict."""

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import EXAMPLES
from scenes import small_scanner
from vpp.coverage.dataset import build_dataset, load_scan
from vpp.coverage.train import metrics
from vpp.errors import VppError


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    files = build_dataset([EXAMPLES / "stair" / "part.step"], out, small_scanner(), n_poses=4,
                          exposures_us=(300.0,), scale=0.5, edge_length=4.0, workers=1, seed=2)
    return out, files


def test_dataset_files_and_resume(tiny):
    out, files = tiny
    assert len(files) >= 3
    d = load_scan(files[0])
    n = len(d["triangles"])
    assert d["features"].shape == (n, 54) and d["labels"].shape == (n,)
    assert d["meta"]["twin"]["reality_twin"] and 0 < d["labels"].mean() < 1
    again = build_dataset([EXAMPLES / "stair" / "part.step"], out, small_scanner(), n_poses=4,
                          exposures_us=(300.0,), scale=0.5, edge_length=4.0, seed=2)
    assert again == files  # nothing redone
    # a scan file cut short (a full disk, a copy stopped): refused by name where it is read, and
    # made again by a resumed run (not kept as finished)
    import shutil

    broken = out.parent / (out.name + "_broken")
    shutil.copytree(out, broken)
    victim = broken / Path(files[0]).relative_to(out)
    victim.write_bytes(victim.read_bytes()[:1000])
    with pytest.raises(VppError, match=f"{victim.name}: not a readable scan file"):
        load_scan(victim)
    redone = build_dataset([EXAMPLES / "stair" / "part.step"], broken, small_scanner(), n_poses=4,
                           exposures_us=(300.0,), scale=0.5, edge_length=4.0, seed=2)
    assert len(redone) == len(files)
    assert np.array_equal(load_scan(victim)["labels"], d["labels"])      # the same scan, made again
    with pytest.raises(VppError, match="other settings"):
        build_dataset([EXAMPLES / "stair" / "part.step"], out, small_scanner(), n_poses=5,
                      exposures_us=(300.0,), scale=0.5, edge_length=4.0, seed=2)


def test_validation_scans_given_are_left_out_of_training(tiny, tmp_path):
    """--val scans that the training datasets also hold are not trained on (the early stop would
    judge the model on what it learnt); the validation scans drawn by default are named."""
    from vpp.coverage.train import train

    out, files = tiny
    said: list[str] = []
    train(files, tmp_path / "m.pt", [files[0]], m=4, depth=3, voxel_size=1.5, epochs=1, progress=said.append)
    assert f"{len(files) - 1} training and 1 validation scans" in " ".join(said)
    assert any("1 of the validation scans are also in the training datasets" in m for m in said)
    said.clear()
    train(files, tmp_path / "n.pt", m=4, depth=3, voxel_size=1.5, epochs=1, progress=said.append)
    drawn = [m for m in said if m.startswith("validation scans (drawn with --seed): ")]
    assert len(drawn) == 1 and sum(Path(f).name in drawn[0] for f in files) == 1


def test_saturated_triangles_are_those_the_nominal_decoder_rejects():
    """vpp predict's overexposure share: where some fringe pattern reaches the sensor's maximum at a
    visible triangle's barycentre. The Pocket's top faces the scanner: nothing saturates at 100 µs,
    most of the visible area at 1000 and 4000 µs, and the nominal simulation decodes almost none of
    what is called saturated while it decodes most of the rest at 4000 µs (the walls)."""
    from vpp.coverage.label import covered_triangles
    from vpp.coverage.predict import prediction_summary, saturated_triangles
    from vpp.coverage.visibility import visible
    from vpp.simulation.config import ScanConfig
    from vpp.simulation.part import load_part
    from vpp.simulation.scanner import Scanner
    from vpp.simulation.virtual import VirtualScanner

    part = load_part(EXAMPLES / "pocket" / "part.step", edge_length=4.0)
    scanner = Scanner.preset()
    base = ScanConfig.load(EXAMPLES / "pocket" / "config.json")
    vis = visible(part, scanner, base)
    tri = np.flatnonzero(vis)
    a = part.areas[tri]
    for exposure, lo, hi in [(100.0, 0.0, 0.0), (1000.0, 0.6, 1.0), (4000.0, 0.6, 1.0)]:
        config = ScanConfig(base.T_part_scanner, exposure)
        sat = saturated_triangles(part, scanner, config, tri)
        assert lo <= a[sat].sum() / a.sum() <= hi, exposure
        if exposure == 100.0:
            continue
        nominal = VirtualScanner(scanner, scale=0.5).scan(part, config)
        cov = covered_triangles(part, config.to_part(nominal.points), mask=vis)[tri]
        assert a[sat & cov].sum() / a[sat].sum() < 0.05, exposure
        if exposure == 4000.0:
            assert a[~sat & cov].sum() / a[~sat].sum() > 0.8
    # the note: only where much of the visible area saturates and the model calls it covered
    full = np.zeros(part.n_triangles, bool)
    full[tri] = sat
    prob = vis.astype(float)
    noted = prediction_summary(part, config, vis, prob, vis, full)
    assert noted["saturated_share"] > 0.6 and noted["saturated_predicted_covered_share"] == 1.0
    assert len(noted["notes"]) == 1 and "overexposes the cameras at 4000 µs" in noted["notes"][0]
    quiet = prediction_summary(part, config, vis, prob * 0, vis & ~full, full)
    assert quiet["saturated_predicted_covered_share"] == 0.0 and not quiet["notes"]


def test_metrics_closed_form():
    # nothing predicted covered: precision 0 where something was covered (not 1), 1 where nothing was
    gave_up = metrics(np.zeros(4, bool), np.array([1, 0, 1, 0], bool))
    assert gave_up["precision"] == 0.0 and gave_up["recall"] == 0.0 and gave_up["fbeta"] == 0.0
    assert metrics(np.zeros(3, bool), np.zeros(3, bool))["precision"] == 1.0
    m = metrics(np.array([1, 1, 0, 0, 1], bool), np.array([1, 0, 0, 1, 1], bool))
    p, r = 2 / 3, 2 / 3
    assert m["precision"] == pytest.approx(p) and m["recall"] == pytest.approx(r)
    assert m["fbeta"] == pytest.approx((1 + 0.5) * p * r / (0.5 * p + r))
    assert m["accuracy"] == pytest.approx(0.6)


def test_train_evaluate_predict(tiny, tmp_path, capsys):
    from vpp.cli import main

    out, files = tiny
    model = tmp_path / "m.pt"
    assert main(["train", str(out), "--out", str(model), "--epochs", "2", "--m", "4", "--depth", "3",
                 "--voxel-size", "1.5", "--lr", "1e-3", "--calibrate-threshold", "-q"]) == 0
    hist = json.loads(model.with_suffix(".history.json").read_text())
    assert len(hist["history"]) == 2 and np.isfinite(hist["history"][-1]["loss"])
    # a model that predicts almost nothing covered is noted, and only then
    assert ("note: a validation Fβ" in capsys.readouterr().err) == (hist["best_val_fbeta"] < 0.1)
    report = tmp_path / "r.json"
    assert main(["evaluate", str(out), "--model", str(model), "--out", str(report), "-q"]) == 0
    r = json.loads(report.read_text())
    assert set(r) >= {"3DSCP-Net", "fov", "hpr", "nominal simulation"}
    assert r["fov"]["recall"] == 1.0  # FOV-only calls every visible triangle covered
    # each configuration's scores, whose means are the table's
    per = r["per_configuration"]
    assert len(per) == r["configurations"] and all(Path(p["scan"]).is_file() for p in per)
    for name in ("3DSCP-Net", "fov", "nominal simulation"):
        assert np.mean([p[name]["fbeta"] for p in per]) == pytest.approx(r[name]["fbeta"], abs=1e-12)
    pred = tmp_path / "pred"
    assert main(["predict", str(EXAMPLES / "stair" / "part.step"), "--config", str(EXAMPLES / "stair" / "config.json"),
                 "--model", str(model), "--edge-length", "4", "--out", str(pred), "-q"]) == 0
    vis, cov = np.load(pred / "visible.npy"), np.load(pred / "covered.npy")
    prob = np.load(pred / "probability.npy")
    from vpp.coverage.net import load_checkpoint

    meta = load_checkpoint(model).meta
    t = meta["threshold"]
    assert 0.0 < t < 1.0 and not (cov & ~vis).any() and ((prob >= t) == cov).all()
    # prediction.json: the covered share of the visible area, whole and per face, from the arrays
    import trimesh

    summary = json.loads((pred / "prediction.json").read_text())
    mesh = trimesh.load(pred / "mesh.ply", process=False)
    area, fid = mesh.area_faces, np.asarray(mesh.metadata["_ply_raw"]["face"]["data"]["face_id"]).ravel()
    assert summary["predicted_covered_share"] == pytest.approx(area[cov].sum() / area[vis].sum(), abs=1e-4)
    for f, face in summary["faces"].items():
        m = vis & (fid == int(f))
        assert face["predicted_covered_share"] == pytest.approx(area[m & cov].sum() / area[m].sum(), abs=1e-4)
    assert sum(f["visible_area_mm2"] for f in summary["faces"].values()) == pytest.approx(area[vis].sum(), rel=1e-4)
    assert (pred / "coverage.png").stat().st_size > 1000 and summary["threshold"] == t
    # beside it, what the nominal simulation of the pose acquires: `vpp simulate --scale 0.25`'s
    # scan, labelled as a recording is (the share of the visible area, whole and per face)
    from vpp.coverage.label import covered_triangles
    from vpp.simulation.config import ScanConfig
    from vpp.simulation.part import load_part
    from vpp.simulation.scanner import Scanner
    from vpp.simulation.virtual import VirtualScanner

    stair = load_part(EXAMPLES / "stair" / "part.step", edge_length=4.0)
    cfg = ScanConfig.load(EXAMPLES / "stair" / "config.json")
    scan = VirtualScanner(Scanner.preset(), seed=0, scale=0.25).scan(stair, cfg)
    nom = covered_triangles(stair, cfg.to_part(scan.points), mask=vis)
    assert summary["nominal_covered_share"] == pytest.approx(area[nom].sum() / area[vis].sum(), abs=1e-4)
    assert all("nominal_covered_share" in f for f in summary["faces"].values())
    # the probability calibration on the validation scans, non-decreasing, in [0, 1]
    cal = meta["calibration"]
    assert cal["scans"] >= 1 and cal["triangles"] > 0 and len(cal["p"]) == len(cal["q"]) >= 1
    assert np.all(np.diff(cal["q"]) >= -1e-12) and 0.0 <= min(cal["q"]) <= max(cal["q"]) <= 1.0
    # |Δcov|: the covered-share error per configuration, FOV-only's is 1 − the covered share
    assert 0.0 <= r["3DSCP-Net"]["expected_coverage_error"] <= 1.0
    assert r["fov"]["coverage_error"] == pytest.approx(1.0 - r["fov"]["precision"], abs=1e-9)
    # vpp calibrate: the setup spread (ρ on the scans, κ on scans of one setup) beside the kept
    # map and the same weights; the planner's setups objective reads it
    cal_model = tmp_path / "c.pt"
    assert main(["calibrate", str(out), "--model", str(model), "--keep-map", "--one-setup", str(out),
                 "--out", str(cal_model), "-q"]) == 0
    c = load_checkpoint(cal_model)
    assert c.meta["calibration"] == cal and 0.0 <= c.meta["setup_spread"]["rho"] <= 0.95
    assert 0.0 <= c.meta["setup_spread"]["kappa"] <= 1.0 and c.meta["setup_spread"]["faces"] > 0
    import torch

    assert all(torch.equal(a, b) for a, b in zip(load_checkpoint(model).model.state_dict().values(),
                                                 c.model.state_dict().values()))
    # --keep-spread: ρ and κ kept, only the correlation between exposures fitted (none here: the
    # scans have one exposure), no datasets needed; refused on a model with no spread to keep
    kept = tmp_path / "k.pt"
    assert main(["calibrate", "--model", str(cal_model), "--keep-map", "--keep-spread", "--one-setup", str(out),
                 "--out", str(kept), "-q"]) == 0
    k = load_checkpoint(kept).meta["setup_spread"]
    assert k["rho"] == c.meta["setup_spread"]["rho"] and k["kappa"] == c.meta["setup_spread"]["kappa"]
    assert "exposure_correlation" not in k
    assert main(["calibrate", "--model", str(model), "--keep-map", "--keep-spread", "--one-setup", str(out),
                 "--out", str(tmp_path / "y.pt"), "-q"]) == 2
    assert main(["calibrate", "--model", str(model), "--out", str(tmp_path / "y.pt"), "-q"]) == 2
    assert not (tmp_path / "y.pt").exists()
    # no scan to fit on: one message, exit 2, nothing written
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["calibrate", str(empty), "--model", str(model), "--out", str(tmp_path / "x.pt"), "-q"]) == 2
    assert not (tmp_path / "x.pt").exists()


def test_unet_baseline_trains_through_the_same_loop(tiny, tmp_path):
    from vpp.coverage.net import load_checkpoint
    from vpp.coverage.train import train

    out, files = tiny
    hist = train(files, tmp_path / "u.pt", model_type="unet_coords", m=4, depth=3, voxel_size=1.5,
                 epochs=2, lr=1e-3, batch=2, seed=0)
    assert len(hist["history"]) == 2 and np.isfinite(hist["history"][-1]["loss"])
    assert load_checkpoint(tmp_path / "u.pt").model.config["type"] == "unet_coords"


def test_coverage_benchmark_runs_end_to_end(tiny, tmp_path):
    """benchmarks/coverage.py on the tiny dataset (as train and as unseen part): every table."""
    import subprocess
    import sys
    from pathlib import Path

    out, _ = tiny
    res = tmp_path / "cov.json"
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(root / "benchmarks/coverage.py"), "--train", str(out), "--test", str(out),
                        "--epochs", "1", "--m", "4", "--depth", "3", "--voxel-size", "1.5",
                        "--sensitivity-configs", "1", "--nominal-too", "--models-dir", str(tmp_path / "models"), "--out", str(res)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.loads(res.read_text())
    t = d["tables"]["all unseen parts (Table 3)"]
    assert {"FOV-only", "HPR", "nominal simulation", "3DSCP-Net", "U-Net (coordinates)",
            "gradient boosting (54 features)"} <= set(t)
    assert sum(k.startswith("3DSCP-Net group") for k in t) == 4
    assert "3DSCP-Net + nominal decoding (group 6)" in t
    assert t["FOV-only"]["recall"] == 1.0 and set(d["sensitivity"]) == {"0.1 mm", "0.5 mm", "1.0 mm"}


def test_threshold_calibration_picks_the_fbeta_optimum():
    """Two configurations; covered triangles have probabilities 0.72–0.9, the others 0.1–0.65:
    the first grid threshold at or above 0.65 separates them exactly (Fβ 1), 0.5 does not."""
    from types import SimpleNamespace

    from vpp.coverage.train import calibrate_threshold

    rng = np.random.default_rng(0)
    samples, probs = [], []
    for _ in range(2):
        lab = rng.random(200) < 0.3
        p = np.where(lab, rng.uniform(0.72, 0.9, 200), rng.uniform(0.1, 0.65, 200))
        samples.append(SimpleNamespace(labels=lab))
        probs.append(p)
    t, f = calibrate_threshold(probs, samples)
    assert t in (0.65, 0.7) and f == pytest.approx(1.0)   # both separate the classes exactly
    assert metrics(probs[0] >= 0.5, samples[0].labels)["fbeta"] < 0.95


def test_one_setup_dataset_shares_the_parts_setup(tmp_path):
    from vpp.cli import main

    out = tmp_path / "one"
    args = ["dataset", str(EXAMPLES / "stair" / "part.step"), "--out", str(out), "--poses", "2",
            "--exposures", "300", "--scale", "0.25", "--edge-length", "5", "--one-setup", "-q"]
    assert main(args + ["--scanner", str(tmp_path / "none.json")]) == 2  # a missing scanner file
    scanner = tmp_path / "scanner.json"
    scanner.write_text(json.dumps(small_scanner().to_dict()))
    assert main(args + ["--scanner", str(scanner)]) == 0
    metas = [load_scan(f)["meta"]["twin"] for f in sorted(out.glob("*/scan_*.npz"))]
    assert len(metas) == 2 and all(m["setup_seed"] is not None for m in metas)
    a, b = ({e["type"]: e for e in m["terms"]} for m in metas)
    assert a["material_mismatch"] == b["material_mismatch"] and a["micro_geometry"] == b["micro_geometry"]
    assert a["pose_error"] != b["pose_error"]
    # a folder made with one setup per part is not completed with scans that draw their own
    with pytest.raises(VppError, match="one_setup"):
        build_dataset([EXAMPLES / "stair" / "part.step"], out, small_scanner(), n_poses=2,
                      exposures_us=(300.0,), scale=0.25, edge_length=5.0)


def test_recordings_made_elsewhere_become_an_evaluation_set(tmp_path, capsys):
    """`vpp dataset PART --recordings DIR`: recordings of another renderer (here the virtual
    scanner with inter-reflection, saved as DESIGN's recording folders) labelled as
    label_recording labels them, with the features and baselines, and `vpp evaluate` reads them;
    a recording of something else is refused by name and leaves no dataset."""
    from vpp.cli import main
    from vpp.coverage.dataset import acquisition_poses
    from vpp.coverage.label import label_recording
    from vpp.simulation.config import ScanConfig
    from vpp.simulation.part import load_part
    from vpp.simulation.terms import make_term
    from vpp.simulation.virtual import VirtualScanner

    step = EXAMPLES / "stair" / "part.step"
    part = load_part(step, edge_length=4.0)
    scanner = small_scanner()
    (tmp_path / "scanner.json").write_text(json.dumps(scanner.to_dict()))
    vs = VirtualScanner(scanner, [make_term({"type": "interreflection"})], seed=3, scale=0.4)
    recs = tmp_path / "recs"
    for k, T in enumerate(acquisition_poses(part, scanner, 2)):
        vs.scan(part, ScanConfig(T, 500.0)).recording().save(recs / f"rec_{k}", images=False)
    out = tmp_path / "ds"
    args = [str(step), "--recordings", str(recs), "--out", str(out), "--edge-length", "4",
            "--scanner", str(tmp_path / "scanner.json"), "-q"]
    assert main(["dataset"] + args) == 0
    files = sorted(out.glob("*/scan_rec_*.npz"))
    assert [f.stem for f in files] == ["scan_rec_0", "scan_rec_1"]
    from vpp.simulation.recording import Recording

    d = load_scan(files[0])
    vis, cov, _ = label_recording(part, scanner, Recording.load(recs / "rec_0"))
    assert np.array_equal(d["labels"], cov[d["triangles"]]) and set(d["triangles"]) == set(np.flatnonzero(vis))
    assert d["features"].shape == (len(d["triangles"]), 54) and 0 < d["labels"].mean() < 1
    assert main(["evaluate", str(out), "-q"]) == 0  # the shipped model beside the baselines
    table = capsys.readouterr().out
    assert "nominal simulation" in table and "3DSCP-Net" in table and "(2 configurations" in table
    assert main(["evaluate", str(out), "--no-model", "-q"]) == 0
    assert "3DSCP-Net" not in capsys.readouterr().out
    # a recording of another part (its points 60 mm off): one message naming it, no dataset
    # (rec_0's 500 points: rec_1's 7 would be labelled as a scan that acquired next to nothing)
    many = Recording.load(recs / "rec_0")
    Recording(many.config, many.points + [0.0, 0.0, 60.0]).save(recs / "rec_2", images=False)
    bad = Recording.load(recs / "rec_1")
    args[4] = str(tmp_path / "ds2")
    assert main(["dataset"] + args) == 2
    assert "rec_2" in capsys.readouterr().err and not (tmp_path / "ds2").exists()
    # refused before any recording is labelled, even into a folder that a resumed run keeps
    from vpp.coverage.dataset import recordings_dataset
    from vpp.errors import RecordingError

    with pytest.raises(RecordingError, match="rec_2: the recorded points do not overlap the part"):
        recordings_dataset(step, [Recording.load(recs / "rec_0"), Recording.load(recs / "rec_2")],
                           tmp_path / "ds5", scanner, edge_length=4.0)
    assert not list((tmp_path / "ds5").glob("**/scan_*.npz"))
    # a recording on the part but none of it where this pose sees (its points on the faces the
    # scanner cannot see, as from another pose): it overlaps the part, yet covers nothing visible
    import shutil

    from vpp.coverage.label import covered_triangles
    from vpp.coverage.visibility import visible
    shutil.rmtree(recs / "rec_2")
    cfg = bad.config
    vis = visible(part, scanner, cfg)
    sees = cfg.T_part_scanner[:3, 2]                                # the scanner's optical axis in the part
    hidden = np.flatnonzero(~vis & (part.normals @ sees > 0.3))     # facing away from it
    on_back = part.barycentres[hidden]
    from scipy.spatial import cKDTree                               # none near the faces it sees
    on_back = on_back[cKDTree(part.barycentres[vis]).query(on_back)[0] > 4.0]
    assert len(on_back) >= 100 and not covered_triangles(part, on_back, mask=vis).any()
    Recording(cfg, cfg.to_scanner(on_back)).save(recs / "rec_3", images=False)
    args[4] = str(tmp_path / "ds3")
    assert main(["dataset"] + args) == 2
    err = capsys.readouterr().err
    assert "rec_3" in err and "cover none of the part's visible triangles" in err and "cannot see" in err, err
    assert not (tmp_path / "ds3").exists()
    # a scan that acquired nothing (glossy metal at a bad exposure) is an outcome: labelled, all uncovered
    shutil.rmtree(recs / "rec_3")
    Recording(cfg, np.zeros((0, 3))).save(recs / "rec_9", images=False)
    args[4] = str(tmp_path / "ds4")
    assert main(["dataset"] + args) == 0
    d = load_scan(tmp_path / "ds4" / "stair" / "scan_rec_9.npz")
    assert len(d["labels"]) > 100 and not d["labels"].any()
    # resumed: a scan file is kept only while its recording is the same; a folder of that name
    # with other points is labelled again, not served the old labels
    kept = tmp_path / "ds4" / "stair" / "scan_rec_0.npz"
    stamp = kept.stat().st_mtime_ns
    shutil.rmtree(recs / "rec_9")
    shutil.copytree(recs / "rec_1", recs / "rec_9")
    assert main(["dataset"] + args) == 0
    assert kept.stat().st_mtime_ns == stamp
    again = load_scan(tmp_path / "ds4" / "stair" / "scan_rec_9.npz")
    assert np.array_equal(again["labels"], load_scan(tmp_path / "ds4" / "stair" / "scan_rec_1.npz")["labels"])
    assert again["labels"].any()


def test_group_6_reads_what_the_nominal_simulation_decodes(tiny, tmp_path):
    """Feature group 6: the 54 features and the nominal decoding. Prediction simulates the pose
    and gets exactly what the dataset recorded for the scan; the network reads it as its 55th
    input (changing it changes the answer), and asking without it is refused."""
    from pathlib import Path

    from vpp.coverage.features import features_exposures
    from vpp.coverage.net import load_checkpoint
    from vpp.coverage.predict import nominal_decoded, predict_exposures, predict_features
    from vpp.coverage.train import train
    from vpp.simulation.config import ScanConfig
    from vpp.simulation.part import load_part

    out, files = tiny
    part = load_part(Path(files[0]).parent / "mesh.ply")
    for f in files:
        d = load_scan(f)
        cfg = ScanConfig(d["T_part_scanner"], float(d["exposure_us"]))
        n = nominal_decoded(part, small_scanner(), cfg, [cfg.exposure_us], d["triangles"], d["meta"]["seed"], 0.5)
        assert n.shape == (1, len(d["triangles"])) and np.array_equal(n[0].astype(bool), d["nominal"])
    assert any(load_scan(f)["nominal"].any() for f in files)
    model = tmp_path / "g6.pt"
    train(files, model, model_type="scpnet", m=4, depth=3, voxel_size=1.5, group=6, epochs=2, lr=1e-3, batch=2,
          seed=0, nominal_scale=0.5)
    ck = load_checkpoint(model)
    assert ck.meta["group"] == 6 and ck.meta["nominal_scale"] == 0.5
    assert len(ck.normalizer.lo) == 55 and ck.model.config["in_channels"] == 55
    d = load_scan(files[0])
    cfg = ScanConfig(d["T_part_scanner"], float(d["exposure_us"]))
    (vis, prob, _), = predict_exposures(part, small_scanner(), cfg, [cfg.exposure_us], ck, seed=d["meta"]["seed"])
    fs = features_exposures(part, small_scanner(), cfg, [cfg.exposure_us], seed=d["meta"]["seed"])
    tri = fs[0].triangles
    same = predict_features(fs, ck, part.n_triangles, d["nominal"][None].astype(float))[0][1]
    assert np.allclose(same, prob)            # the dataset's nominal decoding is what prediction used
    flipped = predict_features(fs, ck, part.n_triangles, 1.0 - d["nominal"][None].astype(float))[0][1]
    assert np.abs(flipped[tri] - prob[tri]).max() > 1e-4
    with pytest.raises(ValueError, match="nominal"):
        predict_features(fs, ck, part.n_triangles)
    with pytest.raises(ValueError, match="feature group"):
        train(files, tmp_path / "g7.pt", group=7, epochs=1)
    from vpp.cli import main

    assert main(["train", str(out), "--out", str(tmp_path / "bad.pt"), "--group", "6", "--nominal-scale", "0",
                 "-q"]) == 2
    assert not (tmp_path / "bad.pt").exists()


def test_prediction_notes_faces_the_model_calls_covered_far_above_the_nominal_simulation():
    from scenes import faced_box
    from vpp.coverage.predict import prediction_summary
    from vpp.simulation.config import ScanConfig

    box = faced_box()
    cfg = ScanConfig(np.eye(4), 1000.0)
    vis = np.isin(box.face_ids, [1, 3])
    cov = vis.copy()                                   # the model: both faces covered
    nominal = vis & (box.face_ids == 3)                # the simulation: the side only
    prob = cov.astype(float)
    s = prediction_summary(box, cfg, vis, prob, cov, nominal=nominal)
    top_share = box.face_areas[1] / (box.face_areas[1] + box.face_areas[3])
    assert s["nominal_covered_share"] == pytest.approx(1 - top_share, abs=1e-4)
    assert s["faces"]["1"]["nominal_covered_share"] == 0.0 and s["faces"]["3"]["nominal_covered_share"] == 1.0
    assert len(s["notes"]) == 1 and "face 1 (100% against 0%)" in s["notes"][0] and "face 3" not in s["notes"][0]
    # a gap under 30 points: no note
    nominal_most = vis & ~((box.face_ids == 1) & (box.barycentres[:, 0] < -20))
    s = prediction_summary(box, cfg, vis, prob, cov, nominal=nominal_most)
    assert 0.0 < 1 - s["faces"]["1"]["nominal_covered_share"] < 0.3 and s["notes"] == []


def test_simulated_decoding_with_terms_is_added_to_a_dataset_and_read_by_group_6(tiny, tmp_path):
    """``vpp dataset --terms``: the scans also carry what the simulation with the terms decodes
    (here inter-reflection), added to finished scans without making them again, the same bits as
    a scan made with the terms from the start and as prediction's own simulation; a group-6 model
    trained on it keeps the terms and prediction simulates with them; the evaluation has it as a
    baseline; scans without it, or with other terms, are refused by name."""
    import shutil

    from vpp.coverage.dataset import make_scan
    from vpp.coverage.features import features_exposures
    from vpp.coverage.net import load_checkpoint
    from vpp.coverage.predict import nominal_decoded, predict_exposures, predict_features
    from vpp.coverage.train import SIMULATED, evaluate, train
    from vpp.simulation.config import ScanConfig
    from vpp.simulation.part import load_part

    out, files = tiny
    ds = tmp_path / "ds"
    shutil.copytree(out, ds)
    terms = [{"type": "interreflection", "samples": 2}]
    kw = dict(n_poses=4, exposures_us=(300.0,), scale=0.5, edge_length=4.0, seed=2)
    said: list[str] = []
    added = build_dataset([EXAMPLES / "stair" / "part.step"], ds, small_scanner(), terms=terms, progress=said.append, **kw)
    assert [Path(f).name for f in added] == [Path(f).name for f in files]
    assert any(f"({len(files)} of them to add the simulated baseline to), 0 to make" in s for s in said)
    assert json.loads((ds / "dataset.json").read_text())["simulated_terms"][0]["samples"] == 2
    part = load_part(Path(files[0]).parent / "mesh.ply")
    differs = 0
    for f, g in zip(files, added):
        a, b = load_scan(f), load_scan(g)
        assert np.array_equal(a["labels"], b["labels"]) and np.array_equal(a["features"], b["features"])
        cfg = ScanConfig(b["T_part_scanner"], float(b["exposure_us"]))
        sim = nominal_decoded(part, small_scanner(), cfg, [cfg.exposure_us], b["triangles"], b["meta"]["seed"], 0.5,
                              json.loads(str(b["simulated_terms"])))
        assert np.array_equal(sim[0].astype(bool), b["simulated"])      # what prediction simulates
        differs += int((b["simulated"] != b["nominal"]).sum())
    assert differs > 0                      # the inter-reflection changes what is decoded
    # a scan made with the terms from the start: the same bits as the one they were added to
    b = load_scan(added[0])
    fresh = make_scan(part, small_scanner(), ScanConfig(b["T_part_scanner"], float(b["exposure_us"])),
                      b["meta"]["seed"], 0.5, terms=json.loads(str(b["simulated_terms"])))
    assert np.array_equal(fresh["simulated"], b["simulated"])
    # resumed with the same terms, or without: nothing made or added; with other terms: refused
    stamp = {f: Path(f).stat().st_mtime_ns for f in added}
    said.clear()
    build_dataset([EXAMPLES / "stair" / "part.step"], ds, small_scanner(), terms=terms, progress=said.append, **kw)
    build_dataset([EXAMPLES / "stair" / "part.step"], ds, small_scanner(), **kw)
    assert stamp == {f: Path(f).stat().st_mtime_ns for f in added}
    assert any("0 to make with" in s for s in said)
    with pytest.raises(VppError, match="other terms"):
        build_dataset([EXAMPLES / "stair" / "part.step"], ds, small_scanner(), terms=[{"type": "interreflection"}], **kw)
    # group 6 on the simulated decoding
    model = tmp_path / "g6s.pt"
    train(added, model, m=4, depth=3, voxel_size=1.5, group=6, decode="simulated", epochs=1, lr=1e-3, batch=2,
          seed=0, nominal_scale=0.5)
    ck = load_checkpoint(model)
    assert ck.meta["decode_terms"] == json.loads(str(b["simulated_terms"]))
    cfg = ScanConfig(b["T_part_scanner"], float(b["exposure_us"]))
    (vis, prob, _), = predict_exposures(part, small_scanner(), cfg, [cfg.exposure_us], ck, seed=b["meta"]["seed"])
    fs = features_exposures(part, small_scanner(), cfg, [cfg.exposure_us], seed=b["meta"]["seed"])
    assert np.allclose(predict_features(fs, ck, part.n_triangles, b["simulated"][None].astype(float))[0][1], prob)
    report = evaluate(model, added)
    assert SIMULATED in report and report["simulated_terms"] == ck.meta["decode_terms"]
    assert report[SIMULATED]["fbeta"] != report["nominal simulation"]["fbeta"] or differs == 0
    with pytest.raises(VppError, match=f"{Path(files[0]).name}: this scan has no simulated decoding"):
        train(files, tmp_path / "no.pt", group=6, decode="simulated", epochs=1)
    with pytest.raises(ValueError, match="group 6"):
        train(added, tmp_path / "no.pt", group=5, decode="simulated", epochs=1)
    from vpp.cli import main

    assert main(["train", str(ds), "--out", str(tmp_path / "bad.pt"), "--decode", "simulated", "-q"]) == 2
    assert not (tmp_path / "bad.pt").exists()


def test_shipped_models_by_name():
    """``--model NAME`` finds a model shipped in the package; the inter-reflection-aware one reads
    the decoding of the simulation with inter-reflection (group 6), and a name that is neither a
    file nor a shipped model is refused with the shipped names."""
    from vpp.coverage.predict import _load, model_file, shipped_model_names, shipped_model_path

    assert {"scpnet_cpu", "scpnet_cpu_ir"} <= set(shipped_model_names())
    assert model_file(None) == shipped_model_path() == model_file("scpnet_cpu")
    ck = _load("scpnet_cpu_ir")
    assert model_file("scpnet_cpu_ir.pt") == model_file("scpnet_cpu_ir") != model_file(None)
    assert ck.meta["group"] == 6 and [t["type"] for t in ck.meta["decode_terms"]] == ["interreflection"]
    assert ck.model.config["in_channels"] == 55 and 0.5 <= ck.meta["threshold"] <= 0.8
    assert ck.meta["calibration"]["p"] and ck.meta["nominal_scale"] == 0.25
    with pytest.raises(VppError, match="no_such_model: model file not found .*scpnet_cpu_ir"):
        _load("no_such_model")


def test_predict_with_a_shipped_model_named(tmp_path):
    """``vpp predict --model scpnet_cpu_ir``: the named model's prediction (its simulation with
    inter-reflection run for it), the library's to the bit."""
    from vpp.cli import main
    from vpp.coverage.predict import _load, predict
    from vpp.simulation.config import ScanConfig
    from vpp.simulation.part import load_part
    from vpp.simulation.scanner import Scanner

    out = tmp_path / "pred"
    cfg_path = EXAMPLES / "stair" / "config.json"
    assert main(["predict", str(EXAMPLES / "stair" / "part.step"), "--config", str(cfg_path),
                 "--model", "scpnet_cpu_ir", "--edge-length", "4", "--out", str(out), "-q"]) == 0
    part = load_part(EXAMPLES / "stair" / "part.step", edge_length=4.0)
    vis, prob, cov = predict(part, Scanner.preset(), ScanConfig.load(cfg_path), _load("scpnet_cpu_ir"))
    assert np.array_equal(np.load(out / "covered.npy"), cov) and vis.any()
    assert np.allclose(np.load(out / "probability.npy"), prob, atol=1e-6)
