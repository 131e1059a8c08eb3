"""Tests for learner.analysis.spectrum: Appendix E's action frequency spectrum."""

from __future__ import annotations

import numpy as np
import pytest

from learner.analysis.spectrum import action_spectrum, frequency_axis, num_frequency_bins


def sinusoid(amplitude: float, f: int, n: int, phase: float = 0.0) -> np.ndarray:
    t = np.arange(n)
    return amplitude * np.cos(2 * np.pi * f * t / n + phase)


def test_shapes_of_appendix_e() -> None:
    m = np.random.default_rng(0).normal(size=(7, 3, 100))
    spec = action_spectrum(m)
    assert spec.P.shape == (3, 51) and spec.d.shape == (51,)
    assert num_frequency_bins(100) == 51 and num_frequency_bins(101) == 51
    assert action_spectrum(m, n=64).P.shape == (3, 33)


def test_sinusoids_peak_at_their_bins() -> None:
    n = 100
    m = np.zeros((1, 2, n))
    m[0, 0] = sinusoid(0.8, 5, n, phase=0.3)
    m[0, 1] = sinusoid(1.5, 12, n, phase=-1.0)
    spec = action_spectrum(m, n=n)
    np.testing.assert_allclose(spec.P[0, 5], n / 2 * 0.8)
    np.testing.assert_allclose(spec.P[1, 12], n / 2 * 1.5)
    others = np.ones(51, dtype=bool)
    others[[5]] = False
    np.testing.assert_allclose(spec.P[0, others], 0.0, atol=1e-9)
    assert int(np.argmax(spec.d)) == 12
    np.testing.assert_allclose(spec.d[[5, 12]], [40.0, 75.0])


def test_constant_gives_only_bin_zero() -> None:
    m = np.full((2, 1, 100), 0.7)
    spec = action_spectrum(m)
    np.testing.assert_allclose(spec.d[0], 100 * 0.7)
    np.testing.assert_allclose(spec.d[1:], 0.0, atol=1e-9)


def test_average_over_n_and_sum_over_k() -> None:
    n = 100
    m = np.zeros((2, 2, n))
    m[0, 0] = sinusoid(1.0, 3, n)
    m[1, 0] = sinusoid(3.0, 3, n, phase=2.0)  # magnitudes average, phases do not cancel
    m[0, 1] = sinusoid(2.0, 3, n)
    spec = action_spectrum(m)
    np.testing.assert_allclose(spec.P[0, 3], (50.0 + 150.0) / 2)
    np.testing.assert_allclose(spec.P[1, 3], (100.0 + 0.0) / 2)
    np.testing.assert_allclose(spec.d[3], 100.0 + 50.0)
    # against a direct evaluation of eq. 12 in float64 double loops
    rng = np.random.default_rng(1)
    x = rng.normal(size=(3, 2, 100))
    ref = np.zeros((2, 51))
    for i in range(3):
        for k in range(2):
            for f in range(51):
                ref[k, f] += abs(sum(x[i, k, t] * np.exp(-2j * np.pi * f * t / 100) for t in range(100))) / 3
    np.testing.assert_allclose(action_spectrum(x).P, ref, atol=1e-9)
    np.testing.assert_allclose(action_spectrum(x).d, ref.sum(0), atol=1e-9)


def test_truncation_and_zero_padding() -> None:
    long = np.zeros((1, 1, 150))
    long[0, 0, :100] = sinusoid(1.0, 4, 100)
    long[0, 0, 100:] = 9.0  # beyond n: ignored
    np.testing.assert_allclose(action_spectrum(long).P[0, 4], 50.0)
    np.testing.assert_allclose(action_spectrum(long).d[0], 0.0, atol=1e-9)
    short = np.ones((1, 1, 40))
    np.testing.assert_allclose(action_spectrum(short).d[0], 40.0)  # zero-padded to 100 steps


def test_frequency_axis_and_errors() -> None:
    hz = frequency_axis(50.0)
    assert hz.shape == (51,)
    np.testing.assert_allclose(hz[:3], [0.0, 0.5, 1.0])
    assert hz[-1] == pytest.approx(25.0)
    with pytest.raises(ValueError, match="N, K, T"):
        action_spectrum(np.zeros((3, 100)))
    with pytest.raises(ValueError):
        frequency_axis(0.0)
