"""The multi-frequency heterodyne phase-shifting patterns that the projector shows.

The scanner projects, in this order, N_1 + N_2 + N_3 sinusoidal fringe patterns (N_k phase steps
of frequency f_k, the coarsest frequency first) and then one flat, full-white pattern (paper eq. 5)::

    I_{k,i}(u) = I0 + Ib cos(2π u / T_k + δ_{k,i}),   T_k = C / f_k,   δ_{k,i} = 2π i / N_k,
    i = 0 … N_k − 1,                                    I_flat(u) = 255.

``u`` is the continuous projector coordinate along the pattern axis, in projector pixels, with the
OpenCV convention: the centre of pixel column ``j`` is at ``u = j``, so the projector spans
``[−0.5, C − 0.5]``. ``C`` (``FringeSpec.columns``) is the projector's extent along that axis (its
width for ``pattern_axis = "x"``). Intensities are in projector digital levels, 0–255.

With the defaults (I0 = 125, Ib = 115, f = (90, 116, 143), N = (3, 4, 6)) that is 13 fringe patterns
and the flat one, 14 images per scan. The three frequencies are chosen so that their beat
``(f3 − f2) − (f2 − f1)`` is 1: the heterodyne phase Φ123 (see :mod:`vpp.simulation.decode`) then
has exactly one period across the projector and identifies every column without ambiguity.

Light transport is linear in the projected pattern, so the renderer traces each configuration once
and calls :func:`pattern_values` with the projector coordinate that each traced path reaches;
:func:`pattern_images` gives the 8-bit images a real projector would display.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np

__all__ = ["FLAT_VALUE", "FringeSpec", "pattern_images", "pattern_values"]

FLAT_VALUE = 255.0
"""Pattern value of the flat (full-white) pattern that follows the fringe patterns."""


def _as_int_tuple(name: str, values, expected: str) -> tuple[int, ...]:
    """Return ``values`` as a tuple of three Python ints, or raise ``ValueError`` naming ``name``."""
    try:
        items = tuple(values)
    except TypeError:
        raise ValueError(f"FringeSpec.{name}: expected {expected}, got {values!r}") from None
    ints = []
    for v in items:
        # bool is an Integral, but True as a frequency or step count is certainly a mistake.
        if isinstance(v, bool) or not isinstance(v, Real) or not float(v).is_integer():
            raise ValueError(f"FringeSpec.{name}: expected {expected}, got {values!r}")
        ints.append(int(v))
    if len(ints) != 3:
        raise ValueError(f"FringeSpec.{name}: expected {expected}, got {len(ints)} values {values!r}")
    return tuple(ints)


@dataclass(frozen=True)
class FringeSpec:
    """The fringe patterns of one projector: contrast, frequencies, phase steps and extent.

    Attributes:
        I0: mean pattern value, in projector levels (0–255). Default 125.
        Ib: fringe amplitude, in projector levels; ``I0 − Ib >= 0`` and ``I0 + Ib <= 255`` so that
            no pattern clips. Default 115.
        frequencies: ``(f1, f2, f3)``, the number of fringe periods across the projector, three
            strictly increasing positive integers whose beat ``(f3 − f2) − (f2 − f1)`` is 1.
            Default ``(90, 116, 143)``.
        steps: ``(N1, N2, N3)``, the number of phase steps of each frequency, each at least 3.
            Default ``(3, 4, 6)``.
        columns: ``C``, the projector's extent along the pattern axis, in projector pixels (its
            width when fringes vary along columns). Must be at least ``2 f3`` so that the finest
            fringe period is at least two pixels (the projector could not display it otherwise).

    Raises:
        ValueError: on any of the conditions above, saying what was expected and what arrived.

    Example:
        >>> spec = FringeSpec(columns=1280)
        >>> spec.n_patterns, [round(t, 3) for t in spec.periods]
        (13, [14.222, 11.034, 8.951])
    """

    columns: int
    I0: float = 125.0
    Ib: float = 115.0
    frequencies: tuple[int, int, int] = (90, 116, 143)
    steps: tuple[int, int, int] = (3, 4, 6)

    def __post_init__(self) -> None:
        freqs = _as_int_tuple("frequencies", self.frequencies, "three positive integers (f1, f2, f3)")
        steps = _as_int_tuple("steps", self.steps, "three integers (N1, N2, N3), each >= 3")
        f1, f2, f3 = freqs
        if not (0 < f1 < f2 < f3):
            raise ValueError(
                f"FringeSpec.frequencies: expected three strictly increasing positive integers, "
                f"got {freqs}"
            )
        beat = (f3 - f2) - (f2 - f1)
        if beat != 1:
            raise ValueError(
                f"FringeSpec.frequencies: expected a beat (f3 - f2) - (f2 - f1) of 1 so that the "
                f"heterodyne phase has one period across the projector, got {freqs} with beat {beat}"
            )
        if min(steps) < 3:
            raise ValueError(f"FringeSpec.steps: expected each number of phase steps >= 3, got {steps}")
        if isinstance(self.columns, bool) or not isinstance(self.columns, Integral):
            raise ValueError(f"FringeSpec.columns: expected an integer number of pixels, got {self.columns!r}")
        if self.columns < 2 * f3:
            raise ValueError(
                f"FringeSpec.columns: expected at least 2 * f3 = {2 * f3} pixels so that the finest "
                f"fringe period is >= 2 projector pixels, got {self.columns}"
            )
        i0, ib = float(self.I0), float(self.Ib)
        if not (np.isfinite(i0) and np.isfinite(ib) and ib > 0 and i0 - ib >= 0 and i0 + ib <= 255):
            raise ValueError(
                f"FringeSpec.I0/Ib: expected Ib > 0, I0 - Ib >= 0 and I0 + Ib <= 255, "
                f"got I0={self.I0!r}, Ib={self.Ib!r}"
            )
        # Normalise once (lists from JSON, numpy ints) so that equal specs compare and hash equal.
        object.__setattr__(self, "frequencies", freqs)
        object.__setattr__(self, "steps", steps)
        object.__setattr__(self, "columns", int(self.columns))
        object.__setattr__(self, "I0", i0)
        object.__setattr__(self, "Ib", ib)

    @property
    def periods(self) -> tuple[float, float, float]:
        """``(T1, T2, T3)``, the fringe periods ``T_k = C / f_k``, in projector pixels."""
        return tuple(self.columns / f for f in self.frequencies)

    @property
    def shifts(self) -> list[np.ndarray]:
        """The phase shifts of each frequency: ``[δ_1, δ_2, δ_3]``, ``δ_k = 2π i / N_k``, each a
        ``(N_k,)`` float64 array in radians, in the order the patterns are projected."""
        return [2.0 * np.pi * np.arange(n) / n for n in self.steps]

    @property
    def n_patterns(self) -> int:
        """Number of fringe patterns, ``N1 + N2 + N3`` (13 by default); the flat pattern follows
        them, so a scan has ``n_patterns + 1`` images."""
        return int(sum(self.steps))

    @property
    def slices(self) -> list[slice]:
        """Where each frequency's N_k patterns sit in the image stack: ``images[slices[k]]``."""
        ends = np.cumsum(self.steps)
        return [slice(int(e - n), int(e)) for e, n in zip(ends, self.steps)]


