"""The oracle as a policy: a privileged planner that reads the true scene, plans, and follows its plan.

It is the ceiling of the benchmark, not a controller of the paper: at the first step of every
episode it reads the environment's true scene (obstacles, goal; ``env.unwrapped.scene``), which
no other policy may, plans a path in joint space under the environment's collision rules
(:mod:`baselines.oracle.planner`; v2: obstacles, floor and self-contact) and follows it through
the velocity actions every policy uses (:mod:`baselines.oracle.follower`). Results label it
"privileged" (``nav_gym.evaluation.policies.PRIVILEGED_POLICIES``).

An episode whose plan fails (no valid goal configuration, or no path within its budget) is
an honest timeout: the policy holds still (a zero action, every step) and ``diagnostics()``
reports ``plan_status``; it never raises.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from baselines.oracle.follower import PathFollower
from baselines.oracle.planner import OraclePlanner, Plan, require_ompl
from baselines.oracle.settings import OracleSettings
from nav_gym.envs.env import DEFAULT_MAX_EPISODE_STEPS
from nav_gym.sim.collision import CollisionChecker

__all__ = ["OraclePolicy"]


class OraclePolicy:
    """Plans each episode with OMPL from the true scene and follows the plan (privileged).

    Build it with :meth:`from_env`. ``predict`` follows the stable-baselines3 protocol for one
    observation; ``diagnostics()`` reports ``privileged`` (True), ``plan_status``, ``plan_time`` (s),
    ``plan_checks``, ``goal_configurations`` and ``waypoints`` of the episode's plan.
    """

    privileged = True

    def __init__(self, env: Any, settings: OracleSettings) -> None:
        require_ompl()
        u = env.unwrapped
        if u.config.control_mode != "velocity":
            raise ValueError(f"the oracle follows its plan through velocity actions: control_mode must be "
                             f"'velocity', got {u.config.control_mode!r}")
        self._env = u
        self.settings = settings
        self.checker = CollisionChecker(u.robot, floor=u.config.floor_collision, self_collision=u.config.self_collision)
        self.planner = OraclePlanner(u.kinematic_model, self.checker, settings)
        self._q_slice = u.observation_layout["q"]
        self._control_dt = u.config.control_dt
        spec = getattr(env, "spec", None) or getattr(u, "spec", None)  # the time limit gym.make gave it
        steps = getattr(spec, "max_episode_steps", None) or DEFAULT_MAX_EPISODE_STEPS
        self._time_budget = settings.time_share * self._control_dt * steps
        self._velocity_limits = np.asarray(u.velocity_limits, dtype=np.float64)
        self._scene = None
        self.plan: Plan | None = None
        self._follower: PathFollower | None = None
        self._steps = 0

    @classmethod
    def from_env(cls, env: Any, **settings: Any) -> "OraclePolicy":
        """Returns the oracle for ``env``; ``settings`` are fields of :class:`OracleSettings` (ValueError naming a
        bad one). Raises OracleUnavailable (an ImportError) with the install command if OMPL is missing."""
        return cls(env, OracleSettings(**settings))

    def _start_episode(self, q: np.ndarray) -> None:
        scene = self._env.scene  # privileged: the true obstacles
        self._scene = scene
        self._steps = 0
        self.plan = self.planner.plan(q, scene.goal, scene.obstacles)
        self._follower = (PathFollower(self.plan.path, self._velocity_limits, self.settings.speed_fraction,
                                       self.settings.feedback_gain, self.settings.slowest_fraction, self._time_budget)
                          if self.plan.solved else None)

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Returns (action, state) for one observation: the path follower's action, or zeros without a plan."""
        q = np.asarray(observation["observation"], dtype=np.float64)[self._q_slice]
        if self._env.scene is not self._scene:
            self._start_episode(q)
        t = self._steps * self._control_dt
        self._steps += 1
        if self._follower is None:
            return np.zeros(len(self._velocity_limits), dtype=np.float32), state
        return self._follower.action(t, q).astype(np.float32), state

    def diagnostics(self) -> dict[str, Any]:
        """Returns the episode's plan: privileged, plan_status, plan_time, goal_configurations, waypoints."""
        if self.plan is None:
            return {}
        return {"privileged": True, "plan_status": self.plan.status, "plan_time": self.plan.plan_time,
                "plan_checks": self.plan.checks, "goal_configurations": len(self.plan.goals),
                "waypoints": len(self.plan.path)}

    def close(self) -> None:
        """Releases the planner's PyBullet client."""
        self.checker.close()
