"""How long episodes of a uniformly random policy last, and how they end: the torque mode's check (random
actions must not end every episode at once).

Usage: python scripts/random_policy_episodes.py [--env-id NavGym/RedundantArmNav-v2]
       [--env control_mode=torque] [--scenario sparse] [--episodes 20] [--steps 50] [--robots kuka_iiwa panda]

For each robot: the fraction of episodes that last at least 1 s (``control_frequency`` steps),
how many ended as ``sim_unstable``, by collision or by success, and the steps with ``too_fast``.
Episode i resets with seed i; the actions come from ``numpy.random.default_rng(0)``.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import tyro

import nav_gym
from nav_gym.cli.settings import EnvSettings, env_settings


@dataclasses.dataclass(frozen=True)
class Args:
    """How long episodes of a uniformly random policy last, and how they end."""

    env_id: str = nav_gym.ENV_ID
    """Env id (default: the current one)."""
    env: EnvSettings = ("control_mode=torque",)
    """An environment setting KEY=VALUE, repeatable (default: torque control, the torque mode's check)."""
    scenario: str = "sparse"
    """Scenario."""
    episodes: int = 20
    """Episodes per robot."""
    steps: int = 50
    """Steps per episode at most."""
    robots: tuple[str, ...] = ("kuka_iiwa", "panda")
    """Robots."""


def main() -> None:
    args = tyro.cli(Args)
    settings = env_settings(args.env)
    for robot in args.robots:
        env = gym.make(args.env_id, robot=robot, scenario=args.scenario, **settings)
        second = int(round(env.unwrapped.config.control_frequency))
        rng = np.random.default_rng(0)
        lengths, unstable, collision, success, too_fast = [], 0, 0, 0, 0
        for seed in range(args.episodes):
            env.reset(seed=seed)
            for t in range(args.steps):
                _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
                too_fast += info["too_fast"]
                if terminated or truncated:
                    break
            lengths.append(t + 1)
            unstable += info["sim_unstable"]
            collision += info["collision"]
            success += info["is_success"]
        lengths = np.array(lengths)
        print(f"{args.env_id} {robot} {' '.join(args.env)} {args.scenario}: {np.mean(lengths >= second):.0%} of "
              f"{args.episodes} episodes last >= 1 s (median {np.median(lengths):.0f} steps of {args.steps}); "
              f"ended sim_unstable {unstable}, collision {collision}, success {success}; too_fast steps {too_fast}")
        env.close()


if __name__ == "__main__":
    main()
