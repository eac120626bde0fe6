"""Oracle demonstrations for the set-point residuals: the oracle's guidance, as set-point actions, in the replay buffer.

A privileged demonstrator (it reads the true scene through ``baselines.oracle.guidance.OracleGuidance``) plays
whole episodes of the set-point residual's semi-MDP (:class:`agents.rl.setpoint.SetpointResidualWrapper`). At
each decision it takes the carrot t on the oracle's end-effector path and gives the action whose sub-goal is t,

    a = (t - x*) / (g(d) delta_max),   scaled to |a| <= 1,     g(d) = min(1, d / r),

so that x_sub = t wherever t lies within the family's reach, and otherwise the point of the reach nearest t along
the same direction (a = 0 at x_e = x*). With the sensing range (``setpoint_range``) the fourth action is
``sensing_action`` (1 by default: the shortest range r_min, the one with which the guided reference entered
``shelf``'s opening, docs/residual-levers.md). The offset is held for the k steps of the decision, as the
learner's is.

The transitions (the learner's flat observation, action, the decision's discounted reward sum, next observation,
the episode's end) go into the replay buffer before the learner's own steps (:func:`add_to_replay_buffer`): a
share of every batch that shows the critic what guidance is worth (Nair et al. 2018 and RLPD, Ball et al. 2023,
keep demonstrations in the buffer; here they stay there, in the order collected). Episodes are reset with the
seeds :data:`DEMONSTRATION_SEED` + i, apart from the validation and held-out seeds; an episode the oracle cannot
plan is skipped. This is its own method (``--oracle-demonstrations N``), privileged in training only: the
learned policy reads the observation alone.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.rl.batch_shares import BatchShareBuffer
from agents.rl.observation import FlatObservation
from baselines.oracle.guidance import GuidanceSettings
from agents.rl.setpoint import SETPOINT_DIM, SetpointResidualWrapper, SetpointSettings
from agents.rl.validation import VALIDATION_SEED

__all__ = ["DEMONSTRATION_SEED", "MAX_DEMONSTRATIONS", "DEMONSTRATION_GUIDANCE", "Demonstrations", "setpoint_action",
           "collect_demonstrations", "add_to_replay_buffer"]

DEMONSTRATION_SEED = 45_000
"""Reset seed of demonstration episode 0 (episode i: DEMONSTRATION_SEED + i)."""

MAX_DEMONSTRATIONS = 1000
"""At most this many demonstration episodes (their seeds stay below the validation seeds)."""

assert DEMONSTRATION_SEED + MAX_DEMONSTRATIONS <= VALIDATION_SEED

DEMONSTRATION_GUIDANCE = {"setpoint": GuidanceSettings(lookahead=6), "setpoint_range": GuidanceSettings(lookahead=12)}
"""Each set-point family's carrot: the guidance probe's rows within that family's reach (docs/residual-levers.md):
30 cm ahead at the set-point reach (11 of 30 `cluttered` validation episodes against the reference's 5), 60 cm ahead
at the wide reach with r_s,max = 0.2 m (5 of 30 on `shelf`, where the reference enters none)."""


def setpoint_action(target: np.ndarray, x_e: np.ndarray, goal: np.ndarray, settings: SetpointSettings,
                    sensing_action: float = 1.0) -> np.ndarray:
    """Returns the set-point action whose sub-goal is ``target`` (projected onto the reach; module docstring), with
    ``sensing_action`` appended when the settings have the sensing range (float64)."""
    d = float(np.linalg.norm(np.asarray(x_e, dtype=np.float64) - goal))
    reach = min(1.0, d / settings.radius) * settings.max_offset
    offset = np.asarray(target, dtype=np.float64) - goal
    norm = float(np.linalg.norm(offset))
    # g(d) delta_max a = offset within the reach (|a| = norm / reach <= 1), else the unit vector towards it
    a = np.zeros(SETPOINT_DIM) if reach == 0.0 or norm == 0.0 else offset / max(norm, reach)
    if settings.min_sensing_range is not None:
        a = np.append(a, float(sensing_action))
    return a


@dataclasses.dataclass
class Demonstrations:
    """Demonstration transitions in the learner's terms (one row per decision) and what they came from."""

    observations: np.ndarray
    next_observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    episodes: int
    """Episodes played (planned)."""
    unplanned: int
    """Episodes skipped: the oracle found no path."""
    successes: int
    """Played episodes that reached the goal."""

    def __len__(self) -> int:
        return len(self.actions)


def collect_demonstrations(env: SetpointResidualWrapper, guidance: Any, episodes: int,
                           sensing_action: float = 1.0, first_seed: int = DEMONSTRATION_SEED) -> Demonstrations:
    """Plays ``episodes`` demonstration episodes of the set-point semi-MDP ``env`` (seeds ``first_seed`` + i) with the
    guidance's carrot (:class:`baselines.oracle.guidance.OracleGuidance`); returns their transitions, the observations
    flattened as the learner's (:class:`agents.rl.observation.FlatObservation`)."""
    flat = FlatObservation(env)
    settings = env.settings
    rows: dict[str, list] = {k: [] for k in ("obs", "next", "action", "reward", "terminated", "truncated")}
    played = unplanned = successes = 0
    for i in range(episodes):
        observation, _ = env.reset(seed=first_seed + i)
        if not guidance.start_episode(env, observation):
            unplanned += 1
            continue
        played += 1
        while True:
            x_e = np.asarray(observation["achieved_goal"], dtype=np.float64)
            goal = np.asarray(observation["desired_goal"], dtype=np.float64)
            action = setpoint_action(guidance.carrot(x_e), x_e, goal, settings, sensing_action)
            following, reward, terminated, truncated, info = env.step(action)
            rows["obs"].append(flat.observation(observation))
            rows["next"].append(flat.observation(following))
            rows["action"].append(action)
            rows["reward"].append(reward)
            rows["terminated"].append(terminated)
            rows["truncated"].append(truncated)
            observation = following
            if terminated or truncated:
                successes += bool(info.get("is_success", False))
                break
    shape = flat.observation_space.shape
    return Demonstrations(
        observations=np.asarray(rows["obs"], dtype=np.float32).reshape(-1, *shape),
        next_observations=np.asarray(rows["next"], dtype=np.float32).reshape(-1, *shape),
        actions=np.asarray(rows["action"], dtype=np.float32).reshape(-1, env.action_space.shape[0]),
        rewards=np.asarray(rows["reward"], dtype=np.float32), terminated=np.asarray(rows["terminated"], dtype=bool),
        truncated=np.asarray(rows["truncated"], dtype=bool), episodes=played, unplanned=unplanned, successes=successes)


def add_to_replay_buffer(replay_buffer: Any, demonstrations: Demonstrations) -> None:
    """Adds the transitions to an SB3 replay buffer of one env, in order: an episode's end is a ``done``, a time-limit
    end is marked ``TimeLimit.truncated`` (so that SB3 bootstraps it, as it does its own). A
    :class:`agents.rl.batch_shares.BatchShareBuffer` marks them as demonstrations (its demonstration share draws from
    them); the buffer must have room for them all (a run sizes it so)."""
    if replay_buffer.n_envs != 1:
        raise ValueError(f"demonstrations go into the buffer of one training env, got n_envs={replay_buffer.n_envs}")
    d = demonstrations
    start = replay_buffer.pos
    if start + len(d) > replay_buffer.buffer_size:
        raise ValueError(f"the replay buffer holds {replay_buffer.buffer_size - start} more rows, fewer than the "
                         f"{len(d)} demonstration transitions")
    for t in range(len(d)):
        done = bool(d.terminated[t] or d.truncated[t])
        infos: list[Mapping[str, Any]] = [{"TimeLimit.truncated": bool(d.truncated[t] and not d.terminated[t])}]
        replay_buffer.add(d.observations[t:t + 1], d.next_observations[t:t + 1], d.actions[t:t + 1],
                          d.rewards[t:t + 1], np.array([done]), infos)
    if isinstance(replay_buffer, BatchShareBuffer):
        replay_buffer.mark_demonstrations(start, start + len(d))
