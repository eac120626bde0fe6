"""What one action does over one control period: one class per ``control_mode``, each with ``run(sim, action)``.

* :class:`VelocityControl` (``"velocity"``): the action is the kinematic command u of eq. (11)
  over the joint velocity limits; Sat (25), the trajectory generator (24) once per control
  period, and the inner loop (RISE (28) or PD) at every physics step.
* :class:`TorqueControl` (``"torque"``): the action is a joint torque, a fraction
  ``torque_action_scale`` of the torque limits, held over the control period, optionally on top
  of gravity compensation.

``run`` is the environment's hot path (one call per ``env.step``, ``substeps`` physics steps
inside): it checks nothing, since the environment checked the action, and all settings were
checked at construction (``EnvConfig``).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from nav_gym.control.actuation import PDController, RiseController, TrajectoryGenerator

__all__ = ["clip", "ActuationStats", "VelocityControl", "TorqueControl", "JOINT_LIMIT_MARGIN", "JOINT_LIMIT_HORIZON"]

JOINT_LIMIT_MARGIN = 0.02  # q_d stays this far (rad) inside the joint limits
JOINT_LIMIT_HORIZON = 0.25  # s: speed towards a limit <= remaining travel / horizon


def clip(a: np.ndarray, low, high) -> np.ndarray:
    """Returns np.clip(a, low, high) for low <= high (the same values, NaN kept) at a fifth of its
    call overhead, which matters on 7-vectors in the hot path."""
    return np.minimum(np.maximum(a, low), high)


@numba.njit(cache=True)
def _accumulate(sums, clipped, tau, q_d, q):
    """Adds one physics step's clipped joints, |tau|^2 and |q_d - q|^2 to ``sums`` (3,), compiled (one
    call instead of six numpy calls). The squares are ``np.dot``, as numpy's ``tau @ tau`` is, so
    the sums are bit for bit those of the numpy loop (a plain loop rounds differently)."""
    for i in range(clipped.shape[0]):
        if clipped[i]:
            sums[0] += 1.0
    sums[1] += np.dot(tau, tau)
    e1 = q_d - q
    sums[2] += np.dot(e1, e1)


class ActuationStats(NamedTuple):
    """What one control period did, for ``info``."""

    contact: bool  # the arm touched an obstacle in some physics step
    torque_saturation: float  # fraction of joint-steps whose torque was clipped
    control_effort: float  # sum of |tau|^2 dt over the period (N^2 m^2 s)
    squared_tracking_error: float  # sum over physics steps of |q_d - q|^2 (rad^2)
    q_d: np.ndarray | None  # the last desired position tracked (None in torque mode)


class VelocityControl:
    """u -> Sat (25) -> generator (24) -> inner loop (RISE (28) or PD) at every physics step.

    Args:
        inner_loop: the tracker, stepped at the physics rate.
        trajectory: the generator of eq. (24), with ``block_size`` = physics steps per control step.
        velocity_limits: Sat's limits and the action's scale (rad/s), shape (n,).
        q_lower, q_upper: the band q_d is kept in (the joint limits less ``JOINT_LIMIT_MARGIN``).
        physics_dt: the physics step (s), for the effort integral.
    """

    def __init__(self, inner_loop: RiseController | PDController, trajectory: TrajectoryGenerator,
                 velocity_limits: np.ndarray, q_lower: np.ndarray, q_upper: np.ndarray, physics_dt: float) -> None:
        self.inner_loop = inner_loop
        self.trajectory = trajectory
        self._vlim = np.asarray(velocity_limits, dtype=np.float64)
        self._neg_vlim = -self._vlim
        self._q_lower = np.asarray(q_lower, dtype=np.float64)
        self._q_upper = np.asarray(q_upper, dtype=np.float64)
        self._physics_dt = float(physics_dt)
        self._joint_steps = trajectory.block_size * len(self._vlim)

    def reset(self, q0: np.ndarray) -> None:
        """Starts the generator at q_d(0) = q0 and the inner loop's clock t0 at rest."""
        zero = np.zeros_like(q0)
        self.trajectory.reset(q0)
        self.inner_loop.reset(q0, zero, q0, zero)

    def limit_aware(self, w: np.ndarray) -> np.ndarray:
        """Returns w with each joint's speed towards its nearest limit bounded by the remaining
        travel of q_d over ``JOINT_LIMIT_HORIZON`` seconds, so the desired trajectory stops short
        of the joint limits (not in the paper, which ignores them; the arm would otherwise
        press against a limit while q_d runs on and the integrals of (28) wind up)."""
        q_d = self.trajectory.q_d
        upper = (self._q_upper - q_d) / JOINT_LIMIT_HORIZON
        lower = (self._q_lower - q_d) / JOINT_LIMIT_HORIZON
        return clip(w, np.minimum(lower, 0.0), np.maximum(upper, 0.0))

    def run(self, sim, action: np.ndarray) -> ActuationStats:
        """Runs one control period of ``action`` (in [-1, 1]^n) on ``sim`` (a ``nav_gym.sim.simulation.Simulation``)."""
        # Sat (25) of u = action * limits, written out (nav_gym.control.actuation.saturate checks its input).
        w = self.limit_aware(clip(action * self._vlim, self._neg_vlim, self._vlim))
        q_d, dq_d = self.trajectory.block(w)
        q_d = clip(q_d, self._q_lower, self._q_upper)
        torque = self.inner_loop.torque
        clipped = self.inner_loop.saturated
        read, step, touching = sim.joint_state, sim.step, sim.in_contact
        sums = np.zeros(3)  # clipped joint-steps, sum of |tau|^2, sum of |q_d - q|^2
        contact = False
        for q_d_k, dq_d_k in zip(q_d, dq_d):
            q, dq = read()
            tau = torque(q, dq, q_d_k, dq_d_k)
            step(tau, dq)
            if not contact:
                contact = touching()
            _accumulate(sums, clipped, tau, q_d_k, q)
        return ActuationStats(contact, float(sums[0] / self._joint_steps), float(sums[1]) * self._physics_dt,
                              float(sums[2]), q_d[-1])


