"""The actuation layer, paper Section V: Sat (25), the trajectory generator (24), RISE (26)-(28).

In velocity mode the environment turns the kinematic command u of eq. (11) into joint torques:

    u --Sat (25)--> w --generator (24)--> q_d, dq_d --RISE (28), every physics step--> tau

Nothing here reads the arm's dynamic model: the controllers see only q, dq, q_d and dq_d (the
dynamic parameters are unknown to them by construction; ``tests/test_actuation.py`` checks that
this module imports no simulator). A PD tracker with the same interface is provided for
comparison.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np
import scipy.linalg

from nav_gym.robots import PDGains, RiseGains
from nav_gym.validation import non_negative, positive, positive_int

__all__ = ["saturate", "TrajectoryGenerator", "RiseController", "PDController"]


def _per_joint(name: str, values: Sequence[float] | np.ndarray, n: int, minimum: float, strict: bool) -> np.ndarray:
    """Returns ``values`` as a float64 array of shape (n,); raises ValueError naming ``name`` if the
    length is not n or an entry is not finite and >= ``minimum`` (> when ``strict``)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have one entry per joint (length {n}), got shape {arr.shape}")
    bad = ~np.isfinite(arr) | ((arr <= minimum) if strict else (arr < minimum))
    if bad.any():
        relation = ">" if strict else ">="
        raise ValueError(f"{name} must be finite and {relation} {minimum:g} on every joint, got {arr.tolist()}")
    return arr


def _check_vector(name: str, value: np.ndarray, n: int) -> np.ndarray:
    """Returns ``value`` as a float64 array; raises ValueError unless its shape is (n,)."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr


def saturate(u: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Returns Sat(u) of eq. (25): each u_i clipped to [-limits_i, limits_i].

    The printed middle case of (25) reads "eta_i > -eta_min or eta_i < eta_max"; "and" is meant
    (docs/paper-notes.md). The limits are symmetric here (eta_min = eta_max = limits_i), naturally the
    joint velocity limits. ``u`` has shape (n,) or (..., n) and ``limits`` shape (n,), >= 0.
    """
    u = np.asarray(u, dtype=np.float64)
    limits = np.asarray(limits, dtype=np.float64)
    if limits.ndim != 1 or u.ndim < 1 or u.shape[-1] != limits.shape[0]:
        raise ValueError(f"saturate needs limits of shape (n,) and u of shape (..., n); "
                         f"got u {u.shape} and limits {limits.shape}")
    if (limits < 0.0).any() or np.isnan(limits).any():
        raise ValueError(f"saturate limits must be >= 0, got {limits.tolist()}")
    return np.clip(u, -limits, limits)


