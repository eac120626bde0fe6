"""Navigation function of Kapadia, Tatlicioglu and Dawson, Sections II-C..E and III-B.

float64, over detection points ``x_i`` (the rows of ``x_points``, shape ``(nd, m)``, the
end-effector last: ``x_nd = x_e``) and detected obstacle points ``x_o`` (the rows of
``x_obstacles``, shape ``(no, m)``). Every public function checks its input
(``baselines.checks``) and calls a compiled kernel of ``baselines.navigation.kernels``, the same
kernels the reference policy calls per observation, so the tests of these functions test the
policy's fast path.

Notation follows the paper's:

* Eq. (5): ``rho_h(x)`` is 1 on ``[0, h]``, ``(1 + cos(pi (x - h)/(1 - h)))/2`` on
  ``(h, 1)`` and 0 on ``[1, inf)``; it is C^1.
* Eq. (6): ``beta_w = prod_i rho_{h_w}(||x_i - x_w|| / (r_w - r_s_min))``,
  ``h_w = (r_w - r_s_max) / (r_w - r_s_min)``.
* Eq. (7): ``beta_io = 1 - rho_{h_o}(||x_i - x_o|| / r_s_max)``, ``h_o = r_s_min / r_s_max``;
  with several detected points the detection point's ``beta_i`` is the product
  over them (docs/paper-notes.md reading of (7)).
* Eq. (9): ``beta = beta_w * prod_i beta_i``.
* Eq. (8): ``phi = d^2 / g^(1/kappa)``, ``d = ||x_e - x*||``, ``g = d^(2 kappa) + beta``.
* Eq. (12): ``u_e = -K_e grad phi``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from baselines.checks import (  # the input checks of the public functions
    _bump_argument,
    _check_h,
    _check_kappa,
    _check_sensor_ranges,
    _check_workspace,
    _point,
    _points,
)
from baselines.navigation.kernels import (  # the compiled kernels the functions below share with the policy
    _beta_kernel,
    _bump_flat,
    _obstacle_terms,
    _product_rule,
    _workspace_terms,
)

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "BetaTerms",
    "FloatArray",
    "beta_and_gradient",
    "detection_point_obstacle_function",
    "speed_floor_gain",
    "navigation_terms",
    "navigation_function",
    "navigation_gradient",
    "obstacle_factors",
    "smooth_bump",
    "smooth_bump_derivative",
    "task_space_controller",
    "workspace_factors",
    "workspace_function",
]


# ----------------------------------------------------------------------------
# smooth bump, eq. (5)
# ----------------------------------------------------------------------------


def _bump_and_slope(x: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
    """Returns (rho_h(x), d rho_h / dx) of eq. (5) elementwise for an array of any shape, unchecked."""
    rho, slope = _bump_flat(np.ascontiguousarray(x, dtype=np.float64).reshape(-1), float(h))
    return rho.reshape(np.shape(x)), slope.reshape(np.shape(x))


def smooth_bump(x: npt.ArrayLike, h: float) -> FloatArray:
    """Returns rho_h(x) of eq. (5), elementwise: 1 on [0, h], (1 + cos(pi (x-h)/(1-h)))/2 on (h, 1), 0 on [1, inf)."""
    return _bump_and_slope(_bump_argument(x), _check_h(h))[0]


def smooth_bump_derivative(x: npt.ArrayLike, h: float) -> FloatArray:
    """Returns d rho_h / dx of eq. (5): -(pi / (2 (1-h))) sin(pi (x-h)/(1-h)) on (h, 1), 0 elsewhere (docs/paper-notes.md)."""
    return _bump_and_slope(_bump_argument(x), _check_h(h))[1]


# ----------------------------------------------------------------------------
# workspace boundary function, eq. (6)
# ----------------------------------------------------------------------------


def workspace_factors(
    x_points: npt.ArrayLike,
    x_w: npt.ArrayLike,
    r_w: float,
    r_s_min: float,
    r_s_max: float,
) -> tuple[FloatArray, FloatArray]:
    """Returns (factors (nd,), gradients (nd, m)): rho_{h_w}(||x_i - x_w|| / (r_w - r_s_min)) of eq. (6) and d/dx_i.

    ``h_w = (r_w - r_s_max) / (r_w - r_s_min)``: a factor is 1 while ``x_i`` is deeper
    than ``r_w - r_s_max`` inside the sphere and 0 within ``r_s_min`` of its wall.
    """
    r_w, r_s_min, r_s_max = _check_workspace(r_w, r_s_min, r_s_max)
    x_points = _points(x_points, "x_points")
    x_w = _point(x_w, "x_w", x_points.shape[1])
    scale = r_w - r_s_min
    return _workspace_terms(x_points, x_w, scale, (r_w - r_s_max) / scale)


def workspace_function(
    x_points: npt.ArrayLike,
    x_w: npt.ArrayLike,
    r_w: float,
    r_s_min: float,
    r_s_max: float,
) -> float:
    """Returns beta_w of eq. (6), the product of the detection points' workspace factors."""
    factors, _ = workspace_factors(x_points, x_w, r_w, r_s_min, r_s_max)
    return float(np.prod(factors))


