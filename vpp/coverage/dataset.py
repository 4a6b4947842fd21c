"""Datasets for learned coverage: the paper's acquisition protocol (§4.2) on the reality twin.

For each part: poses from a uniform (Fibonacci) sampling of a sphere cap centred on the part,
at the middle of the measurement range, looking at the part's centre, with the views whose scanner
body collides with the part or the table, or whose tilt exceeds the cap, dropped; several exposures
per pose. For each scan:

- the *features* of the theoretically visible triangles from the nominal simulation
  (:func:`vpp.coverage.features.features`: F_point, F_scan, F_light, 54 values);
- the *reality* recording from the reality twin (:class:`vpp.simulation.twin.RealityTwin`, its
  nuisance drawn from the scan's seed) and its labels (ICP, then ε_d = 0.3 mm, paper eq. 2);
- the baselines' per-triangle answers that need the scene: HPR and the nominal simulation's own
  coverage;
- with ``terms`` (``vpp dataset --terms F``), what the simulation with those physics terms
  switched on decodes (``simulated``, e.g. the nominal scanner with inter-reflection): a baseline
  of its own and the input of a ``vpp train --group 6 --decode simulated`` model. A re-run with
  ``--terms`` adds it to the finished scans that lack it, without making them again.

One compressed ``.npz`` per scan (``<part>/scan_PPP_E.npz``): written to a temporary name and
renamed, so that an interrupted run never leaves a half-written scan and a re-run skips finished
ones. Scans run in parallel processes; every random draw is seeded from (seed, part, pose,
exposure), so the dataset does not depend on the number of workers.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from vpp.errors import ConfigError, RecordingError
from vpp.simulation.config import ScanConfig, look_at
from vpp.simulation.part import Part, load_part
from vpp.simulation.scanner import Scanner

#: Exposures of the protocol (µs): a factor 4 apart across the preset's range (glossy metal needs
#: short ones facing the scanner and long ones at a tilt).
EXPOSURES_US = (250.0, 1000.0, 4000.0, 16000.0)


def acquisition_poses(part: Part, scanner: Scanner, n_poses: int, cap_deg: float = 60.0,
                      standoff_mm: float | None = None) -> list[np.ndarray]:
    """T_part_scanner of the protocol's poses (collisions and tilts beyond the cap dropped)."""
    from vpp.planning.candidates import body_collides, fibonacci_cap

    centre = part.bounds.mean(axis=0)
    s = standoff_mm or scanner.measurement_volume.middle
    poses = []
    for d in fibonacci_cap(n_poses, cap_deg):
        T = look_at(centre + s * d, centre)
        if not body_collides(part, T, table_z=float(part.bounds[0, 2])):
            poses.append(T)
    return poses


def scan_seed(seed: int, part_name: str, pose: int, exposure: int) -> int:
    """A stable 32-bit seed for one scan."""
    h = hashlib.sha256(f"{seed}/{part_name}/{pose}/{exposure}".encode()).digest()
    return int.from_bytes(h[:4], "little")


def make_scan(part: Part, scanner: Scanner, config: ScanConfig, seed: int, scale: float = 0.5,
              setup_seed: int | None = None, terms: list[dict] | None = None) -> dict:
    """Features, labels and baselines of one scan (arrays over the visible triangles); with
    ``setup_seed`` the twin's setup comes from it (``RealityTwin(setup_seed=...)``); with
    ``terms`` also :func:`simulated_arrays`."""
    from vpp.simulation.twin import RealityTwin

    twin = RealityTwin(scanner, seed=seed, scale=scale, setup_seed=setup_seed)
    rec = twin.scan(part, config).recording(twin.describe())
    return scan_of_recording(part, scanner, rec, seed, scale, {"twin": twin.describe()}, strict=False, terms=terms)


