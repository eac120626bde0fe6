"""Compiled kernels of the kinematic model (``nav_gym.kinematics.model``): the per-step work of eqs. (1) and (3).

numba-compiled (``cache=True``: compiled once, then loaded from ``__pycache__``); called with
float64 arrays that ``KinematicModel`` prepares once at construction, so nothing here checks
its input.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["_world_transforms", "_points_and_jacobians"]


@njit(cache=True)
def _world_transforms(q, rod_A, rod_B, rod_C, local_T):
    """Returns the world transforms (n+1, 4, 4) of the chain at q: frame k's local transform is
    local_T[k] with its rotation R_k(q) = A_k + sin q_k B_k + (1 - cos q_k) C_k (Rodrigues about the
    joint axis, after the fixed origin rotation), the last one (the end-effector link) fixed."""
    n = q.shape[0]
    local = local_T.copy()
    for k in range(n):
        s, c1 = np.sin(q[k]), 1.0 - np.cos(q[k])
        for a in range(3):
            for b in range(3):
                local[k, a, b] = rod_A[k, a, b] + s * rod_B[k, a, b] + c1 * rod_C[k, a, b]
    world = np.empty_like(local)
    world[0] = local[0]
    for k in range(1, n + 1):
        for a in range(4):
            for b in range(4):
                acc = 0.0
                for c in range(4):
                    acc += world[k - 1, a, c] * local[k, c, b]
                world[k, a, b] = acc
    return world


@njit(cache=True)
def _points_and_jacobians(world, frames, local, axes, upstream):
    """Returns x_i (1), J_i (3) with J_i[:, k] = z_k x (x_i - o_k) for the joints upstream of point i,
    and the sensors' rotations, from the world transforms."""
    nd, n = frames.shape[0], axes.shape[0]
    x = np.empty((nd, 3))
    R_s = np.empty((nd, 3, 3))
    for i in range(nd):
        f = frames[i]
        for a in range(3):
            x[i, a] = world[f, a, 3] + world[f, a, 0] * local[i, 0] + world[f, a, 1] * local[i, 1] \
                + world[f, a, 2] * local[i, 2]
            for b in range(3):
                R_s[i, a, b] = world[f, a, b]
    z = np.empty((n, 3))
    for k in range(n):
        for a in range(3):
            z[k, a] = world[k, a, 0] * axes[k, 0] + world[k, a, 1] * axes[k, 1] + world[k, a, 2] * axes[k, 2]
    J = np.zeros((nd, 3, n))
    for i in range(nd):
        for k in range(n):
            if upstream[i, k]:
                r0, r1, r2 = x[i, 0] - world[k, 0, 3], x[i, 1] - world[k, 1, 3], x[i, 2] - world[k, 2, 3]
                J[i, 0, k] = z[k, 1] * r2 - z[k, 2] * r1
                J[i, 1, k] = z[k, 2] * r0 - z[k, 0] * r2
                J[i, 2, k] = z[k, 0] * r1 - z[k, 1] * r0
    return x, J, R_s
