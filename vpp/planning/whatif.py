"""What-if scans: one short-listed view under one what-if setup of :mod:`vpp.planning.robust`,
scanned by the reality twin, registered and labelled as an execution's recording is; and the
cache that keeps them.

Each what-if scan is a full reality-twin scan (traced once per view for all its exposures), with
that setup's physics terms and its draw of the robot's pose error; the recording is registered
to the part (ICP from the nominal pose, :data:`ICP_POINTS` points) and labelled at ε_d, as an
execution's recordings are.

Cost: the setups are simulated only on a *short list* of views
(:func:`vpp.planning.robust.shortlist_views`): the base model's greedy plan and, round-robin over
the required faces, the views the base model ranks best on each face. ``views`` × K twin scans of all a view's exposures, one ICP registration each: about
3.5 s per view and setup at the planner's scale 0.2 on this 2-core machine beside one other job
(24 views × 12 setups ≈ 17 min).

The cache (:class:`WhatIfCache`) is keyed by the content of everything a scan depends on, this
module's code included (:func:`_code_hash`): the robust optimisation around it
(:mod:`vpp.planning.robust`) can change without throwing scans away.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import sparse

from vpp.coverage.label import covered_triangles_sets, register_points
from vpp.coverage.register import MeshDistance
from vpp.coverage.visibility import visible
from vpp.planning.candidates import Candidate
from vpp.planning.matrix import roi_matrix, views_of
from vpp.simulation.linalg import transform
from vpp.simulation.config import ScanConfig
from vpp.simulation.part import Part
from vpp.simulation.scanner import Scanner
from vpp.simulation.twin import RealityTwin

#: Points that register a what-if recording (ICP's cost is linear in them; six unknowns).
ICP_POINTS = 4000
#: The what-if cache's size, MiB, beyond which the scans least recently used are removed, a part
#: (and code version) at a time (``$VPP_CACHE_MAX_MB``; :func:`prune_cache`).
CACHE_MAX_MB = 2048


def cache_limit_bytes() -> int:
    """The what-if cache's size limit in bytes: ``$VPP_CACHE_MAX_MB`` MiB, else :data:`CACHE_MAX_MB`."""
    raw = os.environ.get("VPP_CACHE_MAX_MB")
    if raw is None or raw.strip() == "":
        return CACHE_MAX_MB << 20
    try:
        mb = float(raw)
    except ValueError:
        mb = -1.0
    if not mb >= 0:                                     # NaN too
        from vpp.errors import ConfigError

        raise ConfigError(f"$VPP_CACHE_MAX_MB must be a size in MiB ≥ 0, got {raw!r}")
    return int(min(mb * (1 << 20), 2.0 ** 62))          # inf: no limit


def prune_cache(folder: str | Path, keep: Path | None, max_bytes: int) -> list[Path]:
    """Remove whole entries of the what-if cache under ``folder`` (each part, scanner, ROI and
    code version has its own), least recently used first (an entry's folder time, which every
    plan that opens it renews), until the rest take at most ``max_bytes``; ``keep`` (the entry in
    use) is never removed. Left-over temporary files count. Returns the entries removed."""
    import shutil

    root = Path(folder) / "whatif"
    if not root.is_dir():
        return []
    entries = []
    for d in root.iterdir():
        if d.is_dir():
            size = sum(f.stat().st_size for f in d.iterdir() if f.is_file())
            entries.append((d.stat().st_mtime, d.name, d, size))
    total = sum(e[3] for e in entries)
    removed = []
    for _, _, d, size in sorted(entries):
        if total <= max_bytes:
            break
        if keep is not None and d.resolve() == Path(keep).resolve():
            continue
        shutil.rmtree(d, ignore_errors=True)
        total -= size
        removed.append(d)
    return removed


