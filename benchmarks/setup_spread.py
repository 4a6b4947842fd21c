"""How does one face's coverage spread over twin setups? The data behind the planner's setup spread.

    python benchmarks/setup_spread.py --scans W/test --one-setup W/one1 W/one2 [--model M]
    python benchmarks/setup_spread.py --one-setup W/one7 [--model M]      # κ between exposures only

``--scans``: datasets whose scans each have their own twin setup (``vpp dataset``); ``--one-setup``:
datasets made with ``vpp dataset --one-setup`` (one setup per part, shared by its scans). For
each face of each scan that sees 30 or more of its triangles (:func:`vpp.coverage.train.face_pairs`):
its calibrated mean probability and its covered share. Printed:

1. per bin of the mean probability, the shares' mean, their 10th, 50th and 90th percentiles and
   the faces not covered at all: how far one scan of a face is from its mean;
2. per exposure, the same means and the faces not covered at all;
3. ρ fitted on ``--scans`` (:func:`vpp.coverage.train.fit_setup_spread`) with the faces below each
   quantile's share (target 1 − L);
4. κ (:func:`vpp.coverage.train.fit_setup_sharing`) on the ``--one-setup`` scans, and the same
   quadrant fit on ``--scans``, where two scans of a face never share a setup: what the latent
   shares through the model's own error on that face rather than through the setup; and the
   same fit between two exposures of one pose in one setup, for each distance between them in
   stops (the planner takes it as 0 between any two exposures).

Without ``--scans`` only the fits between exposures of the ``--one-setup`` scans are printed, at
the model's own ρ (its ``setup_spread``).
"""

from __future__ import annotations

import argparse
import glob

import numpy as np

from vpp.coverage.predict import _load
from vpp.coverage.train import face_pairs, fit_setup_sharing, fit_setup_spread, load_samples, probability_samples

BINS = ((0.02, 0.1), (0.1, 0.2), (0.2, 0.4), (0.4, 0.6), (0.6, 1.0))


def _pairs(ck, folders):
    files = sorted(f for d in folders for f in glob.glob(f"{d}/*/scan_*.npz") if ".partial" not in f)
    samples = load_samples(files, ck.meta.get("voxel_size", 0.28))
    prob = probability_samples(ck.model, ck.normalizer, samples, ck.meta.get("group", 5))
    return face_pairs(prob, samples, ck.meta.get("calibration")), len(samples)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scans", nargs="+", default=None, help="datasets, each scan its own setup")
    ap.add_argument("--one-setup", nargs="+", required=True, help="datasets of vpp dataset --one-setup")
    ap.add_argument("--model", default=None, help="checkpoint (default: the shipped one)")
    args = ap.parse_args()
    ck = _load(args.model)
    if not args.scans:
        one, n1 = _pairs(ck, args.one_setup)
        _between_exposures(one, float(ck.meta["setup_spread"]["rho"]), n1)
        return
    pairs, n = _pairs(ck, args.scans)
    mean = np.array([float(q @ a / a.sum()) for q, _, a, _ in pairs])
    share = np.array([float(y @ a / a.sum()) for _, y, a, _ in pairs])
    expo = np.array([k[3] for *_, k in pairs])
    print(f"{len(pairs)} faces of {n} scans, each its own setup")
    print("mean probability | faces | share: mean | q10 | q50 | q90 | not covered")
    for lo, hi in BINS:
        k = (mean >= lo) & (mean < hi)
        if k.any():
            q10, q50, q90 = np.quantile(share[k], [0.1, 0.5, 0.9])
            print(f"[{lo:.2f}, {hi:.2f}) | {k.sum()} | {share[k].mean():.3f} | {q10:.3f} | {q50:.3f} | {q90:.3f} | "
                  f"{np.mean(share[k] < 0.005):.2f}")
    print("exposure µs | faces | mean probability | share | not covered")
    for e in sorted(set(expo.tolist())):
        k = expo == e
        print(f"{e} | {k.sum()} | {mean[k].mean():.3f} | {share[k].mean():.3f} | {np.mean(share[k] < 0.005):.2f}")
    fit = fit_setup_spread(pairs)
    print(f"rho {fit['rho']:.2f} (loss {fit['loss']:.4f}); level | target below | below at rho | below at 0")
    for lv, b, b0 in zip(fit["levels"], fit["below"], fit["below_without_spread"]):
        print(f"{lv:.2f} | {1 - lv:.2f} | {b:.3f} | {b0:.3f}")
    one, n1 = _pairs(ck, args.one_setup)
    within = fit_setup_sharing(one, fit["rho"])
    across = fit_setup_sharing(pairs, fit["rho"])
    print(f"kappa within one setup ({n1} scans): {within['kappa']:.2f} (concordant {within['concordant']:.3f}, "
          f"{within['pairs']} pairs)")
    print(f"kappa across setups ({n} scans): {across['kappa']:.2f} (concordant {across['concordant']:.3f}, "
          f"{across['pairs']} pairs)")
    _between_exposures(one, fit["rho"], n1)


def _between_exposures(one, rho: float, n1: int) -> None:
    expo = fit_setup_sharing(one, rho, between="exposures")
    print(f"kappa within one setup between two exposures of one pose ({n1} scans, rho {rho:.2f}): "
          f"{expo['kappa']:.2f} (correlation {expo['correlation']:.2f}, concordant {expo['concordant']:.3f}, "
          f"{expo['pairs']} pairs)")
    print("stops apart | pairs | concordant | correlation")
    for d, f in expo["by_stops"].items():
        print(f"{d} | {f['pairs']} | {f['concordant']:.3f} | {f['correlation']:.2f}")


if __name__ == "__main__":
    main()