class TrajectoryGenerator:
    """The desired joint trajectory of eq. (24), discretised exactly, vectorised over joints.

    Reading (docs/paper-notes.md, "Trajectory generator (24)"): as printed, (24) filters a joint
    *velocity*, so we implement the joint-position trajectory whose velocity follows the
    saturated command w = Sat(u):

        q_d(s) - q_d(0)/s = w(s) / ((s + eps) (s/wf + 1)^3),

    a leaky integrator 1/(s + eps) (1/eps times the printed factor 1/(s/eps + 1); eps -> 0 is
    an exact integrator) in series with a third-order low-pass of bandwidth wf (the paper's
    second "kappa", here ``filter_bandwidth``), started at q_d(0) = q0. Per joint the states are
    the low-pass chain y1, y2, y3 and the offset z = q_d - q_d(0):

        dy1 = wf (w - y1),  dy2 = wf (y1 - y2),  dy3 = wf (y2 - y3),  dz = y3 - eps z,

    so q_d = q_d(0) + z, dq_d = y3 - eps z, and ddq_d, dddq_d follow from the state equations
    (relative degree 4: the first three derivatives come from the states alone, and they are
    bounded whenever w is, as RISE needs).

    Discretisation: zero-order hold on w, exact for any wf * dt. The augmented matrix
    exp([[A, B], [0, 0]] dt) is computed once in ``__init__`` (scipy.linalg.expm); explicit
    Euler would be unstable once wf * dt > 2. For ``block`` the powers of the augmented transition
    matrix up to ``block_size`` are precomputed too, so one call is one matrix product.

    A constant w gives, once the e^{-wf t} terms have died out, dq_d(t) = w e^{-eps t} / (1 -
    eps/wf)^3 (the residue of the pole at -eps): close to w for t << 1/eps, and 0 as t -> inf
    (the leak); q_d then lags a pure integrator's ramp by about 3/wf seconds.

    Args:
        n_joints: n, the number of joints (>= 1).
        dt: the step of ``step`` (s, > 0).
        eps: the leak of the integrator (1/s, >= 0); the paper's small epsilon.
        filter_bandwidth: wf, the low-pass bandwidth (rad/s, > 0); the paper's large kappa.
        block_size: the number of steps one ``block`` call advances (>= 1).
    """

    def __init__(self, n_joints: int, dt: float, eps: float, filter_bandwidth: float, block_size: int) -> None:
        self.n_joints = positive_int("n_joints", n_joints)
        self.dt = positive("dt", dt)
        self.eps = eps = non_negative("eps", eps)
        self.filter_bandwidth = wf = positive("filter_bandwidth", filter_bandwidth)
        self.block_size = positive_int("block_size", block_size)

        # Continuous model x' = A x + B w, x = (y1, y2, y3, z).
        a = np.array([[-wf, 0.0, 0.0, 0.0],
                      [wf, -wf, 0.0, 0.0],
                      [0.0, wf, -wf, 0.0],
                      [0.0, 0.0, 1.0, -eps]])
        b = np.array([wf, 0.0, 0.0, 0.0])
        augmented = np.zeros((5, 5))
        augmented[:4, :4] = a
        augmented[:4, 4] = b
        phi = scipy.linalg.expm(augmented * self.dt)  # [[Ad, Bd], [0, 1]]
        phi[4] = (0.0, 0.0, 0.0, 0.0, 1.0)
        # Output rows on x: z, dz = q_d', q_d'', q_d''' (C_k = e_z A^k; C_k B = 0 for k <= 2).
        c = np.zeros((4, 4))
        c[0, 3] = 1.0
        for k in range(1, 4):
            c[k] = c[k - 1] @ a
        self._outputs = c

        # The working vector per joint is (y1, y2, y3, z, w, q_d(0)): shape (6, n).
        self._x = np.zeros((6, self.n_joints))
        self._step_matrix = np.ascontiguousarray(phi[:4])  # (4, 5) acting on rows 0..4
        # block: rows 0..N-1 give q_d after steps 1..N, rows N..2N-1 dq_d, rows 2N..2N+3 the
        # final state; all act on the full (6, n) working array.
        n_steps = self.block_size
        big = np.zeros((2 * n_steps + 4, 6))
        power = np.eye(5)
        for j in range(n_steps):
            power = phi @ power
            big[j, :5] = power[3]
            big[j, 5] = 1.0
            big[n_steps + j, :5] = c[1] @ power[:4]
        big[2 * n_steps:, :5] = power[:4]
        self._block_matrix = big
        self.reset(np.zeros(self.n_joints))

    def reset(self, q0: np.ndarray) -> None:
        """Starts the trajectory at q_d(0) = q0 with all derivatives (and the held input) zero."""
        q0 = _check_vector("q0", q0, self.n_joints)
        self._x[:] = 0.0
        self._x[5] = q0

    def step(self, w: np.ndarray) -> None:
        """Advances one dt of eq. (24) with the held input w = Sat(u) (exact ZOH)."""
        x = self._x
        x[4] = w  # raises on a wrong shape (broadcast error) before the state changes
        x[:4] = self._step_matrix @ x[:5]

    def block(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Returns (q_d, dq_d), each (block_size, n), at the end of each of ``block_size`` steps of
        eq. (24) with w held, from one product with the precomputed transition powers; the state
        then equals ``block_size`` calls of ``step(w)``."""
        x = self._x
        x[4] = w
        out = self._block_matrix @ x
        n_steps = self.block_size
        x[:4] = out[2 * n_steps:]
        return out[:n_steps], out[n_steps:2 * n_steps]

    @property
    def q_d(self) -> np.ndarray:
        """Returns the desired joint position q_d = q_d(0) + z of eq. (24), shape (n,)."""
        return self._x[5] + self._x[3]

    @property
    def dq_d(self) -> np.ndarray:
        """Returns dq_d = y3 - eps z, the first derivative of eq. (24)'s q_d, shape (n,)."""
        return self._outputs[1] @ self._x[:4]

    @property
    def ddq_d(self) -> np.ndarray:
        """Returns the second derivative of eq. (24)'s q_d from the state equations, shape (n,)."""
        return self._outputs[2] @ self._x[:4]

    @property
    def dddq_d(self) -> np.ndarray:
        """Returns the third derivative of eq. (24)'s q_d from the state equations, shape (n,)."""
        return self._outputs[3] @ self._x[:4]


def _torque_limits(torque_limits: np.ndarray) -> np.ndarray:
    """Returns the per-joint torque limits (n,) as float64 after checking n >= 1 and limits > 0."""
    limits = np.asarray(torque_limits, dtype=np.float64)
    if limits.ndim != 1 or limits.shape[0] < 1:
        raise ValueError(f"torque_limits must have shape (n,) with n >= 1, got {limits.shape}")
    return _per_joint("torque_limits", limits, limits.shape[0], 0.0, strict=True)


class RiseController:
    """The RISE joint-space tracker of eqs. (26)-(28), model-free, integrated at the physics rate.

        e1 = q_d - q (26),   e2 = de1 + Upsilon_1 e1 (27),
        tau = S [(K_c + I)(e2 - e2(t0) + Upsilon_2 int e2) + Lambda int Sgn(e2)]   (28)

    with S = diag(``gains.torque_scale``), a per-joint change of torque units that is a named
    deviation from (28) as printed (S = I there; see :class:`nav_gym.robots.RiseGains`). It uses
    only q, dq, q_d and dq_d: gravity and the unknown dynamics are compensated by the integrals,
    so tau(t0) = 0 and the arm must settle under the controller before an episode's clock starts.

    Discretisation: the integrals are left Riemann sums at ``dt`` (the torque of step k uses the
    integrals up to t_k, so the first torque after ``reset`` is exactly 0), then updated with e2_k.

    Anti-windup (our choice, not in the paper): tau is clipped to +-``torque_limits``, and while
    a joint's torque is clipped in the direction its integrals are growing (sign(tau_i) =
    sign(e2_i)), that joint's two integrals are frozen (conditional integration). Without it the
    integrals wind up during saturation: on a command the Panda's 12 N m joint 5 cannot follow
    we measured a 1 rad RMS runaway (76 % of steps clipped) against 20 mrad with it.
    ``saturated`` reports which joints the last call clipped.

    Gains and dt: S (K_c + I) acts as a velocity gain D, and the loop is stable in discrete time
    only while dt * lambda_max(M(q)^-1 D) < 2 over the workspace, M the (unknown) inertia matrix.
    The default gains in ``nav_gym.robots`` keep it near 1 at dt = 1 ms; at a larger dt scale
    S down in proportion (``scripts/tune_inner_loop.py`` measures the margin).
    """

    def __init__(self, gains: RiseGains, dt: float, torque_limits: np.ndarray) -> None:
        self.dt = positive("dt", dt)
        self.torque_limits = _torque_limits(torque_limits)
        n = self.torque_limits.shape[0]
        k_c = _per_joint("gains.k_c", gains.k_c, n, 0.0, strict=False)
        lam = _per_joint("gains.lambda_", gains.lambda_, n, 0.0, strict=False)
        scale = _per_joint("gains.torque_scale", gains.torque_scale, n, 0.0, strict=True)
        self.upsilon_1 = positive("gains.upsilon_1", gains.upsilon_1)
        self.upsilon_2 = positive("gains.upsilon_2", gains.upsilon_2)
        self.gains = gains
        self.n_joints = n
        # Precomputed per-joint factors. The integrals are kept as running sums of e2 and Sgn(e2)
        # (int = dt * sum), so tau = kc1 (e2 - e2_0) + kc1_u2_dt * sum_e2 + lam_dt * sum_sgn.
        self._kc1 = scale * (k_c + 1.0)
        self._kc1_u2_dt = self._kc1 * (self.upsilon_2 * self.dt)
        self._lam_dt = scale * lam * self.dt
        self._neg_limits = -self.torque_limits
        self._e2_0 = np.zeros(n)
        self._sum_e2 = np.zeros(n)
        self._sum_sgn = np.zeros(n)
        self._e2 = np.zeros(n)
        self._buf = np.zeros(n)
        self.saturated = np.zeros(n, dtype=bool)

    @property
    def integral_e2(self) -> np.ndarray:
        """Returns the controller state int_{t0}^t e2 of eq. (28), shape (n,)."""
        return self._sum_e2 * self.dt

    @property
    def integral_sgn(self) -> np.ndarray:
        """Returns the controller state int_{t0}^t Sgn(e2) of eq. (28), shape (n,)."""
        return self._sum_sgn * self.dt

    def _filtered_error(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray) -> np.ndarray:
        """Returns e2 = (dq_d - dq) + Upsilon_1 (q_d - q) of eqs. (26)-(27), in an internal buffer."""
        e2, buf = self._e2, self._buf
        np.subtract(q_d, q, out=e2)
        e2 *= self.upsilon_1
        np.subtract(dq_d, dq, out=buf)
        e2 += buf
        return e2

    def reset(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray) -> None:
        """Starts the clock t0: records e2(t0) of eq. (27) and zeroes both integrals of (28)."""
        n = self.n_joints
        args = [_check_vector(name, v, n) for name, v in (("q", q), ("dq", dq), ("q_d", q_d), ("dq_d", dq_d))]
        self._e2_0[:] = self._filtered_error(*args)
        self._sum_e2[:] = 0.0
        self._sum_sgn[:] = 0.0
        self.saturated[:] = False

    def preload(self, torque: np.ndarray) -> None:
        """Sets the integral states of (28) so that its integral terms equal ``torque`` (n,): the
        state the controller would reach after holding the arm against that torque (a warm start
        after ``reset``; the controller itself still never sees a model). Each joint's share goes
        into S Lambda int Sgn(e2), or into S (K_c + I) Upsilon_2 int e2 where Lambda_i = 0; a
        joint with both zero keeps its integrals at zero."""
        torque = _check_vector("torque", torque, self.n_joints)
        use_sgn = self._lam_dt > 0.0
        use_e2 = ~use_sgn & (self._kc1_u2_dt > 0.0)
        self._sum_sgn[:] = np.where(use_sgn, torque / np.where(use_sgn, self._lam_dt, 1.0), 0.0)
        self._sum_e2[:] = np.where(use_e2, torque / np.where(use_e2, self._kc1_u2_dt, 1.0), 0.0)

    def torque(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray) -> np.ndarray:
        """Returns tau of eq. (28) clipped to +-torque_limits for one physics step (a new array),
        after which the integrals of e2 and Sgn(e2) advance by dt (frozen where clipped)."""
        return _rise_step(q, dq, q_d, dq_d, self.upsilon_1, self._e2_0, self._kc1, self._kc1_u2_dt, self._lam_dt,
                          self.torque_limits, self._sum_e2, self._sum_sgn, self.saturated)


@numba.njit(cache=True)
def _rise_step(q, dq, q_d, dq_d, upsilon_1, e2_0, kc1, kc1_u2_dt, lam_dt, limits, sum_e2, sum_sgn, saturated):
    """One physics step of :meth:`RiseController.torque`, compiled: per joint, the same floating-point
    operations in the same order as the numpy expressions they replace (no fast-math), so results
    are bit for bit those of numpy; a Python call of numpy ufuncs on 7-vectors costs ~6 us, this ~1 us.

        e2 = (q_d - q) Upsilon_1 + (dq_d - dq),  tau = (e2 - e2_0) kc1 + kc1_u2_dt sum_e2 + lam_dt sum_sgn,

    clipped (NaN kept); where clipped in the direction the integrals grow (tau e2 > 0), the joint's
    sums are frozen; otherwise sum_e2 += e2 and sum_sgn += Sgn(e2) (Sgn(0) = 0, as np.sign).
    """
    n = q.shape[0]
    out = np.empty(n)
    for i in range(n):
        e2 = (q_d[i] - q[i]) * upsilon_1 + (dq_d[i] - dq[i])
        tau = (e2 - e2_0[i]) * kc1[i] + kc1_u2_dt[i] * sum_e2[i] + lam_dt[i] * sum_sgn[i]
        limit = limits[i]
        clipped = limit if tau > limit else (-limit if tau < -limit else tau)
        out[i] = clipped
        saturated[i] = clipped != tau
        if saturated[i] and tau * e2 > 0.0:  # conditional integration: frozen (adds zeros, as numpy did)
            e2 = 0.0
        sgn = 1.0 if e2 > 0.0 else (-1.0 if e2 < 0.0 else (0.0 if e2 == 0.0 else e2))  # np.sign, NaN kept
        sum_e2[i] += e2
        sum_sgn[i] += sgn
    return out


class PDController:
    """The comparison tracker tau = kp e1 + kd de1 (no model, no gravity compensation), clipped.

    Same interface as :class:`RiseController`; without an integral it keeps a steady error of
    gravity / kp, which is what RISE's integrals remove.
    """

    def __init__(self, gains: PDGains, dt: float, torque_limits: np.ndarray) -> None:
        self.dt = positive("dt", dt)
        self.torque_limits = _torque_limits(torque_limits)
        n = self.torque_limits.shape[0]
        self._kp = _per_joint("gains.kp", gains.kp, n, 0.0, strict=False)
        self._kd = _per_joint("gains.kd", gains.kd, n, 0.0, strict=False)
        self.gains = gains
        self.n_joints = n
        self._neg_limits = -self.torque_limits
        self._tau = np.zeros(n)
        self._buf = np.zeros(n)
        self.saturated = np.zeros(n, dtype=bool)

    def reset(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray) -> None:
        """Checks the shapes and clears ``saturated`` (PD has no state to reset)."""
        n = self.n_joints
        for name, v in (("q", q), ("dq", dq), ("q_d", q_d), ("dq_d", dq_d)):
            _check_vector(name, v, n)
        self.saturated[:] = False

    def torque(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray) -> np.ndarray:
        """Returns tau = kp (q_d - q) + kd (dq_d - dq) clipped to +-torque_limits (a new array)."""
        tau, buf = self._tau, self._buf
        np.subtract(q_d, q, out=tau)
        tau *= self._kp
        np.subtract(dq_d, dq, out=buf)
        buf *= self._kd
        tau += buf
        clipped = np.minimum(tau, self.torque_limits)
        np.maximum(clipped, self._neg_limits, out=clipped)
        np.not_equal(tau, clipped, out=self.saturated)
        return clipped
