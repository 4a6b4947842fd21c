"""Does the nominal simulation's own decision help a per-triangle classifier? (issue 4 experiment)

    python benchmarks/gbt_nominal.py TRAIN_DIR TEST_DIR...

Gradient boosting (scikit-learn, 200 iterations, seed 0) on the dataset scans of TRAIN_DIR with the
54 features, then with the nominal simulation's decoded coverage as a 55th, tested on the scans
below TEST_DIR at decision thresholds 0.3–0.6 (metrics per configuration, then averaged, as in
`vpp evaluate`), beside the nominal simulation alone.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from sklearn.ensemble import HistGradientBoostingClassifier

from vpp.coverage.dataset import load_scan
from vpp.coverage.train import mean_metrics, metrics


def load(folder: str) -> list[dict]:
    return [load_scan(f) for f in sorted(Path(folder).rglob("scan_*.npz"))]


def main() -> None:
    train = load(sys.argv[1])
    test = [s for d in sys.argv[2:] for s in load(d)]
    y = np.concatenate([s["labels"] for s in train])
    for with_nominal in (False, True):
        def X(s):
            return np.column_stack([s["features"], s["nominal"].astype(np.float32)]) if with_nominal else s["features"]

        clf = HistGradientBoostingClassifier(max_iter=200, random_state=0).fit(np.concatenate([X(s) for s in train]), y)
        for t in (0.3, 0.4, 0.5, 0.6):
            m = mean_metrics([metrics(clf.predict_proba(X(s))[:, 1] >= t, s["labels"]) for s in test])
            print(f"{'54 + nominal' if with_nominal else '54 features':13} threshold {t}: "
                  + ", ".join(f"{k} {v:.3f}" for k, v in m.items()), flush=True)
    m = mean_metrics([metrics(s["nominal"], s["labels"]) for s in test])
    print("nominal simulation: " + ", ".join(f"{k} {v:.3f}" for k, v in m.items()))


if __name__ == "__main__":
    main()