def simulated_arrays(part: Part, scanner: Scanner, config: ScanConfig, triangles: np.ndarray, terms: list[dict],
                     seed: int, scale: float) -> dict:
    """``simulated``: (N,) bool, where the virtual scanner with ``terms`` switched on (nominal
    materials, the sensor's noise, images at ``scale``, seeded by the scan's ``seed`` as the
    nominal baseline is) decodes and triangulates a point on ``triangles[n]``; and
    ``simulated_terms``, the terms as JSON (each with all its parameters)."""
    from vpp.coverage.label import covered_triangles
    from vpp.simulation.terms import make_term
    from vpp.simulation.virtual import VirtualScanner

    built = [make_term(t, "--terms") for t in terms]
    scan = VirtualScanner(scanner, built, seed=seed, scale=scale).scan(part, config)
    mask = np.zeros(part.n_triangles, bool)
    mask[triangles] = True
    cov = covered_triangles(part, config.to_part(scan.points), mask=mask)
    return {"simulated": np.asarray(cov, bool)[triangles],
            "simulated_terms": np.array(json.dumps([t.to_dict() for t in built], sort_keys=True))}


def scan_of_recording(part: Part, scanner: Scanner, rec, seed: int = 0, scale: float = 0.5, meta: dict | None = None,
                      strict: bool = True, terms: list[dict] | None = None) -> dict:
    """:func:`make_scan`'s arrays for a recording made elsewhere (a real scanner, another
    renderer): the features of its nominal configuration, its labels (ICP from the nominal pose,
    then ε_d), the baselines (nominal simulation at ``scale``, HPR; with ``terms``, the
    simulation with them, :func:`simulated_arrays`). ``strict``: a recording that does not
    overlap the part is an error (:class:`vpp.errors.RecordingError`)."""
    from vpp.coverage.features import features
    from vpp.coverage.label import covered_triangles, label_recording
    from vpp.coverage.visibility import hpr_visible
    from vpp.simulation.virtual import VirtualScanner

    config = rec.config
    try:
        VirtualScanner(scanner).check(part, config)   # its pose must put the part in the measurement volume
    except ConfigError as exc:
        raise RecordingError(str(exc)) from None
    feats = features(part, scanner, config, seed=seed)
    tri = feats.triangles
    vis, cov, reg = label_recording(part, scanner, rec, strict=strict)
    nominal = VirtualScanner(scanner, seed=seed, scale=scale).scan(part, config)
    nom_cov = covered_triangles(part, config.to_part(nominal.points), mask=vis)
    if strict and len(rec.points) and not cov[vis].any():
        # points near the part (the overlap check passed) yet on none of its visible triangles: where
        # the nominal simulation covers many, or where the points lie on faces this pose cannot see,
        # the recording is not of this part at this pose (a glossy part that gave only stray points
        # near it is a real outcome, coverage 0, and passes)
        from vpp.simulation.linalg import transform
        pts = rec.points_in_part() if reg is None else transform(rec.points_in_part(), reg.T)
        unseen = int(covered_triangles(part, pts, mask=~vis).sum())
        if nom_cov.sum() >= 100 or unseen >= 20:
            found = (f"where the nominal simulation covers {int(nom_cov.sum())}" if nom_cov.sum() >= 100 else
                     f"but lie on {unseen} triangles this pose cannot see")
            raise RecordingError(f"{rec.source}: after registration its points cover none of the part's visible "
                                 f"triangles, {found}: a recording of another part, or at another pose?")
    hpr = hpr_visible(part, scanner, config)
    extra = simulated_arrays(part, scanner, config, tri, terms, seed, scale) if terms else {}
    return {
        "triangles": tri.astype(np.int32),
        "features": feats.values.astype(np.float32),
        "labels": cov[tri],
        "nominal": nom_cov[tri],
        "hpr": hpr[tri],
        "T_part_scanner": config.T_part_scanner,
        "exposure_us": np.float64(config.exposure_us),
        "meta": np.array(json.dumps({"seed": seed, **(meta or {}),
                                     "icp_translation_mm": reg.translation_mm if reg else None,
                                     "points": int(len(rec.points))})),
        **extra,
    }


