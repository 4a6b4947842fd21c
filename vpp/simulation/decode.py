"""Phase decoding: from the 13 fringe images (and the flat one) to a projector column per pixel.

Each pixel of a camera sees, for every frequency k, N_k samples
``I_i = A + B cos(φ_k + δ_i)`` of the pattern of :mod:`vpp.simulation.patterns`, scaled by the
unknown reflectance and offset by ambient light (A, B unknown; φ_k = 2π u / T_k is sought).

**Wrapped phase (paper eq. 6).** With ``S = Σ_i I_i e^{iδ_i}`` (δ_i = 2π i / N, N >= 3, so
``Σ e^{iδ_i} = Σ e^{2iδ_i} = 0``), ``S = (N B / 2) e^{−iφ}``, hence::

    φ = atan2(−Σ I_i sin δ_i, Σ I_i cos δ_i)  mod 2π,      B = (2 / N) |S|.

B, the modulation, is in the images' unit (DN for camera images); on the projector's own
patterns it equals Ib.

**Heterodyne unwrapping (paper eq. 7–8).** Differences of wrapped phases are wrapped phases of
the difference frequencies::

    φ21  = wrap(φ2 − φ1)      frequency f2 − f1          (26 for f = 90, 116, 143)
    φ32  = wrap(φ3 − φ2)      frequency f3 − f2          (27)
    φ123 = wrap(φ32 − φ21)    frequency (f3 − f2) − (f2 − f1) = 1

Φ123 = 2π u / C has one period across the projector and so needs no unwrapping. Going down the
chain, each unwrapped coarse phase Φ_c (frequency f_c) predicts the finer one, and the fringe order
of the finer wrapped phase φ_f (frequency f_f) is the integer that matches the prediction::

    k = round((Φ_c · f_f / f_c − φ_f) / 2π),     Φ_f = φ_f + 2π k,

first Φ123 → Φ32 (f_c = 1, f_f = f3 − f2), then Φ32 → Φ3 (f_c = f3 − f2, f_f = f3). The column
comes from the finest phase, which has the smallest error in pixels::

    column = Φ3 / (2π) · T3,     T3 = C / f3.

All phases are periodic in u with period C, so the column is only defined modulo C; it is returned
in the projector's range ``[−0.5, C − 0.5)`` (so that noise around u = 0, where Φ123 sits at the
wrap, does not push a good pixel to column C).

**Noise tolerance.** Write e_k for the error of φ_k. A stage picks the wrong fringe order when its
argument is off by more than π, i.e. when (for the defaults f = 90, 116, 143)::

    stage Φ123 → Φ32:  |(f3 − f2) e123 − e32| = |26 e3 − 53 e2 + 27 e1| > π
    stage Φ32  → Φ3:   |(f3 / (f3 − f2)) e32 − e3| = |4.30 e3 − 5.30 e2|  > π

The first stage is the fragile one: errors of equal size and the worst signs break it at
|e| = π / 106 ≈ 0.030 rad, the second only at π / 9.6 ≈ 0.33 rad. For independent noise the
phase error is ``σ_φk = σ sqrt(2 / N_k) / B`` (σ the image noise, in the unit of B); with σ = 2 DN
and B = 115 that is 0.014, 0.012, 0.010 rad for N = 3, 4, 6, the first stage's argument has a
standard deviation of 0.80 rad, and about 1e-4 of the pixels take a wrong order (an error of
whole finest periods, T3 ≈ 9 px, or more). Where no order is wrong the column error is
``σ_col = σ_φ3 · T3 / 2π`` (0.014 px in that example).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vpp.simulation.patterns import FringeSpec

__all__ = ["Decoded", "decode", "heterodyne_phase", "unwrap_heterodyne", "wrap", "wrapped_phase"]

TWO_PI = 2.0 * np.pi


def wrap(phase) -> np.ndarray:
    """``phase mod 2π`` in ``[0, 2π)``, float64, any shape; NaN stays NaN.

    ``np.mod`` alone can return exactly 2π for a tiny negative input (−1e-17 mod 2π rounds to
    2π), which is outside the half-open range; such values are mapped to 0.
    """
    out = np.mod(np.asarray(phase, dtype=np.float64), TWO_PI)
    return np.where(out >= TWO_PI, 0.0, out)  # only the rounding case; NaN compares False


def _wrap_turn(phase: np.ndarray) -> np.ndarray:
    """:func:`wrap` of float64 values inside (−2π, 2π), to the last bit (up to the sign of a
    zero) and without ``np.mod``'s division: ``fmod`` leaves such values as they are, and the
    negative ones get 2π added, the one rounding ``np.mod`` does too."""
    out = np.where(phase < 0, phase + TWO_PI, phase)
    return np.where(out >= TWO_PI, 0.0, out)


def wrapped_phase(images_k, shifts_k) -> tuple[np.ndarray, np.ndarray]:
    """Wrapped phase and modulation of one frequency by N-step phase shifting (paper eq. 6).

    ``φ = atan2(−Σ_i I_i sin δ_i, Σ_i I_i cos δ_i) mod 2π`` and ``B = (2 / N) |Σ_i I_i e^{iδ_i}|``.
    The sign matches :func:`vpp.simulation.patterns.pattern_values`: for
    ``I_i = A + B cos(φ + δ_i)`` the result is exactly φ (mod 2π) and B.

    Args:
        images_k: ``(N, *S)`` the N phase-shifted images of one frequency, float or integer, in
            any unit (DN for camera images).
        shifts_k: ``(N,)`` their phase shifts δ_i in radians, equally spaced over 2π, N >= 3.

    Returns:
        ``(phase, modulation)``, each ``(*S)`` float64: phase in ``[0, 2π)`` radians, modulation
        in the images' unit. NaN in any image gives NaN for that pixel.
    """
    images = np.asarray(images_k, dtype=np.float64)
    shifts = np.asarray(shifts_k, dtype=np.float64)
    if shifts.ndim != 1 or shifts.size < 3:
        raise ValueError(f"wrapped_phase: expected shifts of shape (N,) with N >= 3, got shape {shifts.shape}")
    if images.ndim < 1 or images.shape[0] != shifts.size:
        raise ValueError(
            f"wrapped_phase: expected images of shape ({shifts.size}, ...) to match the "
            f"{shifts.size} shifts, got shape {images.shape}"
        )
    phase, s_cos, s_sin = _phase_sums(images, shifts)
    modulation = (2.0 / shifts.size) * np.hypot(s_cos, s_sin)
    return phase, modulation


def _phase_sums(images: np.ndarray, shifts: np.ndarray):
    """The wrapped phase of :func:`wrapped_phase` and its two sums Σ I cos δ, Σ I sin δ."""
    s_cos = np.tensordot(np.cos(shifts), images, axes=1)
    s_sin = np.tensordot(np.sin(shifts), images, axes=1)
    return _wrap_turn(np.arctan2(-s_sin, s_cos)), s_cos, s_sin


def heterodyne_phase(images, spec: FringeSpec) -> np.ndarray:
    """φ123 alone: ``decode(images, spec, 0.0).phi123`` to the last bit, without the modulations,
    the unwrapping into columns and the validity tests (the learned model's features need only
    this phase; see :mod:`vpp.coverage.features`).

    Args:
        images: ``(n_patterns + 1, *S)`` or ``(n_patterns, *S)`` the fringe images (the flat one
            is not used), DN.
    Returns:
        ``(*S)`` float64 in ``[0, 2π)``.
    """
    images = np.asarray(images)
    if images.ndim < 1 or images.shape[0] not in (spec.n_patterns, spec.n_patterns + 1):
        raise ValueError(f"heterodyne_phase: expected {spec.n_patterns} fringe images (and the flat one), "
                         f"got shape {images.shape}")
    fringe = images[: spec.n_patterns]
    phases = np.stack([_phase_sums(np.asarray(fringe[sl], np.float64), np.asarray(d, np.float64))[0]
                       for sl, d in zip(spec.slices, spec.shifts)])
    return _heterodyne(phases)[1]


def _heterodyne(phases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(φ32, φ123) of the three wrapped phases ``phases`` (3, *S): ``φ21 = wrap(φ2 − φ1)``,
    ``φ32 = wrap(φ3 − φ2)``, ``φ123 = wrap(φ32 − φ21)``. Phases in [0, 2π) have differences in
    (−2π, 2π), which :func:`_wrap_turn` wraps without a division; other input goes through
    :func:`wrap`."""
    phi1, phi2, phi3 = phases
    w = _wrap_turn if np.all((phases >= 0) & (phases < TWO_PI)) else wrap   # NaN compares False
    phi32 = w(phi3 - phi2)
    return phi32, w(phi32 - w(phi2 - phi1))


