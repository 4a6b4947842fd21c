"""The ``vpp`` command.

Every command takes ``--scanner scanner.json`` (default: the shipped preset) and writes only into
``--out``. Exit status: 0 on success, 2 for bad input (one line on stderr naming the file and the
problem, nothing written), 1 for an internal error. Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np


from vpp.errors import ConfigError, VppError
from vpp.planning import SIMULATED_SCALE


class VppErrorArg(VppError):
    """A command-line argument out of its range."""


def _progress(quiet: bool):
    start = time.perf_counter()

    def say(msg: str) -> None:
        if not quiet:
            print(f"[{time.perf_counter() - start:7.1f} s] {msg}", file=sys.stderr, flush=True)

    return say


def _add_part_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("part", help="STEP (.step/.stp) or mesh (.ply/.obj/.stl) file")
    p.add_argument("--edge-length", type=float, default=None, metavar="MM",
                   help="STEP meshing: target edge length ε_l in mm (default 0.5, coarser where that "
                        "would give more than --max-triangles); a mesh: its triangles split until no edge "
                        "is longer (default: the mesh as given)")
    p.add_argument("--max-triangles", type=int, default=None, metavar="N",
                   help="STEP meshing: at most about N triangles, coarsening ε_l as needed (default "
                        "1000000 when --edge-length is not given)")
    p.add_argument("--chord-error", type=float, default=0.05, metavar="FRACTION",
                   help="STEP meshing: chord error ε_c as a fraction of the edge length (default 0.05)")
    p.add_argument("--sharp-angle", type=float, default=30.0, metavar="DEG",
                   help="a mesh without face ids: split into faces at edges whose triangles' normals differ "
                        "by more than DEG (default 30; lower it where two faces meet at 30° or less)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress messages")


def _add_scanner_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scanner", default=None, help="scanner.json (default: the Gocator 3210-like preset)")
    p.add_argument("--mode", choices=("stereo", "independent"), default=None,
                   help="override the scanner's mode")


def _load_part(args, say):
    from vpp.simulation.part import load_part

    if not 0 < args.sharp_angle < 180:
        raise VppErrorArg(f"--sharp-angle must be in (0, 180) degrees, got {args.sharp_angle:g}")
    from vpp.simulation.part import mesh_notes

    part = load_part(args.part, edge_length=args.edge_length, chord_error=args.chord_error, progress=say,
                     max_triangles=args.max_triangles, subdivide_to=args.edge_length,
                     sharp_angle_deg=args.sharp_angle)
    for note in mesh_notes(part):
        print(f"note: {note}", file=sys.stderr)
    return part


def _note(message: str) -> None:
    """A note on stderr, shown under --quiet too (it is about the inputs, not progress)."""
    print(f"note: {message}", file=sys.stderr)


def _load_scanner(args):
    from vpp.simulation.scanner import Scanner

    scanner = Scanner.load(args.scanner)
    return scanner.with_mode(args.mode) if args.mode else scanner


def cmd_info(args) -> int:
    say = _progress(args.quiet or args.json)
    part = _load_part(args, say)
    info = part.summary()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    bb = info["bounding_box_mm"]
    print(f"{info['name']}  ({info['source']})")
    if str(info["source"]).lower().endswith((".step", ".stp")):
        print(f"units in file: {info['units']} (all vpp values in mm)")
    else:
        print("units in file: none (a mesh carries no unit; read as mm, as are all vpp values)")
    print(f"triangles: {info['triangles']}  vertices: {info['vertices']}  area: {info['area_mm2']:.1f} mm²")
    print("bounding box: " + " x ".join(f"{s:.2f}" for s in bb["size"]) + " mm, from "
          + ", ".join(f"{v:.2f}" for v in bb["min"]) + " to " + ", ".join(f"{v:.2f}" for v in bb["max"]))
    print(f"faces: {len(info['faces'])}")
    print(f"  {'id':>4}  {'area mm²':>12}  {'triangles':>9}  {'a point on it (mm)':>26}  {'normal':>22}  name")
    for f in info["faces"]:
        point = "(" + ", ".join(f"{x:.2f}" for x in f["point_mm"]) + ")"
        normal = "(" + ", ".join(f"{x:.3f}" for x in f["normal"]) + ")" if f["normal"] else "curved"
        print(f"  {f['id']:>4}  {f['area_mm2']:>12.2f}  {f['triangles']:>9}  {point:>26}  {normal:>22}  "
              f"{f['name'] or ''}")
    return 0


def cmd_visible(args) -> int:
    from vpp.coverage.visibility import hpr_visible, visible
    from vpp.outdir import staged_output
    from vpp.simulation.config import ScanConfig
    from vpp.simulation.picture import picture_from_scanner

    say = _progress(args.quiet)
    scanner = _load_scanner(args)
    config = ScanConfig.load(args.config)
    part = _load_part(args, say)
    from vpp.simulation.virtual import VirtualScanner

    VirtualScanner(scanner).check(part, config)      # the part in the measurement volume, as simulate asks
    say("tracing visibility")
    t0 = time.perf_counter()
    mask = hpr_visible(part, scanner, config) if args.hpr else visible(part, scanner, config)
    seconds = time.perf_counter() - t0
    per_face = {}
    for f in part.faces:
        m = part.face_ids == f
        per_face[str(int(f))] = float(part.areas[m & mask].sum() / max(part.areas[m].sum(), 1e-300))
    summary = {"method": "hpr" if args.hpr else "embree", "mode": scanner.mode,
               "triangles": int(part.n_triangles), "visible_triangles": int(mask.sum()),
               "visible_area_mm2": float(part.areas[mask].sum()), "seconds": seconds,
               "face_visible_fraction": per_face}
    with staged_output(args.out) as out:
        np.save(out / "visible.npy", mask)
        part.save_ply(out / "mesh.ply")
        (out / "visible.json").write_text(json.dumps(summary, indent=2) + "\n")
        colors = np.where(mask[:, None], [0.20, 0.70, 0.35], [0.72, 0.72, 0.74])
        picture_from_scanner(part, scanner, config, colors, out / "visible.png",
                             title=f"{part.name}: {mask.mean():.1%} of triangles theoretically visible "
                                   f"({summary['method']}, {scanner.mode})",
                             legend=[("visible", (0.2, 0.7, 0.35)), ("not visible", (0.72, 0.72, 0.74))])
    say(f"{mask.sum()} of {part.n_triangles} triangles visible; wrote {args.out}")
    return 0


#: coverage pictures: covered, visible and not covered, not visible
COVERED_RGB, MISSED_RGB, HIDDEN_RGB = (0.20, 0.62, 0.85), (0.93, 0.55, 0.25), (0.72, 0.72, 0.74)


def _coverage_picture(part, scanner, config, covered, visible, path, title: str, names: tuple[str, str]) -> None:
    """A PNG of the part seen from the scanner, coloured covered / visible and not covered / not
    visible, the first two named by ``names``."""
    from vpp.simulation.picture import picture_from_scanner

    colors = np.select([covered[:, None], visible[:, None]], [np.array(COVERED_RGB), np.array(MISSED_RGB)],
                       np.array(HIDDEN_RGB))
    picture_from_scanner(part, scanner, config, colors, path, title=title,
                         legend=[(names[0], COVERED_RGB), (names[1], MISSED_RGB), ("not visible", HIDDEN_RGB)])


def cmd_simulate(args) -> int:
    from vpp.outdir import staged_output
    from vpp.simulation.config import ScanConfig
    from vpp.simulation.terms import load_terms
    from vpp.simulation.virtual import VirtualScanner

    say = _progress(args.quiet)
    scanner = _load_scanner(args)
    config = ScanConfig.load(args.config)
    terms = load_terms(args.terms)
    if not 0 < args.scale <= 1:
        raise VppErrorArg(f"--scale must be in (0, 1], got {args.scale}")
    part = _load_part(args, say)
    vs = VirtualScanner(scanner, terms, seed=args.seed, scale=args.scale)
    vs.check(part, config)
    say(f"simulating {scanner.name} ({scanner.mode}) at scale {args.scale:g}"
        + (f" with {', '.join(t.name for t in terms)}" if terms else " (nominal)"))
    if config.ambient_lux and not any(t.name == "ambient_light" for t in terms):
        # the nominal simulation is the dark-room model; the room's light is a physics term
        print(f"vpp simulate: note: {args.config}: ambient_lux {config.ambient_lux:g} lx is applied by the "
              "ambient_light term only; this simulation is in a dark room (add it with --terms, "
              '[{"type": "ambient_light"}])', file=sys.stderr)
    t0 = time.perf_counter()
    scan = vs.scan(part, config)
    seconds = time.perf_counter() - t0
    say(f"{len(scan.points)} points in {seconds:.1f} s")
    # where the part is seen but few points come back, say why: saturated fringes (too long an
    # exposure for a glossy face turned to the projector) or too little modulation (too short)
    seen = sum(int(np.count_nonzero(r.hits.hit)) for r in scan.cameras.values())
    if seen:
        sat = sum(int(np.count_nonzero(r.decoded.saturated & r.hits.hit)) for r in scan.cameras.values()) / seen
        if sat > 0.5:
            print(f"vpp simulate: note: {sat:.0%} of the camera pixels that see the part saturate at "
                  f"{config.exposure_us:g} µs: a shorter exposure (exposure_us) may give more of it", file=sys.stderr)
    from vpp.coverage.label import covered_triangles
    from vpp.coverage.visibility import visible

    vis = visible(part, scanner, config)
    cov = covered_triangles(part, config.to_part(scan.points))
    meta = {"terms": [t.to_dict() for t in terms], "seed": args.seed, "scale": args.scale,
            "scanner": scanner.name, "mode": scanner.mode, "seconds": seconds,
            "points": int(len(scan.points)),
            "visible_area_mm2": float(part.areas[vis].sum()),
            "covered_area_mm2": float(part.areas[cov].sum()),
            "covered_visible_area_mm2": float(part.areas[cov & vis].sum())}
    rec = scan.recording(meta)
    with staged_output(args.out) as out:
        rec.save(out, images=args.images)
        part.save_ply(out / "mesh.ply")
        np.save(out / "visible.npy", vis)
        np.save(out / "covered.npy", cov)
        frac = part.areas[cov & vis].sum() / max(part.areas[vis].sum(), 1e-300)
        _coverage_picture(part, scanner, config, cov, vis, out / "coverage.png",
                          f"{part.name}: {frac:.1%} of the visible area acquired ({len(scan.points)} points)",
                          ("acquired (point within 0.3 mm)", "visible, not acquired"))
    say(f"wrote {args.out}")
    return 0


def _scanner_mount(values: list[str] | None):
    """``--scanner-mount``: ``T_flange_scanner`` from three numbers (the scanner's origin on the
    flange, mm, its axes the flange's), sixteen (a 4x4 transform, row by row) or a JSON file
    holding a 4x4 (a list of rows, ``{"T_flange_scanner": ...}``, or a plan.json whose
    ``solver.flange_to_scanner`` gives it). None: the default mount."""
    if not values:
        return None
    src = "--scanner-mount"
    if len(values) == 1 and not _is_number(values[0]):
        path = Path(values[0])
        src = f"{path}"
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise VppErrorArg(f"{path}: no such file (--scanner-mount)") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise VppErrorArg(f"{path}: not readable as JSON ({exc}) (--scanner-mount)") from None
        if isinstance(data, dict):
            data = data.get("T_flange_scanner", (data.get("solver") or {}).get("flange_to_scanner"))
        try:
            T = np.array(data, float)
        except (TypeError, ValueError):
            T = np.zeros(0)
        if T.shape != (4, 4):
            raise VppErrorArg(f"{path}: --scanner-mount needs a 4x4 transform (a list of 4 rows, "
                              f"'T_flange_scanner', or a plan.json's solver.flange_to_scanner)")
    else:
        if not all(_is_number(v) for v in values) or len(values) not in (3, 16):
            raise VppErrorArg("--scanner-mount takes X Y Z (mm), 16 numbers (a 4x4 transform, row by row) or a "
                              f"JSON file, got {' '.join(values)}")
        nums = [float(v) for v in values]
        T = np.eye(4)
        if len(nums) == 3:
            T[:3, 3] = nums
        else:
            T = np.array(nums).reshape(4, 4)
    if not np.all(np.isfinite(T)):
        raise VppErrorArg(f"{src}: the scanner mount has NaN or infinite entries")
    from vpp.planning.reach import RIGID, is_rigid

    if not is_rigid(T):
        raise VppErrorArg(f"{src}: the scanner mount is not a rigid transform ({RIGID})")
    return T


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def cmd_plan(args) -> int:
    from vpp.planning.plan import file_hash, plan
    from vpp.planning.report import write_plan
    from vpp.planning.roi import load_roi

    say = _progress(args.quiet)
    # the options first: a wrong one is refused before any work
    from vpp.planning.plan import OPTION_MINIMA, check_options

    check_options({k: getattr(args, k) for k in (*OPTION_MINIMA, "scale", "robust_margin", "min_headroom")},
                  name=lambda k: "--" + k.replace("_", "-"), error=ConfigError)
    if not (np.all(np.isfinite(args.part_in_base or [0.0])) and math.isfinite(args.part_yaw)):
        raise VppErrorArg(f"--part-in-base and --part-yaw must be finite numbers, got "
                          f"{' '.join(map(str, args.part_in_base or ['(default)']))} and {args.part_yaw}")
    if args.scanner_mount and args.no_robot:
        raise ConfigError("--scanner-mount places the scanner on the robot's flange: drop --no-robot")
    if (args.setups > 1 or args.part_up == "auto") and args.no_robot:
        raise ConfigError("--setups and --part-up auto need the robot cell (the part is placed on the table in "
                          "it): drop --no-robot")
    mount = _scanner_mount(args.scanner_mount)
    scanner = _load_scanner(args)
    part = _load_part(args, say)
    roi = load_roi(args.roi, part)
    robot = None
    if not args.no_robot:
        from vpp.planning.reach import Robot, default_placement, part_placement

        up = "+z" if args.part_up == "auto" else args.part_up
        if args.part_in_base:
            T = part_placement(args.part_in_base, up, args.part_yaw)
        else:                              # on the table, whatever the CAD origin
            T = default_placement(part.vertices, up, args.part_yaw)
            if abs(T[2, 3]) > 0.01:
                say(f"the part rests on the table: its origin {T[2, 3]:.1f} mm above it "
                    "(--part-in-base X Y Z places the origin itself)")
        robot = Robot(part_in_base=T, flange_to_scanner=mount)
    predictor = None
    if args.coverage == "learned":
        from vpp.coverage.predict import load_predictor

        predictor = load_predictor(args.model)
    from vpp.coverage.predict import model_file

    inputs = {"part": file_hash(args.part), "roi": file_hash(args.roi), "scanner": file_hash(args.scanner),
              "model": file_hash(model_file(args.model)) if args.coverage == "learned" and args.model else None}
    # the candidates' exposures (generate_candidates checks them against the scanner's range)
    candidate_options = {}
    if args.exposures is not None:
        candidate_options["exposures_us"] = tuple(sorted(set(float(e) for e in args.exposures)))
    if args.cap_views is not None:
        candidate_options["n_cap"] = int(args.cap_views)
    candidate_options = candidate_options or None
    from vpp.simulation.terms import load_terms

    terms = load_terms(args.terms)
    inputs["terms"] = file_hash(args.terms)
    cache_dir = None
    if args.robust and not args.no_cache:
        from vpp.planning.whatif import default_cache_dir

        cache_dir = args.cache or default_cache_dir()
    options = dict(coverage=args.coverage, max_poses=args.max_poses, seed=args.seed,
                   redundancy=args.redundancy, terms=terms, robust=args.robust, shortlist=args.shortlist,
                   margin=not args.no_margin, min_headroom=args.min_headroom,
                   exposures_per_pose=args.exposures_per_pose, robust_margin=args.robust_margin,
                   holdout=args.holdout if args.robust else 0, cache_dir=cache_dir,
                   refine=args.refine, time_limit_s=args.time_limit, scale=args.scale,
                   predictor=predictor, progress=say, inputs=inputs, workers=args.workers,
                   leave_one_out=not args.no_leave_one_out, learned_objective=args.learned_objective,
                   learned_union=args.learned_union, learned_setups=args.learned_setups,
                   candidate_options=candidate_options)
    if args.setups > 1 or args.part_up == "auto":
        from vpp.planning.setups import plan_setups

        result = plan_setups(part, roi, scanner, robot=robot, max_setups=args.setups,
                             choose_first=args.part_up == "auto", **options)
    else:
        result = plan(part, roi, scanner, robot=robot, **options)
    write_plan(args.out, part, scanner, result, roi.mask(part))
    import re

    warned = [re.sub(r"^setup \d+: ", "", w) for w in result.solver.get("warnings", [])]
    for spec in result.specs:
        line = f"{spec['name']}: {spec['status']}" + (f" (setup {spec['setup']})" if "setup" in spec else "")
        reason = spec.get("reason", "")
        for w in warned:          # a plan-wide warning is said once, at the end, not on every spec
            reason = reason.replace(f"; {w}", "")
        if reason:
            line += f" ({reason})"
        print(line)
    robot_poses = result.robot_poses
    n_setups = f" in {len(result.setup_plans)} setups" if result.setup_plans else ""
    print(f"{robot_poses} poses{n_setups}" + (f" ({len(result.poses)} scans)" if robot_poses != len(result.poses) else "")
          + f"; wrote {args.out}/plan.json and report.html"
          + (f", and each setup's in {args.out}/setup-N/" if result.setup_plans else ""))
    if result.ok and result.solver.get("warnings") and args.quiet:
        for w in result.solver["warnings"]:        # (said with the progress otherwise)
            print(f"vpp plan: warning: {w}", file=sys.stderr)
    if not result.ok:
        hint = ""
        # a face that the reachable poses do not even see (on the table, turned away) may be seen
        # from another placement; one they see but the model does not acquire would not be
        unseen = result.solver.get("unreachable_faces", {})
        hidden = [f for f, v in unseen.items() if v["visible"] + 1e-9 < v["required"]]
        if args.setups == 1 and robot is not None and hidden:
            shown = hidden[:8]
            hint = ("; the reachable poses of this placement see less of face"
                    + ("s " if len(hidden) > 1 else " ")
                    + ", ".join(f"{f} ({unseen[f]['visible']:.0%} of it, {unseen[f]['required']:.0%} required)"
                                for f in shown)
                    + (f" and {len(hidden) - len(shown)} more" if len(hidden) > len(shown) else "")
                    + " than required: another placement may see more (--setups 2), unless the face is inside "
                    "a hole too deep or narrow for any pose to see it")
        if robot is not None and result.candidates == 0:
            # nothing reachable at all: the placement, not the ROI, is the cause
            d = float(np.linalg.norm(robot.T_base_part[:2, 3]))
            why = result.solver.get("unreachable_poses") or {}
            if why.get("part"):
                # in reach, but the arm would pass through the part (vpp.planning.reach.links_clear_of)
                hint = (f"; no candidate pose is reachable by the robot: {why['part']} of the "
                        f"{sum(why.values())} candidate poses are within its reach but every solution puts the "
                        "arm's links (shoulder, upper arm, elbow, forearm or wrist housings) through the part"
                        + (", the others are out of reach or put the arm into the table"
                           if why["part"] < sum(why.values()) else "")
                        + f"; the part stands {d:.0f} mm "
                        "from the base axis: place it elsewhere or turn it (--part-in-base X Y Z, --part-yaw DEG, "
                        "--part-up AXIS)")
            else:
                hint = (f"; no candidate pose is reachable by the robot: the part stands {d:.0f} mm from its base "
                        f"axis (a UR5e reaches about 850 mm): place it nearer (--part-in-base X Y Z; default 500 0 0)")
        extra = sum(int(p.solver.get("best_effort_poses", 0)) for p in (result.setup_plans or [result]))
        if extra:
            hint += (f"; {extra} of the {result.robot_poses} poses only add to faces that cannot be met (a plan "
                     "without them: --max-poses, per setup)")
        if result.solver.get("warnings"):
            hint += "; " + "; ".join(result.solver["warnings"])
        print(f"vpp plan: error: {args.roi}: not every specification can be met (see above){hint}", file=sys.stderr)
        return 2
    return 0


def cmd_roi(args) -> int:
    from vpp.planning.pmi import main_roi

    if args.out:
        from vpp.outdir import staged_output

        out = Path(args.out)
        with staged_output(out.parent if str(out.parent) else Path(".")) as stage:
            main_roi(args.part, stage / out.name, sys.stderr)
    else:
        main_roi(args.part, None, sys.stderr)
    return 0


def cmd_dataset(args) -> int:
    from vpp.coverage.dataset import build_dataset

    say = _progress(args.quiet)
    scanner = _load_scanner(args)
    for p in args.parts:
        if not Path(p).is_file():
            raise VppErrorArg(f"{p}: file not found")
    terms = None
    if args.terms:
        from vpp.simulation.terms import load_terms

        terms = load_terms(args.terms)
        if not terms:
            raise VppErrorArg(f"{args.terms}: no physics term in it (the nominal simulation is in every scan already)")
    if args.recordings:
        from vpp.coverage.dataset import recordings_dataset
        from vpp.outdir import staged_output

        if len(args.parts) != 1:
            raise VppErrorArg("vpp dataset --recordings: name the one part the recordings are of")
        from vpp.diagnosis import load_recordings

        recordings = load_recordings(args.recordings, notes=_note)
        out = Path(args.out)
        if out.exists():  # resuming: finished files are kept, a failure leaves none half-written
            files = recordings_dataset(args.parts[0], recordings, out, scanner, seed=args.seed, scale=args.scale,
                                       edge_length=args.edge_length, terms=terms, progress=say)
        else:  # a new folder appears only whole
            with staged_output(out) as stage:
                files = recordings_dataset(args.parts[0], recordings, stage, scanner, seed=args.seed,
                                           scale=args.scale, edge_length=args.edge_length, terms=terms, progress=say)
        print(f"{len(files)} scans of recordings in {args.out}")
        return 0
    files = build_dataset(args.parts, args.out, scanner, n_poses=args.poses, exposures_us=args.exposures,
                          seed=args.seed, scale=args.scale, edge_length=args.edge_length,
                          workers=args.workers, one_setup=args.one_setup, terms=terms, progress=say)
    print(f"{len(files)} scans in {args.out}")
    return 0


def _scan_files(folders) -> list[str]:
    files = []
    for f in folders:
        p = Path(f)
        if p.is_file():
            files.append(str(p))
        elif not p.exists():
            raise VppErrorArg(f"{p}: not found")
        else:
            found = sorted(p.glob("**/scan_*.npz"))
            if not found:
                hint = ("; it holds recordings: make a dataset of them first (vpp dataset PART --recordings "
                        f"{p} --out DATASET)" if any(p.glob("**/points.ply")) else "")
                raise VppErrorArg(f"{p}: no scan files (scan_*.npz) in this dataset folder{hint}")
            files += [str(x) for x in found if ".partial" not in x.name]
    return files


def cmd_train(args) -> int:
    from vpp.coverage.train import train

    say = _progress(args.quiet)
    if not args.nominal_scale > 0:
        raise ConfigError(f"--nominal-scale must be > 0, got {args.nominal_scale}")
    if args.decode != "nominal" and args.group != 6:
        raise VppErrorArg(f"--decode {args.decode} is what --group 6 reads; group {args.group} reads no decoding")
    files = _scan_files(args.datasets)
    val = _scan_files(args.val) if args.val else None
    out = Path(args.out)
    hist = train(files, out, val, model_type=args.type, m=args.m, depth=args.depth, voxel_size=args.voxel_size,
                 group=args.group, epochs=args.epochs, lr=args.lr, batch=args.batch, patience=args.patience,
                 seed=args.seed, calibrate=args.calibrate_threshold, centre_points=args.centre_points,
                 nominal_scale=args.nominal_scale, decode=args.decode, progress=say)
    out.with_suffix(".history.json").write_text(json.dumps(hist, indent=2) + "\n")
    print(f"best validation Fβ {hist['best_val_fbeta']:.3f} at epoch {hist['best_epoch']}; wrote {out}")
    if hist["best_val_fbeta"] < 0.1:
        print(f"vpp train: note: a validation Fβ of {hist['best_val_fbeta']:.3f} is a model that predicts almost "
              "nothing covered: train on more scans, longer (--epochs, --patience), or with a larger --lr (the "
              "paper's 1e-4 is the default; the shipped model was trained at 1e-3)", file=sys.stderr)
    return 0


def cmd_calibrate(args) -> int:
    from vpp.coverage.predict import model_file
    from vpp.coverage.train import calibrate_checkpoint

    say = _progress(args.quiet)
    model = model_file(args.model)
    if model is None:
        raise VppErrorArg("no model shipped in this installation: give one with --model")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        if not args.datasets and not args.keep_spread:
            raise VppErrorArg("calibrate: give the datasets to fit ρ on (each scan its own setup), or "
                              "--keep-map --keep-spread --one-setup DATASET to fit the correlation between exposures only")
        got = calibrate_checkpoint(model, _scan_files(args.datasets), out, keep_map=args.keep_map,
                                   one_setup_files=_scan_files(args.one_setup) if args.one_setup else None,
                                   progress=say, keep_spread=args.keep_spread)
    except ValueError as e:
        raise VppErrorArg(f"{model}: {e}") from None
    sp = got["setup_spread"]
    if "exposure_correlation" in sp:
        ec = sp["exposure_correlation"]
        print("between two exposures of one pose: correlation " + ", ".join(
            f"{v:.2f} at {d} stop(s) ({ec['pairs'][d]} pairs)" for d, v in ec["stops"].items()))
    print(f"setup spread ρ = {sp['rho']:.2f} ({sp['faces']} faces of {sp['scans']} scans)"
          + (f", shared between poses κ = {sp['kappa']:.2f}" if "kappa" in sp else
             ": no κ (give scans of one setup with --one-setup for the planner's --learned-objective setups)"))
    print("quantile of the setup | faces below its share: target | with the spread | without")
    for lv, b, b0 in zip(sp["levels"], sp["below"], sp["below_without_spread"]):
        print(f"{lv:21.2f} | {1 - lv:29.2f} | {b:15.3f} | {b0:.3f}")
    print(f"wrote {out}")
    return 0


def cmd_evaluate(args) -> int:
    from vpp.coverage.train import evaluate, format_table, save_report

    say = _progress(args.quiet)
    model = None
    if not args.no_model:
        from vpp.coverage.predict import model_file

        model = model_file(args.model)
        if model is None:
            say("no model shipped in this installation: the baselines only")
    report = evaluate(model, _scan_files(args.datasets),
                      gbt_train_files=_scan_files(args.gbt_train) if args.gbt_train else None, progress=say)
    print(format_table(report))
    if args.out:
        save_report(report, args.out)
    return 0


def cmd_predict(args) -> int:
    from vpp.coverage.predict import _load, nominal_decoded, predict, prediction_summary, saturated_triangles
    from vpp.outdir import staged_output
    from vpp.simulation.config import ScanConfig

    say = _progress(args.quiet)
    scanner = _load_scanner(args)
    config = ScanConfig.load(args.config)
    ck = _load(args.model)
    part = _load_part(args, say)
    from vpp.simulation.virtual import VirtualScanner

    VirtualScanner(scanner).check(part, config)      # the part in the measurement volume, as simulate asks
    vis, prob, cov = predict(part, scanner, config, ck, args.seed)
    saturated = np.zeros(part.n_triangles, bool)
    saturated[vis] = saturated_triangles(part, scanner, config, np.flatnonzero(vis), args.seed)
    # the nominal simulation of the same pose, beside the model: what the dark-room scanner decodes
    nominal = np.zeros(part.n_triangles, bool)
    if vis.any():
        nominal[vis] = nominal_decoded(part, scanner, config, [config.exposure_us], np.flatnonzero(vis), args.seed)[0] > 0
    threshold = float(ck.meta.get("threshold", 0.5))
    summary = prediction_summary(part, config, vis, prob, cov, saturated, str(args.model or "shipped"), threshold,
                                 nominal)
    with staged_output(args.out) as out:
        np.save(out / "visible.npy", vis)
        np.save(out / "covered.npy", cov)
        np.save(out / "probability.npy", prob.astype(np.float32))
        part.save_ply(out / "mesh.ply")
        (out / "prediction.json").write_text(json.dumps(summary, indent=2) + "\n")
        _coverage_picture(part, scanner, config, cov, vis, out / "coverage.png",
                          f"{part.name}: {summary['predicted_covered_share']:.1%} of the visible area predicted "
                          f"covered at {config.exposure_us:g} us ({summary['model']} model)",
                          ("predicted covered", "visible, predicted not covered"))
    for note in summary["notes"]:
        print(f"note: {note}", file=sys.stderr)
    say(f"{cov.sum()} of {vis.sum()} visible triangles predicted covered "
        f"({summary['predicted_covered_share']:.1%} of the visible area); wrote {args.out}")
    return 0


def cmd_check(args) -> int:
    from vpp.outdir import staged_output
    from vpp.planning.check import check_recordings, write_check
    from vpp.planning.plan import faces_text
    from vpp.planning.roi import load_roi
    from vpp.simulation.jsonio import load_json
    from vpp.simulation.recording import load_recordings

    say = _progress(args.quiet)
    scanner = _load_scanner(args)
    recordings = load_recordings(args.recordings, notes=_note)
    plan = None
    if args.plan:
        plan = load_json(args.plan, ConfigError)
        if not isinstance(plan, dict) or not isinstance(plan.get("specs", []), list):
            raise ConfigError(f"{args.plan}: not a plan.json (an object with 'poses' and 'specs')")
    part = _load_part(args, say)
    roi = load_roi(args.roi, part) if args.roi else None
    result = check_recordings(part, scanner, recordings, roi, plan, progress=say)   # (load_recordings gave ≥ 1)
    with staged_output(args.out) as out:
        write_check(out, part, scanner, result, recordings)
    for note in result.notes:
        _note(note)
    for s in result.specs:
        # the short faces (all of them when the spec is met: the margin), the first eight
        shown = s["short"] or s["faces"]
        faces = ", ".join(f"face {f} {s['acquired'][str(f)]:.0%}" for f in shown[:8]) + (" …" if len(shown) > 8 else "")
        line = (f"{s['name']}: {s['status']} ("
                + (f"{len(s['short'])} of {len(s['faces'])} faces short: " if s["short"] and len(s["faces"]) > 1 else "")
                + f"{faces}; {s['required_coverage']:.0%} required)")
        if s.get("promised"):
            line += f"; the plan's {result.coverage_model} model predicted enough of " + faces_text(s["promised"], 8)
        print(line)
    if result.first_time_right is None:
        print(f"{len(recordings)} recordings; no roi.json: every face's acquired share in {args.out}/check.json")
        return 0
    verdict = ("first time right" if result.first_time_right else
               f"not first time right: scan again {faces_text(result.short_faces, 20)}")
    print(f"{verdict}; wrote {args.out}/check.json and acquired.png")
    return 0 if result.first_time_right else 2


def cmd_diagnose(args) -> int:
    from vpp.diagnosis.diagnose import diagnose
    from vpp.outdir import staged_output
    from vpp.diagnosis import load_recordings

    say = _progress(args.quiet)
    scanner = _load_scanner(args)
    recordings = load_recordings(args.recordings, notes=_note)
    for r in recordings:
        if len(r.points) == 0:
            _note(f"{r.source}: points.ply holds no point: compared as a scan that acquired nothing (a glossy "
                  "part at the wrong exposure); leave the folder out if the file is a failed export")
    part = _load_part(args, say)
    with staged_output(args.out) as out:
        result = diagnose(part, scanner, recordings, out_dir=out, seed=args.seed, scale=args.scale, progress=say)
    effect = getattr(result, "effect", None)
    print(f"effect: {effect}; wrote {args.out}/diagnosis.json and report.html")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vpp", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="faces, areas, bounding box and units of a part")
    _add_part_args(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("visible", help="theoretical visibility of a part from one scan configuration")
    _add_part_args(p)
    _add_scanner_arg(p)
    p.add_argument("--config", required=True, help="config.json (scanner pose and exposure)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--hpr", action="store_true", help="Hidden Point Removal baseline instead of Embree")
    p.set_defaults(func=cmd_visible)

    p = sub.add_parser("simulate", help="simulate a scan: camera images, decoding, point cloud")
    _add_part_args(p)
    _add_scanner_arg(p)
    p.add_argument("--config", required=True, help="config.json (scanner pose and exposure)")
    p.add_argument("--terms", default=None, help="terms.json: physics terms to switch on (default: nominal)")
    p.add_argument("--images", action="store_true", help="also write the camera images (left_NN.png, right_NN.png)")
    p.add_argument("--scale", type=float, default=1.0, help="camera resolution factor for quick looks (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of noise and Monte-Carlo draws (default 0)")
    p.add_argument("--out", required=True, help="output recording folder")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("plan", help="plan the scans that cover a roi.json's specifications")
    _add_part_args(p)
    _add_scanner_arg(p)
    p.add_argument("--roi", required=True, help="roi.json (GPS specifications and their faces)")
    p.add_argument("--coverage", choices=("fov", "simulated", "learned"), default="simulated",
                   help="coverage model the planner optimises (default: simulated)")
    p.add_argument("--model", default=None, help="learned model checkpoint, or the name of a shipped one "
                   "(scpnet_cpu, the default; scpnet_cpu_ir, inter-reflection-aware)")
    p.add_argument("--learned-objective", choices=("threshold", "expected", "setups"), default="threshold",
                   help="with --coverage learned: count the union of the model's thresholded predictions "
                        "(default), each face's expected coverage from its calibrated probabilities "
                        "(slower set cover), or its coverage in each of --learned-setups setups sampled "
                        "from them and the model's fitted setup spread (vpp calibrate)")
    p.add_argument("--learned-setups", type=int, default=None, metavar="S",
                   help="with --learned-objective setups: every requirement met in each of S sampled "
                        "setups (default 10)")
    p.add_argument("--learned-union", choices=("independent", "comonotone"), default="independent",
                   help="expected coverage of several scans: their outcomes independent (default), or "
                        "going together (each triangle's highest probability: more cautious)")
    p.add_argument("--max-poses", type=int, default=None, help="at most this many poses")
    p.add_argument("--refine", action="store_true", help="nlopt refinement of the chosen poses (slower)")
    p.add_argument("--terms", default=None,
                   help="terms.json: physics terms switched on in the simulated coverage model "
                        "(e.g. what vpp diagnose found)")
    p.add_argument("--redundancy", type=int, default=1, metavar="K",
                   help="each counted ROI triangle must be covered by K chosen poses (or by every "
                        "candidate that covers it): a margin against what the model misses (default 1)")
    p.add_argument("--no-margin", action="store_true",
                   help="keep the set cover's own plan: by default, of the plans with the fewest poses, the one "
                        "whose weakest face keeps the most headroom above its requirement")
    p.add_argument("--min-headroom", type=float, default=0.0, metavar="H",
                   help="each face also seen on its requirement plus this share of its headroom (what every "
                        "candidate sees above the requirement), e.g. 0.3: more poses, fewer short faces when "
                        "the scans fall short of the model (default 0)")
    p.add_argument("--robust", type=int, default=0, metavar="K",
                   help="also meet every requirement under K what-if setups of the part, room and optics "
                        "(full-physics scans of the short-listed views; slower; default 0: off)")
    p.add_argument("--shortlist", type=int, default=24, metavar="N",
                   help="views simulated under the what-if setups of --robust (default 24)")
    p.add_argument("--robust-margin", type=float, default=0.0, metavar="FRACTION",
                   help="under --robust (each what-if setup) or --learned-objective setups (each sampled "
                        "setup), each setup must give each face its requirement plus this (e.g. 0.05; capped "
                        "at what the setup allows; default 0)")
    p.add_argument("--holdout", type=int, default=0, metavar="M",
                   help="under --robust, check the plan on M more what-if setups it was not made with: "
                        "its first-time-right estimate (default 0)")
    p.add_argument("--no-leave-one-out", action="store_true",
                   help="under --robust, skip the leave-one-setup-out estimate of the first-time-right rate "
                        "(K more set covers, minutes on large instances)")
    p.add_argument("--cache", default=None, metavar="DIR",
                   help="keep the what-if scans of --robust there and reuse them in later plans "
                        "(default $VPP_CACHE, else ~/.cache/vpp)")
    p.add_argument("--no-cache", action="store_true", help="scan every what-if setup afresh, keep nothing")
    p.add_argument("--exposures-per-pose", type=int, default=1, metavar="N",
                   help="let one robot pose take up to N exposures (the scanner's multiple-exposure mode; "
                        "the plan then minimises robot poses; default 1: it minimises scans, and a pose "
                        "may be scanned at two exposures as two scans)")
    p.add_argument("--exposures", type=float, nargs="+", default=None, metavar="US",
                   help="the candidates' exposures, µs (default 250 1000 4000 16000; FOV-only: the scanner's "
                        "default exposure)")
    p.add_argument("--cap-views", type=int, default=None, metavar="N",
                   help="candidate views on the sphere cap around the ROI, each at two standoffs and two "
                        "rolls (default 30; more: a denser search, a slower plan)")
    p.add_argument("--time-limit", type=float, default=60.0, help="ILP time limit, s (default 60)")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="processes for the simulated or learned coverage matrix and the what-if scans "
                        "(the same plan as one; default 1)")
    p.add_argument("--scale", type=float, default=SIMULATED_SCALE,
                   help=f"camera resolution of the simulated model (default {SIMULATED_SCALE})")
    p.add_argument("--no-robot", action="store_true", help="skip the UR5e reachability check")
    p.add_argument("--part-in-base", type=float, nargs=3, metavar=("X", "Y", "Z"), default=None,
                   help="part origin in the robot base frame, mm (default: 500 0, its lowest point on the "
                        "table, z = 0)")
    p.add_argument("--part-up", choices=("+x", "-x", "+y", "-y", "+z", "-z", "auto"), default="+z",
                   help="the part axis that points up in the cell: the part laid on another face "
                        "(default +z: as in the CAD; auto: the placement whose reachable poses can see "
                        "the most specs, of the six axes up, each at four quarter turns)")
    p.add_argument("--scanner-mount", nargs="+", default=None, metavar="X",
                   help="the scanner on the robot's flange, T_flange_scanner: X Y Z (mm, the scanner's axes "
                        "the flange's), 16 numbers (a 4x4 transform, row by row), or a JSON file (a 4x4, "
                        "{\"T_flange_scanner\": ...}, or a plan.json: its solver.flange_to_scanner); "
                        "default 0 0 140: the housing's back on a 10 mm plate on the flange face")
    p.add_argument("--part-yaw", type=float, default=0.0, metavar="DEG",
                   help="the part turned about the vertical by DEG, to show the robot another side (default 0)")
    p.add_argument("--setups", type=int, default=1, metavar="N",
                   help="plan up to N setups: the specs the part as placed leaves unmet (a face on the table, "
                        "or facing away) planned with the part laid on another face, chosen by what its "
                        "reachable poses can see; plan.json holds every setup's poses, setup-K/ each one's "
                        "own plan (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output folder (plan.json, report.html, pictures)")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("dataset", help="scans of parts on the reality twin: features and labels")
    p.add_argument("parts", nargs="+", help="parts (STEP or mesh)")
    _add_scanner_arg(p)
    p.add_argument("--out", required=True, help="dataset folder (resumable: finished scans are kept)")
    p.add_argument("--recordings", default=None, metavar="DIR",
                   help="instead of the twin's scans: recordings made elsewhere (a recording folder or a "
                        "folder of them, config.json + points.ply each) of the one PART, labelled (ICP, "
                        "ε_d) with their features and baselines, for vpp evaluate")
    p.add_argument("--poses", type=int, default=24, help="poses on the sphere cap per part (default 24)")
    p.add_argument("--exposures", type=float, nargs="+", default=[250.0, 1000.0, 4000.0, 16000.0], help="µs")
    p.add_argument("--scale", type=float, default=0.5, help="camera resolution of the twin's scans")
    p.add_argument("--edge-length", type=float, default=1.0, help="meshing edge length, mm (default 1)")
    p.add_argument("--workers", type=int, default=1, help="parallel processes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--one-setup", action="store_true",
                   help="one twin setup per part (materials, tool marks, fixtures, room, optics shared by its "
                        "scans, as when one physical part is scanned); default: each scan draws its own")
    p.add_argument("--terms", default=None, metavar="F",
                   help="terms.json: each scan also carries what the simulation with these physics terms "
                        "decodes (a baseline in vpp evaluate, the input of vpp train --group 6 --decode "
                        "simulated); added to the finished scans of a dataset made without")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_dataset)

    p = sub.add_parser("train", help="train 3DSCP-Net (or the U-Net baseline) on datasets")
    p.add_argument("datasets", nargs="+", help="dataset folders or scan files")
    p.add_argument("--val", nargs="+", default=None, help="validation scans (default: 20 %% of the training ones)")
    p.add_argument("--out", required=True, help="model checkpoint to write")
    p.add_argument("--type", choices=("scpnet", "unet_coords"), default="scpnet")
    p.add_argument("--m", type=int, default=8, help="base width m (paper: 80; CPU default 8)")
    p.add_argument("--depth", type=int, default=4, help="levels D (paper: 5)")
    p.add_argument("--voxel-size", type=float, default=0.28, help="V_s, mm (paper 0.28)")
    p.add_argument("--group", type=int, choices=(1, 2, 3, 4, 5, 6), default=5,
                   help="feature group: 1-4 the paper's ablations, 5 its 54 features (default), 6 the 54 and "
                        "what the nominal simulation decodes (prediction then simulates each pose once more)")
    p.add_argument("--nominal-scale", type=float, default=0.25,
                   help="group 6: the image scale of the training scans' nominal simulation (their vpp dataset "
                        "--scale), at which prediction simulates (default 0.25)")
    p.add_argument("--decode", choices=("nominal", "simulated"), default="nominal",
                   help="group 6: the nominal simulation's decoding (default), or the scans' simulated one (vpp "
                        "dataset --terms; the model keeps the terms and prediction simulates with them)")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate (paper 1e-4)")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--patience", type=int, default=5, help="early stopping patience, epochs")
    p.add_argument("--calibrate-threshold", action="store_true",
                   help="choose the decision threshold on the validation scans (default 0.5)")
    p.add_argument("--centre-points", action="store_true",
                   help="barycentres relative to each scan's mean position, not in the part's own frame "
                        "(default: the paper's features as they are)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("calibrate", help="fit a model's probability map and setup spread on scans it was not "
                                         "trained on (for the planner's expected and setups objectives)")
    p.add_argument("datasets", nargs="*", help="dataset folders or scan files, each scan its own setup")
    p.add_argument("--model", default=None, help="model checkpoint, or the name of a shipped one (default scpnet_cpu; "
                   "scpnet_cpu_ir)")
    p.add_argument("--out", required=True, help="calibrated checkpoint to write")
    p.add_argument("--keep-spread", action="store_true",
                   help="with --keep-map: keep the checkpoint's ρ and κ too, and fit only the correlation "
                        "between exposures of one pose on the --one-setup scans (no datasets needed)")
    p.add_argument("--keep-map", action="store_true",
                   help="keep the checkpoint's probability map, fit the setup spread only")
    p.add_argument("--one-setup", nargs="+", default=None,
                   help="datasets made with vpp dataset --one-setup: the share of a face's setup that its "
                        "scans from other poses have in common (κ), and the correlation between exposures of one pose")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("evaluate", help="Table 3/4-style report of a model and the baselines")
    p.add_argument("datasets", nargs="+", help="test dataset folders or scan files")
    p.add_argument("--model", default=None, help="model checkpoint, or the name of a shipped one (default scpnet_cpu; "
                   "scpnet_cpu_ir)")
    p.add_argument("--no-model", action="store_true", help="the baselines only")
    p.add_argument("--gbt-train", nargs="+", default=None, help="training scans for the gradient-boosting baseline")
    p.add_argument("--out", default=None, help="write the report as JSON")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("predict", help="predicted coverage of a part from one configuration")
    _add_part_args(p)
    _add_scanner_arg(p)
    p.add_argument("--config", required=True)
    p.add_argument("--model", default=None, help="model checkpoint, or the name of a shipped one (default scpnet_cpu; "
                   "scpnet_cpu_ir)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_predict)

    p = sub.add_parser("check", help="what recorded scans acquired of a roi.json's specifications (a plan's "
                                     "execution checked)")
    _add_part_args(p)
    _add_scanner_arg(p)
    p.add_argument("--recordings", required=True,
                   help="a recording folder (config.json, points.ply), or a folder of them")
    p.add_argument("--roi", default=None, help="roi.json (default: every face reported, nothing to meet)")
    p.add_argument("--plan", default=None, help="the plan.json the recordings executed: its predictions "
                                                "beside what was acquired")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("diagnose", help="locate and explain where recordings differ from the simulation")
    _add_part_args(p)
    _add_scanner_arg(p)
    p.add_argument("--recordings", required=True, help="a recording folder, or a folder of recording folders")
    p.add_argument("--scale", type=float, default=0.25,
                   help="camera resolution of the re-simulations (recordings of a finer camera are thinned "
                        "to their point density)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_diagnose)

    p = sub.add_parser("roi", help="roi.json from a STEP AP242 file's semantic PMI")
    p.add_argument("part", help="STEP AP242 file with semantic PMI")
    p.add_argument("-q", "--quiet", action="store_true")
    p.add_argument("--out", default=None, help="write roi.json here (default: stdout)")
    p.set_defaults(func=cmd_roi)
    return parser


#: the commands whose ``--out`` is a file (the others write a folder)
FILE_OUTPUTS = ("roi", "train", "calibrate", "evaluate")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if getattr(args, "out", None):
            from vpp.outdir import check_out

            # refused before any work: a file where the output folder goes, or the other way round
            check_out(args.out, folder=args.command not in FILE_OUTPUTS)
        return args.func(args)
    except VppError as exc:
        print(f"vpp {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vpp {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
