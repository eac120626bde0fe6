"""nav_gym: set-point navigation of a redundant arm with finite-range sensors (Gymnasium + PyBullet).

Importing the package registers ``NavGym/RedundantArmNav-v0``.
"""

from gymnasium.envs.registration import register

from nav_gym.env import DEFAULT_MAX_EPISODE_STEPS, RedundantArmNavEnv

__all__ = ["RedundantArmNavEnv", "ENV_ID"]
__version__ = "0.1.0"

ENV_ID = "NavGym/RedundantArmNav-v0"

register(id=ENV_ID, entry_point="nav_gym.env:RedundantArmNavEnv", max_episode_steps=DEFAULT_MAX_EPISODE_STEPS)
