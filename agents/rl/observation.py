"""The flat observation of the learned policies: the goal-conditioned Dict as one Box, scaled by its bounds.

SB3's n-step returns (``n_steps`` of SAC/TD3) need a flat ``Box`` observation, and a flat
observation needs no HER, whose relabelled goals would not match the ``reference_action`` stored
with them (it was computed for the original goal). :class:`FlatObservation` turns the env's Dict
(plus ``reference_action`` in residual runs) into

    [ scaled observation (q, dq, ranges) | scaled achieved_goal | scaled desired_goal |
      (desired_goal - achieved_goal) / half-width | reference_action ]

where each key is mapped affinely from its space's bounds [low, high] to [-1, 1] (``ranges``
and ``reference_action`` already lie in [0, 1] and [-1, 1]; the map is the same rule for every
key). The scaling is a fixed function of the observation space, so a saved policy needs no
running statistics (no ``VecNormalize``) and the same observation always gives the same input.
The goal offset is given explicitly: it is what the task depends on, and a network would
otherwise have to learn the difference of two inputs.
"""

from __future__ import annotations

from collections.abc import Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["OBSERVATION_MODES", "FlatObservation", "ObservationFlattener"]

OBSERVATION_MODES = ("flat", "goal_dict")
"""How the learner sees the env: ``flat`` (:class:`FlatObservation`, n-step returns, no HER) or
``goal_dict`` (the env's Dict, for HER)."""

_GOAL_KEYS = ("achieved_goal", "desired_goal")


class ObservationFlattener:
    """Maps a Dict observation (one or a batch) of ``space`` to the flat vector described in the module.

    Keys are taken in a fixed order: ``observation``, ``achieved_goal``, ``desired_goal``, then any
    other key in sorted order (``reference_action`` in residual runs); the goal offset follows the goals.
    """

    def __init__(self, space: spaces.Dict) -> None:
        if not isinstance(space, spaces.Dict) or not all(k in space.spaces for k in ("observation", *_GOAL_KEYS)):
            raise TypeError("the flat observation needs the env's Dict space with keys observation, achieved_goal "
                            f"and desired_goal, got {space!r}")
        extra = sorted(k for k in space.spaces if k not in ("observation", *_GOAL_KEYS))
        self.keys = ("observation", *_GOAL_KEYS, *extra)
        self._centre: dict[str, np.ndarray] = {}
        self._half: dict[str, np.ndarray] = {}
        for key in self.keys:
            box = space.spaces[key]
            if not isinstance(box, spaces.Box) or not (np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high))):
                raise TypeError(f"observation key {key!r} must be a bounded Box, got {box!r}")
            low, high = box.low.astype(np.float64), box.high.astype(np.float64)
            self._centre[key] = (high + low) / 2.0
            self._half[key] = np.maximum((high - low) / 2.0, 1e-12)
        goal_half = self._half["desired_goal"]
        self._offset_half = 2.0 * goal_half
        size = sum(int(np.prod(space.spaces[k].shape)) for k in self.keys) + int(goal_half.size)
        self.space = spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32)

    def __call__(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        """Returns the flat float32 vector (leading batch axes kept) of a Dict observation."""
        parts = []
        for key in self.keys:
            value = np.asarray(observation[key], dtype=np.float64)
            parts.append((value - self._centre[key]) / self._half[key])
            if key == "desired_goal":
                offset = value - np.asarray(observation["achieved_goal"], dtype=np.float64)
                parts.append(offset / self._offset_half)
        # The env clips every key into its space, so this only removes float rounding at the bounds.
        return np.clip(np.concatenate(parts, axis=-1), -1.0, 1.0).astype(np.float32)


class FlatObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """The env (or the residual wrapper) with its Dict observation flattened and scaled by :class:`ObservationFlattener`.

    ``compute_reward`` is the inner env's (goals are not in a flat observation; a flat learner does
    not relabel them).
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        self.flattener = ObservationFlattener(env.observation_space)
        self.observation_space = self.flattener.space

    def observation(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        """Returns the flat vector of one Dict observation."""
        return self.flattener(observation)
