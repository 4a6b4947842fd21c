"""Explain a mismatch: fit each physics term to the recordings and rank them by held-out gain.

For every term of :data:`vpp.simulation.terms.TERMS` a :class:`FitSpec` names the one to three
parameters worth fitting (the others stay at documented values), their bounds, and a coarse grid;
the fixtures' layout is measured instead (:mod:`vpp.diagnosis.fixtures`).
A candidate is judged by re-simulation only: the recordings' configurations are simulated with the
term switched on, each simulation is compared with its recording
(:func:`vpp.diagnosis.compare.discrepancy`), and the term's *score* is the gain in agreement on
recordings that the fit did not see:

    score = mean over folds h of  [ D(nominal, h) − D(term fitted on the other recordings, h) ]

(leave-one-recording-out; with a single recording the fit and the score use the same one, and the
report says so). Two stages keep the number of simulations down:

1. **screening**: every term on its coarse grid, on every recording (each simulation is computed
   once and shared by all folds); per fold the best grid point on the training recordings
   (the nominal simulation, "term off", is a candidate too) is scored on the held-out one;
2. **refinement**: the best few terms by screening score (and any term the cheap evidence points
   at, :mod:`vpp.diagnosis.evidence`) are fitted per fold with nlopt (BOBYQA; COBYLA for a single
   parameter), starting from the fold's best grid point, and re-scored.

Parameters are fitted in a unit box (log scale where the spec says so); integer parameters are
taken from the grid and held fixed during refinement. Every simulation uses the same seed whatever
the parameters and whichever recording it stands for (common random numbers), so the objective is
a deterministic, for most terms smooth, function of the parameters, and what a term draws at
random for the scene (tool-mark directions and roughness per face, where the clamps stand) is the
same in every recording's simulation, as it is on the real part and fixture.

Such draws are not in a term's parameter table, yet they decide much of what the term does to a
given part. A spec with ``draws`` > 1 therefore searches a discrete ``draw`` parameter as well:
the scene's random draws of ``draws`` different seeds, the one that fits the training recordings
best kept (a crude random search over the tool-mark directions; refinement keeps it fixed). The
clamps are not searched that way: their places are parameters of the term, measured on the
recorded points off the part, and since one view may be the only one that shows a clamp, that
term stays on in every fold (``always_on``): the held-out gains alone judge the measured layout.

Refinement keeps a fold's screening point unless the fit gains at least a tenth of the noise of
the comparison on the training recordings (a move within the noise fits the noise). The blur of
defocus is searched as the circle of confusion at the recordings' depth and the focus distance,
not as an aperture: aperture and focus alone trade off along a narrow valley.

The robot's pose error is the one term whose parameters differ from scan to scan: each
recording's simulation starts from the pose its own registration found (the nuisance every
comparison already estimates, :func:`pose_from_registration`), and the single fitted and
cross-validated parameter is a gain on that error (0: the nominal pose, 1: as registered).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from vpp.diagnosis.compare import Comparator, Observation, discrepancy
from vpp.diagnosis.fixtures import layout_candidates
from vpp.simulation.part import Part
from vpp.simulation.scanner import Scanner
from vpp.simulation.terms import make_term
from vpp.simulation.virtual import VirtualScanner


@dataclass(frozen=True)
class FitParam:
    """One fitted parameter: its name in the report, the term parameters it sets (several for a
    shared value), bounds, and whether it is searched on a log scale or as an integer."""

    name: str
    #: () for a parameter that sets no term parameter directly: the discrete ``draw`` of a spec,
    #: or one that the spec's ``to_term`` maps
    targets: tuple[str, ...]
    lo: float
    hi: float
    log: bool = False
    integer: bool = False

    def to_unit(self, v: float) -> float:
        if self.log:
            return (math.log(v) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (v - self.lo) / (self.hi - self.lo)

    def from_unit(self, u: float) -> float:
        u = min(max(float(u), 0.0), 1.0)
        if self.log:
            v = math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        else:
            v = self.lo + u * (self.hi - self.lo)
        return float(round(v)) if self.integer else v


@dataclass(frozen=True)
class FitSpec:
    """How to fit one term: the fitted parameters, the fixed ones, the screening grid (points as
    tuples of fitted values), and whether its simulations need registering (terms that move the
    points: the recordings are registered, so their simulations must be too)."""

    term: str
    params: tuple[FitParam, ...]
    grid: tuple[tuple[float, ...], ...]
    fixed: dict = field(default_factory=dict)
    register: bool = False
    why: str = ""
    #: (entry, values, T_correction (4, 4) part frame, config) → the entry for one recording, for
    #: terms whose parameters differ per scan and are estimated from the recording itself.
    per_recording: Callable | None = None
    #: (simulator, spec) → the screening points, chosen from the recordings (replaces the grid;
    #: [] when the recordings show nothing for the term to explain).
    candidates: Callable | None = None
    #: The term stays on in every fold (no "term off" choice on the training recordings): for a
    #: term whose screening points are measured on the recordings themselves, all of them, as
    #: the registration is. Evidence that only one recording shows (a clamp in one view) cannot
    #: switch the term on in the folds that hold that recording out; the held-out gains decide,
    #: and a measured layout that does not explain the held-out recordings scores below zero.
    always_on: bool = False
    #: (values, parameter index) → whether that parameter matters at these values (refinement
    #: leaves the others alone: the position of a clamp that the layout does not have).
    relevant: Callable | None = None
    #: (entry, values, simulator) → the term's entry, for specs whose fitted parameters are not
    #: the term's own (those with no ``targets``).
    to_term: Callable | None = None
    #: nlopt's first step in the unit box (a sharp optimum, as the blur's, needs a short one)
    step: float = 0.15

    def entry(self, values) -> dict:
        """The term's ``{"type": ..., params}`` for fitted values (in the spec's units)."""
        out = {"type": self.term, **self.fixed}
        for p, v in zip(self.params, values):
            for t in p.targets:
                out[t] = float(v)
        return out

    def values_of(self, named: dict) -> tuple:
        """Fitted values from a {parameter name: value} mapping (missing: the lower bound)."""
        return tuple(float(named.get(p.name, p.lo)) for p in self.params)

    def draw(self, values) -> int:
        """The scene draw (seed index) of fitted values; 0 for specs without one."""
        for p, v in zip(self.params, values):
            if p.name == "draw":
                return int(round(v))
        return 0

    @property
    def points(self) -> list[tuple]:
        """The screening grid, crossed with the draws where the spec has them."""
        n = next((int(p.hi) + 1 for p in self.params if p.name == "draw"), 0)
        if not n:
            return [tuple(g) for g in self.grid]
        return [tuple(g) + (float(d),) for g in self.grid for d in range(n)]

    def report(self, values) -> dict:
        """The fitted values by name, those that matter at ``values`` (see ``relevant``)."""
        return {p.name: (int(v) if p.integer else float(v)) for k, (p, v) in enumerate(zip(self.params, values))
                if self.relevant is None or self.relevant(values, k)}


#: The parameters worth fitting per term (read each term's module docstring for the physics).
FIT_SPECS: dict[str, FitSpec] = {s.term: s for s in (
    FitSpec("interreflection",
            (FitParam("gain", ("gain",), 0.25, 4.0, log=True),),
            ((1.0,), (2.5,)),
            {"bounces": 1, "samples": 4},
            why="strength of the indirect light (1: physical); one bounce, 4 samples per pixel"),
    FitSpec("ambient_light",
            (FitParam("lux", ("lux",), 300.0, 80000.0, log=True),),
            ((2000.0,), (7000.0,), (25000.0,)),
            why="room illuminance; the filter transmission and calibration stay at their defaults"),
    FitSpec("defocus",
            (FitParam("blur_mm", (), 0.05, 3.0, log=True),
             FitParam("focus_mm", ("focus_camera_mm", "focus_projector_mm"), 150.0, 300.0)),
            tuple((b, f) for f in (180.0, 260.0) for b in (0.2, 0.26, 0.33, 0.42, 0.54, 0.7, 0.9)),
            why="one aperture and one focus distance shared by cameras and projector, fitted as the "
                "blur (circle of confusion) at the recorded points' median depth and the focus: "
                "the aperture A = blur · focus / |depth − focus| (A and focus alone trade off "
                "along a narrow valley)",
            to_term=lambda entry, values, sim: defocus_apertures(entry, values, sim.depth), step=0.05),
    FitSpec("subsurface",
            (FitParam("mfp_mm", ("mfp_mm",), 0.005, 0.6, log=True),),
            ((0.03,), (0.08,), (0.2,)),
            why="lateral spread of the light under the surface"),
    FitSpec("lens_distortion",
            (FitParam("k1_camera", ("k1_camera",), -0.12, 0.12),
             FitParam("k1_projector", ("k1_projector",), -0.12, 0.12)),
            ((0.03, 0.0), (-0.03, 0.0), (0.0, 0.03), (0.0, -0.03)),
            {"k2_camera": 0.0, "p1_camera": 0.0, "p2_camera": 0.0, "k2_projector": 0.0},
            register=True, why="the radial k1 of the cameras and of the projector dominate"),
    FitSpec("pose_error",
            (FitParam("gain", (), 0.0, 2.0),),
            ((0.6,), (1.0,), (1.4,)),
            {"translation_mm": 0.0, "rotation_deg": 0.0},
            register=True,
            why="the robot's error differs from scan to scan: each recording is simulated from the "
                "pose its registration found, the error scaled by one fitted gain (1: as registered)",
            per_recording=lambda entry, values, T, config: pose_from_registration(entry, values[0], T, config)),
    FitSpec("micro_geometry",
            (FitParam("mark_slope_deg", ("mark_slope_deg",), 0.2, 10.0, log=True),
             FitParam("roughness_spread", ("roughness_spread",), 0.0, 0.6),
             FitParam("draw", (), 0.0, 2.0, integer=True)),
            ((1.2, 0.0), (3.0, 0.0), (1.2, 0.15), (3.0, 0.25)),
            {"mark_period_mm": 1.0, "random_direction": 1.0},
            why="slope of the tool marks and the per-face roughness spread; marks 1 mm apart, "
                "their directions and the roughness factors drawn per face (3 draws searched)"),
    FitSpec("unmodelled_geometry",
            (FitParam("clamp_count", ("clamp_count",), 1.0, 4.0, integer=True),
             FitParam("clamp_height_mm", ("clamp_height_mm",), 5.0, 60.0),
             FitParam("clamp_start_side", ("clamp_start_side",), 0.0, 3.0, integer=True),
             *(FitParam(f"clamp_at_{k}", (f"clamp_at_{k}",), 0.0, 1.0) for k in range(1, 5)),
             FitParam("table_material", ("table_material",), 0.0, 4.0, integer=True)),
            (),
            {"table": 1.0},
            why="a table under the part and clamps beside it, where the recorded points off the part "
                "show them (vpp.diagnosis.fixtures measures the layout, and a bright table by its "
                "points); the clamp height and places are then fitted",
            candidates=lambda sim, spec: layout_candidates(sim, spec), always_on=True,
            relevant=lambda values, k: k < 3 or k == 7 or k - 3 < round(values[0])),
    FitSpec("material_mismatch",
            (FitParam("roughness_scale", ("roughness_scale",), 0.4, 2.5, log=True),
             FitParam("base_color_scale", ("base_color_scale",), 0.3, 2.0, log=True)),
            ((0.8, 1.0), (1.25, 1.0), (1.0, 0.7), (1.0, 1.4)),
            why="one factor on every face's roughness and one on its base colour"),
)}


def defocus_apertures(entry: dict, values, depth: float) -> dict:
    """``entry`` with the apertures whose circle of confusion at ``depth`` mm is ``values[0]`` mm
    when focused at ``values[1]`` mm (thin lens, :mod:`vpp.simulation.terms.defocus`:
    c = A |z − z_f| / z_f), within the term's range."""
    blur, focus = float(values[0]), float(values[1])
    aperture = min(blur * focus / max(abs(depth - focus), 1e-6), 50.0)
    return {**entry, "aperture_camera_mm": aperture, "aperture_projector_mm": aperture}


