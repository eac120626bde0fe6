"""Every setting of the environment, typed, with its default and its validation in one place.

``gym.make("NavGym/RedundantArmNav-v0", **kwargs)`` passes its keywords straight to
:class:`EnvConfig`; an unknown keyword is a ``TypeError`` and a bad value a ``ValueError`` that
names the field and what is allowed.

The numeric ranges are derived, not guessed (:mod:`nav_gym.control.stability` has the derivation):

* the inner loop (velocity mode) must be stable at the physics step for every dynamics draw:
  :func:`nav_gym.control.stability.inner_loop_margin` <= ``stability.MAX_MARGIN``, which bounds
  ``physics_frequency`` from below given the gains, the lowest mass / inertia scale and the
  highest joint damping;
* the trajectory generator (24) must resolve its corner frequency at the physics step,
  ``trajectory_bandwidth / physics_frequency <= pi``, with the leak as its slow pole,
  ``trajectory_eps <= trajectory_bandwidth``;
* a reset is bounded in time: its settle runs ``settle_time * physics_frequency`` physics
  steps, at most ``MAX_SETTLE_STEPS``; scene sampling is bounded by ``scenes.MAX_ATTEMPTS``;
* ``unstable_velocity_factor >= 1``: Sat (25) caps every command at the velocity limits, so a
  smaller factor would call a tracking arm unstable;
* observations, rewards and replay buffers are float32: the position space and the largest
  reward must be finite in float32, and ``sensor_noise_std <= sensor_range_max`` (wider noise
  carries no range and overflows the normalised reading).

Booleans are bools (a string such as "False" is a ValueError: it would be truthy);
:func:`parse_setting` turns command-line text into a typed value (``False``/``false``/``0``
are false).
"""

from __future__ import annotations

import dataclasses
import math

from nav_gym.control.stability import MAX_MARGIN, inner_loop_margin
from nav_gym.kinematics.model import SENSOR_LAYOUTS
from nav_gym.robots import ROBOTS, PDGains, RiseGains
from nav_gym.sensing.sensor import SENSOR_TYPES
from nav_gym.sim.scenes import SCENARIOS
from nav_gym.sim.simulation import FRICTION_MODELS
from nav_gym.validation import fraction, non_negative, number, positive, positive_int

__all__ = ["EnvConfig", "SCENARIOS", "CONTROL_MODES", "INNER_LOOPS", "REWARD_TYPES", "RENAMED_VALUES", "SENSOR_LAYOUTS",
           "MAX_SETTLE_STEPS", "BOOL_FIELDS", "parse_setting"]

CONTROL_MODES = ("velocity", "torque")
INNER_LOOPS = ("rise", "pd")
REWARD_TYPES = ("progress", "dense", "success")
RENAMED_VALUES = {("reward_type", "sparse"): "success"}
"""Values renamed since they were first accepted, (field, old value) -> new value: the old one is an
error that names the new one ("sparse" was both a scenario and a reward type)."""
FLOAT32_MAX = 3.4028234663852886e38
"""Observations, rewards and replay buffers are float32: every bound and reward must be finite in it."""
MAX_SETTLE_STEPS = 100_000
"""Most physics steps a reset's settle may take (settle_time * physics_frequency): about 2.5 s of
wall time at the 25 us a physics step costs on the reference machine; the default takes 1000."""
BOOL_FIELDS = ("randomize_dynamics", "terminate_on_collision", "terminate_on_boundary", "gravity_warm_start",
               "gravity_compensation", "clearance_metric", "floor_collision", "self_collision")
_TRUE_TEXT = ("true", "1", "yes", "on")
_FALSE_TEXT = ("false", "0", "no", "off")


