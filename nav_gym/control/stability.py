"""Which physics steps keep the inner loop stable: the derived bound behind EnvConfig's ranges.

Velocity mode closes a joint-space loop at every physics step dt. PyBullet integrates it
semi-implicitly (v_{k+1} = v_k + dt M^-1 (tau_k - C v_k), q_{k+1} = q_k + dt v_{k+1}) with the
torque tau_k computed from the state of step k. Freeze M = M(q) and linearise the tracker
around the desired trajectory: tau = -K e - D de, with

* RISE (28): D = S (K_c + I) and, since e2 = de1 + Upsilon_1 e1 and its integral is
  e1 + Upsilon_1 int e1, K = (Upsilon_1 + Upsilon_2) D (the pure integral Upsilon_1 Upsilon_2 D
  int e1 and the bounded Lambda int Sgn(e2) are slow terms and are left out);
* PD: D = kd, K = kp;

and C the viscous joint damping, which PyBullet applies explicitly (a wrist with damping
5 N m s/rad at 0.8 x its inertia runs away to PyBullet's 100 rad/s clamp at dt = 1 ms under
zero torque). For one mode of mass m, damping d and stiffness k, with a = dt d / m and
b = dt^2 k / m, one step is the map (e, v) -> ((1 - b) e + dt (1 - a) v, -(b / dt) e + (1 - a) v),
whose characteristic polynomial z^2 - (2 - a - b) z + (1 - a) has both roots inside the unit
circle (Jury) if and only if

    0 < a < 2   and   0 < b < 4 - 2 a.                                        (S)

For the arm, a and b are the largest generalised eigenvalues dt lambda_max(M^-1 (D + C)) and
dt^2 lambda_max(M^-1 K). :func:`inner_loop_margin` returns max(a / 2, (b + 2 a) / 4), stable
below 1. Every per-episode draw is covered at once: M is a sum of positive semi-definite terms
each linear in one link's mass or inertia, so scaling every mass and inertia by at least
s_min gives M >= s_min M_nominal and lambda_max(M^-1 X) <= lambda_max(M_nominal^-1 X) / s_min;
the payload only adds to M; and C is taken at the top of ``joint_damping_range``.

M_nominal(q) is the URDF's mass matrix, read with ``calculateMassMatrix`` at a fixed, seeded set
of configurations (half of them with joints 2, 4, 6 near 0, where joints 1-3-5-7 go coaxial and
the light distal links set the largest eigenvalue; ``scripts/tune_inner_loop.py`` finds its
worst case there too). A sample can miss the exact maximum, so the configuration check asks
for a margin <= ``MAX_MARGIN`` < 1. The samples are computed once per robot per process
(about 50 ms) and read by no controller: the controllers stay model-free.

The trajectory generator (24) needs no such bound: it is discretised exactly (zero-order hold),
so its poles e^{-wf dt} and e^{-eps dt} lie inside the unit circle for every dt. What it needs
is that its corner frequency is resolved at the physics step, wf dt <= pi (above the Nyquist
frequency the held samples alias), and that the leak is the slow pole, eps <= wf (otherwise
(24) is no longer an integrator in series with a low-pass).
"""

from __future__ import annotations

import functools

import numpy as np
import pybullet as p

from nav_gym.robots import PDGains, RiseGains, get_robot
from nav_gym.sim.bullet_client import BulletClient
from nav_gym.sim.simulation import with_armature

__all__ = ["MAX_MARGIN", "N_SAMPLES", "nominal_mass_matrices", "inner_loop_margin"]

MAX_MARGIN = 0.9
"""Largest accepted :func:`inner_loop_margin` (1 is the stability limit of (S)); the 10 % cover
configurations between the samples."""

N_SAMPLES = 256
"""Configurations at which the mass matrix is sampled."""


