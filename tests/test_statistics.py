"""Tests for nav_gym.reporting.statistics: Wilson and bootstrap intervals (SciPy) and our n = 0 and n = 1 conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from nav_gym.reporting.statistics import bootstrap_mean_interval, wilson_interval


def wilson_by_hand(successes: int, n: int, confidence: float) -> tuple[float, float]:
    """Returns the Wilson interval written out from Wilson (1927), independent of the module."""
    z = stats.norm.ppf(1.0 - (1.0 - confidence) / 2.0)
    p = successes / n
    centre = p + z**2 / (2 * n)
    spread = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    return (centre - spread) / (1 + z**2 / n), (centre + spread) / (1 + z**2 / n)


# ----------------------------------------------------------------------------- Wilson


@pytest.mark.parametrize("successes, n", [(0, 1), (1, 1), (3, 7), (5, 10), (17, 20), (1, 100), (412, 1000)])
@pytest.mark.parametrize("confidence", [0.8, 0.95, 0.99])
def test_wilson_matches_formula_by_hand(successes: int, n: int, confidence: float) -> None:
    low, high = wilson_interval(successes, n, confidence)
    expected_low, expected_high = wilson_by_hand(successes, n, confidence)
    assert low == pytest.approx(expected_low, abs=1e-12)
    assert high == pytest.approx(expected_high, abs=1e-12)


@pytest.mark.parametrize(
    "successes, n, expected",
    [
        # Textbook values (z = 1.959964): 0/10 -> [0, 0.2775], 10/10 -> [0.7225, 1], 5/10 -> [0.2366, 0.7634].
        (0, 10, (0.0, 0.27753)),
        (10, 10, (0.72247, 1.0)),
        (5, 10, (0.23659, 0.76341)),
        # 3/10 by hand: p = 0.3, z^2 = 3.841459, centre = (0.3 + 0.192073) / 1.384146 = 0.355507,
        # halfwidth = 1.959964 / 1.384146 * sqrt(0.021 + 0.009604) = 0.247715.
        (3, 10, (0.10779, 0.60322)),
    ],
)
def test_wilson_textbook_cases(successes: int, n: int, expected: tuple[float, float]) -> None:
    low, high = wilson_interval(successes, n)
    assert (low, high) == pytest.approx(expected, abs=1e-5)
    reference = stats.binomtest(successes, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert low == pytest.approx(reference.low, abs=1e-12)
    assert high == pytest.approx(reference.high, abs=1e-12)


def test_wilson_extremes_are_exact() -> None:
    assert wilson_interval(0, 25)[0] == 0.0
    assert wilson_interval(25, 25)[1] == 1.0


def test_wilson_contains_point_estimate_and_stays_in_unit_interval() -> None:
    for n in (1, 2, 5, 13, 50):
        for successes in range(n + 1):
            low, high = wilson_interval(successes, n)
            assert 0.0 <= low <= successes / n <= high <= 1.0


def test_wilson_narrows_with_n_and_widens_with_confidence() -> None:
    widths = [np.subtract(*wilson_interval(3 * m, 10 * m)[::-1]) for m in (1, 2, 4, 8, 16, 32)]
    assert np.all(np.diff(widths) < 0.0)
    narrow = np.subtract(*wilson_interval(7, 20, 0.8)[::-1])
    wide = np.subtract(*wilson_interval(7, 20, 0.99)[::-1])
    assert narrow < wide


def test_wilson_no_trials_is_uninformative() -> None:
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_wilson_accepts_numpy_integers() -> None:
    assert wilson_interval(np.int64(3), np.int32(7)) == wilson_interval(3, 7)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"successes": -1, "n": 5}, "successes"),
        ({"successes": 6, "n": 5}, "successes"),
        ({"successes": 1, "n": 5, "confidence": 0.0}, "confidence"),
        ({"successes": 1, "n": 5, "confidence": 1.0}, "confidence"),
        ({"successes": 1, "n": 5, "confidence": float("nan")}, "confidence"),
        ({"successes": 1, "n": 5, "confidence": 95}, "confidence"),
    ],
)
def test_wilson_rejects_bad_input(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        wilson_interval(**kwargs)


# ----------------------------------------------------------------------------- bootstrap


def test_bootstrap_deterministic_under_seed() -> None:
    values = np.random.default_rng(3).exponential(2.0, size=40)
    assert bootstrap_mean_interval(values, rng=7) == bootstrap_mean_interval(values, rng=7)
    assert bootstrap_mean_interval(values, rng=7) == bootstrap_mean_interval(values, rng=np.random.default_rng(7))
    assert bootstrap_mean_interval(values, rng=7) != bootstrap_mean_interval(values, rng=8)


def test_bootstrap_contains_sample_mean() -> None:
    rng = np.random.default_rng(11)
    for size in (2, 3, 10, 100):
        values = rng.normal(1.0, 3.0, size=size)
        mean, low, high = bootstrap_mean_interval(values, rng=size)
        assert mean == pytest.approx(float(np.mean(values)), abs=1e-12)
        assert low <= mean <= high


def test_bootstrap_covers_true_mean_of_large_normal_sample() -> None:
    values = np.random.default_rng(2024).normal(loc=5.0, scale=2.0, size=5000)
    mean, low, high = bootstrap_mean_interval(values, confidence=0.95, n_resamples=2000, rng=0)
    assert low < 5.0 < high
    # Half-width close to the normal-theory value z * sigma / sqrt(n).
    assert (high - low) / 2.0 == pytest.approx(1.96 * 2.0 / math.sqrt(5000), rel=0.15)


def test_bootstrap_matches_loop_reference() -> None:
    values = np.random.default_rng(5).uniform(size=17)
    mean, low, high = bootstrap_mean_interval(values, confidence=0.9, n_resamples=500, rng=42)
    generator = np.random.default_rng(42)
    indices = generator.integers(0, len(values), size=(500, len(values)))
    resample_means = [float(np.mean(values[row])) for row in indices]
    assert mean == pytest.approx(np.mean(values))
    assert low == pytest.approx(np.quantile(resample_means, 0.05), abs=1e-12)
    assert high == pytest.approx(np.quantile(resample_means, 0.95), abs=1e-12)


def test_bootstrap_single_value_and_constant_sample() -> None:
    assert bootstrap_mean_interval([2.5]) == (2.5, 2.5, 2.5)
    assert bootstrap_mean_interval([0.1] * 9) == pytest.approx((0.1, 0.1, 0.1))
    assert bootstrap_mean_interval(np.array([7.0])) == (7.0, 7.0, 7.0)  # no draw: a Generator is not advanced
    generator = np.random.default_rng(0)
    bootstrap_mean_interval([1.0], rng=generator)
    assert generator.integers(1 << 30) == np.random.default_rng(0).integers(1 << 30)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"values": []}, "values"),
        ({"values": [1.0, float("nan")]}, "values"),
        ({"values": [1.0, float("inf")]}, "values"),
        ({"values": [1.0, 2.0], "confidence": 1.5}, "confidence"),
    ],
)
def test_bootstrap_rejects_bad_input(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        bootstrap_mean_interval(**kwargs)
