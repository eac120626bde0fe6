"""nav_gym: set-point navigation of a redundant arm with finite-range sensors (Gymnasium + PyBullet).

Importing the package registers ``NavGym/RedundantArmNav-v2`` (the current defaults),
``NavGym/RedundantArmNav-v1`` and ``NavGym/RedundantArmNav-v0`` (the earlier releases' defaults; see
:mod:`nav_gym.versions`).
"""

import os
import sys


def _import_pybullet_quietly() -> None:
    """Imports pybullet with its C-level "pybullet build time" banner on stderr silenced, so
    command-line errors are one line."""
    if "pybullet" in sys.modules:
        return
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet  # noqa: F401
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


_import_pybullet_quietly()

from gymnasium.envs.registration import register  # noqa: E402

from nav_gym import _moved  # noqa: E402

_moved.install()  # module paths of earlier layouts keep importing (nav_gym._moved)

from nav_gym.envs.env import DEFAULT_MAX_EPISODE_STEPS, RedundantArmNavEnv  # noqa: E402

from nav_gym.versions import ENV_ID, ENV_ID_V0, ENV_ID_V1, ENV_IDS  # noqa: E402

__all__ = ["RedundantArmNavEnv", "ENV_ID", "ENV_ID_V1", "ENV_ID_V0"]
__version__ = "0.1.0"

for _env_id, _settings in ENV_IDS.items():
    register(id=_env_id, entry_point="nav_gym:RedundantArmNavEnv", max_episode_steps=DEFAULT_MAX_EPISODE_STEPS,
             kwargs=dict(_settings))
