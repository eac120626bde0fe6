"""The versions of the environment id, and what each one changed (Gymnasium's rule: a changed default is a new id).

:class:`nav_gym.envs.config.EnvConfig`'s defaults are those of the newest id, ``ENV_ID``. Each older id is
registered with the settings that restore its defaults (``kwargs`` of ``gym.register``), so a result
produced on it can still be reproduced with ``gym.make(<old id>)``; keywords given to ``gym.make``
still override them.

## Version History
* ``v2``: a solid floor and a solid arm (listed in ``V1_SETTINGS``, whose values are v1's). The
  floor z = 0 is a collision body and contact with it a collision (``floor_collision``); contact
  between two links outside the robot's allowed-collision matrix (neighbours, and pairs touching
  in the home pose: :mod:`nav_gym.sim.collision`) is a collision (``self_collision``). ``info`` says
  which kind (``collision_obstacle``, ``collision_floor``, ``collision_self``), the evaluation
  counts each, and the reset's start configuration and goal witness keep clear of both. On v0
  and v1 the floor is drawn only and links pass through each other, as before.
* ``v1``: every changed default of v1 (listed in ``V0_SETTINGS``, whose values are
  v0's). The progress reward (``reward_type="progress"``, ``collision_penalty`` and
  ``boundary_penalty`` 30 and 40), and leaving the workspace sphere ends the episode
  (``terminate_on_boundary``). Physics at 500 Hz instead of 1 kHz, with an armature of 0.1 kg m^2 on every joint (and
  the default inner-loop gains tuned for it, ``RobotDescription.*_gains_armature``) and joint
  friction as a smooth torque instead of PyBullet motor constraints; the inner
  loop starts holding the gravity torque of q(0) and settles for 0.2 s instead of 1 s from rest;
  torque-mode actions are 5 % of the torque limits instead of 100 %, on top of gravity
  compensation. On both ids ``info`` gained ``too_fast`` (a joint above its rated speed, a flag
  that ends nothing) beside ``sim_unstable`` (unchanged: a non-finite state or a joint above
  ``unstable_velocity_factor`` times its rated speed); v0's rollouts are bit-identical to the
  first release's.
* ``v0``: the first release.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ENV_ID", "ENV_ID_V1", "ENV_ID_V0", "ENV_IDS", "V1_SETTINGS", "V0_SETTINGS", "settings_of"]

ENV_ID = "NavGym/RedundantArmNav-v2"
"""The current id: training and evaluation default to it."""

ENV_ID_V1 = "NavGym/RedundantArmNav-v1"
"""The second id, kept so that results produced on it can be reproduced."""

ENV_ID_V0 = "NavGym/RedundantArmNav-v0"
"""The first id, kept so that results produced on it can be reproduced."""

V0_SETTINGS: dict[str, Any] = {
    # The reward: v0 paid -|x_e - x*| per step, so ending an episode by a collision paid
    # more than carrying on from far away; v1 pays progress (nav_gym.envs.reward) and ends on a boundary exit.
    "reward_type": "dense",
    "collision_penalty": 10.0,
    "boundary_penalty": 1.0,
    "terminate_on_boundary": False,
    # Environment speed: 500 Hz physics with armature, a short settle from a warm start.
    "physics_frequency": 1000.0,
    "armature": 0.0,
    "joint_friction_model": "constraint",
    "settle_time": 1.0,
    "gravity_warm_start": False,
    # A usable torque mode: actions a fraction of the torque limits, on top of gravity compensation.
    "torque_action_scale": 1.0,
    "gravity_compensation": False,
}
"""EnvConfig fields whose default changed in v1, with their v0 values (the v0 id's registered kwargs)."""

V1_SETTINGS: dict[str, Any] = {
    # A solid floor and a solid arm: v1 let the arm pass through the floor and through itself.
    "floor_collision": False,
    "self_collision": False,
}
"""EnvConfig fields whose default changed in v2, with their v1 values (the v1 id's registered kwargs)."""

ENV_IDS: dict[str, dict[str, Any]] = {ENV_ID_V0: {**V1_SETTINGS, **V0_SETTINGS}, ENV_ID_V1: dict(V1_SETTINGS), ENV_ID: {}}
"""Every registered id and the settings it is registered with."""


def settings_of(env_id: str) -> dict[str, Any]:
    """Returns the settings that ``env_id`` (with or without a ``module:`` prefix) is registered with."""
    bare = env_id.split(":", 1)[-1]
    if bare not in ENV_IDS:
        raise ValueError(f"env_id must be one of {sorted(ENV_IDS)}, got {env_id!r}")
    return dict(ENV_IDS[bare])
