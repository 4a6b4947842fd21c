"""The mismatch diagnosis (DESIGN.md "Mismatch diagnosis"): compare, locate, explain, model, show.

:func:`diagnose` takes a part, a scanner and recordings and

1. **compares** each recording with the nominal simulation of its configuration
   (:mod:`vpp.diagnosis.compare`: registration, per-triangle coverage, per-point distances);
   the same comparison between two nominal simulations with different seeds is the *noise* of
   the comparison;
2. **locates** the mismatch as connected regions of triangles on named faces
   (:mod:`vpp.diagnosis.locate`);
3. **explains** it: every physics term is fitted to the recordings and scored by the gain in
   agreement on held-out recordings (:mod:`vpp.diagnosis.explain`), guided by cheap evidence
   (:mod:`vpp.diagnosis.evidence`); the answer is ``none`` unless the best term's gain beats the
   noise;
4. **models and shows** the winner: per held-out recording the agreement before (nominal) and
   after (the term fitted on the other recordings), and, with ``out_dir``, ``diagnosis.json``,
   ``report.html`` and pictures (:mod:`vpp.diagnosis.report`).

The decision. Let D be the discrepancy (a weighted sum, :func:`vpp.diagnosis.compare.discrepancy`)
and N its mean between nominal simulations of different seeds. A term is the answer when its
held-out gain is at least ``max(MIN_GAIN, GAIN_OF_NOISE · N)`` and at least
``MIN_EXPLAINED`` of the excess mismatch ``mean D(nominal) − N``; otherwise the answer is ``none``
(no mismatch beyond the noise, or none that a known term explains).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from vpp.diagnosis import evidence as evidence_mod
from vpp.diagnosis.compare import WEIGHTS, Comparator, Observation, discrepancy
from vpp.diagnosis.explain import FIT_SPECS, Simulator, TermResult, refine, screen
from vpp.diagnosis.locate import face_name, locate, mismatch_masks, triangle_adjacency
from vpp.errors import ConfigError, RecordingError
from vpp.simulation.part import Part
from vpp.simulation.recording import Recording, load_recordings  # noqa: F401 (vpp.diagnosis.load_recordings)
from vpp.simulation.scanner import Scanner

#: The held-out gain a term needs, in absolute terms and relative to the noise of the comparison.
MIN_GAIN = 0.5
GAIN_OF_NOISE = 1.0
#: ... and as a fraction of the excess mismatch it claims to explain.
MIN_EXPLAINED = 0.25
#: Terms refined with nlopt after screening: the best few by screening score, plus hinted ones.
REFINE_TOP = 2
REFINE_HINT = 0.5
REFINE_MAX = 3
#: ... and a refined fit replaces its screening point only when it gains this share of the noise
#: on the training recordings.
REFINE_MIN_GAIN = 0.1
#: Recordings need at least this fraction of their points within 3 mm of the part after ICP.
MIN_OVERLAP = 0.05
#: ... or at least this many points on it, and this share, where the scene (table, clamps) takes most of the points
MIN_OVERLAP_POINTS = 500
MIN_OVERLAP_WITH_SCENE = 0.01
#: a fit that removes less than RESIDUAL_SHARE of the excess mismatch and leaves over
#: RESIDUAL_NOTE times the comparison's noise, or that leaves over RESIDUAL_FAR times it, is said to
#: leave something unexplained. Measured: one effect fitted removes 47–85 % of it and leaves up to
#: 22× the noise (the tests' small cases, a new user's part); two effects with one of them fitted
#: remove 31–36 % (22–29×); recordings of another part leave 49×.
RESIDUAL_SHARE = 0.4
RESIDUAL_NOTE = 5.0
RESIDUAL_FAR = 30.0
NOISE_SEED_OFFSET = 500_000
#: Terms screened only when the cheap evidence shows a sign of them: fixtures always put points
#: off the part (their tops, the table) where the cameras see them.
PRUNE = ("unmodelled_geometry",)


@dataclass
class Diagnosis:
    """What :func:`diagnose` found (``to_dict`` is diagnosis.json).

    Attributes:
        effect: the chosen term name, or ``"none"``.
        ranking: per term, best first: ``effect``, ``score`` (held-out gain), ``parameters``,
            ``faces`` (where its fitted simulation changes coverage most), ``stage``, folds.
        located: regions of mismatch (:class:`vpp.diagnosis.locate.Region` as dicts).
        fit: before/after agreement of the winner on held-out recordings.
        comparison: per recording the discrepancy against the nominal simulation and the noise.
        evidence: the cheap hints per term.
        reason: one line saying why this effect (or none).
    """

    effect: str
    ranking: list[dict]
    located: list[dict]
    fit: dict
    comparison: list[dict]
    evidence: dict
    noise: dict
    reason: str
    settings: dict
    seconds: float
    simulations: int
    pictures: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"effect": self.effect, "reason": self.reason, "ranking": self.ranking,
                "located": self.located, "fit": self.fit, "comparison": self.comparison,
                "noise": self.noise, "evidence": self.evidence, "settings": self.settings,
                "seconds": round(self.seconds, 2), "simulations": self.simulations,
                "pictures": self.pictures}


def check_recordings(part: Part, scanner: Scanner, recordings: list[Recording]) -> None:
    """Refuse recordings the diagnosis cannot use (RecordingError naming the folder)."""
    from vpp.simulation.virtual import VirtualScanner
    if not recordings:
        raise RecordingError("no recordings given: the diagnosis needs at least one recording folder")
    for rec in recordings:
        src = rec.source
        T = getattr(rec.config, "T_part_scanner", None)
        if T is None or np.shape(T) != (4, 4) or not np.isfinite(np.asarray(T, float)).all():
            raise RecordingError(f"{src}: config.json has no usable pose 'T_part_scanner' (4x4 rigid transform)")
        pts = np.asarray(rec.points, float)
        if pts.size == 0:                  # a scan that acquired nothing, however its array was shaped
            pts = pts.reshape(0, 3)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise RecordingError(f"{src}: points.ply holds no N x 3 coordinates (got shape {pts.shape})")
        if not np.isfinite(pts).all():
            raise RecordingError(f"{src}: points.ply has NaN or infinite coordinates")
        try:   # the exposure in the scanner's range, the part in its measurement volume
            VirtualScanner(scanner).check(part, rec.config)
        except ConfigError as exc:
            raise RecordingError(f"{src}: {exc}") from None
    if not any(len(r.points) for r in recordings):
        n = len(recordings)
        raise RecordingError(f"{recordings[0].source}: no recorded point in {'it' if n == 1 else f'any of the {n} recordings'}"
                             ": nothing to compare")


def point_spacing(points: np.ndarray) -> float:
    """The median distance from a point to its nearest neighbour (mm; 0 for fewer than 10
    points): a camera's point spacing on the surface, whatever share of it was acquired."""
    from scipy.spatial import cKDTree

    p = np.asarray(points, float)
    if len(p) < 10:
        return 0.0
    d, _ = cKDTree(p).query(p, k=2)
    return float(np.median(d[:, 1]))


