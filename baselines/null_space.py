"""Kinematic controller and null-space obstacle repulsion, Sections III-A and IV and Appendix I.

float64; the per-observation kernels (``_pinv_sigma3``, ``_projector``, ``_sub_task_*``,
``_null_space_command``, ``_command``) are numba-compiled and shared by the public functions
and the policy. ``J_e`` is the ``(m, n)`` end-effector Jacobian (``m <= n``),
``jacobians`` the ``(nd, m, n)`` stack of detection-point Jacobians ``J_i`` of (3),
``beta_i`` and ``grad_beta_i`` the per-detection-point obstacle function of (7) and
its gradient (``baselines.navigation.function.detection_point_obstacle_function``).

* Eq. (30): ``J_e^+ = J_e^T (J_e J_e^T)^(-1)``; eq. (11): ``P = I_n - J_e^+ J_e``.
* Eq. (14): ``y_a = sum_i k_hi exp(-alpha_i beta_i^2)``.
* Eq. (18): ``J_s = sum_i (dh_i/dx_i)^T J_i``, a ``1 x n`` row, returned as shape ``(n,)``.
* Eq. (20): ``u_m = -k_m (J_s P)^T y_a``; eq. (11): ``u = J_e^+ u_e + P u_m``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from nav_gym.validation import non_negative, positive, positive_array

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "FloatArray",
    "kinematic_command",
    "null_space_controller",
    "null_space_projector",
    "pseudo_inverse",
    "pseudo_inverse_and_sigma_min",
    "smallest_singular_value",
    "sub_task_function",
    "sub_task_jacobian",
]


def _jacobian(J_e: npt.ArrayLike) -> FloatArray:
    """Returns ``J_e`` as a finite float64 ``(m, n)`` array with ``m <= n``."""
    J_e = np.asarray(J_e, dtype=np.float64)
    if J_e.ndim != 2 or J_e.shape[0] > J_e.shape[1]:
        raise ValueError(f"J_e must have shape (m, n) with m <= n, got {J_e.shape}")
    if not np.all(np.isfinite(J_e)):
        raise ValueError("J_e must be finite")
    return J_e


def pseudo_inverse(J_e: npt.ArrayLike, damping: float = 0.0) -> FloatArray:
    """Returns J_e^+ = J_e^T (J_e J_e^T)^(-1) of eq. (30), (n, m), by a linear solve rather than an inverse.

    ``damping = lambda > 0`` gives the damped least-squares inverse
    ``J_e^T (J_e J_e^T + lambda^2 I)^(-1)``: a deviation from (30), for use when Remark 4's
    bound on the smallest singular value fails; it no longer satisfies (32) and (33) exactly.
    """
    return _damped_inverse(_jacobian(J_e), non_negative("damping", damping))


def _damped_inverse(J_e: FloatArray, damping: float) -> FloatArray:
    """:func:`pseudo_inverse` unchecked (J_e float64 (m, n), damping >= 0), for the policy's per-observation path;
    raises ValueError when J_e J_e^T is singular."""
    gram = J_e @ J_e.T + damping**2 * np.eye(J_e.shape[0])
    try:
        return np.linalg.solve(gram, J_e).T  # (J J^T)^(-1) J, transposed: the Gram matrix is symmetric
    except np.linalg.LinAlgError as exc:
        raise ValueError(
            "J_e J_e^T is singular: J_e is rank deficient (Remark 4 assumes its smallest singular "
            "value is bounded away from 0); pass damping > 0 for a damped inverse"
        ) from exc


def null_space_projector(J_e: npt.ArrayLike, J_pinv: npt.ArrayLike | None = None) -> FloatArray:
    """Returns P = I_n - J_e^+ J_e of eq. (11), (n, n); J_pinv defaults to pseudo_inverse(J_e)."""
    J_e = _jacobian(J_e)
    J_pinv = pseudo_inverse(J_e) if J_pinv is None else np.asarray(J_pinv, dtype=np.float64)
    if J_pinv.shape != J_e.shape[::-1]:
        raise ValueError(f"J_pinv must have shape {J_e.shape[::-1]}, got {J_pinv.shape}")
    return _projector(J_e, np.ascontiguousarray(J_pinv))


@njit(cache=True)
def _projector(J_e: FloatArray, J_pinv: FloatArray) -> FloatArray:
    """Kernel of (11)'s P = I_n - J_pinv J_e, unchecked."""
    return np.eye(J_e.shape[1]) - J_pinv @ J_e