def _unwrap_with(coarse: np.ndarray, f_coarse: int, fine: np.ndarray, f_fine: int) -> np.ndarray:
    """Unwrap the wrapped phase ``fine`` (frequency ``f_fine``) with the unwrapped phase
    ``coarse`` (frequency ``f_coarse``): ``fine + 2π round((coarse f_fine / f_coarse − fine) / 2π)``."""
    order = np.round((coarse * (f_fine / f_coarse) - fine) / TWO_PI)
    return fine + TWO_PI * order


def unwrap_heterodyne(phases, spec: FringeSpec) -> tuple[np.ndarray, np.ndarray]:
    """Heterodyne unwrapping of three wrapped phases into the heterodyne phase and a column.

    ``φ21 = wrap(φ2 − φ1)``, ``φ32 = wrap(φ3 − φ2)``, ``φ123 = wrap(φ32 − φ21)`` (frequency 1,
    ``Φ123 = 2π u / C``); then Φ123 → Φ32 → Φ3 with ``k = round((Φ_c f_f / f_c − φ_f) / 2π)``,
    and ``column = Φ3 / (2π) · T3`` taken modulo C into ``[−0.5, C − 0.5)``. See the module
    docstring for the noise each stage tolerates.

    Args:
        phases: ``(3, *S)`` wrapped phases φ1, φ2, φ3 in radians (coarsest frequency first).
        spec: the fringe patterns (frequencies and C).

    Returns:
        ``(phi123, column)``, each ``(*S)`` float64: φ123 in ``[0, 2π)`` radians and the
        projector column in projector pixels. NaN in gives NaN out.
    """
    phases = np.asarray(phases, dtype=np.float64)
    if phases.ndim < 1 or phases.shape[0] != 3:
        raise ValueError(f"unwrap_heterodyne: expected phases of shape (3, ...), got shape {phases.shape}")
    f1, f2, f3 = spec.frequencies
    phi32, phi123 = _heterodyne(phases)
    unwrapped32 = _unwrap_with(phi123, 1, phi32, f3 - f2)
    unwrapped3 = _unwrap_with(unwrapped32, f3 - f2, phases[2], f3)
    column = unwrapped3 / TWO_PI * spec.periods[2]
    c = spec.columns
    column = np.mod(column + 0.5, c) - 0.5
    return phi123, column


