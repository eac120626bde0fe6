"""Compiled kernels of the navigation function's terms, eqs. (5)-(9) (``baselines.navigation.function``).

numba-compiled (``cache=True``: compiled once, then loaded from ``__pycache__``) and unchecked:
``baselines.navigation.function``'s public functions check their input and call these, and the
reference policy calls them with what it checked once at construction. Loops over detection
points x_i (nd, m) and obstacle points x_o (no, m); a pair beyond r_s,max is skipped (its factor
of (7) is exactly 1, its gradient 0).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]

__all__ = ["_bump_scalar", "_bump_flat", "_workspace_terms", "_obstacle_terms", "_product_rule", "_beta_kernel"]


@njit(cache=True)
def _bump_scalar(x: float, h: float) -> tuple[float, float]:
    """Kernel of eq. (5) at one x >= 0, unchecked (0 <= h < 1): (rho_h(x), d rho_h / dx).

    Exactly (1, 0) on [0, h] and (0, 0) on [1, inf); (1 + cos(pi s)) / 2 and
    -(pi / (2 (1 - h))) sin(pi s), s = (x - h) / (1 - h), in between.
    """
    if x <= h:
        return 1.0, 0.0
    if x >= 1.0:
        return 0.0, 0.0
    angle = (x - h) * (np.pi / (1.0 - h))
    return 0.5 + 0.5 * np.cos(angle), (-np.pi / (2.0 * (1.0 - h))) * np.sin(angle)


@njit(cache=True)
def _bump_flat(x: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
    """Kernel of eq. (5) over a 1-D array: (rho_h(x), d rho_h / dx) elementwise."""
    rho, slope = np.empty(x.shape[0]), np.empty(x.shape[0])
    for k in range(x.shape[0]):
        rho[k], slope[k] = _bump_scalar(x[k], h)
    return rho, slope


@njit(cache=True)
def _workspace_terms(x_points: FloatArray, x_w: FloatArray, scale: float, h_w: float) -> tuple[FloatArray, FloatArray]:
    """Kernel of eq. (6)'s factors, unchecked: scale = r_w - r_s_min, h_w = (r_w - r_s_max) / scale."""
    nd, m = x_points.shape
    factors, gradients = np.ones(nd), np.zeros((nd, m))
    for i in range(nd):
        d2 = 0.0
        for c in range(m):
            d2 += (x_points[i, c] - x_w[c]) ** 2
        dist = np.sqrt(d2)
        rho, slope = _bump_scalar(dist / scale, h_w)
        factors[i] = rho
        if slope != 0.0 and dist > 0.0:
            for c in range(m):
                gradients[i, c] = slope / (scale * dist) * (x_points[i, c] - x_w[c])
    return factors, gradients


@njit(cache=True)
def _obstacle_terms(x_points: FloatArray, x_obstacles: FloatArray, r_s_max: float,
                    h_o: float) -> tuple[FloatArray, FloatArray]:
    """Kernel of eq. (7)'s factors, unchecked: h_o = r_s_min / r_s_max."""
    nd, m = x_points.shape
    no = x_obstacles.shape[0]
    factors, gradients = np.ones((nd, no)), np.zeros((nd, no, m))
    for i in range(nd):
        for o in range(no):
            d2 = 0.0
            for c in range(m):
                d2 += (x_points[i, c] - x_obstacles[o, c]) ** 2
            if d2 >= r_s_max * r_s_max:
                continue  # beyond r_s,max: factor exactly 1, gradient 0
            dist = np.sqrt(d2)
            rho, slope = _bump_scalar(dist / r_s_max, h_o)
            factors[i, o] = 1.0 - rho
            if slope != 0.0 and dist > 0.0:  # dist = 0 only inside r_s,min, where the slope is 0
                for c in range(m):
                    gradients[i, o, c] = -slope / (r_s_max * dist) * (x_points[i, c] - x_obstacles[o, c])
    return factors, gradients


@njit(cache=True)
def _product_rule(factors: FloatArray, gradients: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Kernel of (7)'s product over obstacle points and its gradient, unchecked: exclusive prefix and
    suffix products, so a factor that is exactly 0 needs no division."""
    nd, no = factors.shape
    m = gradients.shape[2]
    beta_i, grad = np.ones(nd), np.zeros((nd, m))
    suffix = np.ones(no + 1)
    for i in range(nd):
        for k in range(no - 1, -1, -1):
            suffix[k] = suffix[k + 1] * factors[i, k]  # prod_{j >= k}
        prefix = 1.0  # prod_{j < k}
        for k in range(no):
            others = prefix * suffix[k + 1]
            if others != 0.0:
                for c in range(m):
                    grad[i, c] += others * gradients[i, k, c]
            prefix *= factors[i, k]
        beta_i[i] = prefix
    return beta_i, grad


@njit(cache=True)
def _beta_kernel(x_points: FloatArray, x_obstacles: FloatArray, x_w: FloatArray, scale: float, h_w: float,
                 r_s_max: float, h_o: float):
    """Kernel of eq. (9), unchecked: (beta, d beta / d x_e, beta_w, beta_i, grad beta_i)."""
    w, grad_w = _workspace_terms(x_points, x_w, scale, h_w)
    beta_i, grad_beta_i = _product_rule(*_obstacle_terms(x_points, x_obstacles, r_s_max, h_o))
    nd = x_points.shape[0]
    rest = 1.0  # every factor but x_e's
    for i in range(nd - 1):
        rest *= w[i] * beta_i[i]
    w_e, b_e = w[nd - 1], beta_i[nd - 1]
    grad = rest * (b_e * grad_w[nd - 1] + w_e * grad_beta_i[nd - 1])
    return rest * w_e * b_e, grad, np.prod(w), beta_i, grad_beta_i
