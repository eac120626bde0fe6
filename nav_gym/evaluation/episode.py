"""One evaluated episode: roll a policy out in an environment and measure it from the ground truth.

Every metric comes from the environment's ``info`` and observations (ground truth), never from
the policy, so the reference controller, its ablations and learned policies are measured alike:

=========================  ===================================================================
record key                 definition
=========================  ===================================================================
success                    ``info["is_success"]`` at the last step and no collision at any step
collision                  ``info["collision"]`` at any step
boundary_violation         ``info["boundary_violation"]`` at any step
joint_limit_violation      ``info["joint_limit_violation"]`` at any step
sim_unstable               ``info["sim_unstable"]`` at any step
time_to_goal               control period * steps if success, else None (s)
path_length                sum over steps of |x_e(t+1) - x_e(t)|, x_e from ``achieved_goal`` (m)
min_clearance              min over steps of ``info["min_clearance"]`` (m; the environment caps it
                           at 0.5 m), +inf in a scene without obstacles
control_effort             sum of ``info["control_effort"]`` (sum of |tau|^2 dt, N^2 m^2 s)
rms_tracking_error         sqrt(sum ``info["squared_tracking_error"]`` / (n * substeps * steps))
                           (rad), the RMS of q_d - q over joints and physics steps; None in torque
                           mode, where there is no q_d
steps, return              control steps taken, sum of rewards
final_distance             ``info["distance_to_goal"]`` at the last step (m)
outcome                    "success", "collision", "unstable", "timeout" (time limit) or
                           "terminated" (any other termination)
collision_obstacle,        ``info["collision_<kind>"]`` at any step: which kinds of collision
collision_floor,           the episode had (only where the floor or the arm itself is solid, v2:
collision_self             ``EnvConfig.solid_world``; :mod:`nav_gym.sim.collision`)
solvable                   whether the privileged planner solved this episode (its certificate,
                           :mod:`nav_gym.evaluation.certificates`; added by the evaluation where one exists)
=========================  ===================================================================
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from nav_gym.envs.config import EnvConfig
from nav_gym.evaluation.policies import Diagnosed

__all__ = ["RECORD_KEYS", "COLLISION_KIND_KEYS", "OPTIONAL_RECORD_KEYS", "record_keys", "run_episode"]

RECORD_KEYS: tuple[str, ...] = (
    "policy", "scenario", "robot", "episode", "seed", "success", "collision", "boundary_violation",
    "joint_limit_violation", "sim_unstable", "time_to_goal", "path_length", "min_clearance", "control_effort",
    "rms_tracking_error", "steps", "return", "final_distance", "outcome")
"""The keys of an evaluation record, in the column order of episodes.csv ("episode" is the index in the suite)."""

COLLISION_KIND_KEYS: tuple[str, ...] = ("collision_obstacle", "collision_floor", "collision_self")
"""The kinds of collision a record counts where the floor or the arm itself is solid (v2)."""

OPTIONAL_RECORD_KEYS: tuple[str, ...] = COLLISION_KIND_KEYS + ("solvable",)
"""Keys a record has only in some evaluations, in their column order after RECORD_KEYS."""


def record_keys(kinds: bool, solvable: bool) -> tuple[str, ...]:
    """Returns the columns of an evaluation's records: RECORD_KEYS, then the collision kinds if ``kinds``
    and ``solvable`` if ``solvable``."""
    return RECORD_KEYS + (COLLISION_KIND_KEYS if kinds else ()) + (("solvable",) if solvable else ())


def run_episode(env: gym.Env, policy: Any, seed: int, record_trace: bool = False, render: bool = False,
                policy_name: str | None = None) -> tuple[dict[str, Any], dict[str, Any] | None, list[np.ndarray]]:
    """Returns (record, trace or None, frames) of one episode of `policy` in `env` reset with `seed`.

    The record's keys are defined in the module docstring; its ``policy`` label is `policy_name`
    (default: the policy's class name). The trace (if `record_trace`) follows the contract of
    :mod:`nav_gym.reporting` with T + 1 samples at t = 0, dt, ..., T dt: ``x_ee`` and the goal
    from the observations, ``distance_to_goal`` and ``min_clearance`` from the step infos (NaN
    clearance at t = 0, where no info exists; +inf in a scene without obstacles), ``phi`` and
    ``y_a`` of the policy's ``diagnostics()`` (:class:`nav_gym.evaluation.policies.Diagnosed`) after each
    ``predict`` (NaN at t = T and where a step reports none; absent if no step reports either),
    and the obstacles of the reset info. `frames` holds ``env.render()`` after the reset and
    after every step if `render` (the environment needs ``render_mode="rgb_array"``), else is
    empty.
    """
    unwrapped = env.unwrapped
    cfg: EnvConfig = unwrapped.config
    obs, reset_info = env.reset(seed=int(seed))
    has_obstacles = len(reset_info["obstacles"]) > 0
    x_prev = np.asarray(obs["achieved_goal"], dtype=np.float64)
    frames: list[np.ndarray] = []
    if render:
        frames.append(env.render())
    xs = [x_prev]
    distances = [float(np.linalg.norm(np.asarray(obs["desired_goal"], dtype=np.float64) - x_prev))]
    clearances = [math.nan]
    phis: list[float] = []
    y_as: list[float] = []
    signals = False

    steps = 0
    total_reward = 0.0
    path_length = 0.0
    min_clearance = math.inf
    effort = 0.0
    squared_error = 0.0
    collision = boundary = joint_limit = unstable = False
    kinds = dict.fromkeys(COLLISION_KIND_KEYS, False) if cfg.solid_world else {}
    state = None
    diagnostics = policy.diagnostics if record_trace and isinstance(policy, Diagnosed) else None
    terminated = truncated = False
    info: dict[str, Any] = {}
    while not (terminated or truncated):
        action, state = policy.predict(obs, state=state, episode_start=np.array([steps == 0]), deterministic=True)
        if diagnostics is not None:
            reported = diagnostics()
            signals = signals or "phi" in reported or "y_a" in reported
            phis.append(float(reported.get("phi", math.nan)))
            y_as.append(float(reported.get("y_a", math.nan)))
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        total_reward += float(reward)
        x_e = np.asarray(obs["achieved_goal"], dtype=np.float64)
        path_length += float(np.linalg.norm(x_e - x_prev))
        x_prev = x_e
        if has_obstacles:
            min_clearance = min(min_clearance, float(info["min_clearance"]))
        effort += float(info["control_effort"])
        squared_error += float(info["squared_tracking_error"])
        collision = collision or bool(info["collision"])
        boundary = boundary or bool(info["boundary_violation"])
        joint_limit = joint_limit or bool(info["joint_limit_violation"])
        unstable = unstable or bool(info["sim_unstable"])
        for key in kinds:
            kinds[key] = kinds[key] or bool(info[key])
        if record_trace:
            xs.append(x_e)
            distances.append(float(info["distance_to_goal"]))
            clearances.append(float(info["min_clearance"]) if has_obstacles else math.inf)
        if render:
            frames.append(env.render())

    success = bool(info["is_success"]) and not collision
    if success:
        outcome = "success"
    elif collision:
        outcome = "collision"
    elif unstable:
        outcome = "unstable"
    elif truncated:
        outcome = "timeout"
    else:
        outcome = "terminated"
    if cfg.control_mode == "torque":
        rms_tracking_error = None
    else:
        rms_tracking_error = math.sqrt(squared_error / (unwrapped.robot.n_joints * cfg.substeps * steps))
    record: dict[str, Any] = {
        "policy": policy_name if policy_name is not None else type(policy).__name__,
        "scenario": cfg.scenario,
        "robot": cfg.robot,
        "seed": int(seed),
        "success": success,
        "collision": collision,
        "boundary_violation": boundary,
        "joint_limit_violation": joint_limit,
        "sim_unstable": unstable,
        "time_to_goal": cfg.control_dt * steps if success else None,
        "path_length": path_length,
        "min_clearance": min_clearance,
        "control_effort": effort,
        "rms_tracking_error": rms_tracking_error,
        "steps": steps,
        "return": total_reward,
        "final_distance": float(info["distance_to_goal"]),
        "outcome": outcome,
        **kinds,
    }
    trace = None
    if record_trace:
        trace = {
            "time": cfg.control_dt * np.arange(steps + 1, dtype=np.float64),
            "x_ee": np.stack(xs),
            "goal": np.asarray(reset_info["goal"], dtype=np.float64),
            "distance_to_goal": np.asarray(distances),
            "min_clearance": np.asarray(clearances),
            "obstacles": list(reset_info["obstacles"]),
        }
        if signals:
            trace["phi"] = np.asarray(phis + [math.nan])
            trace["y_a"] = np.asarray(y_as + [math.nan])
    return record, trace, frames