@functools.lru_cache(maxsize=None)
def nominal_mass_matrices(robot_name: str, armature: float = 0.0) -> np.ndarray:
    """Returns M_nominal(q) of ``robot_name`` at N_SAMPLES seeded configurations, shape (N_SAMPLES, n, n),
    with ``armature`` on every arm joint as the simulation carries it (:func:`nav_gym.sim.simulation.with_armature`)."""
    robot = get_robot(robot_name)
    n = robot.n_joints
    client = BulletClient(p.DIRECT)
    try:
        body = client.loadURDF(str(robot.urdf_path), useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE)
        movable = [j for j in range(client.getNumJoints(body))
                   if client.getJointInfo(body, j)[2] != p.JOINT_FIXED]
        if armature > 0.0:
            for j in robot.arm_joints:
                inertia = client.getDynamicsInfo(body, j)[2]
                client.changeDynamics(body, j, localInertiaDiagonal=list(with_armature(inertia, armature)))
        limits = np.array([client.getJointInfo(body, j)[8:10] for j in robot.arm_joints])
        lower, upper = limits[:, 0] + 0.05, limits[:, 1] - 0.05
        held = dict(robot.held_joints)
        rng = np.random.default_rng(0)
        out = np.empty((N_SAMPLES, n, n))
        for k in range(N_SAMPLES):
            q = rng.uniform(lower, upper)
            if k % 2:  # joints 2, 4, 6 near 0: the coaxial, light-link case
                q[1::2] = np.clip(rng.normal(0.0, 0.05, len(q[1::2])), lower[1::2], upper[1::2])
            positions = dict(zip(robot.arm_joints, q))
            dofs = [float(positions.get(j, held.get(j, 0.0))) for j in movable]
            out[k] = np.asarray(client.calculateMassMatrix(body, dofs))[:n, :n]
    finally:
        client.disconnect()
    return out


@functools.lru_cache(maxsize=None)
def _inverse_mass_matrices(robot_name: str, armature: float) -> np.ndarray:
    return np.linalg.inv(nominal_mass_matrices(robot_name, armature))


def _largest_eigenvalue(gain: np.ndarray, robot_name: str, armature: float) -> float:
    """Returns max over the samples of lambda_max(M^-1 diag(gain)) = lambda_max(G^1/2 M^-1 G^1/2)."""
    root = np.sqrt(gain)
    symmetric = root[:, None] * _inverse_mass_matrices(robot_name, armature) * root[None, :]
    return float(np.linalg.eigvalsh(symmetric)[:, -1].max())


@functools.lru_cache(maxsize=256)
def inner_loop_margin(robot: str, inner_loop: str, gains: RiseGains | PDGains | None, physics_dt: float,
                      mass_scale_min: float, damping_max: float, armature: float = 0.0) -> float:
    """Returns max(a / 2, (b + 2 a) / 4) of condition (S) in the module docstring: the loop is stable below 1.

    ``gains`` None takes the robot's defaults for ``armature``; ``mass_scale_min`` is the smallest
    factor on any link's mass or inertia (s_min); ``damping_max`` the largest viscous joint damping
    (N m s/rad); ``armature`` (kg m^2) is in M, unscaled (M >= s_min (M_urdf + M_armature) still
    holds for s_min <= 1, since the armature is not scaled).
    """
    description = get_robot(robot)
    n = description.n_joints
    default_rise, default_pd = description.default_gains(armature)
    if inner_loop == "rise":
        rise = gains or default_rise
        d = np.asarray(rise.torque_scale) * (np.asarray(rise.k_c) + 1.0)
        k = (rise.upsilon_1 + rise.upsilon_2) * d
    else:
        pd = gains or default_pd
        d, k = np.asarray(pd.kd, dtype=np.float64), np.asarray(pd.kp, dtype=np.float64)
    a = physics_dt * _largest_eigenvalue(d + np.full(n, damping_max), robot, armature) / min(mass_scale_min, 1.0)
    b = physics_dt ** 2 * _largest_eigenvalue(k, robot, armature) / min(mass_scale_min, 1.0)
    return max(a / 2.0, (b + 2.0 * a) / 4.0)
