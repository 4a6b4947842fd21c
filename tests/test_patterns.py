"""Fringe patterns and phase decoding against answers known in closed form."""

import numpy as np
import pytest

from vpp.simulation.decode import Decoded, _wrap_turn, decode, heterodyne_phase, unwrap_heterodyne, wrap, wrapped_phase
from vpp.simulation.patterns import FringeSpec, pattern_images, pattern_values

SPECS = {
    "C1280": FringeSpec(columns=1280),
    "C160": FringeSpec(columns=160, frequencies=(10, 13, 17)),
}


def circular_error(a, b, period):
    """Signed ``a − b`` taken into ``[−period/2, period/2)``."""
    return np.mod(a - b + period / 2, period) - period / 2


def test_fringe_spec_defaults():
    spec = SPECS["C1280"]
    assert spec.n_patterns == 13
    np.testing.assert_allclose(spec.periods, (1280 / 90, 1280 / 116, 1280 / 143), rtol=0, atol=1e-12)
    assert [len(d) for d in spec.shifts] == [3, 4, 6]
    np.testing.assert_allclose(spec.shifts[1], [0, np.pi / 2, np.pi, 3 * np.pi / 2], atol=1e-15)
    assert FringeSpec(columns=1280, frequencies=[90, 116, 143]) == spec


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(frequencies=(90, 116, 144)), "beat"),
        (dict(frequencies=(90, 117, 143)), "beat"),
        (dict(frequencies=(116, 90, 143)), "strictly increasing"),
        (dict(frequencies=(90.5, 116, 143)), "integers"),
        (dict(frequencies=(90, 116)), "three"),
        (dict(steps=(3, 2, 6)), ">= 3"),
        (dict(I0=125, Ib=140), "I0 - Ib >= 0"),
        (dict(I0=150, Ib=115), "I0 \\+ Ib <= 255"),
        (dict(columns=200), "2 \\* f3"),
    ],
)
def test_fringe_spec_rejects(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FringeSpec(**{"columns": 1280, **kwargs})


def test_pattern_values_shape_and_range():
    spec = SPECS["C1280"]
    u = np.random.default_rng(1).uniform(-0.5, 1279.5, size=(7, 5))
    values = pattern_values(u, spec)
    assert values.shape == (14, 7, 5) and values.dtype == np.float64
    np.testing.assert_array_equal(values[-1], 255.0)
    assert values[:-1].min() >= spec.I0 - spec.Ib and values[:-1].max() <= spec.I0 + spec.Ib
    # Pattern 4 is frequency 2 with δ = π/2: I0 + Ib cos(x + π/2) = I0 − Ib sin(x).
    x = 2 * np.pi * u / spec.periods[1]
    np.testing.assert_allclose(values[4], spec.I0 - spec.Ib * np.sin(x), rtol=0, atol=1e-9)


def interior(u, columns):
    """Columns the decoder trusts: BORDER_PX away from either end (a border column can wrap)."""
    from vpp.simulation.decode import BORDER_PX

    u = np.asarray(u)
    return (u >= BORDER_PX - 0.5) & (u <= columns - 0.5 - BORDER_PX)


@pytest.mark.parametrize("name", sorted(SPECS))
def test_wrapped_phase_and_modulation_exact(name):
    spec = SPECS[name]
    u = np.random.default_rng(2).uniform(0, spec.columns, 5000)
    values = pattern_values(u, spec)
    for k, (sl, shifts) in enumerate(zip(spec.slices, spec.shifts)):
        phase, modulation = wrapped_phase(values[sl], shifts)
        expected = np.mod(2 * np.pi * u / spec.periods[k], 2 * np.pi)
        assert phase.min() >= 0 and phase.max() < 2 * np.pi
        assert np.abs(circular_error(phase, expected, 2 * np.pi)).max() < 1e-9
        np.testing.assert_allclose(modulation, spec.Ib, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", sorted(SPECS))
def test_decoded_column_exact(name):
    spec = SPECS[name]
    c = spec.columns
    edges = [-0.5, -0.25, 0.0, 0.25, c - 1.0, c - 0.5 - 1e-7]
    u = np.concatenate([edges, np.random.default_rng(3).uniform(-0.5, c - 0.5, 20000)])
    decoded = decode(pattern_values(u, spec), spec, min_modulation_dn=10)
    assert isinstance(decoded, Decoded)
    inside = interior(u, c)
    assert (decoded.valid == inside).all() and not decoded.saturated.any()
    assert np.abs(decoded.column[inside] - u[inside]).max() < 1e-6
    np.testing.assert_allclose(decoded.modulation, spec.Ib, rtol=0, atol=1e-9)
    phi123 = np.mod(2 * np.pi * u / c, 2 * np.pi)
    assert np.abs(circular_error(decoded.phi123, phi123, 2 * np.pi)).max() < 1e-9


@pytest.mark.parametrize("axis", ["x", "y"])
def test_rounded_images_decode_to_pixel_index(axis):
    spec = SPECS["C1280"] if axis == "x" else SPECS["C160"]
    width, height = (spec.columns, 3) if axis == "x" else (4, spec.columns)
    images = pattern_images(spec, width, height, axis=axis)
    assert images.shape == (14, height, width) and images.dtype == np.uint8
    line = images[:, 0, :] if axis == "x" else images[:, :, 0]
    np.testing.assert_array_equal(line, np.rint(pattern_values(np.arange(spec.columns), spec)))
    decoded = decode(images, spec, min_modulation_dn=10)
    index = np.arange(spec.columns)
    expected = np.broadcast_to(index[None, :] if axis == "x" else index[:, None], (height, width))
    inside = interior(expected, spec.columns)
    assert (decoded.valid == inside).all()
    assert np.abs(decoded.column[inside] - expected[inside]).max() < 0.05


def test_dark_pixels_are_left_out_of_decoding_without_changing_it():
    """Pixels whose fringe images stay below half the modulation threshold cannot decode
    (B ≤ 2 max I); decode() skips them, and every other pixel decodes as on its own."""
    spec = SPECS["C1280"]
    rng = np.random.default_rng(4)
    images = pattern_images(spec, spec.columns, 2, axis="x").reshape(14, -1).astype(float)
    scale = rng.choice([0.005, 0.012, 0.05, 0.3, 1.0], size=images.shape[1])   # dark, dim and lit pixels
    dimmed = np.rint(images * scale + rng.normal(scale=0.7, size=images.shape)).clip(0, 255)
    whole = decode(dimmed, spec, min_modulation_dn=10)
    dark = dimmed[:13].max(axis=0) < 5
    assert dark.sum() > 500 and (~dark).sum() > 500
    assert not whole.valid[dark].any() and np.isnan(whole.column[dark]).all()
    one_by_one = decode(dimmed[:, ~dark], spec, min_modulation_dn=10)   # no dark pixel among them
    assert np.array_equal(whole.valid[~dark], one_by_one.valid) and one_by_one.valid.sum() > 500
    assert np.array_equal(whole.column[~dark], one_by_one.column, equal_nan=True)
    assert np.array_equal(whole.modulation[~dark], one_by_one.modulation)


def test_pattern_images_reject_wrong_extent():
    with pytest.raises(ValueError, match="columns = 1280"):
        pattern_images(SPECS["C1280"], 1024, 800)
    with pytest.raises(ValueError, match="axis"):
        pattern_images(SPECS["C1280"], 1280, 800, axis="z")


def test_noise_matches_closed_form():
    """Column noise under additive Gaussian image noise of σ = 2 DN.

    With ``S = Σ I_i e^{iδ_i} = (N Ib / 2) e^{−iφ}``, noise n_i adds ``ΔS = Σ n_i e^{iδ_i}``, whose
    real and imaginary parts are independent with variance ``σ² Σ cos² δ_i = σ² Σ sin² δ_i =
    σ² N / 2``. The phase moves by the part of ΔS perpendicular to S divided by |S|::

        σ_φ = σ sqrt(N / 2) / (N Ib / 2) = σ sqrt(2 / N) / Ib,

    and the column, ``Φ3 T3 / 2π``, by ``σ_col = σ_φ3 T3 / 2π`` (0.0143 px here). A wrong fringe
    order (an error of at least one finest period) is rare: the first unwrapping stage's argument
    ``26 e3 − 53 e2 + 27 e1`` has σ ≈ 0.80 rad against a threshold of π, about 1e-4 of pixels.
    """
    spec = SPECS["C1280"]
    c = spec.columns
    rng = np.random.default_rng(4)
    u = rng.uniform(-0.5, c - 0.5, 200_000)
    sigma = 2.0
    images = pattern_values(u, spec) + rng.normal(0.0, sigma, (spec.n_patterns + 1, u.size))
    decoded = decode(images, spec, min_modulation_dn=10)
    inside = interior(u, c)
    assert decoded.valid[inside].mean() > 0.999
    error = circular_error(np.where(decoded.valid, decoded.column, u), u, c)
    wrong = np.abs(error) > 1.0
    assert wrong.mean() < 1e-3
    sigma_phi3 = sigma * np.sqrt(2.0 / spec.steps[2]) / spec.Ib
    predicted = sigma_phi3 * spec.periods[2] / (2 * np.pi)
    rms = np.sqrt(np.mean(error[~wrong] ** 2))
    assert 0.5 * predicted < rms < 1.5 * predicted


def test_modulation_threshold():
    spec = SPECS["C1280"]
    u = np.random.default_rng(5).uniform(-0.5, 1279.5, 1000)
    values = pattern_values(u, spec)
    for scale, valid in [(8.0 / spec.Ib, False), (12.0 / spec.Ib, True)]:
        images = values.copy()
        images[:-1] = spec.I0 + scale * (images[:-1] - spec.I0)
        decoded = decode(images, spec, min_modulation_dn=10)
        np.testing.assert_allclose(decoded.modulation, spec.Ib * scale, rtol=0, atol=1e-9)
        assert (decoded.valid == (valid & interior(u, spec.columns))).all()
        assert np.isnan(decoded.column[interior(u, spec.columns)]).all() != valid


def test_saturation_marks_invalid():
    spec = SPECS["C1280"]
    u = np.random.default_rng(6).uniform(-0.5, 1279.5, (20, 30))
    images = np.rint(pattern_values(u, spec)).astype(np.uint8)
    images[7, 3, 4] = 255
    images[0, 10, 11] = 255
    decoded = decode(images, spec, min_modulation_dn=10)
    expected = np.zeros(u.shape, bool)
    expected[3, 4] = expected[10, 11] = True
    np.testing.assert_array_equal(decoded.saturated, expected)
    np.testing.assert_array_equal(decoded.valid, ~expected & interior(u, spec.columns))
    assert np.isnan(decoded.column[expected]).all()
    # The flat image is 255 everywhere and marks nothing; a lower saturation value is honoured.
    low = decode(images, spec, 10, saturation_dn=239)
    np.testing.assert_array_equal(low.saturated, (images[:-1] >= 239).any(axis=0))
    assert 0 < low.saturated.mean() < 1


def test_nan_in_nan_out():
    spec = SPECS["C160"]
    u = np.array([[3.0, 40.0], [100.0, 150.0]])
    values = pattern_values(u, spec)
    values[5, 0, 1] = np.nan
    decoded = decode(values, spec, min_modulation_dn=10)
    assert np.isnan(decoded.column[0, 1]) and np.isnan(decoded.phi123[0, 1]) and not decoded.valid[0, 1]
    np.testing.assert_allclose(decoded.column[[0, 1, 1], [0, 0, 1]], [3.0, 100.0, 150.0], atol=1e-6)
    phases = np.full((3, 2), np.nan)
    phases[:, 1] = 1.0
    phi123, column = unwrap_heterodyne(phases, spec)
    assert np.isnan(phi123[0]) and np.isnan(column[0]) and np.isfinite(column[1])


def test_wrap_of_one_turn_equals_np_mod():
    """The division-free wrap equals ``wrap`` (np.mod) on (−2π, 2π), the rounding cases included."""
    rng = np.random.default_rng(3)
    tau = 2 * np.pi
    x = np.concatenate([rng.uniform(-tau, tau, 100_000), [-1e-17, -1e-300, -0.0, 0.0, np.nextafter(tau, 0),
                                                          -np.nextafter(tau, 0), np.pi, -np.pi, np.nan]])
    assert np.array_equal(_wrap_turn(x), wrap(x), equal_nan=True)
    assert _wrap_turn(np.array([-1e-17]))[0] == 0.0          # np.mod's 2π is mapped to 0 as well


def test_heterodyne_phase_equals_the_decoders():
    """φ123 alone equals ``decode(...).phi123`` to the bit, on noisy integer images."""
    spec = FringeSpec(columns=912)
    rng = np.random.default_rng(4)
    u = rng.uniform(0, 912, 20_000)
    images = np.rint(pattern_values(u, spec) * rng.uniform(0.05, 1.0, u.size) + rng.normal(0, 2, (14, u.size)))
    images = np.clip(images, 0, 255)
    phi = heterodyne_phase(images, spec)
    assert np.array_equal(phi, decode(images, spec, 0.0, 256).phi123)
    assert np.array_equal(phi, heterodyne_phase(images[:-1], spec))
    good = np.abs(np.angle(np.exp(1j * (phi - 2 * np.pi * u / 912)))) < 0.05
    assert good.mean() > 0.5
    with pytest.raises(ValueError, match="13 fringe images"):
        heterodyne_phase(images[:5], spec)