def smallest_singular_value(J_e: npt.ArrayLike) -> float:
    """Returns the smallest singular value of J_e, the quantity that Remark 4 bounds below by delta."""
    J_e = _jacobian(J_e)
    return float(np.linalg.svd(J_e, compute_uv=False)[-1])


def sub_task_function(beta_i: npt.ArrayLike, k_h: float | npt.ArrayLike, alpha: float | npt.ArrayLike) -> float:
    """Returns y_a = sum_i k_hi exp(-alpha_i beta_i^2) of eq. (14); k_h, alpha: positive scalars or (nd,) arrays."""
    beta_i = np.asarray(beta_i, dtype=np.float64)
    if beta_i.ndim != 1:
        raise ValueError(f"beta_i must have shape (nd,), got {beta_i.shape}")
    k_h = positive_array("k_h", k_h)
    alpha = positive_array("alpha", alpha)
    return _sub_task_value(beta_i, np.broadcast_to(k_h, beta_i.shape).astype(np.float64),
                           np.broadcast_to(alpha, beta_i.shape).astype(np.float64))


@njit(cache=True)
def _sub_task_value(beta_i: FloatArray, k_h: FloatArray, alpha: FloatArray) -> float:
    """Kernel of (14), unchecked: sum_i k_hi exp(-alpha_i beta_i^2), k_h and alpha per point."""
    y_a = 0.0
    for i in range(beta_i.shape[0]):
        y_a += k_h[i] * np.exp(-alpha[i] * beta_i[i] * beta_i[i])
    return y_a


def sub_task_jacobian(
    beta_i: npt.ArrayLike,
    grad_beta_i: npt.ArrayLike,
    jacobians: npt.ArrayLike,
    k_h: float | npt.ArrayLike,
    alpha: float | npt.ArrayLike,
) -> FloatArray:
    """Returns J_s = sum_i (dh_i/dx_i)^T J_i of eq. (18), shape (n,), the 1 x n row.

    ``dh_i/dx_i = -2 alpha_i k_hi beta_i exp(-alpha_i beta_i^2) grad beta_i`` (chain rule on (14)).
    """
    beta_i = np.asarray(beta_i, dtype=np.float64)
    grad_beta_i = np.asarray(grad_beta_i, dtype=np.float64)
    jacobians = np.asarray(jacobians, dtype=np.float64)
    if beta_i.ndim != 1 or grad_beta_i.ndim != 2 or jacobians.ndim != 3:
        raise ValueError("beta_i, grad_beta_i and jacobians must have shapes (nd,), (nd, m) and (nd, m, n)")
    if grad_beta_i.shape[0] != beta_i.shape[0] or jacobians.shape[:2] != grad_beta_i.shape:
        raise ValueError(
            f"shapes disagree: beta_i {beta_i.shape}, grad_beta_i {grad_beta_i.shape}, jacobians {jacobians.shape}"
        )
    k_h = positive_array("k_h", k_h)
    alpha = positive_array("alpha", alpha)
    return _sub_task_row(beta_i, grad_beta_i, jacobians, np.broadcast_to(k_h, beta_i.shape).astype(np.float64),
                         np.broadcast_to(alpha, beta_i.shape).astype(np.float64))


@njit(cache=True)
def _sub_task_row(beta_i: FloatArray, grad_beta_i: FloatArray, jacobians: FloatArray, k_h: FloatArray,
                  alpha: FloatArray) -> FloatArray:
    """Kernel of (18), unchecked: J_s = sum_i (dh_i/dx_i)^T J_i with
    dh_i/dx_i = -2 alpha_i k_hi beta_i exp(-alpha_i beta_i^2) grad beta_i."""
    nd, m, n = jacobians.shape
    J_s = np.zeros(n)
    for i in range(nd):
        slope = -2.0 * alpha[i] * k_h[i] * beta_i[i] * np.exp(-alpha[i] * beta_i[i] * beta_i[i])
        for c in range(m):
            g = slope * grad_beta_i[i, c]
            if g != 0.0:
                for j in range(n):
                    J_s[j] += g * jacobians[i, c, j]
    return J_s


def null_space_controller(J_s: npt.ArrayLike, P: npt.ArrayLike, y_a: float, k_m: float) -> FloatArray:
    """Returns u_m = -k_m (J_s P)^T y_a of eq. (20), shape (n,); J_s may be given as (n,) or (1, n)."""
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[0] != P.shape[1]:
        raise ValueError(f"P must be square (n, n), got {P.shape}")
    J_s = np.asarray(J_s, dtype=np.float64)
    if J_s.size != P.shape[0] or J_s.ndim > 2:
        raise ValueError(f"J_s must have shape ({P.shape[0]},) or (1, {P.shape[0]}), got {J_s.shape}")
    k_m = positive("k_m", k_m)
    return _null_space_command(np.ascontiguousarray(J_s.reshape(-1)), np.ascontiguousarray(P), float(y_a), k_m)