def default_cache_dir() -> Path:
    """Where ``vpp plan`` keeps what-if scans: ``$VPP_CACHE``, else ``$XDG_CACHE_HOME/vpp`` (``~/.cache/vpp``)."""
    if os.environ.get("VPP_CACHE"):
        return Path(os.environ["VPP_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "vpp"


def _code_hash() -> str:
    """The source of everything a what-if scan's result depends on: a change to the twin, the
    decoding or the labelling invalidates the cache by itself. Python files count by their syntax
    tree without docstrings (:func:`_code_text`), so an edited comment or docstring keeps the
    cache, and any change to the code itself does not."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted((root / "simulation").rglob("*")) + [root / "coverage" / n for n in
                                                        ("label.py", "register.py", "visibility.py")] + [Path(__file__)]:
        if f.is_file() and f.suffix in (".py", ".json"):
            h.update(f.relative_to(root).as_posix().encode() + _code_text(f))
    return h.hexdigest()[:16]


def _code_text(path: Path) -> bytes:
    """A Python file's syntax tree less its docstrings (comments never reach the tree), as text;
    any other file's bytes."""
    if path.suffix != ".py":
        return path.read_bytes()
    tree = ast.parse(path.read_bytes())
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and body
                and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree).encode()


class WhatIfCache:
    """What-if scans on disk, one small file per (setup, view): the ROI triangles each exposure of
    the view acquired. The key is the content of everything the scan depends on (the part's
    mesh, the scanner, the ROI, the twin's scale and samples, the view's pose, exposures and seeds,
    the code), so a re-plan with more setups, another short list or other options scans only
    what it has not scanned before, and a stale entry cannot be read. Files are written whole
    (a temporary file renamed), so an interrupted plan leaves none half-written. The cache is
    kept under ``$VPP_CACHE_MAX_MB`` (default :data:`CACHE_MAX_MB`) by removing the entries least
    recently used (:func:`prune_cache`) whenever a plan opens it."""

    def __init__(self, folder: str | Path, part: Part, scanner: Scanner, roi_mask: np.ndarray, scale: float,
                 samples: int):
        h = hashlib.sha256()
        for a in (part.vertices, part.triangles, np.asarray(roi_mask, bool)):
            h.update(np.ascontiguousarray(a).tobytes())
        h.update(json.dumps(scanner.to_dict(), sort_keys=True).encode())
        h.update(f"{scale!r} {samples} {ICP_POINTS} {_code_hash()}".encode())
        self.folder = Path(folder) / "whatif" / h.hexdigest()[:24]
        if self.folder.is_dir():
            os.utime(self.folder)                       # in use: the last entry to be removed
        # what older code versions and other parts left: the least recently used go first
        prune_cache(folder, self.folder, cache_limit_bytes())

    def _path(self, setup: int, twin_seed: int, T: np.ndarray, exposures) -> Path:
        h = hashlib.sha256(np.ascontiguousarray(T, float).tobytes())
        h.update(json.dumps([int(setup), int(twin_seed), [float(e) for e in exposures]]).encode())
        return self.folder / f"{h.hexdigest()[:32]}.npz"

    def has(self, setup, twin_seed, T, exposures) -> bool:
        return self._path(setup, twin_seed, T, exposures).is_file()

    def get(self, setup, twin_seed, T, exposures, n_triangles: int) -> list[np.ndarray] | None:
        path = self._path(setup, twin_seed, T, exposures)
        if not path.is_file():
            return None
        try:
            with np.load(path) as z:
                out = []
                for k in range(len(exposures)):
                    m = np.zeros(n_triangles, bool)
                    m[z[f"e{k}"]] = True
                    out.append(m)
                return out
        except (OSError, KeyError, ValueError):  # unreadable: scan again
            return None

    def put(self, setup, twin_seed, T, exposures, covered: list[np.ndarray]) -> None:
        path = self._path(setup, twin_seed, T, exposures)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **{f"e{k}": np.flatnonzero(c).astype(np.int32) for k, c in enumerate(covered)})
        os.replace(tmp, path)


def _scan_init(part: Part, scanner: Scanner, scale: float, samples: int, vis: dict) -> dict:
    """What every what-if scan of one part needs, built once per process (``vis``: view → the
    ROI triangles it can see)."""
    return {"part": part, "scanner": scanner, "scale": scale, "samples": samples, "vis": vis,
            "distance": MeshDistance(part.vertices, part.triangles)}


