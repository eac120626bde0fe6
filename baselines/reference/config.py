"""Gains and named deviations of the reference controller (``baselines.reference.policy``), validated once here.

Kapadia, Tatlicioglu and Dawson's controller has the gains kappa (8), K_e (12), k_m (20), k_hi and
alpha_i (14) and Remark 4's delta. Every change to the controller as printed is a *named
deviation*, a field of :class:`ReferenceConfig` that :meth:`ReferenceConfig.as_printed` turns off:

* ``preserve_direction`` (Sat (25) keeps the direction of u);
* ``joint_limit_margin`` (joints at a limit are taken out of J_e);
* ``damping`` (damped inverse when Remark 4 fails; off by default);
* ``null_space_budget`` (when saturating, the null-space term gets the velocity the task term leaves);
* ``speed_floor`` / ``max_gain_ratio`` (a positive-definite gain schedule K(x_e) >= K_e that keeps
  the commanded end-effector speed above a floor, so that the last centimetres and the small-beta
  stretches are not crept at the vanishing speed of (12)).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from nav_gym.validation import non_negative, number, positive

__all__ = ["ReferenceConfig"]


@dataclasses.dataclass(frozen=True)
class ReferenceConfig:
    """Gains of the reference controller, with defaults chosen by measurement on both robots.

    Scalar gains stand for the paper's diagonal matrices and per-point constants
    (K_e = K_e I_3 in (12), k_hi = k_h and alpha_i = alpha for every detection point in (14)).
    Three named deviations are on by default because they were measured to matter
    (``preserve_direction``, ``joint_limit_margin`` and ``speed_floor``); :meth:`as_printed`
    returns the same gains with every deviation off, the controller exactly as printed.

    How each default was measured (the ``scripts/bench_reference.py sweep`` grids, their seeds
    and counts) is logged in docs/tuning-log.md, "The reference controller's gains".
    """

    kappa: float = 2.0
    """Navigation-function exponent kappa of (8); docs/paper-notes.md's "Scale and conditioning" puts it in 2-6."""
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
    null_space_budget: bool = False
    """Deviation from (25), off by default: with ``preserve_direction``, when u = J_e^+ u_e + P u_m
    leaves the velocity box but J_e^+ u_e alone does not, only the null-space part is scaled,
    u = J_e^+ u_e + s P u_m with the largest s in [0, 1] that fits; x_e then keeps the speed (12)
    asks for (s P u_m is still in the null space of J_e) instead of being slowed by the whole
    command's scaling whenever u_m is large. Off (or when J_e^+ u_e alone leaves the box): the
    uniform scaling of ``preserve_direction``."""
    joint_limit_margin: float = 0.05
    """Deviation, on by default (the paper ignores joint limits; 0 turns it off): a joint within
    this margin (rad) of a limit of the kinematic model that u would drive further in is removed
    from J_e (its column zeroed, so u_j = 0) and u is recomputed from (30), (11), (20) with the
    remaining joints, unless those alone fall below delta (Remark 4)."""
    speed_floor: float = 0.05
    """Deviation from (12), a gain schedule (0 turns it off): u_e = -K(x_e) grad phi with
    K = K_e min(max_gain_ratio, max(1, speed_floor / (K_e ||grad phi||))), so that x_e is commanded
    at least ``speed_floor`` (m/s) wherever K_e ||grad phi|| falls below it, with the gain boosted at
    most ``max_gain_ratio`` times. K is a positive scalar at every x_e, so d phi/dt = -K ||grad phi||^2
    <= 0 still holds and Theorem 1's Lyapunov argument is unchanged. It acts where (12) creeps: in the
    last centimetres (grad phi ~ 2 e / beta^(1/kappa) vanishes with e, below what RISE tracks through
    Coulomb friction) and where beta is small but positive far from the goal."""
    max_gain_ratio: float = 20.0
    """Largest factor by which ``speed_floor`` may raise K_e (bounds the gain near x*, where grad phi -> 0)."""

    @classmethod
    def as_printed(cls, **gains: Any) -> "ReferenceConfig":
        """Returns the config with every deviation off (Sat clipping, no joint-limit clamping, no
        damping, constant K_e): the controller exactly as printed."""
        return cls(**{"preserve_direction": False, "joint_limit_margin": 0.0, "damping": 0.0, "speed_floor": 0.0, "null_space_budget": False,
                      **gains})

    def __post_init__(self) -> None:
        for name in ("preserve_direction", "null_space_budget"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        for name in ("kappa", "K_e", "k_m", "k_h", "alpha", "delta"):
            positive(name, getattr(self, name))
        number("max_gain_ratio", self.max_gain_ratio, at_least=1)
        for name in ("damping", "joint_limit_margin", "speed_floor"):
            non_negative(name, getattr(self, name))