def _pattern_table(spec: FringeSpec) -> tuple[np.ndarray, np.ndarray]:
    """Per fringe pattern, its angular frequency ``2π / T_k`` (rad per projector pixel) and its
    shift ``δ_{k,i}`` (rad): two ``(n_patterns,)`` float64 arrays in projection order."""
    omega = np.concatenate(
        [np.full(n, 2.0 * np.pi * f / spec.columns) for f, n in zip(spec.frequencies, spec.steps)]
    )
    delta = np.concatenate(spec.shifts)
    return omega, delta


def pattern_values(u, spec: FringeSpec) -> np.ndarray:
    """The value of every pattern at continuous projector coordinates ``u``.

    ``I_{k,i}(u) = I0 + Ib cos(2π u / T_k + δ_{k,i})`` for the fringe patterns in projection order,
    then ``255`` for the flat pattern. No rounding: this is what the renderer evaluates at the
    projector coordinate each traced path reaches (one vectorised call per trace, no loop over
    points). Coordinates outside the projector ``[−0.5, C − 0.5]`` are evaluated as well (the
    cosine simply continues); masking light that misses the projector is the renderer's job.

    Args:
        u: projector coordinate along the pattern axis, in projector pixels (pixel ``j``'s centre
            at ``u = j``); any shape ``S``, array-like of floats.
        spec: the fringe patterns.

    Returns:
        ``(n_patterns + 1, *S)`` float64, pattern values in projector levels (0–255); the last
        entry is the flat pattern.
    """
    u = np.asarray(u, dtype=np.float64)
    omega, delta = _pattern_table(spec)
    out = np.empty((spec.n_patterns + 1,) + u.shape, dtype=np.float64)
    fringes = out[:-1].reshape(spec.n_patterns, -1)
    np.multiply(omega[:, None], u.reshape(1, -1), out=fringes)
    fringes += delta[:, None]
    np.cos(fringes, out=fringes)
    fringes *= spec.Ib
    fringes += spec.I0
    out[-1] = FLAT_VALUE
    return out