def _scan(shared: dict, task) -> list[np.ndarray]:
    """One view under one setup: the twin's scans at the view's exposures, registered (ICP from
    the nominal pose; the exposures of one view share its pose, so one registration serves
    them all) and labelled as a recording is. Returns the acquired triangles per exposure."""
    setup, twin_seed, T, exposures, view = task
    part, scanner, vis = shared["part"], shared["scanner"], shared["vis"][view]
    cfg = ScanConfig(T, float(exposures[0]), source="<candidate>")
    twin = RealityTwin(scanner, seed=twin_seed, scale=shared["scale"], samples=shared["samples"],
                       setup_seed=int(setup))
    pts = [cfg.to_part(sc.points) for sc in twin.scan_exposures(part, cfg, exposures)]
    union = np.concatenate(pts)
    reg = (register_points(part, union, strict=False, distance=shared["distance"], max_points=ICP_POINTS)
           if len(union) else None)
    if reg is not None:
        pts = [transform(p, reg.T) for p in pts]
    return [np.flatnonzero(c).astype(np.int32) for c in covered_triangles_sets(part, pts, mask=vis)]


def scenario_matrices(part: Part, scanner: Scanner, candidates: list[Candidate], roi_mask: np.ndarray,
                      setup_seeds, scale: float = 0.25, samples: int = 4,
                      progress: Callable[[str], None] | None = None,
                      cache_dir: str | Path | None = None, workers: int = 1) -> list[sparse.csr_matrix]:
    """One (n_candidates, n_roi_triangles) bool matrix per what-if setup: the ROI triangles that
    the virtual scanner with that setup's physics terms acquires from each candidate (the robot
    missing the pose, the recording registered by ICP and labelled, ε_d: see the module docstring).
    ``cache_dir``: keep and reuse the scans there (:class:`WhatIfCache`). ``workers``: scans in
    that many processes (:func:`vpp.parallel.pool_map`), the same matrices as one."""
    from vpp.parallel import pool_map

    say = progress or (lambda m: None)
    cache = WhatIfCache(cache_dir, part, scanner, roi_mask, scale, samples) if cache_dir is not None else None
    by_view = views_of(candidates)
    # what each view can see does not depend on the setup: once per view
    vis = {view: visible(part, scanner, candidates[members[0]].config(), mask=roi_mask)
           for view, members in by_view.items()}

    def key(s, view):
        members = by_view[view]
        return (setup_seeds[s], int(setup_seeds[s]) + 1 + int(view), candidates[members[0]].T_part_scanner,
                [candidates[i].exposure_us for i in members])

    # the scans to make: every (setup, view) that sees the ROI and is not in the cache
    todo = [(s, view) for s in range(len(setup_seeds)) for view in by_view
            if vis[view].any() and not (cache is not None and cache.has(*key(s, view)))]
    n_all = len(setup_seeds) * len(by_view)
    n_cached = n_all - len(todo) - sum(not v.any() for v in vis.values()) * len(setup_seeds)
    tasks = [key(s, view) + (view,) for s, view in todo]
    scanned = pool_map(_scan, tasks, workers, _scan_init, (part, scanner, scale, samples, vis))
    pending = iter(zip(todo, tasks))
    nxt = next(pending, None)
    out = []
    n_done = 0
    for s in range(len(setup_seeds)):
        covered: dict[int, np.ndarray] = {}
        for view, members in by_view.items():
            n_done += 1
            if not vis[view].any():
                continue
            if nxt is not None and nxt[0] == (s, view):
                sets = [_mask(i, part.n_triangles) for i in next(scanned)]
                if cache is not None:
                    cache.put(*nxt[1][:4], sets)
                nxt = next(pending, None)
            else:
                sets = cache.get(*key(s, view), part.n_triangles)
                if sets is None:                    # the file went bad since it was listed: scan again
                    sets = [_mask(i, part.n_triangles) for i in
                            _scan(_scan_init(part, scanner, scale, samples, vis), key(s, view) + (view,))]
            covered.update(zip(members, sets))
            if n_done % 10 == 0:
                say(f"what-if setups: {n_done}/{n_all} scans (setup {s + 1}/{len(setup_seeds)})"
                    + (f", {n_cached} from the cache" if n_cached else ""))
        out.append(roi_matrix(covered, len(candidates), roi_mask))
    say(f"what-if setups: {n_all}/{n_all} scans ({len(setup_seeds)} setups)"
        + (f", {n_cached} from the cache" if n_cached else ""))
    return out


def _mask(idx: np.ndarray, n: int) -> np.ndarray:
    m = np.zeros(n, bool)
    m[idx] = True
    return m