def recordings_dataset(part_path: str | Path, recordings: list, out: str | Path, scanner: Scanner | None = None,
                       seed: int = 0, scale: float = 0.5, edge_length: float = 1.0, terms=None,
                       progress: Callable[[str], None] | None = None) -> list[str]:
    """Scan files (``<out>/<part>/scan_<recording folder>.npz``, as :func:`build_dataset` writes them)
    of recordings made elsewhere (:class:`vpp.simulation.recording.Recording`, e.g. from
    :func:`vpp.diagnosis.load_recordings`), for ``vpp evaluate`` and ``vpp train``.
    Resumable (finished files are kept); a recording that does not overlap the part raises
    :class:`vpp.errors.RecordingError` naming it, and leaves no file for it."""
    scanner = scanner or Scanner.preset()
    say = progress or (lambda m: None)
    terms = _canonical_terms(terms)
    part = _part(str(part_path), edge_length)
    check_recordings_first(part, scanner, recordings)
    folder = _part_folder(Path(out), part)
    done, start = [], time.perf_counter()
    say(f"{len(recordings)} recordings: registration (ICP), labels, features and the nominal simulation of each")
    for i, rec in enumerate(recordings, 1):
        name = Path(rec.source).name
        target = folder / f"scan_{name}.npz"
        key = recording_key(rec, scanner, seed, scale, edge_length)
        if _finished(target, say) and _scan_meta(target).get("recording_key") != key:
            # a folder of that name made before from other points, another pose or other settings:
            # its labels are not this recording's
            say(f"{target.name}: made from another recording named {name} (or other settings); made again")
            target.unlink()
        if not target.exists():
            _save_scan(scan_of_recording(part, scanner, rec, seed, scale,
                                         {"recording": str(rec.source), "recording_key": key}, terms=terms), target)
        elif terms and _needs_simulated(target, json.dumps(terms, sort_keys=True)):
            _add_simulated(part, scanner, target, terms, scale)
        done.append(str(target))
        say(f"[{i}/{len(recordings)}] {name} ({(time.perf_counter() - start) / i:.1f} s per recording)")
    return done


def recording_key(rec, scanner: Scanner, seed: int, scale: float, edge_length) -> str:
    """A hash of what a recording's scan file is made from: its points, configuration (pose,
    exposure, materials), the scanner, and the run's seed, scale and mesh size; a resumed
    ``vpp dataset --recordings`` keeps a scan file only where it matches."""
    h = hashlib.sha256(np.ascontiguousarray(rec.points, np.float64).tobytes())
    h.update(json.dumps([rec.config.to_dict(), scanner.to_dict(), int(seed), float(scale),
                         None if edge_length is None else float(edge_length)], sort_keys=True, default=str).encode())
    return h.hexdigest()


def check_recordings_first(part: Part, scanner: Scanner, recordings: list, sample: int = 2000) -> None:
    """Refuse a set of recordings before any is labelled where one's pose puts the part outside
    the measurement volume, or one's points do not overlap the part: the checks
    :func:`scan_of_recording` makes, at the cost of one nearest-surface query of ``sample`` points
    per recording, ICP (the same verdict as labelling) only for those under half on the part at
    the nominal pose. :class:`vpp.errors.RecordingError` names the recording."""
    from vpp.coverage.label import register_points
    from vpp.simulation.geometry import MeshDistance
    from vpp.simulation.virtual import VirtualScanner

    md = None
    for rec in recordings:
        try:
            VirtualScanner(scanner).check(part, rec.config)
        except ConfigError as exc:
            raise RecordingError(str(exc)) from None
        pts = rec.points_in_part()
        if not len(pts):
            continue
        md = md or MeshDistance(part.vertices, part.triangles)
        sub = pts[np.random.default_rng(0).choice(len(pts), min(len(pts), sample), replace=False)]
        if (md.nearest(sub, 2.0)[1] >= 0).mean() < 0.5:
            register_points(part, pts, strict=True, source=str(rec.source), distance=md)


@dataclass(frozen=True)
class ScanTask:
    part_path: str
    part_name: str
    edge_length: float
    pose: int
    exposure: int
    T: np.ndarray
    exposure_us: float
    seed: int
    scale: float
    path: str
    scanner: dict
    setup_seed: int | None = None
    terms: tuple | None = None      # dicts of the simulated baseline's terms
    add_only: bool = False          # the scan is made: add its simulated baseline alone


_PARTS: dict[tuple, Part] = {}


