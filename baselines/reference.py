"""The paper's reference controller as a policy: kinematic controller (11)-(12) + null-space term (20).

Kapadia, Tatlicioglu and Dawson, Sections II-IV. From one observation the policy rebuilds
everything it needs with the *kinematic model* alone (joint axes, link frames, sensor mounts;
``nav_gym.kinematics.KinematicModel``):

1. ``q`` and the normalised ranges are read from ``obs["observation"]``, the goal x* from
   ``obs["desired_goal"]``;
2. ``state = kinematic_model.evaluate(q)`` gives the detection points x_i (1), their Jacobians
   J_i (3) and the ray directions;
3. the detected obstacle points x_o are the ray hit points ``x_i + r * r_s,max * d`` of the rays
   that hit (reading < 1), ``kinematic_model.hit_points``;
4. ``baselines.navigation`` gives beta_w (6), beta_i (7), beta (9), phi (8), grad phi and
   u_e = -K_e grad phi (12);
5. ``baselines.null_space`` gives J_e^+ (30), P = I - J_e^+ J_e (11), y_a (14), J_s (18),
   u_m = -k_m (J_s P)^T y_a (20) and u = J_e^+ u_e + P u_m (11);
6. the action is u / velocity_limits brought into [-1, 1] (float32): in velocity mode the
   environment scales it back and applies Sat (25), the trajectory generator (24) and RISE (28),
   the paper's Section V.

Two deviations from the printed controller are on by default, because the gain sweeps in
:class:`ReferenceConfig` measured them to matter; ``ReferenceConfig.as_printed()`` turns both off:

* ``preserve_direction``: u is scaled uniformly into the velocity box instead of being clipped
  per joint (``clip(u / velocity_limits, -1, 1)``, what Sat (25) does), so saturation keeps the
  direction of u and the null-space term still cannot move x_e;
* ``joint_limit_margin``: a joint at its limit that u drives further in is removed from J_e and
  u recomputed with the same equations (the paper ignores joint limits).

Remark 4 is watched: ``singular`` is set when the smallest singular value of J_e is below
``delta`` (and J_e^+ is damped only if ``damping > 0``, a third, optional deviation).

The policy never reads the simulator, the true obstacles, the scene or the dynamics: it is a
function of the observation and of the quantities stored by :meth:`ReferencePolicy.from_env`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from baselines.navigation import (
    BetaTerms,
    beta_and_gradient,
    navigation_function,
    navigation_gradient,
    task_space_controller,
)
from baselines.null_space import (
    kinematic_command,
    null_space_controller,
    null_space_projector,
    pseudo_inverse,
    smallest_singular_value,
    sub_task_function,
    sub_task_jacobian,
)

__all__ = ["ReferenceConfig", "ReferencePolicy", "Evaluation"]

FloatArray = npt.NDArray[np.float64]


def _check_positive(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _check_non_negative(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


@dataclasses.dataclass(frozen=True)
class ReferenceConfig:
    """Gains of the reference controller, with defaults chosen by measurement on both robots.

    Scalar gains stand for the paper's diagonal matrices and per-point constants
    (K_e = K_e I_3 in (12), k_hi = k_h and alpha_i = alpha for every detection point in (14)).
    Two named deviations are on by default because they were measured to matter
    (``preserve_direction`` and ``joint_limit_margin``); :meth:`as_printed` returns the same
    gains with both off, the controller exactly as printed.

    How the defaults were chosen (``scripts/bench_reference.py sweep``, velocity mode, RISE,
    default ``EnvConfig``; 250 control steps = 10 s per episode; counts are successes /
    collisions out of the episodes run):

    * Grid on "sparse", seeds 1000-1019, both robots: kappa in {2, 3, 4}, K_e in
      {0.25, 0.35, 0.5, 1}, alpha in {2, 10, 20, 50, 100}, k_m in {0.1, 1, 5, 20}, with and
      without ``preserve_direction``. K_e = 1 collides in 2-5 of 20 episodes per robot (the
      end-effector arrives faster than the 32-ray fans detect a 5-10 cm sphere and the
      trajectory generator's lag lets it stop); K_e <= 0.5 with alpha >= 10 and k_m >= 5
      gives 0-1. Without ``preserve_direction`` the iiwa collides in 2-3 of 20 where it
      collides in 0-1 with it (per-joint clipping of a large u_m turns self-motion into
      end-effector motion). kappa = 3 or 4 was no better than 2.
    * Validation on seeds 1100-1139 (40 episodes per cell), the defaults:
      iiwa empty 40/0, iiwa sparse 32/0, Panda empty 40/0, Panda sparse 35/0.
      Without ``joint_limit_margin`` (= 0): iiwa empty 38/0 and sparse 28/1, Panda empty
      40/0 and sparse 34/0 (the iiwa's elbow joint 4 stalls at its limit while J_e^+ still
      asks it for most of the motion). With K_e = 0.5 instead: iiwa sparse 34/0, Panda sparse
      36/1 (faster, one collision), so K_e = 0.35. As printed (:meth:`as_printed`, same
      gains): iiwa empty 38/0, sparse 27/3; Panda empty 40/0, sparse 32/4.
    * The defaults on the grid's seeds 1000-1019: iiwa empty 20/0, sparse 16/0; Panda empty
      20/0, sparse 20/0. Over all 240 episodes: no collision.
    Most remaining "sparse" failures are local minima of phi behind an obstacle (Remark 3)
    or the last centimetre crept too slowly (end distance 0.01-0.02 m).
    """

    kappa: float = 2.0
    """Navigation-function exponent kappa of (8); paper-notes' "Scale and conditioning" puts it in 2-6."""
    K_e: float = 0.35
    """Task-space gain of (12), u_e = -K_e grad phi (1/s; x_e in metres). Near the goal the
    end-effector converges at a rate of about 2 K_e / beta^(1/kappa) per second."""
    k_m: float = 20.0
    """Null-space gain of (20), u_m = -k_m (J_s P)^T y_a; must be > 0 (condition (23))."""
    k_h: float = 1.0
    """Sub-task weight k_hi of (14), the same for every detection point."""
    alpha: float = 20.0
    """Sub-task exponent alpha_i of (14), h_i = k_h exp(-alpha beta_i^2); the repulsion
    dh_i/dbeta_i peaks at beta_i = 1 / sqrt(2 alpha), so a larger alpha keeps it acting closer in."""
    delta: float = 0.05
    """Remark 4's lower bound on the smallest singular value of J_e (m/rad); below it the
    command is flagged ``singular`` (and damped if ``damping > 0``), and the joint-limit
    clamping never leaves a Jacobian below it."""
    damping: float = 0.0
    """Deviation from (30), off by default: when sigma_min(J_e) < delta, use the damped
    least-squares inverse J_e^T (J_e J_e^T + damping^2 I)^(-1) instead of J_e^+."""
    preserve_direction: bool = True
    """Deviation from (25), on by default: scale u uniformly, u / max(1, max_j |u_j| / v_j), so
    that it lies inside the velocity box before the environment's Sat; Sat then clips nothing,
    and the direction of u, hence J_e u = J_e J_e^+ u_e up to a positive factor (the null-space
    term still does not move x_e), survives saturation. Off: the action is clip(u / v, -1, 1)."""
    joint_limit_margin: float = 0.05
    """Deviation, on by default (the paper ignores joint limits; 0 turns it off): a joint within
    this margin (rad) of a limit of the kinematic model that u would drive further in is removed
    from J_e (its column zeroed, so u_j = 0) and u is recomputed from (30), (11), (20) with the
    remaining joints, unless those alone fall below delta (Remark 4)."""

    @classmethod
    def as_printed(cls, **gains: Any) -> "ReferenceConfig":
        """Returns the config with the deviations off (Sat clipping, no joint-limit clamping)."""
        return cls(**{"preserve_direction": False, "joint_limit_margin": 0.0, **gains})

    def __post_init__(self) -> None:
        if not isinstance(self.preserve_direction, bool):
            raise ValueError(f"preserve_direction must be a bool, got {self.preserve_direction!r}")
        for name in ("kappa", "K_e", "k_m", "k_h", "alpha", "delta"):
            _check_positive(name, getattr(self, name))
        _check_non_negative("damping", self.damping)
        _check_non_negative("joint_limit_margin", self.joint_limit_margin)


@dataclasses.dataclass(slots=True)
class Evaluation:
    """Every intermediate quantity of one evaluation of the controller (one observation)."""

    u: FloatArray
    """Joint-velocity command u of (11), rad/s, (n,)."""
    u_e: FloatArray
    """End-effector command u_e of (12), (3,)."""
    u_m: FloatArray
    """Null-space command u_m of (20), (n,)."""
    phi: float
    """Navigation function (8) at x_e."""
    grad_phi: FloatArray
    """d phi / d x_e, (3,)."""
    beta: BetaTerms
    """beta (9), beta_w (6), beta_i (7) and their gradients."""
    y_a: float
    """Sub-task function (14)."""
    J_s: FloatArray
    """Sub-task Jacobian (18), (n,)."""
    J_pinv: FloatArray
    """The inverse used in (11), (n, 3): J_e^+ of (30); with deviations, the damped one or that of
    J_e with the ``clamped`` columns zeroed."""
    P: FloatArray
    """Null-space projector of (11), (n, n): I - J_pinv J_e (J_e with the ``clamped`` columns zeroed)."""
    J_e: FloatArray
    """End-effector Jacobian, (3, n)."""
    sigma_min: float
    """Smallest singular value of J_e (Remark 4)."""
    singular: bool
    """True when sigma_min < delta (Remark 4's assumption fails)."""
    clamped: np.ndarray
    """Joints taken out of J_e by the joint-limit clamping (all False unless ``joint_limit_margin > 0``)."""
    x_obstacles: FloatArray
    """Detected obstacle points x_o rebuilt from the ranges, (no, 3)."""
    x_points: FloatArray
    """Detection points x_i, (nd, 3), x_e last."""


class ReferencePolicy:
    """The paper's kinematic controller (11) as a stable-baselines3-style predictor.

    Build it with :meth:`from_env`. ``predict(obs)`` accepts one Dict observation or a batch
    (a leading axis on every key) and returns ``(action, state)``. After each call the last
    computed values are exposed as attributes ``phi``, ``beta``, ``beta_w``, ``y_a``, ``u``,
    ``u_e``, ``u_m``, ``sigma_min``, ``singular``, ``clamped`` and ``n_obstacle_points`` (arrays with a
    leading batch axis for a batch).
    """

    #: whether the null-space term (20) is applied (the ``no_null_space`` ablation turns it off)
    use_null_space: bool = True
    #: whether the sensed obstacle points enter beta (9) and u_m (the ``no_obstacles`` ablation turns it off)
    use_obstacles: bool = True

    def __init__(
        self,
        kinematic_model: Any,
        observation_layout: dict[str, slice],
        sensor_range_min: float,
        sensor_range_max: float,
        workspace_center: npt.ArrayLike,
        workspace_radius: float,
        velocity_limits: npt.ArrayLike,
        config: ReferenceConfig | None = None,
    ) -> None:
        self.config = ReferenceConfig() if config is None else config
        if not isinstance(self.config, ReferenceConfig):
            raise ValueError(f"config must be a ReferenceConfig, got {type(self.config).__name__}")
        self.kinematic_model = kinematic_model
        self.n_joints = int(kinematic_model.n_joints)
        self.observation_layout = dict(observation_layout)
        for key in ("q", "ranges"):
            if key not in self.observation_layout:
                raise ValueError(f"observation_layout must have a {key!r} slice")
        self.r_s_min = float(sensor_range_min)
        self.r_s_max = float(sensor_range_max)
        self.x_w = np.asarray(workspace_center, dtype=np.float64).copy()
        self.r_w = float(workspace_radius)
        self.velocity_limits = np.asarray(velocity_limits, dtype=np.float64).copy()
        if self.velocity_limits.shape != (self.n_joints,) or np.any(~(self.velocity_limits > 0)):
            raise ValueError(f"velocity_limits must be {self.n_joints} positive numbers, got {velocity_limits!r}")
        # constants of the hot path
        self._q_slice = self.observation_layout["q"]
        self._ranges_slice = self.observation_layout["ranges"]
        self._no_points = np.zeros((0, 3))
        self._zeros_n = np.zeros(self.n_joints)
        self._y_a_free = sub_task_function(np.ones(kinematic_model.n_sensors), self.config.k_h, self.config.alpha)
        self._lower_margin = np.asarray(kinematic_model.joint_lower, dtype=np.float64) + self.config.joint_limit_margin
        self._upper_margin = np.asarray(kinematic_model.joint_upper, dtype=np.float64) - self.config.joint_limit_margin
        self.last: Evaluation | list[Evaluation] | None = None
        self._expose([])

    @classmethod
    def from_env(cls, env: Any, config: ReferenceConfig | None = None, **gains: Any) -> "ReferencePolicy":
        """Returns a policy for ``env`` (wrappers allowed): it keeps only the kinematic model, the
        observation layout, r_s,min, r_s,max, x_w, r_w and the velocity limits.

        ``gains`` are fields of :class:`ReferenceConfig` (overriding ``config``'s).
        """
        u = env.unwrapped
        base = ReferenceConfig() if config is None else config
        config = dataclasses.replace(base, **gains) if gains else base
        return cls(
            kinematic_model=u.kinematic_model,
            observation_layout=u.observation_layout,
            sensor_range_min=u.config.sensor_range_min,
            sensor_range_max=u.config.sensor_range_max,
            workspace_center=u.workspace_center,
            workspace_radius=u.config.workspace_radius,
            velocity_limits=u.velocity_limits,
            config=config,
        )

    # ------------------------------------------------------------------ one observation
    def obstacle_points(self, q: npt.ArrayLike, ranges: npt.ArrayLike, state: Any = None) -> FloatArray:
        """Returns the detected obstacle points x_o (no, 3): hit points of the rays whose reading is < 1."""
        if state is None:
            state = self.kinematic_model.evaluate(np.asarray(q, dtype=np.float64))
        points, hit = self.kinematic_model.hit_points(state, ranges)
        return points[hit]

    def evaluate(self, q: npt.ArrayLike, ranges: npt.ArrayLike, x_goal: npt.ArrayLike) -> Evaluation:
        """Returns every term of the controller at joint angles q, normalised ranges and goal x*."""
        cfg = self.config
        q = np.asarray(q, dtype=np.float64)
        x_goal = np.asarray(x_goal, dtype=np.float64)
        state = self.kinematic_model.evaluate(q)
        x_points, jacobians = state.x_points, state.jacobians
        x_obstacles = self.obstacle_points(q, ranges, state) if self.use_obstacles else self._no_points
        sensed = x_obstacles.shape[0] > 0
        # (6), (7), (9)
        beta = beta_and_gradient(x_points, x_obstacles, self.x_w, self.r_w, self.r_s_min, self.r_s_max)
        # (8), (12)
        x_e = x_points[-1]
        phi = float(navigation_function(x_e, x_goal, beta.beta, cfg.kappa))
        grad_phi = navigation_gradient(x_e, x_goal, beta.beta, beta.grad_beta_ee, cfg.kappa)
        u_e = task_space_controller(grad_phi, cfg.K_e)
        # Remark 4, (30), (11)
        J_e = jacobians[-1]
        sigma_min = smallest_singular_value(J_e)
        singular = bool(sigma_min < cfg.delta)
        damping = cfg.damping if singular else 0.0
        J_pinv = self._inverse(J_e, damping)
        P = null_space_projector(J_e, J_pinv)
        # (14), (18), (20)
        # with nothing sensed every beta_i is exactly 1 and y_a is the constant of __init__
        y_a = sub_task_function(beta.beta_i, cfg.k_h, cfg.alpha) if sensed else self._y_a_free
        if sensed:
            J_s = sub_task_jacobian(beta.beta_i, beta.grad_beta_i, jacobians, cfg.k_h, cfg.alpha)
        else:  # no obstacle point: every grad beta_i is 0, so J_s (18) and u_m (20) are exactly 0
            J_s = self._zeros_n.copy()
        use_null_space = self.use_null_space and sensed
        u_m = null_space_controller(J_s, P, y_a, cfg.k_m) if use_null_space else self._zeros_n.copy()
        # (11)
        u = kinematic_command(J_pinv, P, u_e, u_m)
        clamped = np.zeros(self.n_joints, dtype=bool)
        if cfg.joint_limit_margin > 0.0:
            # Deviation (joint-limit clamping, not in the paper): a joint within the margin of a
            # limit that u drives further in is taken out of J_e (its column zeroed) and the
            # command recomputed with the same equations; repeated until no joint is blocked.
            for _ in range(self.n_joints):
                blocked = ~clamped & (((q <= self._lower_margin) & (u < 0.0)) | ((q >= self._upper_margin) & (u > 0.0)))
                if not blocked.any() or np.count_nonzero(~(clamped | blocked)) < J_e.shape[0]:
                    break
                trial = clamped | blocked
                J_c = np.where(trial, 0.0, J_e)
                if smallest_singular_value(J_c) < max(cfg.delta, sigma_min if singular else 0.0):
                    break  # the free joints alone are (near) singular (Remark 4): keep the last command
                J_pinv_c = self._inverse(J_c, damping)
                clamped = trial
                J_pinv, P = J_pinv_c, null_space_projector(J_c, J_pinv_c)
                if use_null_space:
                    u_m = null_space_controller(np.where(clamped, 0.0, J_s), P, y_a, cfg.k_m)
                u = kinematic_command(J_pinv, P, u_e, u_m)
        return Evaluation(u=u, u_e=u_e, u_m=u_m, phi=phi, grad_phi=grad_phi, beta=beta, y_a=y_a, J_s=J_s,
                          J_pinv=J_pinv, P=P, J_e=J_e, sigma_min=sigma_min, singular=singular,
                          clamped=clamped, x_obstacles=x_obstacles, x_points=x_points)

    def _inverse(self, J: FloatArray, damping: float) -> FloatArray:
        """Returns pseudo_inverse(J, damping) (30); if J J^T is exactly singular and no damping is
        set, the damped inverse with lambda = delta (a deviation, flagged by ``singular``)."""
        try:
            return pseudo_inverse(J, damping)
        except ValueError:
            if damping > 0.0:
                raise
            return pseudo_inverse(J, self.config.delta)

    def action_from_command(self, u: npt.ArrayLike) -> np.ndarray:
        """Returns the velocity-mode action clip(u / velocity_limits, -1, 1) as float32 (with
        ``preserve_direction``, u / velocity_limits scaled uniformly into [-1, 1] instead)."""
        a = np.asarray(u, dtype=np.float64) / self.velocity_limits
        if self.config.preserve_direction:
            peak = float(np.max(np.abs(a))) if a.size else 0.0
            if peak > 1.0:
                a = a / peak
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    # ------------------------------------------------------------------ SB3 predictor protocol
    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Returns (action, state) for one Dict observation or a batch (leading axis on every key).

        ``state`` is passed through unchanged (the controller is memoryless); ``episode_start``
        and ``deterministic`` are accepted for the stable-baselines3 protocol and ignored.
        """
        flat = np.asarray(observation["observation"])
        goal = np.asarray(observation["desired_goal"])
        if flat.ndim == 1:
            ev = self.evaluate(flat[self._q_slice], flat[self._ranges_slice], goal)
            self.last = ev
            self._expose([ev], batched=False)
            return self.action_from_command(ev.u), state
        if flat.ndim != 2 or goal.ndim != 2 or goal.shape[0] != flat.shape[0]:
            raise ValueError(f"observation must be one Dict observation or a batch, got shapes "
                             f"{flat.shape} and {goal.shape}")
        evs = [self.evaluate(flat[b, self._q_slice], flat[b, self._ranges_slice], goal[b])
               for b in range(flat.shape[0])]
        self.last = evs
        self._expose(evs, batched=True)
        actions = np.stack([self.action_from_command(ev.u) for ev in evs]) if evs else \
            np.zeros((0, self.n_joints), dtype=np.float32)
        return actions, state

    def __call__(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        """Returns the action for ``observation`` (``predict`` without the state)."""
        return self.predict(observation)[0]

    _EXPOSED = ("phi", "beta", "beta_w", "y_a", "u", "u_e", "u_m", "sigma_min", "singular", "clamped",
                "n_obstacle_points")

    @staticmethod
    def _exposed_values(ev: Evaluation) -> tuple:
        """Returns the values of ``_EXPOSED`` for one evaluation, in that order."""
        return (ev.phi, ev.beta.beta, ev.beta.beta_w, ev.y_a, ev.u, ev.u_e, ev.u_m, ev.sigma_min, ev.singular,
                ev.clamped, ev.x_obstacles.shape[0])

    def _expose(self, evs: list[Evaluation], batched: bool = True) -> None:
        """Sets the attributes that hold the last computed values (batched: arrays over the batch)."""
        if not evs:
            values: tuple = (None,) * len(self._EXPOSED)
        elif not batched:
            values = self._exposed_values(evs[0])
        else:
            values = tuple(np.asarray(column) for column in zip(*(self._exposed_values(e) for e in evs)))
        for name, value in zip(self._EXPOSED, values):
            setattr(self, name, value)
