"""Confidence intervals for evaluation metrics.

Two estimators, both policy-agnostic:

* :func:`wilson_interval` for rates (success, collision, ...): the Wilson score
  interval, E. B. Wilson, "Probable inference, the law of succession, and
  statistical inference", JASA 22 (1927) 209-212. It stays inside [0, 1] and
  keeps close to nominal coverage at the small episode counts and extreme
  rates (0/n, n/n) that robot evaluations produce, where the Wald interval
  collapses to a point (Brown, Cai and DasGupta, Statistical Science 16 (2001)).
* :func:`bootstrap_mean_interval` for means (time to goal, path length, ...):
  the percentile bootstrap, B. Efron and R. Tibshirani, "An Introduction to the
  Bootstrap" (1993), Sec. 13.3, with all resamples drawn in one vectorised call.

:func:`summarise` applies them to a list of episode records.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from statistics import NormalDist
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["wilson_interval", "bootstrap_mean_interval", "summarise"]

# Upper bound on the number of resampled elements held in memory at once by
# bootstrap_mean_interval (resamples are processed in blocks of this size).
_MAX_BLOCK_ELEMENTS = 1 << 22


def _check_confidence(confidence: float) -> float:
    """Returns `confidence` as a float after checking it lies in the open interval (0, 1)."""
    if isinstance(confidence, bool) or not isinstance(confidence, numbers.Real):
        raise ValueError(f"confidence must be a real number in (0, 1), got {confidence!r}")
    value = float(confidence)
    if not 0.0 < value < 1.0:  # also rejects NaN
        raise ValueError(f"confidence must be in the open interval (0, 1), got {confidence!r}")
    return value


def _check_count(value: Any, name: str) -> int:
    """Returns `value` as a non-negative Python int, or raises ValueError naming `name`."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    count = int(value)
    if count < 0:
        raise ValueError(f"{name} must be a non-negative integer (>= 0), got {count}")
    return count