def pose_from_registration(entry: dict, gain: float, T_correction: np.ndarray, config) -> dict:
    """``entry`` with the pose error's fixed parts set to ``gain`` × the error that the registration
    found: T_true = T_corr · T_nominal = T_nominal · ΔT, so ΔT = T_nominal⁻¹ · T_corr · T_nominal
    (nominal scanner frame, :mod:`vpp.simulation.terms.pose_error`), clipped to the term's range."""
    from scipy.spatial.transform import Rotation

    T = np.asarray(config.T_part_scanner, float)
    delta = np.linalg.inv(T) @ np.asarray(T_correction, float) @ T
    t = np.clip(gain * delta[:3, 3], -5.0, 5.0)
    w = np.clip(gain * np.degrees(Rotation.from_matrix(delta[:3, :3]).as_rotvec()), -2.0, 2.0)
    return {**entry, "dx_mm": float(t[0]), "dy_mm": float(t[1]), "dz_mm": float(t[2]),
            "rx_deg": float(w[0]), "ry_deg": float(w[1]), "rz_deg": float(w[2])}


class Simulator:
    """Simulates the recordings' configurations with given terms and compares them with the
    recordings; every (terms, recording) pair is simulated once (a cache of discrepancies)."""

    def __init__(self, part: Part, scanner: Scanner, comparator: Comparator, configs, recorded: list[Observation],
                 seed: int = 0, scale: float = 0.25, progress: Callable[[str], None] | None = None):
        self.part = part
        self.scanner = scanner
        self.comparator = comparator
        self.configs = list(configs)
        self.recorded = recorded
        self.seed = int(seed)
        self.scale = float(scale)
        self.say = progress or (lambda msg: None)
        # Simulated intensities are compared only when every recording carries one.
        self.intensity = all(r.light for r in recorded)
        self.cache: dict[tuple[str, int], dict] = {}
        self.simulations = 0
        # the median depth (scanner z, mm) of the recorded points on the part, all recordings
        z = [cfg.to_scanner(o.points[~o.off_part])[:, 2] for cfg, o in zip(self.configs, recorded)]
        z = np.concatenate(z) if z else np.zeros(0)
        self.depth = float(np.median(z)) if len(z) else float(scanner.measurement_volume.middle)

    def seed_of(self, draw: int = 0) -> int:
        """The simulation seed of a scene draw (the same for every recording, see module doc)."""
        return self.seed + 7919 * int(draw)

    def observe(self, entry: dict | None, i: int, register: bool = False, seed: int | None = None,
                draw: int = 0) -> Observation:
        """Simulate recording ``i``'s configuration with one term (None: nominal) and observe it."""
        terms = [] if entry is None else [make_term(entry, "<diagnosis>")]
        vs = VirtualScanner(self.scanner, terms=terms, seed=self.seed_of(draw) if seed is None else seed,
                            scale=self.scale)
        scan = vs.scan(self.part, self.configs[i])
        self.simulations += 1
        return self.comparator.observe(self.configs[i], scan.points, register=register, seed=i,
                                       intensity=scan.intensity if self.intensity else None)

    def discrepancy(self, entry: dict | None, i: int, register: bool = False, draw: int = 0) -> dict:
        key = (json.dumps(entry, sort_keys=True), i) if draw == 0 else (json.dumps(entry, sort_keys=True), i, draw)
        if key not in self.cache:
            self.cache[key] = discrepancy(self.part, self.recorded[i], self.observe(entry, i, register, draw=draw))
        return self.cache[key]

    def total(self, entry: dict | None, indices, register: bool = False, draw: int = 0) -> float:
        return float(np.mean([self.discrepancy(entry, i, register, draw)["total"] for i in indices]))

    def term_entry(self, spec: "FitSpec", values) -> dict:
        """``spec``'s term entry at fitted ``values`` (shared by all recordings)."""
        entry = spec.entry(values)
        return entry if spec.to_term is None else spec.to_term(entry, values, self)


    def entry_for(self, spec: "FitSpec", values, i: int) -> dict:
        """``spec``'s term entry at fitted ``values`` for recording ``i``."""
        entry = self.term_entry(spec, values)
        if spec.per_recording is not None:
            reg = self.recorded[i].registration
            entry = spec.per_recording(entry, values, np.eye(4) if reg is None else reg.T, self.configs[i])
        return entry

    def of(self, spec: "FitSpec", values, i: int) -> dict:
        """The discrepancy of recording ``i`` with ``spec``'s term at fitted ``values``."""
        return self.discrepancy(self.entry_for(spec, values, i), i, spec.register, spec.draw(values))


