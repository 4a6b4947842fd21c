"""The reality twin: the virtual scanner with every physics term on and nuisance drawn per scan.

No real scanner is at hand, so ground truth comes from this twin (DESIGN.md "Reality twin"). Each
scan draws its nuisance from one documented, seeded distribution (:data:`NUISANCE`), so that
recordings differ from the nominal simulation the way a real scanner's do: materials vary per
face, surfaces carry tool marks, the robot misses the pose, the LED's output drifts, the room has
light, the lenses are not perfectly calibrated, light bounces, optics blur, the part sits on a
table and may be clamped.

The distribution (U = uniform, logU = log-uniform, per scan):

=====================  ==================================================================
term                   parameters
=====================  ==================================================================
material_mismatch      roughness_scale logU(0.8, 1.25), base_color_scale U(0.85, 1.1),
                       face_spread U(0.05, 0.25) (per-face roughness/albedo spread)
micro_geometry         mark_period_mm U(0.2, 1.2), mark_slope_deg U(0.5, 4), random_direction 1,
                       roughness_spread U(0.05, 0.3)
pose_error             translation_mm U(0.1, 1.0), rotation_deg U(0.01, 0.1)
ambient_light          lux U(100, 1000)
lens_distortion        k1_camera U(-0.004, 0.004), k1_projector U(-0.004, 0.004)
interreflection        bounces 1, samples ``samples`` (4 by default)
defocus                aperture_camera_mm U(1, 3), aperture_projector_mm U(1, 4), focus at the
                       middle of the range
subsurface             mfp_mm U(0.002, 0.02)
unmodelled_geometry    table 1, clamp_count 0–2 (uniform integer)
exposure (nuisance)    the LED's output: exposure × U(0.85, 1.15)
sensor noise           always on (shot and read noise)
=====================  ==================================================================

One *setup*, many scans: a dataset draws everything per scan (DESIGN.md), but when one plan is
executed the part, its fixtures, the room and the scanner's optics stay what they are from one pose
to the next. ``RealityTwin(..., setup_seed=S)`` draws the terms of the setup (every term but
:data:`PER_SCAN`) and their random placements from ``S`` alone, so that the scans of one execution
share them, while the robot's pose error, the LED's drift, the sensor noise and the Monte-Carlo
paths still come from each scan's own ``seed``.
"""

from __future__ import annotations

import numpy as np

from vpp.simulation.config import ScanConfig
from vpp.simulation.part import Part
from vpp.simulation.render import Scene
from vpp.simulation.scanner import Scanner
from vpp.simulation.terms import make_term
from vpp.simulation.virtual import VirtualScanner


#: Terms drawn per scan even within one setup: the robot misses each pose afresh.
PER_SCAN = ("pose_error",)


def draw_nuisance(seed: int, samples: int = 4) -> tuple[list[dict], float]:
    """The terms (as ``{"type": ..., params}``) and the exposure factor of one reality-twin scan."""
    rng = np.random.default_rng([int(seed), 20261214])
    u = rng.uniform

    def logu(a, b):
        return float(np.exp(u(np.log(a), np.log(b))))

    terms = [
        {"type": "material_mismatch", "roughness_scale": logu(0.8, 1.25),
         "base_color_scale": float(u(0.85, 1.1)), "face_spread": float(u(0.05, 0.25))},
        {"type": "micro_geometry", "mark_period_mm": float(u(0.2, 1.2)), "mark_slope_deg": float(u(0.5, 4.0)),
         "random_direction": 1, "roughness_spread": float(u(0.05, 0.3))},
        {"type": "pose_error", "translation_mm": float(u(0.1, 1.0)), "rotation_deg": float(u(0.01, 0.1))},
        {"type": "ambient_light", "lux": float(u(100.0, 1000.0))},
        {"type": "lens_distortion", "k1_camera": float(u(-0.004, 0.004)),
         "k1_projector": float(u(-0.004, 0.004))},
        {"type": "interreflection", "bounces": 1, "samples": int(samples)},
        {"type": "defocus", "aperture_camera_mm": float(u(1.0, 3.0)),
         "aperture_projector_mm": float(u(1.0, 4.0))},
        {"type": "subsurface", "mfp_mm": float(u(0.002, 0.02))},
        {"type": "unmodelled_geometry", "table": 1, "clamp_count": int(rng.integers(0, 3))},
    ]
    return terms, float(u(0.85, 1.15))


class RealityTwin(VirtualScanner):
    """A :class:`VirtualScanner` with the nuisance of :func:`draw_nuisance` (see module doc)."""

    def __init__(self, scanner: Scanner, seed: int = 0, scale: float = 1.0, samples: int = 4,
                 exclude: tuple[str, ...] = (), setup_seed: int | None = None):
        entries, self.exposure_factor = draw_nuisance(seed, samples)
        self.setup_seed = None if setup_seed is None else int(setup_seed)
        if self.setup_seed is not None:
            setup = {e["type"]: e for e in draw_nuisance(self.setup_seed, samples)[0]}
            entries = [e if e["type"] in PER_SCAN else setup[e["type"]] for e in entries]
        self.entries = [e for e in entries if e["type"] not in exclude]
        super().__init__(scanner, [make_term(e, "<reality twin>") for e in self.entries], seed=seed,
                         scale=scale, noise=True)

    def build_scene(self, part: Part, config: ScanConfig, hr: bool = False) -> Scene:
        scene = super().build_scene(part, config, hr)
        return scene.replace(exposure_us=scene.exposure_us * self.exposure_factor)

    def term_generators(self):
        if self.setup_seed is None:
            return super().term_generators()
        # the setup's terms draw from the setup's generator, in the same order in every scan
        own = super().term_generators()
        setup = np.random.default_rng([self.setup_seed, 7])
        return lambda term: own(term) if term.name in PER_SCAN else setup

    def describe(self) -> dict:
        return {"reality_twin": True, "seed": self.seed, "setup_seed": self.setup_seed, "terms": self.entries,
                "exposure_factor": self.exposure_factor}


def reality_twin(scanner: Scanner, part: Part | None = None, seed: int = 0, scale: float = 1.0,
                 samples: int = 4) -> RealityTwin:
    """The reality twin of ``scanner`` for one scan (``part`` is accepted for symmetry, unused)."""
    return RealityTwin(scanner, seed=seed, scale=scale, samples=samples)
