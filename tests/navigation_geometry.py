"""Geometry helpers shared by the tests of baselines.navigation.function: the test scene's constants,
random points and a central finite difference."""

from __future__ import annotations

import numpy as np

R_S_MIN, R_S_MAX, R_W = 0.05, 0.30, 1.0
"""r_s,min, r_s,max (7) and r_w (6) of the test scenes (m)."""
X_W = np.zeros(3)
"""Workspace centre x_w of (6)."""


def central_fd(f, x: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """Central finite-difference gradient of a scalar function of a vector."""
    grad = np.zeros_like(x)
    for c in range(x.size):
        dx = np.zeros_like(x)
        dx[c] = step
        grad[c] = (f(x + dx) - f(x - dx)) / (2.0 * step)
    return grad


def random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def band_points(rng: np.random.Generator, centre: np.ndarray, r_lo: float, r_hi: float, k: int) -> np.ndarray:
    """k points at distances uniform in (r_lo, r_hi) from centre."""
    return centre + rng.uniform(r_lo, r_hi, size=(k, 1)) * np.array([random_unit(rng) for _ in range(k)])