def match_density(part: Part, scanner: Scanner, recordings: list[Recording], scale: float, seed: int = 0,
                  say: Callable[[str], None] = lambda m: None, nearest=None) -> tuple[list[Recording], float]:
    """The recordings thinned to the point density of the simulations at ``scale``, and the
    fraction of points kept (1: as they are). A camera of finer resolution than the simulation's
    (a real scanner at full resolution, ``vpp simulate`` at its default scale 1 against the
    diagnosis's 0.25) gives each face many times the points, which the comparison would read as
    physics. The density ratio is the square of the ratio of point spacings
    (:func:`point_spacing`) against the nominal simulation of each recording's configuration (at
    half the scale, twice the spacing), the median over the recordings, rounded to a power of 4
    (one halving of the camera resolution): the spacing of what was acquired, which an effect
    that removes part of the surface leaves as it is; only a ratio of 2 or more thins, by 4^-k,
    the same random share of every recording (seeded)."""
    from vpp.simulation.virtual import VirtualScanner

    # the nominal count from scans at half the scale, 4× (points go as the square of the
    # resolution; a quarter of the cost, and the rounding to a power of 4 absorbs the difference)
    from vpp.diagnosis.compare import OFF_PART_MM, NearestTriangles

    vs = VirtualScanner(scanner, seed=seed, scale=0.5 * scale)
    # only the points on the part count (a real scanner's also fall on the table and the clamps,
    # which the nominal simulation has none of): within OFF_PART_MM of it at the nominal pose
    # (``nearest``: the comparison's NearestTriangles of the part, to reuse)
    near = nearest or NearestTriangles(part.vertices, part.triangles)
    # The density is measured where points were acquired, by the spacing of neighbouring points,
    # not by their count: an effect that costs half the surface (ambient light washing out the
    # fringes) halves the count of a finer camera's points but leaves their spacing as it is.
    ratios = []
    for r in recordings:
        pts = r.points_in_part()
        on = pts[near.nearest(pts, OFF_PART_MM)[1] >= 0]
        nom = vs.scan(part, r.config).points
        s_rec, s_nom = point_spacing(on), point_spacing(nom)
        if s_rec > 0 and s_nom > 0:
            ratios.append((0.5 * s_nom / s_rec) ** 2)       # the nominal at half the scale: twice the spacing
    ratio = float(np.median(ratios)) if ratios else 1.0
    k = int(np.floor(np.log(max(ratio, 1e-9)) / np.log(4.0) + 0.5)) if ratio >= 2.0 else 0
    if k < 1:
        return recordings, 1.0
    keep = 4.0 ** -k
    say(f"the recordings have {ratio:.1f}× the point density of the simulation at scale {scale:g}: a finer camera; "
        f"each is thinned to {keep:.3g} of its points (or give --scale {min(1.0, scale * 2 ** k):g})")
    rng = np.random.default_rng([seed, 11])
    out = []
    for r in recordings:
        idx = np.sort(rng.choice(len(r.points), min(len(r.points), max(1, int(round(keep * len(r.points))))),
                                 replace=False))
        out.append(Recording(r.config, r.points[idx], None if r.intensity is None else r.intensity[idx],
                             r.images, r.meta, r.source))
    return out, keep


