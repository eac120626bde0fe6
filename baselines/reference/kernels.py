"""Compiled kernels of the reference policy's two per-observation steps after (11): the joint-limit
test of the ``joint_limit_margin`` deviation and the action mapping of Sat (25).

numba-compiled (``cache=True``) and unchecked, like ``baselines.navigation.kernels``: the policy
checked their constant arguments once, at construction. Each replaces a handful of numpy calls
on 7-vectors (about 1-2 us apiece) and computes exactly what they did, element by element.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]

__all__ = ["_blocked_joints", "_velocity_action"]


@njit(cache=True)
def _blocked_joints(q: FloatArray, lower: FloatArray, upper: FloatArray, u: FloatArray,
                    clamped: np.ndarray) -> tuple[np.ndarray, int]:
    """Returns (blocked, its count): the joints not yet ``clamped`` that sit at or beyond a margin
    (q <= lower or q >= upper) and that u drives further out (u < 0 at the lower, u > 0 at the upper)."""
    n = q.shape[0]
    blocked = np.zeros(n, dtype=np.bool_)
    count = 0
    for j in range(n):
        if not clamped[j] and ((q[j] <= lower[j] and u[j] < 0.0) or (q[j] >= upper[j] and u[j] > 0.0)):
            blocked[j] = True
            count += 1
    return blocked, count


@njit(cache=True)
def _velocity_action(u: FloatArray, inv_velocity_limits: FloatArray, preserve_direction: bool) -> np.ndarray:
    """Returns the float32 action a = u / v of velocity mode: unchanged if max_j |a_j| <= 1, else
    scaled by 1 / max_j |a_j| (``preserve_direction``) and then clipped to [-1, 1] as Sat (25) does."""
    n = u.shape[0]
    a = np.empty(n)
    peak = 0.0
    for j in range(n):
        a[j] = u[j] * inv_velocity_limits[j]
        if np.isnan(a[j]) or abs(a[j]) > peak:  # a NaN peak propagates, as numpy's max does
            peak = abs(a[j]) if not np.isnan(peak) else peak
    out = np.empty(n, dtype=np.float32)
    if peak <= 1.0:
        for j in range(n):
            out[j] = a[j]
        return out
    scale = 1.0 / peak
    for j in range(n):
        value = a[j] * scale if preserve_direction else a[j]
        out[j] = min(max(value, -1.0), 1.0)
    return out