def _part(path: str, edge_length: float) -> Part:
    key = (path, edge_length)
    if key not in _PARTS:
        _PARTS[key] = load_part(path, edge_length=edge_length)
    return _PARTS[key]


def _run(task: ScanTask) -> str:
    part = _part(task.part_path, task.edge_length)
    scanner = Scanner.from_dict(task.scanner)
    terms = list(task.terms) if task.terms else None
    if task.add_only:
        _add_simulated(part, scanner, task.path, terms, task.scale)
        return task.path
    data = make_scan(part, scanner, ScanConfig(task.T, task.exposure_us), task.seed, task.scale, task.setup_seed,
                     terms=terms)
    _save_scan(data, task.path)
    return task.path


def _add_simulated(part: Part, scanner: Scanner, path: str | Path, terms: list[dict], scale: float) -> None:
    """Add :func:`simulated_arrays` to a finished scan file (rewritten whole, as it was written)."""
    data = dict(np.load(path, allow_pickle=False))
    seed = int(json.loads(str(data["meta"]))["seed"])
    config = ScanConfig(data["T_part_scanner"], float(data["exposure_us"]))
    data.update(simulated_arrays(part, scanner, config, data["triangles"], terms, seed, scale))
    _save_scan(data, path)


def _needs_simulated(path: Path, terms_json: str) -> bool:
    """Whether a finished scan file lacks the simulated baseline of ``terms_json``."""
    with np.load(path, allow_pickle=False) as z:
        return "simulated_terms" not in z.files or str(z["simulated_terms"]) != terms_json


def _canonical_terms(terms) -> list[dict] | None:
    """Terms (dicts or Term objects) as dicts with every parameter, or None."""
    if not terms:
        return None
    from vpp.simulation.terms import make_term

    return [(make_term(t, "--terms") if isinstance(t, dict) else t).to_dict() for t in terms]


def _save_scan(data: dict, path: str | Path) -> None:
    """One scan file, written whole: a temporary name, then renamed (a re-run skips it)."""
    tmp = str(path) + ".partial.npz"
    np.savez_compressed(tmp, **data)
    os.replace(tmp, path)


def _part_folder(out: Path, part: Part) -> Path:
    """``<out>/<part name>/`` with the part's mesh.ply, the folder of its scan files."""
    folder = Path(out) / part.name.replace(" ", "_").replace("/", "_")
    folder.mkdir(parents=True, exist_ok=True)
    part.save_ply(folder / "mesh.ply")
    return folder


