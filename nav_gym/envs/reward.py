"""The reward of the environment, batched, with the argument that v1's reward never pays for ending an episode early.

Notation: d_t = |x_e(t) - x*| after step t (d_0 after the reset), k = ``progress_weight``,
S = ``success_reward``, C = ``collision_penalty``, B = ``boundary_penalty``, r_w = ``workspace_radius``.

``reward_type="progress"`` (v1's default), a potential-based progress term (Ng et al. 1999, with
the potential -k d and no discount inside the term) plus event terms:

    r_t = k (d_{t-1} - d_t) + S * success_t - C * collision_t - B * boundary_t

``"dense"`` (v0's default): ``-distance_weight * d_t + S * success_t - C * collision_t - B * boundary_t``.
``"success"`` (paid for success alone): ``-(not success_t) - C * collision_t - B * boundary_t``, the term
``not_success``. (It was called ``"sparse"``, which is also a scenario; ``EnvConfig`` now refuses
that value with an error naming ``"success"``.)

## No incentive to collide or to leave the workspace (progress reward)
Take any episode still running after step t-1, at distance d = d_{t-1}, and compare two ways
to go on: (a) the episode ends at step t by a collision (or by leaving the workspace sphere,
``terminate_on_boundary``), and (b) the arm holds still from there until the time limit. Both
share the rewards up to step t-1, so their discounted returns differ only by gamma^(t-1) times the
return from step t on:

* (b) collects k (d - d) = 0 at every remaining step: its remainder is exactly 0;
* (a) collects one reward, k (d - d_t) - C (success is impossible in contact), with d_t >= 0 and
  d <= |x_e - x_w| + |x* - x_w| <= 2 r_w, since x_e was inside the workspace sphere at step t-1
  (a boundary exit would have ended the episode) and the goal lies inside it. So the remainder
  of (a) is at most 2 k r_w - C.

With C > 2 k r_w (``EnvConfig`` refuses anything else when a collision ends the episode), (a)'s
return is strictly lower than (b)'s, for every discount gamma (only the first reward of the
remainder enters, with weight gamma^0 = 1), every step t, and every start distance a scenario can
produce (all are below 2 r_w). A boundary exit is the same argument with one difference: it can
happen with x_e on the goal while another detection point is outside the sphere, so the success
bonus can come with it, and B > 2 k r_w + S is required. At the defaults (k = 10, r_w = 1.25,
S = 10, C = 30, B = 40) both margins are 5: they also cover an arm that drifts while it stops, up
to 5 / k = 0.5 m. ``tests/test_reward.py``
checks the claim numerically on the environment's own reward, and shows that v0's reward fails it.

Under v0's dense reward the remainder of (b) is -w d (1 + gamma + ... ) ~ -w d / (1 - gamma), about
-20 d at gamma = 0.95, while (a) costs at most -C - w d_t: from d > 0.53 m a collision paid more.

## Relabelling (HER)
Every term is a function of (achieved goal, desired goal, the previous achieved goal, the event
flags), so :func:`compute_reward` recomputes it for any desired goal; the previous achieved goal
and the flags travel in ``info`` (``previous_achieved_goal``, ``collision``,
``boundary_violation``), which HER copies with ``copy_info_dict=True``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from nav_gym.envs.config import EnvConfig

__all__ = ["reward_terms", "step_reward_terms", "compute_reward", "PREVIOUS_GOAL_KEY"]

PREVIOUS_GOAL_KEY = "previous_achieved_goal"
"""``info`` key of x_e before the step (float32, as the observation's ``achieved_goal``)."""


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64), axis=-1)


def reward_terms(config: EnvConfig, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                 previous_achieved_goal: np.ndarray, collision: np.ndarray,
                 boundary: np.ndarray) -> dict[str, np.ndarray]:
    """Returns the reward's terms (batched over leading axes); their sum is the reward (see the module)."""
    distance = _distance(achieved_goal, desired_goal)
    success = (distance <= config.goal_tolerance) & ~collision
    if config.reward_type == "progress":
        previous = _distance(previous_achieved_goal, desired_goal)
        main = {"progress": config.progress_weight * (previous - distance), "success": config.success_reward * success}
    elif config.reward_type == "dense":
        main = {"distance": -config.distance_weight * distance, "success": config.success_reward * success}
    else:
        main = {"not_success": -(~success).astype(np.float64)}
    return {**main, "collision": -config.collision_penalty * collision, "boundary": -config.boundary_penalty * boundary}


def _norm3(a: np.ndarray, b: np.ndarray) -> float:
    d0, d1, d2 = float(a[0]) - float(b[0]), float(a[1]) - float(b[1]), float(a[2]) - float(b[2])
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


def step_reward_terms(config: EnvConfig, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                      previous_achieved_goal: np.ndarray, collision: bool, boundary: bool) -> dict[str, float]:
    """Returns :func:`reward_terms` of one step as Python floats (the per-step path, without numpy's overhead)."""
    distance = _norm3(achieved_goal, desired_goal)
    success = distance <= config.goal_tolerance and not collision
    if config.reward_type == "progress":
        previous = _norm3(previous_achieved_goal, desired_goal)
        terms = {"progress": config.progress_weight * (previous - distance), "success": config.success_reward * success}
    elif config.reward_type == "dense":
        terms = {"distance": -config.distance_weight * distance, "success": config.success_reward * success}
    else:
        terms = {"not_success": -float(not success)}
    terms["collision"] = -config.collision_penalty * collision
    terms["boundary"] = -config.boundary_penalty * boundary
    return terms


def compute_reward(config: EnvConfig, achieved_goal: Any, desired_goal: Any,
                   info: Mapping[str, Any] | Sequence[Mapping[str, Any]] | np.ndarray | None) -> np.ndarray | float:
    """Returns the step reward for (batches of) goals, reading flags and the previous x_e from ``info``.

    ``info`` is one dict or a sequence/array of dicts with the batch's shape (as HER passes
    them). Missing flags count as False; a missing previous achieved goal counts as the achieved
    goal itself (no progress), which only happens for infos that did not come from a step.
    """
    achieved = np.asarray(achieved_goal, dtype=np.float64)
    batch = achieved.shape[:-1]
    collision = np.zeros(batch, dtype=bool)
    boundary = np.zeros(batch, dtype=bool)
    previous = achieved.copy()
    if isinstance(info, Mapping):
        collision |= bool(info.get("collision", False))
        boundary |= bool(info.get("boundary_violation", False))
        if PREVIOUS_GOAL_KEY in info:
            previous = np.broadcast_to(np.asarray(info[PREVIOUS_GOAL_KEY], dtype=np.float64), achieved.shape)
    elif info is not None:
        infos = np.asarray(info, dtype=object).reshape(batch)
        for index in np.ndindex(batch):
            item = infos[index] or {}
            collision[index] = bool(item.get("collision", False))
            boundary[index] = bool(item.get("boundary_violation", False))
            if PREVIOUS_GOAL_KEY in item:
                previous[index] = item[PREVIOUS_GOAL_KEY]
    total = sum(reward_terms(config, achieved, desired_goal, previous, collision, boundary).values())
    return float(total) if np.ndim(total) == 0 else total