# ----------------------------------------------------------------------------
# obstacle detection function, eq. (7)
# ----------------------------------------------------------------------------


def obstacle_factors(
    x_points: npt.ArrayLike,
    x_obstacles: npt.ArrayLike,
    r_s_min: float,
    r_s_max: float,
) -> tuple[FloatArray, FloatArray]:
    """Returns (factors (nd, no), gradients (nd, no, m)): eq. (7) beta_io = 1 - rho_{h_o}(||x_i - x_o|| / r_s_max), d/dx_i.

    ``h_o = r_s_min / r_s_max``: a factor is 0 at distance <= r_s_min (contact) and
    1 beyond r_s_max. ``no = 0`` (nothing detected) gives arrays with a zero-length axis.
    """
    r_s_min, r_s_max = _check_sensor_ranges(r_s_min, r_s_max)
    x_points = _points(x_points, "x_points")
    x_obstacles = _points(x_obstacles, "x_obstacles", x_points.shape[1])
    return _obstacle_terms(x_points, x_obstacles, r_s_max, r_s_min / r_s_max)


def detection_point_obstacle_function(
    factors: npt.ArrayLike,
    gradients: npt.ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Returns (beta_i (nd,), grad_beta_i (nd, m)): beta_i = prod_o beta_io of eq. (7) and its product-rule gradient.

    ``grad beta_i = sum_k (prod_{j != k} beta_ij) grad beta_ik``, with the products over
    ``j != k`` formed from exclusive prefix and suffix products, so a factor that is
    exactly 0 needs no division. With no obstacle points ``beta_i = 1`` and the gradient is 0.
    """
    factors = np.asarray(factors, dtype=np.float64)
    gradients = np.asarray(gradients, dtype=np.float64)
    if factors.ndim != 2 or gradients.ndim != 3 or gradients.shape[:2] != factors.shape:
        raise ValueError(
            f"factors must be (nd, no) and gradients (nd, no, m), got {factors.shape} and {gradients.shape}"
        )
    return _product_rule(factors, gradients)


# ----------------------------------------------------------------------------
# beta, eq. (9)
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class BetaTerms:
    """The terms of eq. (9) at one configuration; the end-effector is the last detection point."""

    beta: float
    """beta = beta_w * prod_i beta_i, eq. (9)."""
    grad_beta_ee: FloatArray
    """d beta / d x_e (m,), other detection points held fixed."""
    beta_w: float
    """Workspace boundary function, eq. (6)."""
    beta_i: FloatArray
    """Per-detection-point obstacle function (nd,), eq. (7) multiplied over obstacle points."""
    grad_beta_i: FloatArray
    """d beta_i / d x_i (nd, m)."""


def beta_and_gradient(
    x_points: npt.ArrayLike,
    x_obstacles: npt.ArrayLike,
    x_w: npt.ArrayLike,
    r_w: float,
    r_s_min: float,
    r_s_max: float,
) -> BetaTerms:
    """Returns the BetaTerms of eq. (9): beta = beta_w prod_i beta_i and d beta / d x_e, x_e = x_points[-1].

    Only the end-effector's workspace factor ``w_e`` and obstacle factor ``beta_e`` depend
    on ``x_e``, so ``grad beta = C (beta_e grad w_e + w_e grad beta_e)`` with ``C`` the
    product of all other factors (no division, robust to zero factors).
    """
    x_points = _points(x_points, "x_points")
    if x_points.shape[0] == 0:
        raise ValueError("x_points must hold at least one detection point (the end-effector, last)")
    r_w, r_s_min, r_s_max = _check_workspace(r_w, r_s_min, r_s_max)
    x_obstacles = _points(x_obstacles, "x_obstacles", x_points.shape[1])
    x_w = _point(x_w, "x_w", x_points.shape[1])
    scale = r_w - r_s_min
    return _beta_terms(x_points, x_obstacles, x_w, scale, (r_w - r_s_max) / scale, r_s_max, r_s_min / r_s_max)


def _beta_terms(x_points: FloatArray, x_obstacles: FloatArray, x_w: FloatArray, scale: float, h_w: float,
                r_s_max: float, h_o: float) -> BetaTerms:
    """Returns the BetaTerms of eq. (9), unchecked (the arguments of ``_workspace_terms`` and ``_obstacle_terms``)."""
    beta, grad, beta_w, beta_i, grad_beta_i = _beta_kernel(x_points, x_obstacles, x_w, scale, h_w, r_s_max, h_o)
    return BetaTerms(beta=float(beta), grad_beta_ee=grad, beta_w=float(beta_w), beta_i=beta_i,
                     grad_beta_i=grad_beta_i)


# ----------------------------------------------------------------------------
# navigation function, eq. (8), and the task-space controller, eq. (12)
# ----------------------------------------------------------------------------


def navigation_function(
    x_e: npt.ArrayLike,
    x_goal: npt.ArrayLike,
    beta: npt.ArrayLike,
    kappa: float,
) -> FloatArray:
    """Returns phi of eq. (8): d^2 / (d^(2 kappa) + beta)^(1/kappa), d = ||x_e - x*||, in [0, 1].

    Broadcasts over leading axes (``x_e`` (..., m), ``beta`` (...)). At ``d = 0`` phi = 0
    (also in the degenerate case beta = 0 there, which the assumption x* in D excludes);
    at ``beta = 0`` and ``d > 0`` phi = 1 exactly. Rounding above 1 is clipped.
    """
    kappa = _check_kappa(kappa)
    beta = np.asarray(beta, dtype=np.float64)
    if np.any(~(beta >= 0.0)):
        raise ValueError("beta must be non-negative and not NaN (eq. (9) lies in [0, 1])")
    e = np.asarray(x_e, dtype=np.float64) - np.asarray(x_goal, dtype=np.float64)
    d2 = np.sum(e * e, axis=-1)
    g = d2**kappa + beta
    positive = g > 0.0
    phi = np.where(positive, d2 / np.where(positive, g, 1.0) ** (1.0 / kappa), 0.0)
    phi = np.where((beta == 0.0) & (d2 > 0.0), 1.0, phi)
    return np.minimum(phi, 1.0)


def navigation_gradient(
    x_e: npt.ArrayLike,
    x_goal: npt.ArrayLike,
    beta: npt.ArrayLike,
    grad_beta: npt.ArrayLike,
    kappa: float,
) -> FloatArray:
    """Returns d phi / d x_e of eq. (8) in closed form: (2 beta e - (d^2/kappa) grad beta) / g^(1 + 1/kappa).

    ``e = x_e - x*``, ``d = ||e||``, ``g = d^(2 kappa) + beta`` (docs/paper-notes.md). Broadcasts
    over leading axes. Where ``g`` is 0 (d = 0 and beta = 0) or underflows, the
    gradient is returned as 0: the numerator vanishes there too for the beta of (9),
    whose zero factors have zero slope.
    """
    kappa = _check_kappa(kappa)
    beta = np.asarray(beta, dtype=np.float64)
    if np.any(~(beta >= 0.0)):
        raise ValueError("beta must be non-negative and not NaN (eq. (9) lies in [0, 1])")
    e = np.asarray(x_e, dtype=np.float64) - np.asarray(x_goal, dtype=np.float64)
    grad_beta = np.asarray(grad_beta, dtype=np.float64)
    d2 = np.sum(e * e, axis=-1)
    denom = (d2**kappa + beta) ** (1.0 + 1.0 / kappa)
    numer = 2.0 * beta[..., None] * e - (d2 / kappa)[..., None] * grad_beta
    positive = denom > 0.0
    return np.where(positive[..., None], numer / np.where(positive, denom, 1.0)[..., None], 0.0)


def task_space_controller(grad_phi: npt.ArrayLike, K_e: float | npt.ArrayLike) -> FloatArray:
    """Returns u_e = -K_e grad phi of eq. (12); K_e is a positive scalar or the (m,) diagonal of the gain matrix."""
    grad_phi = np.asarray(grad_phi, dtype=np.float64)
    K_e = np.asarray(K_e, dtype=np.float64)
    if K_e.ndim > 1 or (K_e.ndim == 1 and K_e.shape != grad_phi.shape[-1:]):
        raise ValueError(f"K_e must be a scalar or of shape {grad_phi.shape[-1:]}, got {K_e.shape}")
    if np.any(~(K_e > 0.0)) or not np.all(np.isfinite(K_e)):
        raise ValueError("K_e must be positive and finite (positive definite diagonal gain of eq. (12))")
    return -K_e * grad_phi


def navigation_terms(e: FloatArray, d2: float, beta: float, grad_beta: FloatArray,
                     kappa: float) -> tuple[float, FloatArray]:
    """Returns (phi, grad phi) of eq. (8) at one point, e = x_e - x* (3,), d2 = e . e, unchecked: the hot path.

    The same closed forms as :func:`navigation_function` and :func:`navigation_gradient`
    (phi = d^2 / g^(1/kappa), grad phi = (2 beta e - (d^2/kappa) grad beta) / g^(1 + 1/kappa),
    g = d^(2 kappa) + beta) on Python floats; phi = 0 and grad phi = 0 where g = 0, phi = 1 where
    beta = 0 < d.
    """
    g = d2**kappa + beta
    if g <= 0.0:
        return 0.0, np.zeros(e.shape)
    root = g ** (1.0 / kappa)
    phi = 1.0 if (beta == 0.0 and d2 > 0.0) else min(d2 / root, 1.0)
    denom = g * root
    if denom <= 0.0:
        return phi, np.zeros(e.shape)
    return phi, (2.0 * beta / denom) * e - (d2 / (kappa * denom)) * grad_beta


def speed_floor_gain(grad_norm: float, K_e: float, speed_floor: float, max_gain_ratio: float) -> float:
    """Returns the scheduled gain K = K_e min(r, max(1, v / (K_e ||grad phi||))) of the speed-floor deviation from (12).

    v = ``speed_floor``, r = ``max_gain_ratio`` >= 1. K_e <= K <= r K_e everywhere (positive
    definite and bounded), K = K_e wherever (12) already commands at least v, and K is continuous
    in ||grad phi||; so u_e = -K grad phi still descends phi (d phi / dt = -K ||grad phi||^2).
    """
    if speed_floor == 0.0:
        return K_e
    nominal = K_e * grad_norm
    if nominal >= speed_floor:
        return K_e
    if nominal * max_gain_ratio <= speed_floor:
        return K_e * max_gain_ratio
    return speed_floor / grad_norm
