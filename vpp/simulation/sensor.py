"""The camera sensor: linear, then noise, then rounding and clipping (DESIGN.md "Sensor").

    DN = clip(round(signal + noise), 0, 2^bits − 1),   signal = 255 · (L / L_ref) · (t / t_ref)

Noise is shot noise (``electrons_per_dn`` electrons per DN, Poisson, taken as Gaussian with
variance signal / electrons_per_dn, which is exact to well below one DN above a few electrons)
plus read noise (``read_noise_dn``). The noise of each (pixel, pattern) is drawn from a counter-
based generator keyed by (seed, camera, pattern, pixel index): the same pixel gets the same noise
whether the whole image or a few pixels are rendered, which is what lets the per-point feature path
give exactly the image path's values.
"""

from __future__ import annotations

import numpy as np

from vpp.simulation.scanner import Sensor

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _splitmix(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser, vectorised over uint64 (a good 64-bit hash)."""
    with np.errstate(over="ignore"):
        z = x + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return z ^ (z >> np.uint64(31))


def keyed_normal_pair(keys: np.ndarray, stream: int) -> tuple[np.ndarray, np.ndarray]:
    """Two independent standard normal deviates per uint64 key, deterministic in (key, stream).

    One hash gives two 32-bit uniforms, Box–Muller turns them into two normals (cos and sin).
    """
    k = np.asarray(keys, np.uint64)
    with np.errstate(over="ignore"):
        h = _splitmix(k ^ _splitmix(np.full(1, stream, np.uint64)))
    # float32 is ample for noise (the deviates feed a rounding to integer DN) and twice as fast.
    u1 = ((h >> np.uint64(32)).astype(np.float32) + np.float32(0.5)) * np.float32(1.0 / 2.0 ** 32)
    u2 = (h & np.uint64(0xFFFFFFFF)).astype(np.float32) * np.float32(2.0 * np.pi / 2.0 ** 32)
    r = np.sqrt(np.float32(-2.0) * np.log(u1))
    return r * np.cos(u2), r * np.sin(u2)


def keyed_normal(keys: np.ndarray, stream: int) -> np.ndarray:
    """One standard normal deviate per uint64 key, deterministic in (key, stream)."""
    return keyed_normal_pair(keys, stream)[0]


def noise_stream(seed: int, camera: int, pattern: int) -> int:
    """The stream number of one (seed, camera, pattern) triple."""
    return (int(seed) * 1_000_003 + camera * 101 + pattern) & 0xFFFFFFFFFFFF


def expose(signal: np.ndarray, sensor: Sensor, pixel_ids: np.ndarray, seed: int, camera: int,
           noise: bool = True, normals: dict | None = None, patterns=None) -> np.ndarray:
    """(K, P) signal in DN (float) to (K, P) recorded DN (float64 holding integers 0..max_dn).

    ``pixel_ids``: (P,) flat indices of the pixels in their full-resolution image (noise keys).
    ``normals``: a dict this call fills with the standard normals it draws (and reuses where
    filled): the same pixels exposed again (another exposure time of one pose) draw the same
    numbers, so passing one dict to each such call saves the hashing.
    ``patterns``: the pattern index of each of the K rows (default 0..K−1), which keys its noise:
    exposing only some patterns of a stack gives exactly their rows of the whole stack's result.
    """
    signal = np.asarray(signal, np.float64)
    out = np.empty_like(signal)
    keys = np.asarray(pixel_ids, np.uint64)
    normals = {} if normals is None else normals
    rows = range(signal.shape[0]) if patterns is None else [int(j) for j in patterns]
    if len(rows) != signal.shape[0]:
        raise ValueError(f"expose: {len(rows)} pattern indices for {signal.shape[0]} rows")
    for k, j in enumerate(rows):
        s = np.maximum(signal[k], 0.0)
        if noise:
            pair = j - j % 2  # patterns 2i and 2i + 1 share one hash (Box–Muller's two outputs)
            z = normals.get(pair)
            if z is None:
                z = normals[pair] = keyed_normal_pair(keys, noise_stream(seed, camera, pair))
            sigma = np.sqrt(s / sensor.electrons_per_dn + sensor.read_noise_dn ** 2)
            s = s + sigma * z[j % 2]
        np.clip(np.rint(s), 0, sensor.max_dn, out=out[k])
    return out