@dataclass
class TermResult:
    """A term's fit and score: ``score`` (mean held-out gain), ``folds`` (per held-out recording:
    fitted values, held-out discrepancy), ``values`` (fit on all recordings), ``stage``
    ("screened" or "refined")."""

    term: str
    score: float
    folds: list[dict]
    values: tuple
    stage: str
    train_total: float = float("nan")


def folds_of(n: int) -> list[tuple[list[int], int]]:
    """Leave-one-out folds (train indices, held-out index); one recording: train on itself."""
    if n == 1:
        return [([0], 0)]
    return [([j for j in range(n) if j != h], h) for h in range(n)]


def screen(sim: Simulator, spec: FitSpec, nominal: list[float]) -> TermResult | None:
    """Stage 1: the grid on every recording; per fold the best training point is scored.
    None when the spec's candidates say the recordings show nothing for the term."""
    n = len(sim.configs)
    points = spec.candidates(sim, spec) if spec.candidates is not None else spec.points
    if not points:
        return None
    table = np.array([nominal] + [[sim.of(spec, g, i)["total"] for i in range(n)] for g in points])
    folds = []
    for train, h in folds_of(n):
        kk = 1 + int(np.argmin(table[1:, train].mean(axis=1)))  # best non-nominal point
        k = kk if spec.always_on else int(np.argmin(table[:, train].mean(axis=1)))
        folds.append({"held_out": h, "train": train, "values": points[kk - 1],
                      "start": points[kk - 1], "off": k == 0,
                      "held_out_total": float(table[k, h]), "gain": float(nominal[h] - table[k, h])})
    best_all = 1 + int(np.argmin(table[1:].mean(axis=1)))
    score = float(np.mean([f["gain"] for f in folds]))
    return TermResult(spec.term, score, folds, tuple(points[best_all - 1]), "screened",
                      float(table[best_all].mean()))


