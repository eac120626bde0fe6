"""The Gymnasium environment: a redundant arm with finite-range ray sensors among unknown obstacles."""

from __future__ import annotations

import math
import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from nav_gym.control.actuation import PDController, RiseController, TrajectoryGenerator
from nav_gym.envs.config import EnvConfig
from nav_gym.sim.collision import FLOOR, SELF
from nav_gym.control.modes import JOINT_LIMIT_HORIZON, JOINT_LIMIT_MARGIN, TorqueControl, VelocityControl, clip
from nav_gym.kinematics.model import KinematicModel
from nav_gym.envs.reset_options import check_reset_options
from nav_gym.envs.reward import PREVIOUS_GOAL_KEY, compute_reward, step_reward_terms
from nav_gym.robots import get_robot
from nav_gym.sim.scenes import Scene, sample_scene
from nav_gym.sim.rendering import SceneRenderer
from nav_gym.sensing.world import SensingWorld
from nav_gym.sensing.sensor import make_sensors
from nav_gym.sim.simulation import DynamicsParameters, Simulation

__all__ = ["RedundantArmNavEnv", "DEFAULT_MAX_EPISODE_STEPS", "JOINT_LIMIT_MARGIN", "JOINT_LIMIT_HORIZON"]

DEFAULT_MAX_EPISODE_STEPS = 250
_CLEARANCE_CAP = 0.5  # min_clearance is reported up to this distance (m)
_JOINT_MARGIN = 1e-3  # rad: joint_limit_violation within this of a limit