def build_dataset(parts: list[str | Path], out: str | Path, scanner: Scanner | None = None, n_poses: int = 24,
                  exposures_us=EXPOSURES_US, seed: int = 0, scale: float = 0.5, edge_length: float = 1.0,
                  workers: int = 1, one_setup: bool = False, terms=None,
                  progress: Callable[[str], None] | None = None) -> list[str]:
    """Make (or complete) a dataset; returns the scan files. See the module docstring.

    ``one_setup``: one reality-twin setup per part (materials, tool marks, fixtures, room and
    optics shared by all its scans, as when one physical part is scanned; pose error, LED drift
    and noise still per scan). Default: every scan draws its own setup (DESIGN.md).
    ``terms`` (dicts or terms): each scan also carries what the simulation with them decodes
    (:func:`simulated_arrays`); given to a dataset made without, it is added to the finished
    scans; a dataset keeps one set of terms (a re-run without ``terms`` keeps its own)."""
    from vpp.errors import VppError

    scanner = scanner or Scanner.preset()
    out = Path(out)
    say = progress or (lambda m: None)
    # The scans of a folder must come from one protocol: a re-run with other settings would mix
    # pose numbering, so it is refused.
    settings = {"n_poses": n_poses, "exposures_us": [float(e) for e in exposures_us], "seed": seed,
                "scale": scale, "edge_length": edge_length, "scanner": scanner.to_dict()}
    if one_setup:  # absent otherwise, so that folders made before the option still resume
        settings["one_setup"] = True
    terms = _canonical_terms(terms)
    out.mkdir(parents=True, exist_ok=True)
    stamp = out / "dataset.json"
    if stamp.exists():
        old = json.loads(stamp.read_text())
        old_terms = old.pop("simulated_terms", None)
        if old != json.loads(json.dumps(settings)):
            new = json.loads(json.dumps(settings))
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise VppError(f"{stamp}: this dataset was made with other settings ({', '.join(diff)}); "
                           "use another --out or the same settings")
        if old_terms is not None and terms is not None and old_terms != json.loads(json.dumps(terms)):
            raise VppError(f"{stamp}: this dataset's simulated baseline has other terms ({json.dumps(old_terms)}); "
                           "use another --out, or the same --terms")
        terms = terms or old_terms
    if terms:
        settings["simulated_terms"] = terms
    stamp.write_text(json.dumps(settings, indent=1) + "\n")
    terms_json = json.dumps(terms, sort_keys=True) if terms else None
    tasks = []
    for path in parts:
        part = _part(str(path), edge_length)
        folder = _part_folder(out, part)
        name = folder.name
        setup = scan_seed(seed, name, -1, -1) if one_setup else None
        for k, T in enumerate(acquisition_poses(part, scanner, n_poses)):
            for e, exp in enumerate(exposures_us):
                target = folder / f"scan_{k:03d}_{e}.npz"
                made = _finished(target, say)
                if made and not (terms and _needs_simulated(target, terms_json)):
                    continue
                tasks.append(ScanTask(str(path), name, edge_length, k, e, T, float(exp),
                                      scan_seed(seed, name, k, e), scale, str(target), scanner.to_dict(), setup,
                                      tuple(terms) if terms else None, add_only=made))
    for stale in out.glob("*/*.partial.npz"):
        stale.unlink()
    adding = {t.path for t in tasks if t.add_only}
    done = sorted(str(p) for p in out.glob("*/scan_*.npz") if str(p) not in adding)
    say(f"{len(done) + len(adding)} scans already done"
        + (f" ({len(adding)} of them to add the simulated baseline to)" if adding else "")
        + f", {len(tasks) - len(adding)} to make with {workers} worker(s)")
    start = time.perf_counter()
    if workers <= 1:
        for i, t in enumerate(tasks, 1):
            done.append(_run(t))
            say(f"[{i}/{len(tasks)}] {Path(t.path).parent.name}/{Path(t.path).name} "
                f"({(time.perf_counter() - start) / i:.1f} s per scan)")
    else:
        with ProcessPoolExecutor(workers) as pool:
            futures = [pool.submit(_run, t) for t in tasks]
            for i, f in enumerate(as_completed(futures), 1):
                done.append(f.result())
                say(f"[{i}/{len(tasks)}] {Path(done[-1]).parent.name}/{Path(done[-1]).name}")
    return sorted(set(done))


#: the arrays every scan file has
SCAN_KEYS = {"triangles", "features", "labels", "meta"}


def load_scan(path: str | Path) -> dict:
    """One scan file as a dict of arrays (``meta`` parsed).

    Raises:
        VppError: the file is not a whole scan file (truncated, corrupt, or not one)."""
    from vpp.errors import VppError

    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
        out["meta"] = json.loads(str(out["meta"]))
    except Exception as exc:
        raise VppError(f"{path}: not a readable scan file ({type(exc).__name__}: {exc}); remove it and run "
                       "vpp dataset again to make it anew") from None
    if not SCAN_KEYS <= set(out):
        raise VppError(f"{path}: not a scan file (it lacks {', '.join(sorted(SCAN_KEYS - set(out)))})")
    return out


def _scan_meta(path: Path) -> dict:
    """A whole scan file's ``meta`` alone (the arrays stay unread)."""
    with np.load(path, allow_pickle=False) as z:
        return json.loads(str(z["meta"]))


def _finished(path: Path, say) -> bool:
    """Whether a resumed run finds ``path`` made, and whole (its zip directory readable, its
    arrays there); a broken one is removed, to be made again instead of kept."""
    if not path.exists():
        return False
    try:
        with np.load(path, allow_pickle=False) as z:
            if SCAN_KEYS <= set(z.files):
                return True
    except Exception:
        pass
    say(f"{path}: broken, made again")
    path.unlink()
    return False