def diagnose(part: Part, scanner: Scanner, recordings: list[Recording], out_dir: str | Path | None = None,
             seed: int = 0, scale: float = 0.25, progress: Callable[[str], None] | None = None, *,
             terms: Sequence[str] | None = None, refine_evals: int = 8, thin: bool = True) -> Diagnosis:
    """Diagnose the mismatch between the nominal simulation and ``recordings`` (module docstring).

    Args:
        part: the meshed part.
        scanner: the nominal scanner.
        recordings: one or more recordings of the part (points in the scanner frame, nominal pose).
        out_dir: where to write diagnosis.json, report.html and pictures (None: nothing written).
        seed: seeds every simulation of the diagnosis.
        scale: camera resolution of the simulations; match it to the recordings' point density.
        progress: called with one-line messages.
        terms: the candidate terms (default: every term of :data:`FIT_SPECS`); ``()`` compares and
            locates only.
        refine_evals: nlopt evaluations per fold in the refinement (0: screening only).
        thin: recordings of a finer camera than ``scale`` are thinned to its density
            (:func:`match_density`); False: compared as they are.

    Raises:
        RecordingError: a recording without points, without a usable pose, or not on the part.
    """
    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    recordings = list(recordings)
    check_recordings(part, scanner, recordings)
    kept = 1.0
    comparator = Comparator(part, scanner)
    if thin:
        recordings, kept = match_density(part, scanner, recordings, scale, seed, say, comparator.nearest)
    configs = [r.config for r in recordings]

    # 1. compare ------------------------------------------------------------------------------
    say(f"registering {len(recordings)} recording(s)")
    recs: list[Observation] = []
    for i, rec in enumerate(recordings):
        obs = comparator.observe(rec.config, rec.points, register=True, seed=i, intensity=rec.intensity)
        on_part = obs.fraction(~obs.off_part)
        n_on = int(np.count_nonzero(~obs.off_part))
        # a share of the points, or enough of them: a scan that sees much of the table and its
        # clamps puts a small share of its points on the part, and is a recording of it
        if len(rec.points) and (obs.registration is not None and obs.registration.inliers < MIN_OVERLAP
                                or on_part < MIN_OVERLAP) \
                and (n_on < MIN_OVERLAP_POINTS or on_part < MIN_OVERLAP_WITH_SCENE):
            from vpp.coverage.label import units_hint

            raise RecordingError(f"{rec.source}: the recorded points do not overlap the part (only "
                                 f"{on_part:.1%}, {n_on} points, lie within 3 mm of its surface after registration)"
                                 + units_hint(rec.points, part))
        recs.append(obs)
    sim = Simulator(part, scanner, comparator, configs, recs, seed=seed, scale=scale, progress=say)
    say("simulating the nominal scans and their noise")
    noms = [sim.observe(None, i) for i in range(len(recs))]
    noise_obs = [sim.observe(None, i, register=True, seed=sim.seed_of() + NOISE_SEED_OFFSET)
                 for i in range(len(recs))]
    for i in range(len(recs)):
        sim.cache[("null", i)] = discrepancy(part, recs[i], noms[i])
    before = [sim.cache[("null", i)] for i in range(len(recs))]
    noise = [discrepancy(part, noise_obs[i], noms[i]) for i in range(len(recs))]
    nominal = [d["total"] for d in before]
    noise_level = float(np.mean([d["total"] for d in noise]))
    excess = float(np.mean(nominal)) - noise_level
    threshold = max(MIN_GAIN, GAIN_OF_NOISE * noise_level)

    # 2. locate -------------------------------------------------------------------------------
    adjacency = triangle_adjacency(part)
    regions = locate(part, mismatch_masks(part, recs, noms), adjacency)
    noise_regions = locate(part, mismatch_masks(part, noise_obs, noms), adjacency)
    noise_area = float(sum(r.area_mm2 for r in noise_regions))

    # 3. explain ------------------------------------------------------------------------------
    left = scanner.left
    hints = evidence_mod.hints(part, recs, noms, noise_obs, left.width, left.height, adjacency)
    candidates = list(FIT_SPECS) if terms is None else list(terms)
    unknown = sorted(set(candidates) - set(FIT_SPECS))
    if unknown:
        raise ValueError(f"unknown term {unknown[0]!r}; the diagnosis fits {sorted(FIT_SPECS)}")
    significant = excess > threshold
    results: dict[str, TermResult] = {}
    if significant:
        for name in candidates:
            if name in PRUNE and hints[name]["strength"] <= 0:
                continue  # cheap evidence rules it out (see PRUNE)
            say(f"screening {name}")
            res = screen(sim, FIT_SPECS[name], nominal)
            if res is not None:
                results[name] = res
        order = sorted(results, key=lambda k: -results[k].score)
        chosen = [k for k in order[:REFINE_TOP] if results[k].score > 0.5 * threshold]
        chosen += [k for k in order if k not in chosen and hints.get(k, {}).get("strength", 0) >= REFINE_HINT]
        for name in chosen[:REFINE_MAX] if refine_evals > 0 else []:
            say(f"fitting {name}")
            results[name] = refine(sim, FIT_SPECS[name], results[name], nominal, maxeval=refine_evals,
                                   min_improvement=REFINE_MIN_GAIN * noise_level)
    order = sorted(results, key=lambda k: -results[k].score)
    best = results[order[0]] if order else None
    need = max(threshold, MIN_EXPLAINED * excess)
    if not significant:
        effect = "none"
        reason = (f"no mismatch beyond the noise of the comparison (discrepancy {np.mean(nominal):.2f}, "
                  f"noise {noise_level:.2f}; a mismatch above {noise_level + threshold:.2f} would count); no term fitted")
    elif best is None:
        effect = "none"
        reason = "no candidate terms were given: compared and located only"
    elif best.score >= need:
        effect = best.term
        scored = "held-out discrepancy" if len(recs) > 1 else "discrepancy (one recording: fitted and scored on it, no held-out check)"
        reason = (f"{effect} gains {best.score:.2f} in {scored} (needs {need:.2f}: noise "
                  f"{noise_level:.2f}, mismatch {np.mean(nominal):.2f})")
    else:
        effect = "none"
        reason = (f"mismatch {np.mean(nominal):.2f} above the noise {noise_level:.2f}, but no term explains "
                  f"it on held-out recordings (best: {best.term}, gain {best.score:.2f} < {need:.2f})")
        if np.mean(nominal) > RESIDUAL_FAR * noise_level:
            reason += (f"; a mismatch of {np.mean(nominal) / noise_level:.0f}× the noise that no physics term "
                       "explains: are the recordings of this part, at the poses their configs say?")
    say(f"effect: {effect}")

    # 4. model and show -----------------------------------------------------------------------
    fit = fit_report(sim, results[effect] if effect != "none" else None, before, noise_level)
    if effect != "none":
        left_over = float(fit["after"]["discrepancy"])
        if (fit["mismatch_removed"] < RESIDUAL_SHARE and left_over > RESIDUAL_NOTE * noise_level) \
                or left_over > RESIDUAL_FAR * noise_level:
            # the fit explains part of the mismatch only: say what is left, and what it may be
            others = [k for k in order[1:] if results[k].score >= need]
            fit["unexplained"] = round(left_over - noise_level, 4)
            reason += (f"; after its fit the mismatch is still {left_over:.2f}, {left_over / noise_level:.0f}× the "
                       f"noise ({fit['mismatch_removed']:.0%} of it removed): something else differs too"
                       + (f" ({', '.join(others)} also explain{'s' if len(others) == 1 else ''} part of it)"
                          if others else "")
                       + ", or the recordings are not of this part or not at the poses their configs say")
            say(f"note: the fit of {effect} leaves {left_over:.2f} ({left_over / noise_level:.0f}× the noise)")
    ranking = [ranking_entry(part, sim, results[k], hints) for k in order]
    diag = Diagnosis(
        effect=effect, ranking=ranking, located=[r.to_dict(part) for r in regions], fit=fit,
        comparison=[{"recording": rec.source, **_rounded(b), "noise": _rounded(n),
                     # the registration of the recording to the part (ICP from its config's pose): what
                     # a pose error moved it by
                     "registration_correction_mm": round(float(o.correction_mm), 4),
                     "registration_T": (np.asarray(o.registration.T).round(6).tolist()
                                        if o.registration is not None else None)}
                    for rec, b, n, o in zip(recordings, before, noise, recs)],
        evidence=hints,
        noise={"discrepancy": noise_level, "mismatch_area_mm2": noise_area, "threshold": need,
               "excess": excess},
        reason=reason,
        settings={"seed": seed, "scale": scale, "recordings": [r.source for r in recordings],
                  "points_kept": kept,   # the recordings thinned to the simulation's density (match_density)
                  "held_out": "leave-one-recording-out" if len(recordings) > 1 else
                  "none (a single recording: fitted and scored on the same one)"},
        seconds=0.0, simulations=0)
    diag.seconds = time.perf_counter() - t0
    diag.simulations = sim.simulations
    if out_dir is not None:
        from vpp.diagnosis.report import write_json, write_outputs

        say("writing diagnosis.json, report.html and the pictures")
        write_outputs(diag, part, scanner, recordings, sim, recs, noms, results, Path(out_dir))
        write_json(diag, Path(out_dir))
    return diag


