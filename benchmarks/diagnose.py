"""The diagnosis, proven blind on concealed-effect datasets made with the virtual scanner.

    python benchmarks/diagnose.py [--quick] [--effects a,b] [--parts pocket,stair] [--keep DIR]

Each case hides one physics term with random parameters (:mod:`vpp.diagnosis.concealed`: a clearly
visible but realistic strength) on an example part (meshed at ε_l = 1 mm), scans it from the part's
``config.json`` and two tilted views (3 recordings, preset scanner, scale 0.25, seeds the diagnosis
does not use), and runs :func:`vpp.diagnosis.diagnose` on the recordings alone. Controls hide
nothing. Reported: top-1 identification accuracy over the effect cases, the confusion matrix
(true effect x answer, ``none`` included), false alarms on controls (an answer other than ``none``),
the fraction of the excess mismatch removed on held-out recordings, and the time per diagnosis.
Prints a table and writes ``benchmarks/results/diagnose.json``.

``--quick``: each effect on one part (the parts taken in turn) and two controls; the full run puts
each effect on three parts and two controls on every part.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from vpp.diagnosis import diagnose
from vpp.diagnosis.concealed import EFFECTS, concealed_recordings, hidden_params, tilted_configs
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import load_part
from vpp.simulation.scanner import Scanner

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("stair", "pocket", "cylinder", "car")
GOALS = {"top1_accuracy": 0.90, "false_alarm_rate": 0.10, "mismatch_removed": 0.5, "seconds_per_diagnosis": 300.0}


def cases(quick: bool, effects, parts, per_effect: int = 3) -> list[tuple[str, str, int]]:
    """(part, effect or "none", case seed) of the run, round-robin: the first case of every effect
    and the first controls, then the second round, and so on, so that a run cut short (see
    ``--resume``) still covers every effect and some controls."""
    per_effect = 1 if quick else per_effect
    rounds = [[] for _ in range(per_effect)]
    for j, effect in enumerate(effects):
        for r in range(per_effect):
            rounds[r].append((parts[(j + r) % len(parts)], effect, 100 + j * per_effect + r))
    controls = [(parts[c % len(parts)], "none", 900 + c) for c in range(2)] if quick else \
        [(p, "none", 900 + 10 * i + c) for i, p in enumerate(parts) for c in range(2)]
    out = []
    for r, block in enumerate(rounds):
        out += block + controls[r::per_effect]
    return out


def run_case(part_name: str, effect: str, case_seed: int, parts_cache: dict, keep: Path | None) -> dict:
    if part_name not in parts_cache:
        parts_cache[part_name] = load_part(ROOT / "vpp/data/examples" / part_name / "part.step", edge_length=1.0)
    part = parts_cache[part_name]
    scanner = Scanner.preset()
    rng = np.random.default_rng(case_seed)
    base = ScanConfig.load(ROOT / "vpp/data/examples" / part_name / "config.json")
    configs = tilted_configs(part, base, 3, rng)
    entry = None if effect == "none" else {"type": effect, **hidden_params(effect, rng)}
    recs = concealed_recordings(part, scanner, entry, configs, seed=10_000 + 37 * case_seed,
                                name=f"{part_name}-{effect}-{case_seed}")
    out_dir = keep / f"{part_name}-{effect}-{case_seed}" if keep else None
    t = time.perf_counter()
    d = diagnose(part, scanner, recs, out_dir=out_dir, seed=0, scale=0.25)
    seconds = time.perf_counter() - t
    top = d.ranking[0] if d.ranking else None
    return {
        "part": part_name, "truth": effect, "hidden": entry, "answer": d.effect, "reason": d.reason,
        "seconds": round(seconds, 1), "simulations": d.simulations,
        "top_score": top["score"] if top else None, "top_effect": top["effect"] if top else None,
        "ranking": [(r["effect"], r["score"]) for r in d.ranking],
        "noise": round(d.noise["discrepancy"], 4), "threshold": round(d.noise["threshold"], 4),
        "mismatch": round(float(np.mean([c["total"] for c in d.comparison])), 4),
        "fit": {k: d.fit.get(k) for k in ("before", "after", "mismatch_removed", "mismatch_area_removed")},
    }


def summarise(rows: list[dict]) -> dict:
    labels = list(EFFECTS) + ["none"]
    confusion = {t: {a: 0 for a in labels} for t in labels}
    for r in rows:
        confusion[r["truth"]][r["answer"]] += 1
    eff = [r for r in rows if r["truth"] != "none"]
    ctl = [r for r in rows if r["truth"] == "none"]
    correct = [r for r in eff if r["answer"] == r["truth"]]
    removed = [r["fit"]["mismatch_removed"] for r in correct if r["fit"].get("mismatch_removed") is not None]
    area_removed = [r["fit"]["mismatch_area_removed"] for r in correct
                    if r["fit"].get("mismatch_area_removed") is not None]
    per_effect = {e: f"{sum(r['answer'] == e for r in eff if r['truth'] == e)}/{sum(r['truth'] == e for r in eff)}"
                  for e in EFFECTS if any(r["truth"] == e for r in eff)}
    seconds = [r["seconds"] for r in rows]
    s = {
        "cases": len(rows), "effect_cases": len(eff), "controls": len(ctl),
        "top1_accuracy": len(correct) / len(eff) if eff else None,
        "per_effect": per_effect,
        "false_alarm_rate": sum(r["answer"] != "none" for r in ctl) / len(ctl) if ctl else None,
        "mismatch_removed": float(np.median(removed)) if removed else None,
        "mismatch_removed_mean": float(np.mean(removed)) if removed else None,
        "mismatch_area_removed": float(np.median(area_removed)) if area_removed else None,
        "seconds_per_diagnosis": float(np.median(seconds)) if seconds else None,
        "seconds_max": float(np.max(seconds)) if seconds else None,
        "confusion": confusion,
    }
    s["goals"] = {
        "top1_accuracy >= 0.90": _reached(s["top1_accuracy"], GOALS["top1_accuracy"], True),
        "false_alarm_rate <= 0.10": _reached(s["false_alarm_rate"], GOALS["false_alarm_rate"], False),
        "mismatch_removed >= 0.5 (median, correct cases)": _reached(s["mismatch_removed"], GOALS["mismatch_removed"], True),
        "seconds_per_diagnosis < 300 (median)": _reached(s["seconds_per_diagnosis"], GOALS["seconds_per_diagnosis"], False),
        "seconds_per_diagnosis < 300 (max)": _reached(s["seconds_max"], GOALS["seconds_per_diagnosis"], False),
    }
    return s


def _reached(value, goal, at_least: bool) -> bool | None:
    if value is None:
        return None
    return bool(value >= goal) if at_least else bool(value <= goal)


def print_table(rows: list[dict], s: dict) -> None:
    print(f"{'part':9} {'truth':20} {'answer':20} {'score':>7} {'thr':>6} {'mism':>7} {'removed':>8} {'s':>6}")
    for r in rows:
        rem = r["fit"].get("mismatch_removed")
        print(f"{r['part']:9} {r['truth']:20} {r['answer']:20} {r['top_score'] or 0:7.2f} {r['threshold']:6.2f} "
              f"{r['mismatch']:7.2f} {'' if rem is None else f'{rem:.2f}':>8} {r['seconds']:6.1f}")
    print()
    labels = list(EFFECTS) + ["none"]
    short = [l[:6] for l in labels]
    print("confusion (rows: truth, columns: answer)")
    print(f"{'':20} " + " ".join(f"{x:>6}" for x in short))
    for t in labels:
        if sum(s["confusion"][t].values()):
            print(f"{t:20} " + " ".join(f"{s['confusion'][t][a]:6d}" for a in labels))
    print()
    for k in ("top1_accuracy", "false_alarm_rate", "mismatch_removed", "mismatch_area_removed",
              "seconds_per_diagnosis", "seconds_max"):
        v = s[k]
        print(f"{k:24} {'n/a' if v is None else f'{v:.3f}'}")
    print("per effect", s["per_effect"])
    for g, ok in s["goals"].items():
        print(f"goal {g:50} {'reached' if ok else 'NOT reached' if ok is not None else 'n/a'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one case per effect and two controls")
    ap.add_argument("--effects", default=",".join(EFFECTS))
    ap.add_argument("--parts", default=",".join(PARTS))
    ap.add_argument("--controls-only", action="store_true")
    ap.add_argument("--per-effect", type=int, default=3, help="cases per effect in the full run (parts in turn)")
    ap.add_argument("--resume", action="store_true",
                    help="keep the cases already in OUT.partial.jsonl (written after every case) and run the rest")
    ap.add_argument("--keep", default=None, help="write each diagnosis (json, html, pictures) under this folder")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/diagnose.json"))
    args = ap.parse_args()
    effects = [] if args.controls_only else [e for e in args.effects.split(",") if e]
    parts = [p for p in args.parts.split(",") if p]
    keep = Path(args.keep) if args.keep else None
    plan = cases(args.quick, effects, parts, args.per_effect)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_suffix(".partial.jsonl")
    done = {}
    if args.resume and partial.exists():
        for line in partial.read_text().splitlines():
            r = json.loads(line)
            done[(r["part"], r["truth"], r["case_seed"])] = r
    elif partial.exists():
        partial.unlink()
    rows, cache = [], {}
    t0 = time.perf_counter()
    for k, (p, e, seed) in enumerate(plan):
        if (p, e, seed) in done:
            rows.append(done[(p, e, seed)])
            continue
        r = run_case(p, e, seed, cache, keep)
        r["case_seed"] = seed
        rows.append(r)
        with partial.open("a") as f:
            f.write(json.dumps(r, default=float) + "\n")
        print(f"[{k + 1}/{len(plan)}] {p} {e} -> {r['answer']} ({r['seconds']:.0f} s; {r['reason']})", flush=True)
    s = summarise(rows)
    print()
    print_table(rows, s)
    result = {"benchmark": "diagnose", "mode": "quick" if args.quick else "full",
              "machine": {"platform": platform.platform(), "processor": platform.processor(),
                          "cpus": __import__("os").cpu_count()},
              "settings": {"scale": 0.25, "recordings_per_case": 3, "per_effect": 1 if args.quick else args.per_effect, "edge_length_mm": 1.0, "diagnosis_seed": 0},
              "goals": GOALS, "summary": s, "cases": rows, "seconds_total": round(time.perf_counter() - t0, 1)}
    out.write_text(json.dumps(result, indent=2, default=float) + "\n")
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
