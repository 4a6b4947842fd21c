"""The set cover of a real plan solved by two versions of the solver, in the same run.

    git show 69645e7:vpp/planning/setcover.py > /tmp/setcover_old.py
    python benchmarks/setcover_search.py --baseline /tmp/setcover_old.py -- PLAN ARGUMENTS...

    e.g. -- benchmarks/parts/flange/part.step --roi benchmarks/parts/flange/roi.json
            --coverage simulated --terms benchmarks/parts/flange/terms_interreflection.json
            --redundancy 2 --exposures 250 500 1000 2000 4000 8000 16000 --exposures-per-pose 7
            --edge-length 1 --workers 2

Runs ``vpp plan`` with the arguments after ``--`` up to its set cover (the coverage matrix, the
exposure sets, the searched rows: exactly the instance the planner solves), then solves that
instance with this tree's :func:`vpp.planning.setcover.solve` and with the ``--baseline`` module's
(another commit's setcover.py, loaded on its own), one after the other, each with the planner's
time limit, and, when the planner asks for the margin tie-break (its default), this tree without
it too. Prints and writes (``--out``, JSON) each one's poses, status, bound, weakest headroom
(:func:`vpp.planning.setcover.headroom`) and seconds.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class _Captured(Exception):
    pass


def capture(plan_args: list[str]):
    """(A, areas, groups, keyword arguments) of the first set cover the planner solves."""
    import vpp.planning.setcover as S
    from vpp.cli import main as cli

    got = {}
    original = S.solve

    def grab(A, areas, groups, **kw):
        got["instance"] = (A, areas, groups, kw)
        raise _Captured

    S.solve = grab
    try:
        with tempfile.TemporaryDirectory() as out:
            try:
                cli(["plan", *plan_args, "--out", str(Path(out) / "plan")])
            except _Captured:
                pass
    finally:
        S.solve = original
    if "instance" not in got:
        raise SystemExit("the planner solved no set cover (nothing reachable, or FOV-only cut short?)")
    return got["instance"]


def load_module(path: str, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod                   # (its dataclasses look their module up there)
    spec.loader.exec_module(mod)
    return mod


def main() -> None:
    argv = sys.argv[1:]
    plan_args = argv[argv.index("--") + 1:] if "--" in argv else []
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default=None, help="another commit's setcover.py")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/setcover_search.json"))
    args = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    if not plan_args:
        ap.error("give the vpp plan arguments after --")
    import vpp.planning.setcover as S

    A, areas, groups, kw = capture(plan_args)
    print(f"instance: {A.shape[0]} rows × {A.shape[1]} columns, {len(groups)} groups, "
          f"redundancy {kw.get('redundancy', 1)}, time limit {kw.get('time_limit', 60):.0f} s", flush=True)
    solvers = [("this tree", S.solve, kw)]
    if kw.get("margin"):
        # the margin tie-break's effect in the same run: this tree without it
        solvers.append(("this tree, --no-margin", S.solve, dict(kw, margin=False)))
    if args.baseline:
        # an older solver knows neither the margin nor a per-triangle need
        old = {k: v for k, v in kw.items() if k not in ("margin", "need")}
        solvers.append((f"baseline {args.baseline}", load_module(args.baseline, "setcover_baseline").solve, old))
    results = {"plan_args": plan_args, "rows": int(A.shape[0]), "columns": int(A.shape[1]), "solvers": {}}
    for name, solve, options in solvers:
        t = time.perf_counter()
        r = solve(A, areas, groups, **options)
        s = time.perf_counter() - t
        # the plan's weakest headroom: the least share over the groups of what every row sees of
        # a group above its requirement that the plan's rows see
        weakest = float(S.group_headroom(A, areas, groups, r.chosen).min(initial=1.0))
        results["solvers"][name] = {"poses": len(r.chosen), "status": r.status, "bound": r.bound, "gap": r.gap,
                                    "greedy": r.greedy_size, "feasible": bool(r.feasible), "seconds": s,
                                    "weakest_headroom": weakest}
        print(f"{name}: {len(r.chosen)} poses ({r.status}, bound {r.bound:.0f}, gap {r.gap:.2f}; greedy "
              f"{r.greedy_size}), weakest headroom {weakest:.3f}, {s:.1f} s", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
