"""The group-6 planner model of session 17: the four-part group-6 checkpoint, its probability map
kept, ρ fitted on the 48 test scans (`vpp calibrate W/test --model W/models/four_g6.pt --keep-map
--out W/models/four_g6_cal.pt`), and κ and the correlation between exposures borrowed from the
shipped model (their one-setup datasets were not made again for it).

    python benchmarks/results/group6_s17/borrow_spread.py W/models/four_g6_cal.pt W/models/four_g6_planner.pt
"""
import sys

from vpp.coverage.net import load_checkpoint, save_checkpoint
from vpp.coverage.predict import shipped_model_path

shipped = load_checkpoint(shipped_model_path()).meta["setup_spread"]
ck = load_checkpoint(sys.argv[1])
spread = dict(ck.meta["setup_spread"])
spread.update(kappa=shipped["kappa"], kappa_fit=shipped.get("kappa_fit"),
              exposure_correlation=shipped["exposure_correlation"],
              borrowed="kappa and exposure_correlation from the shipped model (session 17)")
save_checkpoint(sys.argv[2], ck.model, ck.normalizer, dict(ck.model.config), {**ck.meta, "setup_spread": spread})
