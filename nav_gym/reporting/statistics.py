"""Confidence intervals for evaluation metrics, computed by SciPy.

* :func:`wilson_interval` for rates (success, collision, ...): the Wilson score interval
  (E. B. Wilson, JASA 22 (1927) 209-212), ``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``.
  It stays inside [0, 1] and keeps close to nominal coverage at the small episode counts and
  extreme rates (0/n, n/n) of robot evaluations, where the Wald interval collapses to a point
  (Brown, Cai and DasGupta, Statistical Science 16 (2001)).
* :func:`exact_mcnemar` for a paired comparison of two policies on the same episodes: the exact
  (binomial) McNemar test on the discordant pairs (McNemar, Psychometrika 12 (1947) 153-157; exact
  form: ``scipy.stats.binomtest(gains, gains + losses, 0.5)``), which stays valid at the few
  discordant episodes of a 100-200 episode suite, where the chi-squared form does not.
* :func:`bootstrap_mean_interval` for means (time to goal, path length, ...): the percentile
  bootstrap (B. Efron and R. Tibshirani, "An Introduction to the Bootstrap" (1993), Sec. 13.3),
  ``scipy.stats.bootstrap(..., method="percentile")``.

Ours are only the two degenerate sample sizes SciPy refuses: no trials (n = 0) gives the
uninformative rate interval (0, 1), and a single value v gives the mean interval (v, v, v).
Both functions are called with counts and values the evaluation produced, so they check only
what SciPy would not report by name (the confidence level, k <= n).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

__all__ = ["wilson_interval", "bootstrap_mean_interval", "exact_mcnemar"]


def _check_confidence(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:  # also rejects NaN
        raise ValueError(f"confidence must be in the open interval (0, 1), got {confidence!r}")
    return float(confidence)


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Returns the Wilson score interval (low, high) of the proportion successes / n.

    With p = k / n and z the two-sided normal quantile of `confidence` it is
    (p + z^2/(2n) -+ z sqrt(p(1-p)/n + z^2/(4n^2))) / (1 + z^2/n) (Wilson 1927), as SciPy
    computes it; the ends are exactly 0 for k = 0 and exactly 1 for k = n. With no trials
    (n = 0) nothing is known and (0.0, 1.0) is returned, so an empty group still tabulates.

    Raises ValueError naming the argument unless 0 <= successes <= n and 0 < confidence < 1.
    """
    confidence = _check_confidence(confidence)
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, n] = [0, {n}], got {successes}")
    if n == 0:
        return 0.0, 1.0
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def bootstrap_mean_interval(
    values: ArrayLike, confidence: float = 0.95, n_resamples: int = 2000, rng: np.random.Generator | int = 0
) -> tuple[float, float, float]:
    """Returns (mean, low, high): the sample mean and its percentile-bootstrap interval.

    `n_resamples` resamples of size n are drawn with replacement; low and high are the alpha/2
    and 1 - alpha/2 percentiles (alpha = 1 - `confidence`) of their means (Efron and
    Tibshirani 1993, Sec. 13.3). An integer `rng` seeds a fresh Generator (the result is
    deterministic); a Generator is advanced. A single value v gives (v, v, v) without drawing.
    `values` hold only the defined values: the caller decides which episodes a mean is over.

    Raises ValueError naming the argument if `values` is empty or not finite, or if
    `confidence` is not in (0, 1).
    """
    confidence = _check_confidence(confidence)
    data = np.asarray(values, dtype=np.float64)
    if data.size == 0 or not np.all(np.isfinite(data)):
        raise ValueError(f"values must be one or more finite numbers (only the defined ones), got {data!r}")
    mean = float(np.mean(data))
    if data.size == 1:  # SciPy needs two observations; every resample of one value is that value
        return mean, mean, mean
    result = stats.bootstrap(
        (data,), np.mean, n_resamples=n_resamples, confidence_level=confidence, method="percentile",
        rng=np.random.default_rng(rng), vectorized=True,
    )
    return mean, float(result.confidence_interval.low), float(result.confidence_interval.high)


def exact_mcnemar(gains: int, losses: int, alternative: str = "two-sided") -> float:
    """Returns the exact McNemar p-value of ``gains`` episodes won and ``losses`` lost by A against B (same episodes).

    Under the null hypothesis that A and B succeed equally often, each of the n = gains + losses discordant
    episodes is a gain with probability 1/2: p = binomtest(gains, n, 0.5, alternative). ``alternative`` is
    "two-sided", "greater" (A better than B) or "less". With no discordant episode nothing separates the two:
    p = 1. Raises ValueError naming the argument for negative counts or another alternative.
    """
    if alternative not in ("two-sided", "greater", "less"):
        raise ValueError(f"alternative must be 'two-sided', 'greater' or 'less', got {alternative!r}")
    for name, value in (("gains", gains), ("losses", losses)):
        if int(value) != value or value < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    n = int(gains) + int(losses)
    if n == 0:
        return 1.0
    return float(stats.binomtest(int(gains), n, 0.5, alternative=alternative).pvalue)
