"""Tests for nav_gym.statistics: Wilson and bootstrap intervals, and summarise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from nav_gym.statistics import bootstrap_mean_interval, summarise, wilson_interval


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
        ({"successes": 2.0, "n": 5}, "successes"),
        ({"successes": True, "n": 5}, "successes"),
        ({"successes": 1, "n": -2}, "n must"),
        ({"successes": 1, "n": 5.5}, "n must"),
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


def test_bootstrap_blocks_give_same_result_as_one_block(monkeypatch: pytest.MonkeyPatch) -> None:
    import nav_gym.statistics as statistics_module

    values = np.random.default_rng(9).normal(size=51)
    whole = bootstrap_mean_interval(values, n_resamples=300, rng=1)
    monkeypatch.setattr(statistics_module, "_MAX_BLOCK_ELEMENTS", 51 * 7)  # 43 blocks of 7 resamples, the last with 6
    assert bootstrap_mean_interval(values, n_resamples=300, rng=1) == whole


def test_bootstrap_single_value_and_constant_sample() -> None:
    assert bootstrap_mean_interval([2.5]) == (2.5, 2.5, 2.5)
    assert bootstrap_mean_interval([0.1] * 9) == pytest.approx((0.1, 0.1, 0.1))


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"values": []}, "values"),
        ({"values": [1.0, float("nan")]}, "values"),
        ({"values": [1.0, float("inf")]}, "values"),
        ({"values": [[1.0, 2.0]]}, "values"),
        ({"values": ["a", "b"]}, "values"),
        ({"values": [1.0, 2.0], "confidence": 1.5}, "confidence"),
        ({"values": [1.0, 2.0], "n_resamples": 0}, "n_resamples"),
        ({"values": [1.0, 2.0], "rng": -1}, "rng"),
        ({"values": [1.0, 2.0], "rng": "seed"}, "rng"),
    ],
)
def test_bootstrap_rejects_bad_input(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        bootstrap_mean_interval(**kwargs)


# ----------------------------------------------------------------------------- summarise


EPISODES = [
    {"success": True, "collision": False, "time": 2.0, "length": 1.0},
    {"success": False, "collision": True, "time": None, "length": 3.0},
    {"success": True, "collision": False, "time": 4.0, "length": float("nan")},
    {"success": np.bool_(True), "collision": 0, "time": np.float64(6.0), "length": 2.0},
]


def test_summarise_hand_built_list() -> None:
    summary = summarise(EPISODES, ["success", "collision"], ["time", "length"], n_resamples=500, rng=3)
    assert list(summary) == ["success", "collision", "time", "length"]
    assert summary["success"]["value"] == 0.75 and summary["success"]["n"] == 4
    assert (summary["success"]["low"], summary["success"]["high"]) == wilson_interval(3, 4)
    assert summary["collision"]["value"] == 0.25
    assert (summary["collision"]["low"], summary["collision"]["high"]) == wilson_interval(1, 4)
    # None and NaN are skipped for that key only.
    assert summary["time"]["n"] == 3 and summary["time"]["value"] == 4.0
    assert summary["length"]["n"] == 3 and summary["length"]["value"] == 2.0
    mean, low, high = bootstrap_mean_interval([2.0, 4.0, 6.0], n_resamples=500, rng=3)
    assert (summary["time"]["value"], summary["time"]["low"], summary["time"]["high"]) == (mean, low, high)
    mean, low, high = bootstrap_mean_interval([1.0, 3.0, 2.0], n_resamples=500, rng=3)
    assert (summary["length"]["low"], summary["length"]["high"]) == (low, high)


def test_summarise_key_interval_independent_of_other_keys_with_int_seed() -> None:
    both = summarise(EPISODES, [], ["time", "length"], rng=5)
    alone = summarise(EPISODES, [], ["length"], rng=5)
    assert both["length"] == alone["length"]


def test_summarise_empty_and_undefined() -> None:
    summary = summarise([], ["success"], ["time"])
    assert math.isnan(summary["success"]["value"]) and summary["success"]["n"] == 0
    assert (summary["success"]["low"], summary["success"]["high"]) == (0.0, 1.0)
    assert math.isnan(summary["time"]["value"]) and summary["time"]["n"] == 0
    undefined = summarise([{"time": None}, {"time": float("nan")}], [], ["time"])
    assert undefined["time"]["n"] == 0 and math.isnan(undefined["time"]["low"])


@pytest.mark.parametrize(
    "episodes, rate_keys, mean_keys, name",
    [
        ([{"success": True}], ["success"], ["time"], r"episodes\[0\] is missing the key 'time'"),
        ([{"success": 0.5}], ["success"], [], r"episodes\[0\]\['success'\] must be a boolean"),
        ([{"success": None}], ["success"], [], r"episodes\[0\]\['success'\]"),
        ([{"time": "fast"}], [], ["time"], r"episodes\[0\]\['time'\] must be a real number"),
        ([{"time": float("inf")}], [], ["time"], r"episodes\[0\]\['time'\] must be finite"),
        ([{"success": True}], "success", [], "rate_keys"),
        ([{"success": True}], ["success"], ["success"], "disjoint"),
        ([{"a": 1.0}], [], ["a", "a"], "mean_keys"),
        ({"success": True}, ["success"], [], "episodes"),
        ([3], [], [], r"episodes\[0\] must be a mapping"),
    ],
)
def test_summarise_rejects_bad_input(episodes, rate_keys, mean_keys, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        summarise(episodes, rate_keys, mean_keys)