def refine(sim: Simulator, spec: FitSpec, screened: TermResult, nominal: list[float],
           maxeval: int = 8, min_improvement: float = 0.0) -> TermResult:
    """Stage 2: nlopt from each fold's best grid point on its training recordings; the fit
    replaces that point only when it improves the training discrepancy by ``min_improvement``
    (a move within the comparison's noise is the noise fitted, not the term)."""
    folds = []
    for f in screened.folds:
        values, train_total = fit(sim, spec, f["train"], f["start"], maxeval)
        start_total = float(np.mean([sim.of(spec, f["start"], i)["total"] for i in f["train"]]))
        if start_total - train_total < min_improvement:
            values, train_total = tuple(f["start"]), start_total
        # The fit may only keep the term on when it beats the nominal simulation on training.
        nominal_train = float(np.mean([nominal[i] for i in f["train"]]))
        off = train_total >= nominal_train and not spec.always_on
        h = f["held_out"]
        held = nominal[h] if off else sim.of(spec, values, h)["total"]
        folds.append({"held_out": h, "train": f["train"], "values": tuple(values), "off": off,
                      "train_total": train_total, "held_out_total": float(held),
                      "gain": float(nominal[h] - held)})
    score = float(np.mean([f["gain"] for f in folds]))
    # Parameters to report: the fold fit with the best training agreement (no extra fit).
    best = min(folds, key=lambda f: f["train_total"])
    return TermResult(spec.term, score, folds, best["values"], "refined", best["train_total"])