def pattern_images(spec: FringeSpec, width: int, height: int, axis: str = "x", dtype=np.uint8) -> np.ndarray:
    """The images a projector displays: every pattern sampled at pixel centres and rounded.

    Args:
        spec: the fringe patterns; ``spec.columns`` must equal the image extent along ``axis``.
        width, height: image size in projector pixels.
        axis: ``"x"``: fringes vary along columns (``u`` = column index, constant down each
            column); ``"y"``: along rows (``u`` = row index).
        dtype: output dtype; values are always rounded to whole levels (the projector is 8-bit).

    Returns:
        ``(n_patterns + 1, height, width)`` array of ``dtype``: the fringe patterns in projection
        order, then the flat (255) pattern.

    Raises:
        ValueError: for an unknown axis or an extent along it that differs from ``spec.columns``.
    """
    if axis not in ("x", "y"):
        raise ValueError(f"pattern_images: expected axis 'x' or 'y', got {axis!r}")
    extent = width if axis == "x" else height
    if extent != spec.columns:
        raise ValueError(
            f"pattern_images: expected the image extent along axis {axis!r} to equal "
            f"FringeSpec.columns = {spec.columns}, got {extent}"
        )
    line = np.rint(pattern_values(np.arange(extent, dtype=np.float64), spec))  # (n, extent)
    shaped = line[:, None, :] if axis == "x" else line[:, :, None]
    return np.broadcast_to(shaped, (line.shape[0], height, width)).astype(dtype)


def accumulate_signal(weight: np.ndarray, u: np.ndarray, spec: FringeSpec,
                      blur_px: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
    """Σ_s weight[p, s] · I_k(u[p, s]) / 255 for every pattern k: the signal that paths bring.

    Light transport is linear in the projected pattern, so a pixel reached by paths s with
    throughput ``weight`` (DN at full white) landing at projector coordinates ``u`` records
    Σ_s weight · value_k(u) / 255 under pattern k. ``blur_px`` (same shape, projector pixels) is a
    Gaussian blur of the pattern along its axis seen by each path (projector defocus, subsurface
    scattering): a cosine of angular frequency ω keeps its mean and has its amplitude multiplied by
    exp(−(ω σ)² / 2); the flat pattern is unchanged.

    The phase shifts make every pattern of one frequency a linear combination of two sums,
    Σ w cos(ω u + δ) = cos δ · Σ w cos ω u − sin δ · Σ w sin ω u, so only one cosine and one sine
    per frequency and path are evaluated (6 instead of 13), and paths of zero weight are skipped.

    Args:
        weight, u: (P, S) float arrays (S = 1 for the direct term alone).
    Returns:
        (n_patterns + 1, P) float64, added into ``out`` when given.
    """
    weight = np.asarray(weight, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    p = weight.shape[0]
    if out is None:
        out = np.zeros((spec.n_patterns + 1, p))
    w = weight.reshape(p, -1)
    nz = w != 0
    rows = np.nonzero(nz)[0]
    wv = w[nz] / FLAT_VALUE
    uv = u.reshape(p, -1)[nz]
    bv = None if blur_px is None else np.asarray(blur_px, np.float64).reshape(p, -1)[nz]
    total = np.bincount(rows, weights=wv, minlength=p)
    out[-1] += total * FLAT_VALUE  # = flat_pattern_signal(weight) for S = 1, to the bit
    row = 0
    for f, sl, shifts in zip(spec.frequencies, spec.slices, spec.shifts):
        omega = 2.0 * np.pi * f / spec.columns
        theta = omega * uv
        amp = wv if bv is None else wv * np.exp(-0.5 * (omega * bv) ** 2)
        sum_c = np.bincount(rows, weights=amp * np.cos(theta), minlength=p)
        sum_s = np.bincount(rows, weights=amp * np.sin(theta), minlength=p)
        for delta in shifts:
            out[row] += spec.I0 * total + spec.Ib * (np.cos(delta) * sum_c - np.sin(delta) * sum_s)
            row += 1
    return out


def flat_pattern_signal(weight: np.ndarray) -> np.ndarray:
    """(P,) the flat pattern's row of :func:`accumulate_signal` for one path per sample
    (``weight`` (P,), DN at full white), with the same rounding: ``weight / 255 · 255``."""
    w = np.asarray(weight, dtype=np.float64)
    out = np.zeros(len(w))
    nz = w != 0
    out[nz] = w[nz] / FLAT_VALUE
    return out * FLAT_VALUE
