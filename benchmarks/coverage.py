"""Learned coverage against every baseline in one run: paper Tables 3, 4 and 5 on reality-twin data.

    python benchmarks/coverage.py --train DS_POCKET --test DS_OTHER [--epochs 30] [--quick]

``--train``: a dataset folder of the Pocket part (``vpp dataset``); its poses are split, by pose so
that the exposures of one pose stay together, into training (60 %), validation (15 %, early
stopping) and *unseen poses* (25 %, Table 4). ``--test``: dataset folders of parts the models never
see (one table row block per part, then all pooled).

Methods, all on the same scans and the same labels (ICP-registered twin recordings, ε_d = 0.3 mm):

- FOV-only (every theoretically visible triangle covered), HPR, the nominal simulation's coverage;
- 3DSCP-Net (feature group 5, all 54 features) and its ablations, groups 1–4 of paper Table 3
  (F_point; + F_scan; + the 26 pattern intensities; + the 3 phases), each trained alike;
- with ``--nominal-too``, 3DSCP-Net on feature group 6 (ours): the 54 features and the share of
  each voxel that the nominal simulation itself decodes, so that it learns reality's departure
  from the simulation;
- the paper's U-Net on voxel coordinates only;
- a per-triangle gradient-boosted classifier (scikit-learn) on the same 54 features.

Table 5 (robot-positioning sensitivity): for test configurations of the unseen parts the pose is
moved by 0.1, 0.5 and 1 mm in a random direction (seeded) and the prediction redone from the
nominal features at the moved pose; reported: the RMSD over configurations of the predicted
coverage rate (fraction of visible triangles predicted covered), as in the paper, and the mean
per-triangle change of probability.

Also: inference seconds per configuration and voxels per second on this machine (features
excluded, one thread). Metrics are averaged per configuration (β = 1/√2), as in the paper. Writes
``benchmarks/results/coverage.json`` and prints the tables.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import time
from pathlib import Path

import numpy as np

from vpp.coverage.train import GROUPS, load_samples, mean_metrics, metrics, predict_samples, train

ROOT = Path(__file__).resolve().parents[1]
ABLATION = {1: "F_point", 2: "+ F_scan", 3: "+ intensities", 4: "+ phases"}
NOMINAL_ROW = "3DSCP-Net + nominal decoding (group 6)"


def scan_files(folder: Path) -> list[Path]:
    return sorted(p for p in Path(folder).rglob("scan_*.npz") if ".partial" not in p.name)


def pose_of(path: Path) -> tuple[str, int]:
    m = re.match(r"scan_(\d+)_\d+\.npz", path.name)
    return path.parent.name, int(m.group(1))


def split_by_pose(files: list[Path], seed: int):
    poses = sorted({pose_of(f) for f in files})
    rng = np.random.default_rng(seed)
    order = [poses[i] for i in rng.permutation(len(poses))]
    n_test = max(1, int(round(0.25 * len(poses))))
    n_val = max(1, int(round(0.15 * len(poses))))
    test, val = set(order[:n_test]), set(order[n_test:n_test + n_val])
    pick = lambda s: [f for f in files if pose_of(f) in s]  # noqa: E731
    return pick(set(order) - test - val), pick(val), pick(test)


def evaluate_all(models: dict, gbt, samples) -> dict:
    rows: dict[str, list] = {"FOV-only": [], "HPR": [], "nominal simulation": []}
    for s in samples:
        rows["FOV-only"].append(metrics(s.baselines["fov"], s.labels))
        rows["HPR"].append(metrics(s.baselines["hpr"], s.labels))
        rows["nominal simulation"].append(metrics(s.baselines["nominal simulation"], s.labels))
    for name, (ck, group) in models.items():
        preds = predict_samples(ck.model, ck.normalizer, samples, group, ck.meta.get("threshold", 0.5))
        rows[name] = [metrics(p, s.labels) for p, s in zip(preds, samples)]
    if gbt is not None:
        rows["gradient boosting (54 features)"] = [metrics(gbt.predict(s.raw).astype(bool), s.labels) for s in samples]
    out = {name: mean_metrics(r) for name, r in rows.items()}
    out["configurations"] = len(samples)
    out["covered_fraction"] = float(np.mean([s.labels.mean() for s in samples])) if samples else None
    return out


def sensitivity(ck, group: int, files: list[Path], n_configs: int, seed: int) -> dict:
    """Table 5: prediction change under robot pose error (see the module docstring)."""
    import torch
    from scipy.spatial.transform import Rotation

    from vpp.coverage.dataset import load_scan
    from vpp.coverage.predict import predict
    from vpp.simulation.config import ScanConfig
    from vpp.simulation.part import load_part
    from vpp.simulation.scanner import Scanner

    rng = np.random.default_rng(seed)
    picks = [files[i] for i in sorted(rng.choice(len(files), min(n_configs, len(files)), replace=False))]
    parts, out = {}, {}
    scanner = Scanner.preset()
    base = {}
    for f in picks:
        if f.parent not in parts:
            parts[f.parent] = load_part(f.parent / "mesh.ply")
        d = load_scan(f)
        cfg = ScanConfig(d["T_part_scanner"], float(d["exposure_us"]))
        vis, prob, cov = predict(parts[f.parent], scanner, cfg, ck, seed=0)
        base[f] = (cfg, vis, prob, cov)
    torch.set_num_threads(1)
    for mm in (0.1, 0.5, 1.0):
        d_rate, d_prob = [], []
        for f in picks:
            cfg, vis, prob, cov = base[f]
            u = rng.normal(size=3)
            u *= mm / np.linalg.norm(u)
            T = np.array(cfg.T_part_scanner, float)
            dT = np.eye(4)
            dT[:3, 3] = u
            dT[:3, :3] = Rotation.from_rotvec(rng.normal(size=3) * np.radians(0.01 * mm)).as_matrix()
            moved = ScanConfig(T @ dT, cfg.exposure_us)
            vis2, prob2, cov2 = predict(parts[f.parent], scanner, moved, ck, seed=0)
            r1 = cov[vis].mean() if vis.any() else 0.0
            r2 = cov2[vis2].mean() if vis2.any() else 0.0
            d_rate.append(r2 - r1)
            both = vis & vis2
            d_prob.append(float(np.abs(prob2[both] - prob[both]).mean()) if both.any() else 0.0)
        out[f"{mm} mm"] = {"rmsd_coverage_rate": float(np.sqrt(np.mean(np.square(d_rate)))),
                           "mean_abs_probability_change": float(np.mean(d_prob)), "configurations": len(picks)}
    return out


def inference_speed(ck, group: int, samples) -> dict:
    import torch

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    predict_samples(ck.model, ck.normalizer, samples, group)
    seconds = time.perf_counter() - t0
    voxels = sum(len(s.coords) for s in samples)
    return {"seconds_per_configuration": seconds / max(len(samples), 1), "voxels_per_second": voxels / seconds,
            "mean_voxels": voxels / max(len(samples), 1)}


def fmt(table: dict, title: str) -> str:
    lines = [title, f"| method | recall | precision | accuracy | Fβ |", "| --- | --- | --- | --- | --- |"]
    for name, m in table.items():
        if isinstance(m, dict) and "fbeta" in m:
            lines.append(f"| {name} | {m['recall']:.3f} | {m['precision']:.3f} | {m['accuracy']:.3f} | {m['fbeta']:.3f} |")
    lines.append(f"({table['configurations']} configurations; covered fraction of visible triangles "
                 f"{table['covered_fraction']:.3f})")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", required=True, help="dataset folder of the training part (Pocket)")
    ap.add_argument("--test", nargs="+", required=True, help="dataset folders of unseen parts")
    ap.add_argument("--m", type=int, default=8)
    ap.add_argument("--depth", type=int, default=4)
    ap.add_argument("--voxel-size", type=float, default=0.6)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--ablation-epochs", type=int, default=None, help="epochs of groups 1–4 and the U-Net")
    ap.add_argument("--patience", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--models-dir", default=str(ROOT / "benchmarks/results/coverage_models"))
    ap.add_argument("--no-ablation", action="store_true")
    ap.add_argument("--centred-too", action="store_true",
                    help="also 3DSCP-Net with barycentres relative to each scan's mean (vpp train --centre-points)")
    ap.add_argument("--nominal-too", action="store_true",
                    help="also 3DSCP-Net on feature group 6: the 54 features and the nominal simulation's decoding")
    ap.add_argument("--sensitivity-configs", type=int, default=8)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/coverage.json"))
    args = ap.parse_args()
    from vpp.coverage.net import load_checkpoint

    t_start = time.perf_counter()
    files = scan_files(Path(args.train))
    tr, va, te = split_by_pose(files, args.seed)
    say = lambda m: print(m, flush=True)  # noqa: E731
    say(f"Pocket: {len(tr)} training, {len(va)} validation, {len(te)} unseen-pose scans")
    mdir = Path(args.models_dir)
    mdir.mkdir(parents=True, exist_ok=True)
    common = dict(m=args.m, depth=args.depth, voxel_size=args.voxel_size, lr=args.lr, batch=args.batch,
                  patience=args.patience, seed=args.seed, progress=None)
    runs = [("3DSCP-Net", "scpnet", 5, args.epochs)]
    if args.centred_too:
        runs += [("3DSCP-Net, centred points", "scpnet", 5, args.epochs)]
    if args.nominal_too:
        runs += [(NOMINAL_ROW, "scpnet", 6, args.epochs)]
    if not args.no_ablation:
        ab = args.ablation_epochs or args.epochs
        runs += [(f"3DSCP-Net group {g} ({ABLATION[g]})", "scpnet", g, ab) for g in (1, 2, 3, 4)]
        runs += [("U-Net (coordinates)", "unet_coords", 5, ab)]
    models, training = {}, {}
    for name, kind, group, epochs in runs:
        centred = "centred" in name
        path = mdir / f"{kind}_g{group}{'_centred' if centred else ''}.pt"
        t0 = time.perf_counter()
        hist = train(tr, path, va, model_type=kind, group=group, epochs=epochs, centre_points=centred, **common)
        training[name] = {"seconds": time.perf_counter() - t0, "best_epoch": hist["best_epoch"],
                          "best_val_fbeta": hist["best_val_fbeta"], "path": str(path)}
        say(f"trained {name}: best validation Fβ {hist['best_val_fbeta']:.3f} at epoch {hist['best_epoch']} "
            f"({training[name]['seconds']:.0f} s)")
        models[name] = (load_checkpoint(path), group)
    gbt = None
    try:
        from sklearn.ensemble import HistGradientBoostingClassifier
    except ImportError:
        say("scikit-learn missing: no gradient-boosting baseline")
    else:
        s_tr = load_samples(tr + va, args.voxel_size)
        gbt = HistGradientBoostingClassifier(max_iter=200, random_state=args.seed).fit(
            np.concatenate([s.raw for s in s_tr]), np.concatenate([s.labels for s in s_tr]))
    tables = {}
    s_te = load_samples(te, args.voxel_size)
    tables["Pocket, unseen poses (Table 4)"] = evaluate_all(models, gbt, s_te)
    pooled = []
    test_files = {}
    for folder in args.test:
        for part_dir in sorted({f.parent for f in scan_files(Path(folder))}):
            fs = scan_files(part_dir)
            test_files[part_dir.name] = fs
            s = load_samples(fs, args.voxel_size)
            pooled += s
            tables[f"{part_dir.name} (unseen part)"] = evaluate_all(models, gbt, s)
    tables["all unseen parts (Table 3)"] = evaluate_all(models, gbt, pooled)
    main_ck = models["3DSCP-Net"]
    all_test = [f for fs in test_files.values() for f in fs]
    sens = sensitivity(main_ck[0], main_ck[1], all_test, args.sensitivity_configs, args.seed)
    speed = inference_speed(main_ck[0], main_ck[1], pooled)
    for title, t in tables.items():
        say("\n" + fmt(t, f"### {title}"))
    say("\n### Robot-positioning sensitivity (Table 5)")
    for k, v in sens.items():
        say(f"{k}: RMSD of predicted coverage rate {v['rmsd_coverage_rate']:.4f}, "
            f"mean |Δp| {v['mean_abs_probability_change']:.4f} ({v['configurations']} configurations)")
    say(f"inference: {speed['seconds_per_configuration']:.3f} s per configuration, "
        f"{speed['voxels_per_second']:.0f} voxels/s ({speed['mean_voxels']:.0f} voxels per configuration)")
    fov = tables["all unseen parts (Table 3)"]["FOV-only"]["fbeta"]
    net = tables["all unseen parts (Table 3)"]["3DSCP-Net"]["fbeta"]
    best_base = max(v["fbeta"] for k, v in tables["all unseen parts (Table 3)"].items()
                    if isinstance(v, dict) and "fbeta" in v and k not in ("3DSCP-Net", NOMINAL_ROW))
    say(f"\n3DSCP-Net Fβ on unseen parts {net:.3f}; margin over FOV-only {net - fov:+.3f}; "
        f"over the best other method {net - best_base:+.3f}; goal Fβ ≥ 0.95 "
        f"{'reached' if net >= 0.95 else 'NOT reached'}")
    if NOMINAL_ROW in tables["all unseen parts (Table 3)"]:
        g6 = tables["all unseen parts (Table 3)"][NOMINAL_ROW]["fbeta"]
        nom = tables["all unseen parts (Table 3)"]["nominal simulation"]["fbeta"]
        say(f"{NOMINAL_ROW}: Fβ on unseen parts {g6:.3f}; over the nominal simulation {g6 - nom:+.3f}, "
            f"over 3DSCP-Net {g6 - net:+.3f}")
    result = {"benchmark": "coverage", "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
              "settings": vars(args), "split": {"train": len(tr), "val": len(va), "unseen_poses": len(te)},
              "training": training, "tables": tables, "sensitivity": sens, "inference": speed,
              "seconds_total": time.perf_counter() - t_start}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, default=float) + "\n")
    say(f"wrote {out}")


if __name__ == "__main__":
    main()