def _rounded(d: dict) -> dict:
    return {k: (round(v, 5) if isinstance(v, float) else v) for k, v in d.items() if not isinstance(v, np.ndarray)}


def ranking_entry(part: Part, sim: Simulator, res: TermResult, hints: dict) -> dict:
    spec = FIT_SPECS[res.term]
    return {
        "effect": res.term,
        "score": round(res.score, 4),
        "parameters": spec.report(res.values),
        "term": sim.term_entry(spec, res.values),
        "stage": res.stage,
        "faces": improved_faces(part, sim, res),
        "hint": hints.get(res.term),
        "folds": [{"held_out": f["held_out"], "parameters": spec.report(f["values"]), "off": bool(f["off"]),
                   "held_out_discrepancy": round(f["held_out_total"], 4), "gain": round(f["gain"], 4)}
                  for f in res.folds],
    }


def improved_faces(part: Part, sim: Simulator, res: TermResult, top: int = 5) -> list[dict]:
    """The faces whose held-out coverage mismatch the term's fit reduces most (mm², all folds)."""
    spec = FIT_SPECS[res.term]
    gain = np.zeros(len(part.faces))
    for f in res.folds:
        if f["off"]:
            continue
        h = f["held_out"]
        after = sim.of(spec, f["values"], h)["face_mismatch_mm2"]
        gain += sim.cache[("null", h)]["face_mismatch_mm2"] - after
    order = [k for k in np.argsort(-gain) if gain[k] > 0][:top]
    return [{"id": int(part.faces[k]), "name": face_name(part, part.faces[k]),
             "mismatch_removed_mm2": round(float(gain[k]), 3)} for k in order]