class RedundantArmNavEnv(gym.Env):
    """Set-point navigation of a redundant arm that senses obstacles only through range rays.

    ## Description
    A fixed-base 7-joint arm (KUKA iiwa or Franka Panda) must bring its end-effector x_e to a
    goal x* inside a workspace sphere (paper eq. 6) among obstacles it does not know. Its only
    knowledge of them is ``n_sensors`` detection points along the arm, each casting
    ``rays_per_sensor`` rays of range ``sensor_range_max`` (Section II). Link masses, inertias,
    joint damping and friction and an end-effector payload are drawn anew every episode.

    ## Action space
    ``Box(-1, 1, (n,), float32)``. With ``control_mode="velocity"`` the action is the kinematic
    command u of eq. (10)-(11) divided by the joint velocity limits; the environment applies
    Sat (25), the trajectory generator (24) and the inner loop (RISE (28) or PD) at every
    physics step. With ``control_mode="torque"`` the action is the joint torque as a fraction
    ``torque_action_scale`` of the torque limits, held over the physics steps of one control step
    (on top of gravity compensation if ``gravity_compensation``); see ``nav_gym.control.modes``.

    ## Observation space
    ``Dict`` of float32 boxes: ``observation`` = [q (n, rad), dq (n, rad/s), then the reading of
    each sensor named in ``sensors``, in order, inside that sensor's own space (``nav_gym.sensing.sensor``;
    the default ``"ranges"``: n_sensors * rays_per_sensor ranges normalised to [0, 1], 1 = nothing
    within range)]; ``achieved_goal`` = x_e (3, m); ``desired_goal`` = x* (3, m). The slices are in
    ``observation_layout`` (keys "q", "dq" and the sensors' names), and what a controller may know
    of each sensor in ``sensor_geometry``. No observation holds an obstacle's position.

    ## Rewards
    Progress (``reward_type="progress"``, v1): ``progress_weight * (d_prev - d) + success_reward *
    success - collision_penalty * collision - boundary_penalty * boundary_violation`` with
    d = |x_e - x*|; :mod:`nav_gym.envs.reward` proves that ending an episode by a collision or a boundary
    exit never pays more than holding still. Dense (v0): ``-distance_weight * d`` in place of the
    progress term. Success (``reward_type="success"``): ``-(not success)`` with the same penalties. The terms are in
    ``info["reward_terms"]`` and sum to the reward; ``compute_reward`` recomputes it from goals
    and infos (batched; x_e before the step is ``info["previous_achieved_goal"]``).

    ## Starting state
    Drawn by the scenario (``nav_gym.sim.scenes``); the arm then settles for ``settle_time`` under the
    inner loop holding q(0), so RISE's integrals carry gravity before the episode's clock starts.
    With ``gravity_warm_start`` RISE's integrals start at the gravity torque of q(0) (the state a
    controller that has been holding q(0) is in), so a short settle suffices; without it they
    start at zero and the arm sags until they have grown.

    ## Episode end
    Terminated on success (|x_e - x*| <= ``goal_tolerance``), if ``terminate_on_collision`` on
    contact with an obstacle (v2, ``floor_collision`` and ``self_collision``: also with the floor
    z = 0, or between two links outside the allowed-collision matrix, found at the end of each
    control step; ``info["collision_obstacle"]``, ``["collision_floor"]``, ``["collision_self"]``
    say which; ``nav_gym.sim.collision``), and if ``terminate_on_boundary`` when a detection point leaves the
    workspace sphere. Truncated by the time limit (``max_episode_steps`` of
    ``gym.make``) and when the simulation blows up (``info["sim_unstable"]``: a non-finite state,
    or a joint faster than ``unstable_velocity_factor`` times its rated speed, which no drive
    reaches). ``info["too_fast"]`` flags a joint above its rated speed (the velocity limits),
    without ending the episode.

    ## Arguments
    Every field of :class:`nav_gym.envs.config.EnvConfig`, plus ``render_mode`` ("rgb_array" or "human").
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 25}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        if render_mode == "human" and not os.environ.get("DISPLAY"):
            raise ValueError("render_mode='human' opens the PyBullet GUI and needs a display (DISPLAY is "
                             "not set); use render_mode='rgb_array' for headless frames")
        self.config = EnvConfig(**kwargs)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.config.control_frequency}
        cfg = self.config
        self.robot = get_robot(cfg.robot)
        n = self.robot.n_joints
        self.kinematic_model = KinematicModel(self.robot, cfg.n_sensors, layout=cfg.sensor_layout)
        self.workspace_center = (self.kinematic_model.shoulder() if cfg.workspace_center is None
                                 else np.asarray(cfg.workspace_center, dtype=np.float64))
        self.velocity_limits = self.robot.velocity_limit_array()
        self.torque_limits = self.robot.torque_limit_array()
        self.sim = Simulation(self.robot, cfg.physics_dt, gui=render_mode == "human", armature=cfg.armature,
                              visual=render_mode is not None, friction_model=cfg.joint_friction_model,
                              floor=cfg.floor_collision, self_collision=cfg.self_collision)
        self.sensing_world = SensingWorld()
        self.sensors = make_sensors(cfg, self.kinematic_model, self.sensing_world)
        self.sensor_geometry = {name: sensor.geometry for name, sensor in self.sensors.items()}
        self.trajectory = TrajectoryGenerator(n, cfg.physics_dt, cfg.trajectory_eps, cfg.trajectory_bandwidth,
                                              block_size=cfg.substeps)
        rise_gains, pd_gains = self.robot.default_gains(cfg.armature)
        if cfg.inner_loop == "rise":
            self.inner_loop = RiseController(cfg.rise_gains or rise_gains, cfg.physics_dt, self.torque_limits)
        else:
            self.inner_loop = PDController(cfg.pd_gains or pd_gains, cfg.physics_dt, self.torque_limits)

        # The goal is not in "observation": HER relabels desired_goal only, and a copy of the
        # goal elsewhere would contradict the relabelled one.
        self.observation_layout = {"q": slice(0, n), "dq": slice(n, 2 * n)}
        start = 2 * n
        for name, sensor in self.sensors.items():
            self.observation_layout[name] = slice(start, start + sensor.space.shape[0])
            start += sensor.space.shape[0]
        reach = cfg.workspace_radius + 0.5
        self._dq_bound = 2.0 * self.velocity_limits
        spaces_ = [sensor.space for sensor in self.sensors.values()]
        low = np.concatenate([self.kinematic_model.joint_lower, -self._dq_bound, *(s.low for s in spaces_)])
        high = np.concatenate([self.kinematic_model.joint_upper, self._dq_bound, *(s.high for s in spaces_)])
        self._obs_low, self._obs_high = low.astype(np.float32), high.astype(np.float32)
        position = spaces.Box((self.workspace_center - reach).astype(np.float32),
                              (self.workspace_center + reach).astype(np.float32), dtype=np.float32)
        self._position_space = position
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(self._obs_low, self._obs_high, dtype=np.float32),
            "achieved_goal": position,
            "desired_goal": position,
        })
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)

        margin = JOINT_LIMIT_MARGIN
        self._q_lower = self.kinematic_model.joint_lower + margin
        self._q_upper = self.kinematic_model.joint_upper - margin
        if cfg.control_mode == "velocity":
            self.actuation = VelocityControl(self.inner_loop, self.trajectory, self.velocity_limits,
                                             self._q_lower, self._q_upper, cfg.physics_dt)
        else:
            self.actuation = TorqueControl(self.torque_limits, cfg.torque_action_scale, cfg.gravity_compensation,
                                           cfg.substeps, cfg.control_dt)
        # Precomputed for the hot path.
        self._action_shape = self.action_space.shape
        self._unstable_speed = cfg.unstable_velocity_factor * self.velocity_limits
        self._violation_lower = self.kinematic_model.joint_lower + _JOINT_MARGIN
        self._violation_upper = self.kinematic_model.joint_upper - _JOINT_MARGIN
        self._solid_world = cfg.solid_world
        self._goal32 = np.zeros(3, dtype=np.float32)
        self._previous_achieved_goal = np.zeros(3, dtype=np.float32)
        self.scene: Scene | None = None
        self.dynamics: DynamicsParameters | None = None
        self._q = np.zeros(n)
        self._dq = np.zeros(n)
        self._readings = {name: sensor.space.high.astype(np.float64) for name, sensor in self.sensors.items()}
        self._x_points = np.zeros((cfg.n_sensors, 3))  # detection points x_i of the stored state (1)
        self._rotations = np.zeros((cfg.n_sensors, 3, 3))  # and their frames' world rotations
        self._renderer = SceneRenderer(self.sim.client, self.workspace_center) if render_mode else None
        self._closed = False

    # ----------------------------------------------------------------- episode start
    def _draw_dynamics(self) -> DynamicsParameters:
        """Returns this episode's dynamics: nominal values, or a draw from the configured ranges."""
        cfg, n, rng = self.config, self.robot.n_joints, self.np_random
        if not cfg.randomize_dynamics:
            return DynamicsParameters(np.ones(n), np.ones(n), np.full(n, cfg.joint_damping_range[0]),
                                      np.full(n, cfg.joint_friction_range[0]), cfg.payload_mass_range[0])
        return DynamicsParameters(
            mass_scale=rng.uniform(*cfg.mass_scale_range, size=n),
            inertia_scale=rng.uniform(*cfg.inertia_scale_range, size=n),
            joint_damping=rng.uniform(*cfg.joint_damping_range, size=n),
            joint_friction=rng.uniform(*cfg.joint_friction_range, size=n),
            payload_mass=float(rng.uniform(*cfg.payload_mass_range)),
        )

    def _scene_from_options(self, options: dict) -> Scene:
        """Returns a scene given explicitly in ``options`` (checked by ``check_reset_options``)."""
        q_start = np.asarray(options.get("q_start", self.robot.home), dtype=np.float64)
        goal = np.asarray(options["goal"], dtype=np.float64)
        if np.linalg.norm(goal - self.workspace_center) > self.config.workspace_radius:
            raise ValueError(f"options['goal'] must lie inside the workspace sphere (|goal - x_w| <= workspace_radius = "
                             f"{self.config.workspace_radius}), got {goal.tolist()}")
        obstacles = list(options.get("obstacles", []))
        self.sim.add_obstacles(obstacles)
        self.sim.reset_joints(q_start)
        return Scene(obstacles, q_start, goal, q_start)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Returns (observation, info) of a new episode; ``options`` may fix "goal", "q_start", "obstacles".

        Raises ValueError naming the key for unknown or inconsistent options, RuntimeError once closed.
        """
        if self._closed:
            raise RuntimeError(self._closed_message("reset"))
        options = check_reset_options(options, self.kinematic_model.joint_lower,
                                      self.kinematic_model.joint_upper)
        super().reset(seed=seed)
        if self._renderer is not None:
            self._renderer.clear()
        self.sim.build([])
        if options is not None:
            self.scene = self._scene_from_options(options)
        else:
            self.scene = sample_scene(self.np_random, self.config, self.kinematic_model, self.sim,
                                      self.workspace_center, self.sim.collision_checker)
        self.dynamics = self._draw_dynamics()
        self.sim.apply_dynamics(self.dynamics)
        self.sensing_world.set_obstacles(self.scene.obstacles)
        q0 = self.scene.q_start
        self._goal32 = self.scene.goal.astype(np.float32)
        self.sim.reset_joints(q0)
        self.actuation.reset(q0)
        cfg = self.config
        if cfg.control_mode == "velocity":
            if cfg.gravity_warm_start and isinstance(self.inner_loop, RiseController):
                self.inner_loop.preload(self.sim.gravity_torque())
            hold = np.zeros_like(q0)
            for _ in range(int(round(cfg.settle_time * cfg.control_frequency))):
                self.actuation.run(self.sim, hold)
        self._q, self._dq = self.sim.joint_state()
        self._sense()
        info = {
            "dynamics": self.dynamics.as_dict(),
            "obstacles": [ob.as_dict() for ob in self.scene.obstacles],
            "settle_error": float(np.abs(q0 - self._q).max()),
            "goal": self.scene.goal.copy(),
        }
        obs = self._observation()
        self._previous_achieved_goal = obs["achieved_goal"]
        return obs, info

    # ----------------------------------------------------------------- stepping
    def step(self, action):
        """Returns (observation, reward, terminated, truncated, info) after one control period."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self._action_shape:
            raise ValueError(f"action must have shape {self._action_shape}, got {action.shape}")
        if not np.isfinite(action).all():
            raise ValueError(f"action must be finite (no NaN or inf), got {action}")
        if self.scene is None:
            raise RuntimeError(self._closed_message("step") if self._closed else "call reset() before step()")
        cfg = self.config
        stats = self.actuation.run(self.sim, clip(action, -1.0, 1.0))
        q, dq = self.sim.joint_state()
        tracking_error = 0.0 if stats.q_d is None else float(np.abs(stats.q_d - q).max())
        # NaN or inf fail both comparisons.
        unstable = not (np.isfinite(q).all() and (np.abs(dq) <= self._unstable_speed).all())
        if not unstable:
            self._q, self._dq = q, dq
            self._sense()
        info = self._metrics(stats.contact, self.sim.solid_contacts(q) if self._solid_world else 0)
        info.update(tracking_error=tracking_error, torque_saturation=stats.torque_saturation,
                    control_effort=stats.control_effort, squared_tracking_error=stats.squared_tracking_error,
                    sim_unstable=unstable, too_fast=bool(unstable or (np.abs(dq) > self.velocity_limits).any()))
        info[PREVIOUS_GOAL_KEY] = self._previous_achieved_goal
        obs = self._observation()
        self._previous_achieved_goal = obs["achieved_goal"]
        reward = self._step_reward(obs, info)
        terminated = bool(info["is_success"] or (info["collision"] and cfg.terminate_on_collision)
                          or (info["boundary_violation"] and cfg.terminate_on_boundary))
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, unstable, info

    # ----------------------------------------------------------------- sensing, metrics, reward
    def _sense(self) -> None:
        """Reads every sensor at the detection points of the current configuration and stores the readings."""
        self._x_points, _, self._rotations = self.kinematic_model.points_and_jacobians(self._q)
        for name, sensor in self.sensors.items():
            self._readings[name] = sensor.read(self._x_points, self._rotations, self.np_random)

    def _observation(self) -> dict[str, np.ndarray]:
        """Returns the observation dict of the stored state (float32, clipped into the space)."""
        x_e = self._x_points[-1]
        position = self._position_space
        flat = np.concatenate([self._q, self._dq, *self._readings.values()])
        return {
            "observation": clip(flat.astype(np.float32), self._obs_low, self._obs_high),
            "achieved_goal": clip(x_e.astype(np.float32), position.low, position.high),
            "desired_goal": self._goal32.copy(),
        }

    def _metrics(self, contact: bool, solid: int = 0) -> dict[str, Any]:
        """Returns the ground-truth metrics of the current state for ``info``: ``contact`` with an obstacle in some
        physics step, ``solid`` the floor and self contacts at the step's end (``nav_gym.sim.collision``, v2)."""
        cfg = self.config
        x_points = self._x_points
        to_goal = x_points[-1] - self.scene.goal
        distance = math.sqrt(to_goal @ to_goal)  # = np.linalg.norm of a vector, bit for bit
        if not self.scene.obstacles:
            clearance = _CLEARANCE_CAP
        elif cfg.clearance_metric:
            clearance = self.sim.min_clearance(_CLEARANCE_CAP)
        else:  # not computed: collision then comes from the contacts alone
            clearance = math.nan
        offsets = x_points - self.workspace_center
        radii = np.sqrt(np.add.reduce(offsets * offsets, axis=1))  # = np.linalg.norm(offsets, axis=1)
        q = self._q
        obstacle = bool(contact or clearance < 0.0)
        metrics = {
            "is_success": bool(distance <= cfg.goal_tolerance and not (contact or solid)),
            "collision": obstacle or bool(solid),
            "min_clearance": clearance,
            "distance_to_goal": distance,
            "boundary_violation": bool(radii.max() > cfg.workspace_radius),
            "joint_limit_violation": bool(((q <= self._violation_lower) | (q >= self._violation_upper)).any()),
        }
        if self._solid_world:
            metrics.update(collision_obstacle=obstacle, collision_floor=bool(solid & FLOOR),
                           collision_self=bool(solid & SELF))
        return metrics

    def _step_reward(self, obs: dict, info: dict) -> float:
        """Returns the reward from the observation's (float32) goals, exactly as compute_reward sees
        them, and stores its terms in ``info["reward_terms"]``."""
        terms = step_reward_terms(self.config, obs["achieved_goal"], obs["desired_goal"], info[PREVIOUS_GOAL_KEY],
                                  info["collision"], info["boundary_violation"])
        info["reward_terms"] = terms
        return float(sum(terms.values()))

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray | float:
        """Returns the step reward for (batches of) goals (:func:`nav_gym.envs.reward.compute_reward`).

        ``info`` is one dict or a sequence/array of dicts (as HER passes them); the collision and
        boundary flags and the previous achieved goal are read from it.
        """
        return compute_reward(self.config, achieved_goal, desired_goal, info)

    # ----------------------------------------------------------------- rendering and cleanup
    def render(self):
        """Returns an RGB frame (H, W, 3) uint8 with "rgb_array" (TinyRenderer, headless); with
        "human" it updates the markers in the GUI (``nav_gym.sim.rendering``)."""
        if self._closed:
            raise RuntimeError(self._closed_message("render"))
        if self._renderer is None or self.scene is None:
            return None
        detected = [sensor.detected_points(self._x_points, self._rotations, self._readings[name])
                    for name, sensor in self.sensors.items()]
        self._renderer.update(self.scene.goal, np.concatenate([np.zeros((0, 3)), *detected]))
        return self._renderer.frame() if self.render_mode == "rgb_array" else None

    def _closed_message(self, method: str) -> str:
        """Returns the error message of ``method`` called on a closed environment."""
        return f"the environment is closed: {method}() needs a new one (gym.make again)"

    def close(self) -> None:
        """Releases both PyBullet clients; calling it twice is fine. Afterwards reset, step and render
        raise RuntimeError saying the environment is closed."""
        self._closed = True
        self.scene = None
        self.sim.close()
        self.sensing_world.close()