def _is_number(value: object) -> bool:
    """Returns True for a finite real number that is not a bool (True would pass as 1)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _range(name: str, value: tuple[float, float], lowest: float = -math.inf) -> None:
    if (not isinstance(value, (tuple, list)) or len(value) != 2
            or not all(_is_number(v) for v in value)):
        raise ValueError(f"{name} must be a (low, high) pair of finite numbers, got {value!r}")
    if not lowest <= value[0] <= value[1]:
        raise ValueError(f"{name} must satisfy {lowest} <= low <= high, got {tuple(value)}")


def _choice(name: str, value: str, allowed) -> None:
    if isinstance(value, str) and (name, value) in RENAMED_VALUES:
        raise ValueError(f"{name}={value!r} is now {name}={RENAMED_VALUES[name, value]!r}")
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Settings of :class:`nav_gym.envs.env.RedundantArmNavEnv` (each field with its range: docs/environment.md,
    "Settings").

    Geometry follows the paper: r_s,min = ``sensor_range_min``, r_s,max = ``sensor_range_max``
    (7), r_w = ``workspace_radius`` and x_w = ``workspace_center`` (6); ``workspace_center=None``
    puts x_w at the robot's shoulder (its second joint at the zero pose).
    """

    robot: str = "kuka_iiwa"
    scenario: str = "sparse"
    control_mode: str = "velocity"
    inner_loop: str = "rise"
    # Sensors (Section II): which ones (nav_gym.sensing.sensor.SENSOR_TYPES), where, and their rays.
    sensors: tuple[str, ...] = ("ranges",)
    sensor_layout: str = "axis"
    n_sensors: int = 8
    rays_per_sensor: int = 32
    sensor_range_min: float = 0.10
    sensor_range_max: float = 0.35
    sensor_noise_std: float = 0.0
    sensor_dropout: float = 0.0
    # Workspace sphere (6).
    workspace_radius: float = 1.25
    workspace_center: tuple[float, float, float] | None = None
    # Rates, and the start of an episode (v0: 1000 Hz, 1 s settle from rest, no armature).
    control_frequency: float = 25.0
    physics_frequency: float = 500.0
    settle_time: float = 0.2
    gravity_warm_start: bool = True
    # Reflected rotor inertia (kg m^2) on every arm joint (nav_gym.robots.ARMATURE; nav_gym.sim.simulation).
    armature: float = 0.1
    # Coulomb joint friction: "smooth" (a torque, needs armature > 0) or "constraint" (v0: motors
    # solved by PyBullet, exact stiction, about half of a physics step's cost); nav_gym.sim.simulation.
    joint_friction_model: str = "smooth"
    # Torque mode: an action of 1 is this fraction of the torque limits (v0: 1.0), on top of the
    # arm's gravity torque if gravity_compensation (v0: False; nav_gym.control.modes.TorqueControl).
    torque_action_scale: float = 0.05
    gravity_compensation: bool = True
    # Trajectory generator (24): eps and wf (the paper's second kappa).
    trajectory_eps: float = 1e-3
    trajectory_bandwidth: float = 20.0
    rise_gains: RiseGains | None = None
    pd_gains: PDGains | None = None
    # Uncertain dynamics, drawn per episode.
    randomize_dynamics: bool = True
    mass_scale_range: tuple[float, float] = (0.8, 1.2)
    inertia_scale_range: tuple[float, float] = (0.8, 1.2)
    joint_damping_range: tuple[float, float] = (0.1, 0.7)
    joint_friction_range: tuple[float, float] = (0.0, 0.3)
    payload_mass_range: tuple[float, float] = (0.0, 1.0)
    # Reward and episode end (nav_gym.envs.env.RedundantArmNavEnv.reward_terms; the progress reward's
    # argument against ending an episode early is in nav_gym.envs.reward).
    reward_type: str = "progress"
    progress_weight: float = 10.0
    distance_weight: float = 1.0
    success_reward: float = 10.0
    collision_penalty: float = 30.0
    boundary_penalty: float = 40.0
    goal_tolerance: float = 0.01
    terminate_on_collision: bool = True
    terminate_on_boundary: bool = True
    # info["min_clearance"] (a getClosestPoints query per step, about 10 % of a step): False skips
    # it (NaN in info; collision from the contact points alone), e.g. for training.
    clearance_metric: bool = True
    # Simulator blow-up guard: |dq| above this multiple of the velocity limits is unstable.
    unstable_velocity_factor: float = 10.0
    # A solid floor and a solid arm (v2; v0 and v1: False, where the floor is drawn only and links pass
    # through each other): contact with the plane z = 0, or between two links outside the robot's
    # allowed-collision matrix, is a collision (info["collision_floor"], info["collision_self"]), and the
    # reset's start and goal configurations keep clear of both (nav_gym.sim.collision, nav_gym.sim.scenes).
    floor_collision: bool = True
    self_collision: bool = True

    def __post_init__(self) -> None:
        _choice("robot", self.robot, tuple(sorted(ROBOTS)))
        _choice("scenario", self.scenario, SCENARIOS)
        _choice("control_mode", self.control_mode, CONTROL_MODES)
        _choice("inner_loop", self.inner_loop, INNER_LOOPS)
        _choice("reward_type", self.reward_type, REWARD_TYPES)
        if (not isinstance(self.sensors, (tuple, list)) or not all(isinstance(v, str) for v in self.sensors)
                or len(set(self.sensors)) != len(self.sensors)):
            raise ValueError(f"sensors must be a tuple of distinct names from {list(SENSOR_TYPES)}, "
                             f"got {self.sensors!r}")
        for name in self.sensors:
            _choice("sensors entries", name, SENSOR_TYPES)
        _choice("sensor_layout", self.sensor_layout, SENSOR_LAYOUTS)
        if self.sensor_layout == "surface" and isinstance(self.n_sensors, int) and self.n_sensors < 2:
            raise ValueError(f"n_sensors must be >= 2 with sensor_layout='surface' (x_e and one surface point), "
                             f"got {self.n_sensors}")
        for name in ("n_sensors", "rays_per_sensor"):
            positive_int(name, getattr(self, name))
        if self.n_sensors * self.rays_per_sensor > 100_000:
            raise ValueError("n_sensors * rays_per_sensor must be <= 100000, got "
                             f"{self.n_sensors * self.rays_per_sensor}")
        non_negative("sensor_range_min", self.sensor_range_min)
        positive("sensor_range_max", self.sensor_range_max)
        if self.sensor_range_min >= self.sensor_range_max:
            raise ValueError("sensor_range_min must be < sensor_range_max (r_s,min < r_s,max), got "
                             f"{self.sensor_range_min} >= {self.sensor_range_max}")
        positive("workspace_radius", self.workspace_radius)
        if self.workspace_radius <= self.sensor_range_max:
            raise ValueError("workspace_radius must be > sensor_range_max (r_w > r_s,max, eq. 6), got "
                             f"{self.workspace_radius} <= {self.sensor_range_max}")
        if self.workspace_center is not None and (
                not isinstance(self.workspace_center, (tuple, list)) or len(self.workspace_center) != 3
                or not all(_is_number(v) for v in self.workspace_center)):
            raise ValueError(f"workspace_center must be None or 3 finite numbers, got {self.workspace_center!r}")
        non_negative("sensor_noise_std", self.sensor_noise_std)
        if self.sensor_noise_std > self.sensor_range_max:
            raise ValueError("sensor_noise_std must be <= sensor_range_max (a noise wider than the ray carries no "
                             f"range and overflows the normalised reading), got {self.sensor_noise_std} > "
                             f"{self.sensor_range_max}")
        centre = max((abs(v) for v in self.workspace_center), default=0.0) if self.workspace_center else 0.0
        if centre + self.workspace_radius + 0.5 >= FLOAT32_MAX:
            raise ValueError("workspace_center and workspace_radius must keep the float32 position space finite, "
                             f"got |x_w| {centre} and r_w {self.workspace_radius}")
        number("sensor_dropout", self.sensor_dropout, at_least=0, below=1)
        positive("control_frequency", self.control_frequency)
        positive("physics_frequency", self.physics_frequency)
        ratio = self.physics_frequency / self.control_frequency
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError("physics_frequency must be a whole multiple (>= 1) of control_frequency, got "
                             f"{self.physics_frequency} / {self.control_frequency} = {ratio}")
        non_negative("settle_time", self.settle_time)
        non_negative("armature", self.armature)
        _choice("joint_friction_model", self.joint_friction_model, FRICTION_MODELS)
        if self.joint_friction_model == "smooth" and self.armature == 0:
            raise ValueError("joint_friction_model='smooth' needs armature > 0 (its stability rests on the "
                             "armature); use joint_friction_model='constraint' with armature=0")
        fraction("torque_action_scale", self.torque_action_scale)  # of the torque limits
        if self.settle_time * self.physics_frequency > MAX_SETTLE_STEPS:
            raise ValueError(f"settle_time * physics_frequency must be <= {MAX_SETTLE_STEPS} physics steps (a reset "
                             f"bounded in time), got {self.settle_time} s * {self.physics_frequency} Hz")
        non_negative("trajectory_eps", self.trajectory_eps)
        positive("trajectory_bandwidth", self.trajectory_bandwidth)
        if self.trajectory_bandwidth / self.physics_frequency > math.pi:
            raise ValueError("trajectory_bandwidth must be <= pi * physics_frequency (the generator (24) resolved "
                             f"at the physics step), got {self.trajectory_bandwidth} rad/s at "
                             f"{self.physics_frequency} Hz")
        if self.trajectory_eps > self.trajectory_bandwidth:
            raise ValueError("trajectory_eps must be <= trajectory_bandwidth (the leak is the slow pole of (24)), "
                             f"got {self.trajectory_eps} > {self.trajectory_bandwidth}")
        for name in BOOL_FIELDS:
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool (True or False), got {getattr(self, name)!r}")
        _range("mass_scale_range", self.mass_scale_range, lowest=1e-3)
        _range("inertia_scale_range", self.inertia_scale_range, lowest=1e-3)
        _range("joint_damping_range", self.joint_damping_range, lowest=0.0)
        _range("joint_friction_range", self.joint_friction_range, lowest=0.0)
        _range("payload_mass_range", self.payload_mass_range, lowest=0.0)
        for name in ("progress_weight", "distance_weight", "success_reward", "collision_penalty", "boundary_penalty"):
            non_negative(name, getattr(self, name))
        if self.reward_type == "progress":
            progress = self.progress_weight * self.max_goal_distance
            # A boundary exit can coincide with x_e on the goal (another detection point outside): it
            # must outweigh the success bonus too; success is impossible in contact.
            for name, ends, bound, formula in (
                    ("collision_penalty", self.terminate_on_collision, progress,
                     "progress_weight * 2 * workspace_radius"),
                    ("boundary_penalty", self.terminate_on_boundary, progress + self.success_reward,
                     "progress_weight * 2 * workspace_radius + success_reward")):
                if ends and not getattr(self, name) > bound:
                    raise ValueError(
                        f"{name} must be > {formula} = {bound:g} with the progress reward when that event ends "
                        f"the episode (else ending it early can pay, see nav_gym.envs.reward), got {getattr(self, name)!r}")
        # |reward| <= the distance or progress weight * (largest distance in the position space) + the three bonuses.
        weight = max(self.distance_weight, self.progress_weight)
        largest = weight * 2.0 * math.sqrt(3.0) * (self.workspace_radius + 0.5 + centre) + \
            self.success_reward + self.collision_penalty + self.boundary_penalty
        if largest >= FLOAT32_MAX:
            raise ValueError("distance_weight, progress_weight, success_reward, collision_penalty and boundary_penalty "
                             "must keep the "
                             f"reward finite in float32 (|reward| up to {largest:.3g})")
        positive("goal_tolerance", self.goal_tolerance)
        positive("unstable_velocity_factor", self.unstable_velocity_factor)
        if self.unstable_velocity_factor < 1.0:
            raise ValueError("unstable_velocity_factor must be >= 1 (Sat (25) commands up to 1 x the velocity "
                             f"limits), got {self.unstable_velocity_factor}")
        n = ROBOTS[self.robot].n_joints
        if self.rise_gains is not None:
            if not isinstance(self.rise_gains, RiseGains):
                raise ValueError(f"rise_gains must be a nav_gym.robots.RiseGains or None, got {self.rise_gains!r}")
            for field in ("k_c", "lambda_", "torque_scale"):
                if len(getattr(self.rise_gains, field)) != n:
                    raise ValueError(f"rise_gains.{field} must have {n} entries (one per joint)")
        if self.pd_gains is not None:
            if not isinstance(self.pd_gains, PDGains):
                raise ValueError(f"pd_gains must be a nav_gym.robots.PDGains or None, got {self.pd_gains!r}")
            for field in ("kp", "kd"):
                if len(getattr(self.pd_gains, field)) != n:
                    raise ValueError(f"pd_gains.{field} must have {n} entries (one per joint)")
        if self.control_mode == "velocity":
            self._check_inner_loop_stability()

    def _check_inner_loop_stability(self) -> None:
        """Raises ValueError unless the inner loop is stable at physics_dt for every dynamics draw
        (condition (S) of :mod:`nav_gym.control.stability`)."""
        if self.randomize_dynamics:
            scale = min(self.mass_scale_range[0], self.inertia_scale_range[0])
            damping = self.joint_damping_range[1]
        else:
            scale, damping = 1.0, self.joint_damping_range[0]
        gains = self.rise_gains if self.inner_loop == "rise" else self.pd_gains
        margin = inner_loop_margin(self.robot, self.inner_loop, gains, self.physics_dt, scale, damping,
                                   float(self.armature))
        if margin > MAX_MARGIN:
            lowest = self.physics_frequency * margin / MAX_MARGIN
            raise ValueError(
                f"physics_frequency {self.physics_frequency} Hz is too low for the {self.inner_loop} inner loop of "
                f"{self.robot}: stability margin {margin:.2f} > {MAX_MARGIN} (nav_gym.control.stability) with masses and "
                f"inertias down to {scale} x nominal (mass_scale_range, inertia_scale_range) and joint damping up "
                f"to {damping} (joint_damping_range); raise physics_frequency above about {lowest:.0f} Hz, or "
                "narrow those ranges, or lower the gains")

    @property
    def solid_world(self) -> bool:
        """Returns True if the floor or the arm itself counts as a collision (v2): ``info`` then tells the
        kinds apart (``collision_obstacle``, ``collision_floor``, ``collision_self``)."""
        return self.floor_collision or self.self_collision

    @property
    def max_goal_distance(self) -> float:
        """Returns the largest |x_e - x*| (m) while x_e and x* are inside the workspace sphere: 2 r_w."""
        return 2.0 * self.workspace_radius

    @property
    def substeps(self) -> int:
        """Returns the number of physics steps per control step."""
        return int(round(self.physics_frequency / self.control_frequency))

    @property
    def control_dt(self) -> float:
        """Returns the control period (s)."""
        return 1.0 / self.control_frequency

    @property
    def physics_dt(self) -> float:
        """Returns the physics step (s)."""
        return 1.0 / self.physics_frequency


def parse_setting(key: str, text: str) -> object:
    """Returns the typed value of a command-line setting ``key=text``: JSON if it parses, else a Python literal
    (``(0.4, 1.2)``, ``None``), else the text; lists become tuples, so a pair is ``[0.4,1.2]`` or ``(0.4,1.2)``.
    A bool field (BOOL_FIELDS) takes true/false/1/0/yes/no/on/off in any case.

    Raises ValueError naming ``key`` for a bool field given anything else.
    """
    import ast
    import json

    if key in BOOL_FIELDS:
        lowered = str(text).strip().lower()
        if lowered in _TRUE_TEXT:
            return True
        if lowered in _FALSE_TEXT:
            return False
        raise ValueError(f"{key} must be true or false (also True/False, 1/0, yes/no, on/off), got {text!r}")
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        try:
            value = ast.literal_eval(text.strip())
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
            return text
    return tuple(value) if isinstance(value, list) else value