def _z_score(confidence: float) -> float:
    """Returns the two-sided standard normal quantile z_{1 - alpha/2} for `confidence` = 1 - alpha."""
    return NormalDist().inv_cdf(0.5 + 0.5 * confidence)


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Returns the Wilson score interval (low, high) for a binomial proportion successes / n.

    With p = successes / n and z the two-sided normal quantile for `confidence`,

        centre    = (p + z^2 / (2 n)) / (1 + z^2 / n)
        halfwidth = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / (4 n^2))

    and the interval is [centre - halfwidth, centre + halfwidth]. The endpoints
    are exactly 0 when successes == 0 and exactly 1 when successes == n.

    With no trials (n == 0) nothing is known about the proportion and the
    uninformative interval (0.0, 1.0) is returned (the limit of the formula's
    support, not an error), so empty groups can still be tabulated.

    Raises ValueError if `successes` or `n` is not a non-negative integer, if
    successes > n, or if `confidence` is not in (0, 1).
    """
    successes = _check_count(successes, "successes")
    n = _check_count(n, "n")
    confidence = _check_confidence(confidence)
    if successes > n:
        raise ValueError(f"successes must be in [0, n] = [0, {n}], got {successes}")
    if n == 0:
        return 0.0, 1.0
    z = _z_score(confidence)
    z2 = z * z
    p = successes / n
    denominator = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denominator
    halfwidth = z / denominator * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n))
    low = 0.0 if successes == 0 else max(0.0, centre - halfwidth)
    high = 1.0 if successes == n else min(1.0, centre + halfwidth)
    return low, high


def _as_generator(rng: np.random.Generator | int) -> np.random.Generator:
    """Returns `rng` itself if it is a Generator, else a new Generator seeded with the integer `rng`."""
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (bool, np.bool_)) or not isinstance(rng, numbers.Integral) or int(rng) < 0:
        raise ValueError(
            f"rng must be a numpy.random.Generator or a non-negative integer seed, got {rng!r}"
        )
    return np.random.default_rng(int(rng))


def bootstrap_mean_interval(
    values: ArrayLike,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    rng: np.random.Generator | int = 0,
) -> tuple[float, float, float]:
    """Returns (mean, low, high): the sample mean and its percentile-bootstrap confidence interval.

    `n_resamples` resamples of size n are drawn with replacement from `values`;
    low and high are the alpha/2 and 1 - alpha/2 quantiles (alpha = 1 -
    `confidence`) of the resample means (Efron and Tibshirani 1993, Sec. 13.3).
    The draws are vectorised (one index array per block of resamples), and the
    result is deterministic for a given integer seed `rng`; a Generator passed
    as `rng` is advanced.

    `values` must hold only defined, finite values: NaN is rejected, not
    skipped, so the caller decides which episodes a mean is over (e.g. time to
    goal only for successful episodes). A single value v gives (v, v, v)
    without drawing from `rng`.

    Raises ValueError if `values` is empty, not one-dimensional, not numeric or
    not finite, if `n_resamples` < 1, if `confidence` is not in (0, 1), or if
    `rng` is neither a Generator nor a non-negative integer.
    """
    confidence = _check_confidence(confidence)
    n_resamples = _check_count(n_resamples, "n_resamples")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples}")
    generator = _as_generator(rng)
    try:
        data = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"values must be a 1-D sequence of real numbers: {error}") from error
    if data.ndim != 1:
        raise ValueError(f"values must be one-dimensional, got shape {data.shape}")
    n = data.shape[0]
    if n == 0:
        raise ValueError("values must contain at least one value, got an empty sequence")
    if not np.all(np.isfinite(data)):
        raise ValueError(
            "values must be finite (no NaN or inf); pass only the defined values, "
            "e.g. time to goal of successful episodes only"
        )
    mean = float(np.mean(data))
    if n == 1:
        return mean, mean, mean
    resample_means = np.empty(n_resamples, dtype=np.float64)
    block = max(1, _MAX_BLOCK_ELEMENTS // n)
    for start in range(0, n_resamples, block):
        stop = min(start + block, n_resamples)
        indices = generator.integers(0, n, size=(stop - start, n))
        resample_means[start:stop] = data[indices].mean(axis=1)
    alpha = 1.0 - confidence
    low, high = np.quantile(resample_means, [0.5 * alpha, 1.0 - 0.5 * alpha])
    return mean, float(low), float(high)


def _check_keys(keys: Sequence[str], name: str) -> list[str]:
    """Returns `keys` as a list after checking it is a sequence of distinct strings (not a bare string)."""
    if isinstance(keys, str) or not isinstance(keys, Sequence):
        raise ValueError(f"{name} must be a sequence of key strings (not a single string), got {keys!r}")
    key_list = list(keys)
    for key in key_list:
        if not isinstance(key, str):
            raise ValueError(f"{name} must contain only strings, got {key!r}")
    if len(set(key_list)) != len(key_list):
        raise ValueError(f"{name} must not repeat a key, got {key_list!r}")
    return key_list


def _is_undefined(value: Any) -> bool:
    """Returns True if `value` is None or a floating-point NaN (a metric that is undefined for an episode)."""
    if value is None:
        return True
    return isinstance(value, (float, np.floating)) and math.isnan(value)


def summarise(
    episodes: Sequence[Mapping[str, Any]],
    rate_keys: Sequence[str],
    mean_keys: Sequence[str],
    confidence: float = 0.95,
    n_resamples: int = 2000,
    rng: np.random.Generator | int = 0,
) -> dict[str, dict[str, float | int]]:
    """Returns {key: {"value", "low", "high", "n"}} for every key in `rate_keys` then `mean_keys`.

    Rate keys must hold a boolean (bool, numpy bool, or the integers 0 / 1) in
    every episode; "value" is the fraction of True and (low, high) its
    :func:`wilson_interval`. With no episodes, "value" is NaN and the interval
    is (0, 1).

    Mean keys hold a real number, or None / NaN when the metric is undefined
    for that episode; such episodes are skipped for that key only, and "n"
    counts the episodes used. "value", "low" and "high" come from
    :func:`bootstrap_mean_interval`; if no episode defines the key they are NaN
    and "n" is 0.

    With an integer seed `rng`, every mean key is bootstrapped with a fresh
    Generator from that seed, so a key's interval does not depend on which
    other keys are summarised; a Generator `rng` is shared and advanced in
    key order.

    Raises ValueError naming the episode index and key if a key is missing or
    holds a value of the wrong type, or if a key is listed twice.
    """
    if isinstance(episodes, Mapping) or not isinstance(episodes, Sequence):
        raise ValueError(f"episodes must be a sequence of mappings, got {type(episodes).__name__}")
    rate_list = _check_keys(rate_keys, "rate_keys")
    mean_list = _check_keys(mean_keys, "mean_keys")
    overlap = set(rate_list) & set(mean_list)
    if overlap:
        raise ValueError(f"rate_keys and mean_keys must be disjoint, both contain {sorted(overlap)!r}")
    confidence = _check_confidence(confidence)
    if _check_count(n_resamples, "n_resamples") < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples}")
    shared_rng = _as_generator(rng)
    for index, episode in enumerate(episodes):
        if not isinstance(episode, Mapping):
            raise ValueError(f"episodes[{index}] must be a mapping, got {type(episode).__name__}")
        for key in rate_list + mean_list:
            if key not in episode:
                raise ValueError(f"episodes[{index}] is missing the key {key!r}")

    summary: dict[str, dict[str, float | int]] = {}
    for key in rate_list:
        successes = 0
        for index, episode in enumerate(episodes):
            value = episode[key]
            if isinstance(value, (bool, np.bool_)):
                successes += bool(value)
            elif isinstance(value, numbers.Integral) and int(value) in (0, 1):
                successes += int(value)
            else:
                raise ValueError(f"episodes[{index}][{key!r}] must be a boolean (rate key), got {value!r}")
        n = len(episodes)
        low, high = wilson_interval(successes, n, confidence)
        summary[key] = {"value": successes / n if n else math.nan, "low": low, "high": high, "n": n}

    for key in mean_list:
        defined: list[float] = []
        for index, episode in enumerate(episodes):
            value = episode[key]
            if _is_undefined(value):
                continue
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
                raise ValueError(
                    f"episodes[{index}][{key!r}] must be a real number, None or NaN (mean key), got {value!r}"
                )
            if not math.isfinite(float(value)):
                raise ValueError(f"episodes[{index}][{key!r}] must be finite, got {value!r}")
            defined.append(float(value))
        if not defined:
            summary[key] = {"value": math.nan, "low": math.nan, "high": math.nan, "n": 0}
            continue
        key_rng = shared_rng if isinstance(rng, np.random.Generator) else _as_generator(rng)
        mean, low, high = bootstrap_mean_interval(defined, confidence, n_resamples, key_rng)
        summary[key] = {"value": mean, "low": low, "high": high, "n": len(defined)}
    return summary