class TorqueControl:
    """Joint torques tau = g(q) [optional] + action * scale * torque_limits, held over the control period.

    Args:
        torque_limits: |tau| limits (N m), shape (n,); the applied torque is clipped to them.
        action_scale: the fraction of the torque limits that an action of 1 commands.
        gravity_compensation: add the gravity torque g(q) of the simulated arm (its true masses,
            payload included), computed once per control period at the period's start.
        substeps: physics steps per control step.
        control_dt: the control period (s), for the effort integral.
    """

    def __init__(self, torque_limits: np.ndarray, action_scale: float, gravity_compensation: bool,
                 substeps: int, control_dt: float) -> None:
        self._limits = np.asarray(torque_limits, dtype=np.float64)
        self._neg_limits = -self._limits
        self._scale = action_scale * self._limits
        self._gravity_compensation = bool(gravity_compensation)
        self._substeps = int(substeps)
        self._control_dt = float(control_dt)

    def reset(self, q0: np.ndarray) -> None:
        """Torque mode keeps no state between control periods."""

    def run(self, sim, action: np.ndarray) -> ActuationStats:
        """Holds the torque of ``action`` (in [-1, 1]^n) on ``sim`` over one control period."""
        tau = action * self._scale
        saturation = 0.0
        if self._gravity_compensation:
            wanted = tau + sim.gravity_torque()
            tau = clip(wanted, self._neg_limits, self._limits)
            saturation = float(np.count_nonzero(tau != wanted) / len(tau))
        step, touching = sim.step, sim.in_contact
        contact = False
        for _ in range(self._substeps):
            step(tau)
            if not contact:
                contact = touching()
        return ActuationStats(contact, saturation, float(tau @ tau) * self._control_dt, 0.0, None)