@dataclass(frozen=True)
class Decoded:
    """What decoding yields at each camera pixel; every array has the images' pixel shape ``S``.

    Attributes:
        column: float64, the projector column in projector pixels (pixel centres at integers),
            NaN where not ``valid``.
        phi123: float64, the heterodyne phase φ123 in ``[0, 2π)`` radians (kept where invalid too,
            for diagnosis; NaN only where the images were).
        modulation: float64, the smallest modulation B of the three frequencies, in the images'
            unit (DN).
        saturated: bool, some fringe image reached the saturation value.
        valid: bool, the pixel decodes: modulation >= threshold for every frequency, no fringe
            image saturated, column finite and inside ``[−0.5, C − 0.5]``.
    """

    column: np.ndarray
    phi123: np.ndarray
    modulation: np.ndarray
    saturated: np.ndarray
    valid: np.ndarray


#: Projector columns this close to either border are not decoded (see :func:`decode`).
BORDER_PX = 1.0


def decode(images, spec: FringeSpec, min_modulation_dn: float, saturation_dn: float = 255) -> Decoded:
    """Decode a scan's image stack into projector columns.

    A pixel is valid where ``B_k >= min_modulation_dn`` for k = 1, 2, 3, no fringe image is
    ``>= saturation_dn`` (the flat image is not tested: it is the full-white reference, not used
    to decode, and overexposing it alone does not corrupt any phase), and the column from
    :func:`unwrap_heterodyne` lies in ``[−0.5 + b, C − 0.5 − b]`` with b = ``BORDER_PX``: the
    column wraps modulo C, so a pixel lit by the last projector column can decode as the first
    one (and triangulate far off the surface, seen in a lens-distortion test); the outermost
    columns are therefore not trusted, as a real decoder does not.

    Args:
        images: ``(n_patterns + 1, *S)`` the fringe images in projection order and then the flat
            image, float or integer, in DN.
        spec: the fringe patterns that were projected.
        min_modulation_dn: the modulation threshold (``decoder.min_modulation_dn``), DN.
        saturation_dn: the value at which the sensor saturates, DN (255 for 8 bits).

    Returns:
        A :class:`Decoded` with arrays of shape ``S``. A pixel whose fringe images all stay below
        ``min_modulation_dn / 2`` cannot reach the threshold (B ≤ 2 max I) and is not decoded:
        invalid, with NaN column, phase and modulation.
    """
    images = np.asarray(images)
    if images.ndim < 1 or images.shape[0] != spec.n_patterns + 1:
        raise ValueError(
            f"decode: expected images of shape ({spec.n_patterns + 1}, ...) "
            f"({spec.n_patterns} fringe images and the flat one), got shape {images.shape}"
        )
    fringe = images[: spec.n_patterns]
    saturated = np.any(fringe >= saturation_dn, axis=0)
    # B = (2/N)|Σ I_i e^{iδ_i}| ≤ 2 max_i I_i: a pixel whose fringe images all stay below half the
    # threshold cannot decode (a dark pixel, most of a scan's background); it is left out.
    lit = np.max(fringe, axis=0) >= 0.5 * min_modulation_dn if min_modulation_dn > 0 else None
    if lit is not None and lit.all():
        lit = None
    sub = fringe if lit is None else fringe[:, lit]
    results = [wrapped_phase(sub[sl], d) for sl, d in zip(spec.slices, spec.shifts)]
    phases = np.stack([p for p, _ in results])
    modulations = np.stack([b for _, b in results])
    phi123, column = unwrap_heterodyne(phases, spec)
    # NaN modulation or column compares False, so such pixels come out invalid.
    valid = (
        np.all(modulations >= min_modulation_dn, axis=0)
        & ~(saturated if lit is None else saturated[lit])
        & (column >= BORDER_PX - 0.5)
        & (column <= spec.columns - 0.5 - BORDER_PX)
    )
    column = np.where(valid, column, np.nan)
    modulation = modulations.min(axis=0)
    if lit is not None:
        full = [np.full(lit.shape, np.nan) for _ in range(3)]
        for out, v in zip(full, (column, phi123, modulation)):
            out[lit] = v
        column, phi123, modulation = full
        ok = np.zeros(lit.shape, bool)
        ok[lit] = valid
        valid = ok
    return Decoded(column=column, phi123=phi123, modulation=modulation, saturated=saturated, valid=valid)
