"""Input checks of the equation functions in ``baselines.navigation.function``: each raises a ValueError that
names the argument and what is allowed. Only the public, validated functions call them; the
per-observation path of the policy relies on the checks made once at construction.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from nav_gym.validation import number, positive

FloatArray = npt.NDArray[np.float64]


def _check_h(h: float) -> float:
    """Returns ``h`` as a float after checking ``0 <= h < 1`` (eq. (5) needs h < 1)."""
    return number("h", h, at_least=0, below=1)


def _bump_argument(x: npt.ArrayLike) -> FloatArray:
    """Returns ``x`` as float64 after checking it lies in the domain R_+ of eq. (5)."""
    x = np.asarray(x, dtype=np.float64)
    if np.any(np.isnan(x)) or np.any(x < 0.0):
        raise ValueError("x must be non-negative and not NaN (domain of rho_h is R_+)")
    return x


def _check_sensor_ranges(r_s_min: float, r_s_max: float) -> tuple[float, float]:
    """Returns ``(r_s_min, r_s_max)`` after checking ``0 <= r_s_min < r_s_max``."""
    r_s_max = positive("r_s_max", r_s_max)
    r_s_min = float(r_s_min)
    if not 0.0 <= r_s_min < r_s_max:
        raise ValueError(f"r_s_min must satisfy 0 <= r_s_min < r_s_max = {r_s_max!r}, got {r_s_min!r}")
    return r_s_min, r_s_max


def _check_workspace(r_w: float, r_s_min: float, r_s_max: float) -> tuple[float, float, float]:
    """Returns ``(r_w, r_s_min, r_s_max)`` after checking ``r_w > r_s_max > r_s_min >= 0``."""
    r_s_min, r_s_max = _check_sensor_ranges(r_s_min, r_s_max)
    r_w = float(r_w)
    if not np.isfinite(r_w) or r_w <= r_s_max:
        raise ValueError(f"r_w must be finite and greater than r_s_max = {r_s_max!r}, got {r_w!r}")
    return r_w, r_s_min, r_s_max


def _points(x: npt.ArrayLike, name: str, m: int | None = None) -> FloatArray:
    """Returns ``x`` as a finite float64 array of shape ``(k, m)``."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0 and m is not None:
        x = x.reshape(0, m)
    if x.ndim != 2 or (m is not None and x.shape[1] != m):
        want = f"(k, {m})" if m is not None else "(k, m)"
        raise ValueError(f"{name} must have shape {want}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite")
    return x


def _point(x: npt.ArrayLike, name: str, m: int) -> FloatArray:
    """Returns ``x`` as a finite float64 vector of shape ``(m,)``."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (m,):
        raise ValueError(f"{name} must have shape ({m},), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite")
    return x


def _check_kappa(kappa: float) -> float:
    """Returns ``kappa`` as a float after checking it is positive and finite (eq. (8))."""
    return positive("kappa", kappa)