@njit(cache=True)
def _null_space_command(J_s: FloatArray, P: FloatArray, y_a: float, k_m: float) -> FloatArray:
    """Kernel of (20), unchecked: u_m = -k_m y_a (J_s P)^T."""
    return (-k_m * y_a) * (J_s @ P)


def kinematic_command(J_pinv: npt.ArrayLike, P: npt.ArrayLike, u_e: npt.ArrayLike, u_m: npt.ArrayLike) -> FloatArray:
    """Returns u = J_e^+ u_e + P u_m of eq. (11), the joint-velocity command (n,)."""
    J_pinv = np.asarray(J_pinv, dtype=np.float64)
    P = np.asarray(P, dtype=np.float64)
    return _command(np.ascontiguousarray(J_pinv, dtype=np.float64), np.ascontiguousarray(P, dtype=np.float64),
                    np.ascontiguousarray(u_e, dtype=np.float64), np.ascontiguousarray(u_m, dtype=np.float64))


@njit(cache=True)
def _command(J_pinv: FloatArray, P: FloatArray, u_e: FloatArray, u_m: FloatArray) -> FloatArray:
    """Kernel of (11), unchecked: u = J_pinv u_e + P u_m."""
    return J_pinv @ u_e + P @ u_m


def pseudo_inverse_and_sigma_min(J_e: FloatArray) -> tuple[FloatArray | None, float]:
    """Returns (J_e^+ of eq. (30), sigma_min(J_e) of Remark 4), unchecked: the hot path.

    For m = 3 (``_pinv_sigma3``): G = J_e J_e^T, J_e^+ = J_e^T adj(G) / det(G) and
    sigma_min = sqrt(lambda_min(G)) from the closed form for the eigenvalues of a symmetric 3 x 3
    matrix (trigonometric solution of its characteristic cubic). Other m use ``numpy.linalg.eigh``.
    If G is singular (det <= 0 after rounding) the inverse is None, for the caller's fallback.
    """
    if J_e.shape[0] == 3:
        J_pinv, sigma, ok = _pinv_sigma3(np.ascontiguousarray(J_e))
        return (J_pinv if ok else None), sigma
    lam, V = np.linalg.eigh(J_e @ J_e.T)
    lowest = float(lam[0])
    if not lowest > 0.0:
        return None, math.sqrt(max(lowest, 0.0))
    return J_e.T @ ((V / lam) @ V.T), math.sqrt(lowest)


@njit(cache=True)
def _pinv_sigma3(J_e: FloatArray):
    """Kernel of (30) and Remark 4 for a (3, n) J_e: (J_e^+, sigma_min, G invertible)."""
    G = J_e @ J_e.T
    a, b, c, d, e, f = G[0, 0], G[0, 1], G[0, 2], G[1, 1], G[1, 2], G[2, 2]
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d  # first row of adj(G)
    det = a * A + b * B + c * C
    mean = (a + d + f) / 3.0
    off = b * b + c * c + e * e
    spread = np.sqrt(((a - mean) ** 2 + (d - mean) ** 2 + (f - mean) ** 2 + 2.0 * off) / 6.0)
    if spread <= 1e-12 * max(mean, 1e-300):
        lowest = mean  # G is (a multiple of) the identity
    else:
        a0, d0, f0 = a - mean, d - mean, f - mean  # det((G - mean I) / spread) / 2 = cos(3 theta)
        half_det = (a0 * (d0 * f0 - e * e) - b * (b * f0 - e * c) + c * (b * e - d0 * c)) / (2.0 * spread**3)
        theta = np.arccos(min(1.0, max(-1.0, half_det))) / 3.0
        lowest = mean + 2.0 * spread * np.cos(theta + 2.0 * np.pi / 3.0)
    sigma_min = np.sqrt(max(lowest, 0.0))
    n = J_e.shape[1]
    if not det > 0.0:
        return np.zeros((n, 3)), sigma_min, False
    inverse = np.empty((3, 3))
    inverse[0, 0], inverse[0, 1], inverse[0, 2] = A, B, C
    inverse[1, 0], inverse[1, 1], inverse[1, 2] = B, a * f - c * c, b * c - a * e
    inverse[2, 0], inverse[2, 1], inverse[2, 2] = C, b * c - a * e, a * d - b * b
    return J_e.T @ (inverse / det), sigma_min, True