def fit(sim: Simulator, spec: FitSpec, train: list[int], start, maxeval: int = 8) -> tuple[tuple, float]:
    """Minimise the mean training discrepancy over the spec's continuous parameters (nlopt)."""
    import nlopt

    free = [k for k, p in enumerate(spec.params) if not p.integer
            and (spec.relevant is None or spec.relevant(start, k))]
    base = list(start)

    def total(v) -> float:
        return float(np.mean([sim.of(spec, v, i)["total"] for i in train]))

    best = [tuple(base), total(base)]
    if not free or maxeval <= 1:
        return best[0], best[1]

    def values_of(u):
        v = list(base)
        for k, x in zip(free, u):
            v[k] = spec.params[k].from_unit(x)
        return v

    def objective(u, grad):
        v = values_of(u)
        t = total(v)
        if t < best[1]:
            best[0], best[1] = tuple(v), t
        return t

    algo = nlopt.LN_BOBYQA if len(free) >= 2 else nlopt.LN_COBYLA
    opt = nlopt.opt(algo, len(free))
    opt.set_lower_bounds([0.0] * len(free))
    opt.set_upper_bounds([1.0] * len(free))
    opt.set_min_objective(objective)
    opt.set_maxeval(maxeval)
    opt.set_initial_step(spec.step)
    opt.set_xtol_abs(0.01)
    u0 = [min(max(spec.params[k].to_unit(base[k]), 0.0), 1.0) for k in free]
    try:
        opt.optimize(u0)
    except (nlopt.RoundoffLimited, RuntimeError, ValueError):
        pass  # keep the best point seen
    return best[0], best[1]
