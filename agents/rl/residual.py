"""Residual policy learning on top of the reference controller.

The learned policy outputs a residual ``a_res`` in [-1, 1]^n; the environment receives

    a = clip(a_ref + scale * g(d) * a_res, -1, 1),    g(d) = min(1, d / goal_gate_radius),

where ``a_ref`` is the reference policy's action (``baselines.ReferencePolicy``, the paper's
navigation-function + null-space controller) for the current observation (Silver et al. 2018,
"Residual Policy Learning"; Johannink et al. 2019, "Residual Reinforcement Learning for Robot
Control"). The agent sees ``a_ref`` as an extra observation key, so a residual of zero is
enough to reproduce the reference and the critic can tell what the reference is about to do.

The goal gate g (d = |x_e - x*| of the observation the action answers) fades the residual out
within ``goal_gate_radius`` of the goal, so the goal stays an equilibrium of the combined
controller: near x* the reference's u_e -> 0, and any constant residual would move the
equilibrium off the goal, by more than the 1 cm tolerance (the run that showed it:
docs/tuning-log.md, "The residual's scale and goal gate"). Far from the goal, where the
navigation function's local minima are, the residual acts in full. ``goal_gate_radius=0`` turns
the gate off.

The pure-RL variant (``residual=False`` in ``train.py``) uses the same agents on the
unwrapped environment.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from baselines.reference import ReferencePolicy
from agents.rl.stall_gate import StallGate, StallGateSettings, stall_observation_spaces
from nav_gym.evaluation.policies import Policy, diagnostics_of
from nav_gym.validation import non_negative, positive

__all__ = ["ResidualActionWrapper", "REFERENCE_KEY", "APPLIED_ACTION_KEY", "DEFAULT_RESIDUAL_SCALE",
           "DEFAULT_GOAL_GATE_RADIUS", "combine_actions", "goal_gate", "augment_observation",
           "augmented_observation_space"]

REFERENCE_KEY = "reference_action"
"""Observation key that carries a_ref (added by :class:`ResidualActionWrapper`)."""

APPLIED_ACTION_KEY = "applied_action"
"""``info`` key of the env action a of the step (HER's relabelling recomputes the residual from it)."""

DEFAULT_RESIDUAL_SCALE = 0.2
"""Default residual scale: the residual can move each joint's command by a fifth of its range (within the
published residual methods' 0.03-0.3; measured against 0.5 in docs/tuning-log.md)."""

DEFAULT_GOAL_GATE_RADIUS = 0.1
"""Distance to the goal (m) within which the residual fades out linearly (see the module)."""


def goal_gate(observation: dict[str, np.ndarray], radius: float) -> np.ndarray:
    """Returns g = min(1, |achieved_goal - desired_goal| / radius) (1 when ``radius`` is 0), batched, shape (..., 1)."""
    if radius <= 0.0:
        return np.ones(np.shape(observation["achieved_goal"])[:-1] + (1,))
    d = np.linalg.norm(np.asarray(observation["achieved_goal"], dtype=np.float64)
                       - np.asarray(observation["desired_goal"], dtype=np.float64), axis=-1, keepdims=True)
    return np.minimum(1.0, d / radius)


def _distance(observation: Mapping[str, np.ndarray]) -> float:
    """Returns d = |achieved_goal - desired_goal| of one observation."""
    return float(np.linalg.norm(np.asarray(observation["achieved_goal"], dtype=np.float64)
                                - np.asarray(observation["desired_goal"], dtype=np.float64)))


def combine_actions(reference_action: np.ndarray, residual_action: np.ndarray, scale: float | np.ndarray) -> np.ndarray:
    """Returns clip(a_ref + scale * a_res, -1, 1) as float32 (any matching leading batch axes; ``scale`` may
    carry the goal gate, shape (..., 1))."""
    a_ref = np.asarray(reference_action, dtype=np.float64)
    a_res = np.asarray(residual_action, dtype=np.float64)
    return np.clip(a_ref + scale * a_res, -1.0, 1.0).astype(np.float32)


def augmented_observation_space(observation_space: spaces.Dict, action_space: spaces.Box,
                                stall_gate: bool = False) -> spaces.Dict:
    """Returns the Dict space of the env's observation plus ``reference_action`` (bounds of the action), plus the
    stall gate's keys with ``stall_gate`` (:mod:`agents.rl.stall_gate`)."""
    if not isinstance(observation_space, spaces.Dict):
        raise TypeError(f"the residual wrapper needs a Dict observation space, got {type(observation_space).__name__}")
    if REFERENCE_KEY in observation_space.spaces:
        raise ValueError(f"the observation already holds a {REFERENCE_KEY!r} key (wrapped twice?)")
    reference_space = spaces.Box(action_space.low.astype(np.float32), action_space.high.astype(np.float32),
                                 dtype=np.float32)
    extra = stall_observation_spaces() if stall_gate else {}
    return spaces.Dict({**observation_space.spaces, REFERENCE_KEY: reference_space, **extra})


def augment_observation(observation: dict[str, np.ndarray], reference_action: np.ndarray,
                        extra: Mapping[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Returns a new dict: the observation's arrays plus ``reference_action`` (float32) and ``extra``'s keys."""
    out = dict(observation)
    out[REFERENCE_KEY] = np.asarray(reference_action, dtype=np.float32)
    if extra:
        out.update(extra)
    return out


class ResidualActionWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Turns the env into the residual's MDP: action a_res, env action clip(a_ref + scale * g(d) * a_res, -1, 1).

    ## Action space
    ``Box(-1, 1, (n,), float32)``: the residual a_res. It is not clipped before scaling (the
    formula above is applied as written; SB3's agents keep their actions in the space anyway).

    ## Observation space
    The env's Dict (``observation``, ``achieved_goal``, ``desired_goal``, unchanged, so HER can
    relabel goals) plus ``reference_action``: a_ref for this observation, in the action's bounds.
    a_ref is computed from the raw observation at ``reset`` and after each ``step``.

    ## Info
    The env's, plus ``applied_action`` (a, 7 floats: what relabelling with
    :class:`agents.rl.relabelling.ReferenceRelabellingHerBuffer` needs); ``last_applied_action``
    holds the a of the latest step.

    ``compute_reward`` passes through to the env (the reward does not depend on the action).

    Args:
        env: an environment with a Dict observation and a Box(-1, 1) action.
        scale: the residual's scale (> 0); ``scale=1`` lets the residual span the whole range.
        reference: any object with the SB3 ``predict`` protocol; default
            ``baselines.ReferencePolicy.from_env(env)``.
        goal_gate_radius: the residual fades out linearly within this distance (m) of the goal (0: never).
        stall_gate: the settings of a stall gate (:mod:`agents.rl.stall_gate`): the residual acts only once the
            reference has stalled, and the observation carries the gate; None: no stall gate.
    """

    def __init__(self, env: gym.Env, scale: float = DEFAULT_RESIDUAL_SCALE, reference: Policy | None = None,
                 goal_gate_radius: float = DEFAULT_GOAL_GATE_RADIUS,
                 stall_gate: StallGateSettings | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, scale=scale, reference=reference,
                                                 goal_gate_radius=goal_gate_radius, stall_gate=stall_gate)
        gym.Wrapper.__init__(self, env)
        self.scale = positive("scale", scale)
        self.goal_gate_radius = non_negative("goal_gate_radius", goal_gate_radius)  # m; 0: no gate
        action_space = env.action_space
        if not isinstance(action_space, spaces.Box):
            raise TypeError(f"the residual wrapper needs a Box action space, got {type(action_space).__name__}")
        if not (np.all(action_space.low == -1.0) and np.all(action_space.high == 1.0)):
            raise ValueError("the residual wrapper needs an action space of [-1, 1]^n")
        self.stall_gate = None if stall_gate is None else StallGate(stall_gate, self.goal_gate_radius)
        self.observation_space = augmented_observation_space(env.observation_space, action_space,
                                                             stall_gate=self.stall_gate is not None)
        self.action_space = spaces.Box(-1.0, 1.0, shape=action_space.shape, dtype=np.float32)
        if reference is None:
            reference = ReferencePolicy.from_env(env)
        self.reference = reference
        self._reference_state: Any = None
        self._reference_action: np.ndarray | None = None
        self._applied_action: np.ndarray | None = None
        self._gate = 1.0

    @property
    def reference_action(self) -> np.ndarray | None:
        """Returns a_ref for the latest observation (None before the first reset)."""
        return None if self._reference_action is None else self._reference_action.copy()

    @property
    def last_applied_action(self) -> np.ndarray | None:
        """Returns the env action a = clip(a_ref + scale * a_res, -1, 1) of the latest step (None before one)."""
        return None if self._applied_action is None else self._applied_action.copy()

    def _compute_reference_action(self, observation: dict[str, np.ndarray], episode_start: bool) -> np.ndarray:
        """Returns the reference's action for one raw observation, clipped to [-1, 1] (the environment's
        ``step`` rejects a non-finite action with its own error; nothing is re-checked here)."""
        action, self._reference_state = self.reference.predict(
            observation, state=self._reference_state, episode_start=np.array([episode_start]), deterministic=True)
        action = np.asarray(action, dtype=np.float32).reshape(self.action_space.shape)
        self._reference_action = np.clip(action, -1.0, 1.0)
        return self._reference_action

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Returns (augmented observation, info) of a new episode."""
        observation, info = self.env.reset(seed=seed, options=options)
        self._reference_state = None
        self._applied_action = None
        self._gate = float(goal_gate(observation, self.goal_gate_radius)[0])
        if self.stall_gate is not None:
            self.stall_gate.reset(_distance(observation))
        a_ref = self._compute_reference_action(observation, episode_start=True)
        return augment_observation(observation, a_ref, self._gate_observation()), info

    def _gate_observation(self) -> dict[str, np.ndarray] | None:
        return None if self.stall_gate is None else self.stall_gate.observation()

    @property
    def gate(self) -> float:
        """Returns the factor the residual is multiplied with at the next step: g(d), times the stall gate's 0 or 1."""
        return self._gate if self.stall_gate is None else self._gate * self.stall_gate.value

    def step(self, action):
        """Returns (augmented observation, reward, terminated, truncated, info) after applying a."""
        if self._reference_action is None:
            raise RuntimeError("call reset() before step()")
        residual = np.asarray(action, dtype=np.float64)
        if residual.shape != self.action_space.shape:
            raise ValueError(f"residual action must have shape {self.action_space.shape}, got {residual.shape}")
        if not np.all(np.isfinite(residual)):
            raise ValueError(f"residual action must be finite (no NaN or inf), got {residual}")
        a_ref = self._reference_action
        applied = combine_actions(a_ref, residual, self.scale * self.gate)
        observation, reward, terminated, truncated, info = self.env.step(applied)
        self._applied_action = applied
        info[APPLIED_ACTION_KEY] = applied
        self._gate = float(goal_gate(observation, self.goal_gate_radius)[0])
        if self.stall_gate is not None:
            self.stall_gate.update(_distance(observation))
        next_ref = self._compute_reference_action(observation, episode_start=False)
        return augment_observation(observation, next_ref, self._gate_observation()), reward, terminated, truncated, info

    def diagnostics(self) -> Mapping[str, Any]:
        """Returns the reference's diagnostics for the latest observation, the one a_ref answers
        (:class:`nav_gym.evaluation.policies.Diagnosed`; empty if the reference reports none)."""
        return diagnostics_of(self.reference)

    def reference_actions(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        """Returns a_ref (clipped to [-1, 1], float32) for a batch of raw observations (leading axis on every key).

        The reference is memoryless, so this is what it would have output at those observations.
        """
        actions, _ = self.reference.predict(observations, deterministic=True)
        return np.clip(np.asarray(actions, dtype=np.float32), -1.0, 1.0)

    def compute_reward(self, achieved_goal, desired_goal, info):
        """Returns the env's reward for (batches of) goals: the reward does not depend on the residual."""
        return self.env.get_wrapper_attr("compute_reward")(achieved_goal, desired_goal, info)