def fit_report(sim: Simulator, res: TermResult | None, before: list[dict], noise_level: float) -> dict:
    """Before/after agreement on each held-out recording (after = the fold's fitted term)."""
    rows = []
    for i, b in enumerate(before):
        row = {"recording": i, "before": _agreement(b)}
        if res is not None:
            f = next(f for f in res.folds if f["held_out"] == i)
            spec = FIT_SPECS[res.term]
            a = b if f["off"] else sim.of(spec, f["values"], i)
            row["after"] = _agreement(a)
            row["parameters"] = spec.report(f["values"])
        rows.append(row)
    out = {"held_out": rows, "noise_discrepancy": round(noise_level, 4)}
    if res is not None:
        b = np.mean([r["before"]["discrepancy"] for r in rows])
        a = np.mean([r["after"]["discrepancy"] for r in rows])
        out["before"] = _mean_agreement([r["before"] for r in rows])
        out["after"] = _mean_agreement([r["after"] for r in rows])
        out["mismatch_removed"] = round(float((b - a) / (b - noise_level)) if b > noise_level else 0.0, 4)
        ab = np.mean([r["before"]["mismatch_area_mm2"] for r in rows])
        aa = np.mean([r["after"]["mismatch_area_mm2"] for r in rows])
        out["mismatch_area_removed"] = round(float(1 - aa / ab) if ab > 0 else 0.0, 4)
    return out


def _agreement(d: dict) -> dict:
    return {"f_beta": round(d["f_beta"], 4), "iou": round(d["iou"], 4),
            "mean_distance_mm": round(d["mean_distance_mm"], 5),
            "recorded_mean_distance_mm": round(d["recorded_mean_distance_mm"], 5),
            "mismatch_area_mm2": round(d["mismatch_area_mm2"], 3), "discrepancy": round(d["total"], 4),
            "parts": {k: round(d[k], 5) for k in WEIGHTS}}


def _mean_agreement(rows: list[dict]) -> dict:
    keys = ("f_beta", "iou", "mean_distance_mm", "recorded_mean_distance_mm", "mismatch_area_mm2", "discrepancy")
    return {k: round(float(np.mean([r[k] for r in rows])), 5) for k in keys}
