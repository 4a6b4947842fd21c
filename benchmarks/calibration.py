"""Is 3DSCP-Net's covered probability a probability? Its reliability on scan sets, and the map.

    python benchmarks/calibration.py NAME=GLOB [NAME=GLOB ...] [--model M]

Each ``NAME=GLOB`` is a set of dataset scans (``vpp dataset`` .npz files), e.g.
``train='W/train/*/scan_00[0-6]_*.npz' val='W/train/*/scan_007_*.npz' test='W/test/*/*.npz'`` for
the folders of ``scripts/shipped_model.sh W``. For each set: the network's mean probability and
the covered share of its visible triangles, then the covered share in each tenth of the
probability (and the share of triangles there), then the calibration map fitted on that set
(:func:`vpp.coverage.train.calibrate_probabilities`) at a few probabilities, beside the map the
checkpoint carries. A calibrated model has the covered share equal to the probability in every
bin; the same map fitted on every set says the miscalibration is the network's, not the set's.
"""

from __future__ import annotations

import argparse
import glob

import numpy as np

from vpp.coverage.predict import _load
from vpp.coverage.train import calibrate_probabilities, calibrated, load_samples, probability_samples

AT = (0.2, 0.5, 0.7, 0.8, 0.9)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sets", nargs="+", help="NAME=GLOB of dataset scans")
    ap.add_argument("--model", default=None, help="checkpoint (default: the shipped one)")
    args = ap.parse_args()
    ck = _load(args.model)
    print(f"the checkpoint's map at {AT}: {np.round(calibrated(np.array(AT), ck.meta.get('calibration')), 2).tolist()}")
    for spec in args.sets:
        name, _, pattern = spec.partition("=")
        files = sorted(glob.glob(pattern))
        if not files:
            raise SystemExit(f"calibration.py: no scans match {pattern!r}")
        samples = load_samples(files, ck.meta.get("voxel_size", 0.28))
        probs = probability_samples(ck.model, ck.normalizer, samples, ck.meta.get("group", 5))
        p = np.concatenate(probs)
        y = np.concatenate([s.labels for s in samples])
        b = np.minimum((p * 10).astype(int), 9)
        bins = " ".join(f"{y[b == k].mean():.2f} ({(b == k).mean():.0%})" if (b == k).any() else "–" for k in range(10))
        fit = calibrate_probabilities(probs, samples)
        print(f"{name}: {len(samples)} scans, {len(p)} triangles; mean probability {p.mean():.3f}, covered {y.mean():.3f}")
        print(f"  covered share per tenth of the probability (share of triangles): {bins}")
        print(f"  map fitted on {name} at {AT}: {np.round(calibrated(np.array(AT), fit), 2).tolist()}")


if __name__ == "__main__":
    main()
