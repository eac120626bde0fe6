"""Scenario generators: obstacles, start configuration and goal of an episode, from a seeded rng.

All randomness comes from the generator passed in (the environment's ``np_random``). Every
scene returned is feasible at the start, checked against the simulator's true geometry:
the arm at q(0) is at least ``START_CLEARANCE`` from every obstacle, the goal is at least
r_s,min + ``GOAL_MARGIN`` from every obstacle surface, and the goal is reachable: damped
least-squares IK finds a configuration within the joint limits that puts the end-effector on
the goal with the arm clear of every obstacle (``q_goal`` in the scene is that witness; it is
not given to policies). Where the floor and the arm itself are solid (v2: ``floor_collision``,
``self_collision``), q(0) and the goal witness also keep ``CONTACT_CLEARANCE`` from the floor and
between links outside the allowed-collision matrix (:class:`nav_gym.sim.collision.CollisionChecker`),
and the witness is one the oracle planner may aim at: ``CONTACT_CLEARANCE`` from the obstacles
too, and every joint ``GOAL_JOINT_MARGIN`` inside its limits (``SceneContext.reach``).

Scenarios are registered by name in ``SCENARIOS``, the one mapping that ``EnvConfig`` validates
``scenario`` against and :func:`sample_scene` draws from (``tests/test_scenes.py`` iterates over it).
A new scenario is one generator function decorated with ``@scenario("name")`` (in this file, or in
any module imported before the environment is made; ``docs/extending.md``). A generator receives
the :class:`SceneContext`, the episode's rng and the drawn start q(0), and returns (obstacles, goal)
or (obstacles, None) to reject the draw; :func:`sample_scene` checks every feasibility condition
below, so a generator need not. The built-in ones, in their registration order (the order of
"all" in evaluations and reports):

* ``empty``: no obstacles (the paper's Theorem 1 case).
* ``sparse``: RMP2's PyBullet protocol: 3 spheres of radius 0.05-0.10 m; obstacle centres and
  goals in a half-torus in front of the arm (major radius 0.5 m, minor 0.3 m, around the
  vertical axis through the base at shoulder height); goal >= 0.5 m from the start
  end-effector; start clearance >= 0.1 m.
* ``cluttered``: 8-12 spheres and boxes in the same half-torus, 3-4 of them within 0.1 m of
  the straight segment from the start end-effector to the goal.
* ``shelf``: an open-fronted shelf box with the goal inside it, standing 0.7-1.2 rad of base
  yaw to one side of the start with its front turned away from the start, so that the
  straight line to the goal runs into its back or side wall: the case where navigation
  functions get caught.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from nav_gym.sim.obstacles import Obstacle, box, distance_to_point, sphere

if TYPE_CHECKING:  # config reads SCENARIOS from here, so this module must not import it
    from nav_gym.envs.config import EnvConfig
    from nav_gym.sim.collision import CollisionChecker
    from nav_gym.kinematics.model import KinematicModel
    from nav_gym.sim.simulation import Simulation

__all__ = ["Scene", "SceneContext", "SCENARIOS", "scenario", "sample_scene", "TORUS_MAJOR_RADIUS",
           "TORUS_MINOR_RADIUS", "START_CLEARANCE"]

TORUS_MAJOR_RADIUS = 0.5
TORUS_MINOR_RADIUS = 0.3
START_CLEARANCE = 0.1
CONTACT_CLEARANCE = 0.01  # m: v2's q(0) and goal witness from the floor and between non-ACM links (witness: obstacles too)
GOAL_JOINT_MARGIN = 0.02  # rad: v2's goal witness inside the joint limits (nav_gym.control_modes.JOINT_LIMIT_MARGIN)
GOAL_MARGIN = 0.03
MIN_GOAL_DISTANCE = 0.5
START_NOISE = 0.3  # rad, uniform noise on the robot's home pose
ARM_RADIUS = 0.08  # conservative link radius for the analytic pre-check (m)
MAX_ATTEMPTS = 500


@dataclasses.dataclass(frozen=True)
class Scene:
    """One episode's world: obstacles, start configuration q(0), goal x*, and an IK witness q_goal."""

    obstacles: list[Obstacle]
    q_start: np.ndarray
    goal: np.ndarray
    q_goal: np.ndarray


class SceneContext:
    """What the generators share: config, kinematic model, the simulator, and the torus centre (the
    workspace centre x_w of (6), by default the shoulder)."""

    def __init__(self, config: EnvConfig, kinematics: KinematicModel, sim: Simulation,
                 workspace_center: np.ndarray, checker: CollisionChecker | None = None) -> None:
        self.config = config
        self.checker = checker
        self.kinematics = kinematics
        self.sim = sim
        self.torus_center = workspace_center
        self.home = np.asarray(kinematics.robot.home, dtype=np.float64)

    def sample_start(self, rng: np.random.Generator, base_yaw: float | None = None) -> np.ndarray:
        """Returns q(0): the home pose with uniform noise, within the joint limits."""
        q = self.home + rng.uniform(-START_NOISE, START_NOISE, size=self.home.shape)
        if base_yaw is not None:
            q[0] = base_yaw
        margin = 0.05
        return np.clip(q, self.kinematics.joint_lower + margin, self.kinematics.joint_upper - margin)

    def sample_torus(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """Returns ``count`` points uniform in the front half-torus (volume-uniform in the disc)."""
        azimuth = rng.uniform(-np.pi / 2, np.pi / 2, size=count)
        r = TORUS_MINOR_RADIUS * np.sqrt(rng.random(count))
        psi = rng.uniform(0.0, 2.0 * np.pi, size=count)
        radial = TORUS_MAJOR_RADIUS + r * np.cos(psi)
        return self.torus_center + np.stack(
            [radial * np.cos(azimuth), radial * np.sin(azimuth), r * np.sin(psi)], axis=1)

    def skeleton(self, q: np.ndarray, per_segment: int = 6) -> np.ndarray:
        """Returns points along the arm's joint-origin polyline at q (for the analytic pre-check)."""
        _, origins = self.kinematics.frames(q)
        knots = np.vstack([origins, self.kinematics.end_effector(q)])
        t = np.linspace(0.0, 1.0, per_segment, endpoint=False)[:, None, None]
        return (knots[:-1][None] + t * np.diff(knots, axis=0)[None]).reshape(-1, 3)

    def clear_of_floor_and_self(self, q: np.ndarray) -> bool:
        """Returns True if q keeps ``CONTACT_CLEARANCE`` from the floor and between non-ACM links (always
        True where neither is solid)."""
        return self.checker is None or self.checker.is_clear(q, 0.0, CONTACT_CLEARANCE, CONTACT_CLEARANCE)

    def reach(self, goal: np.ndarray, seeds: list[np.ndarray]) -> np.ndarray | None:
        """Returns an IK configuration that reaches ``goal`` within 2 mm with the arm clear of the
        obstacles now in the simulator (true geometry), or None.

        Where the floor and the arm are solid (v2) the witness must also be one the arm can hold and
        the oracle may aim at: every joint ``GOAL_JOINT_MARGIN`` inside its limits (the band the
        actuation keeps q_d in) and ``CONTACT_CLEARANCE`` from the obstacles, the floor and itself;
        v0 and v1 ask for more than 5 mm from the obstacles only."""
        solid = self.checker is not None
        for seed in seeds:
            q, residual = self.kinematics.inverse_kinematics(goal, seed, iterations=150)
            if residual < 2e-3:
                if solid and ((q < self.kinematics.joint_lower + GOAL_JOINT_MARGIN).any()
                              or (q > self.kinematics.joint_upper - GOAL_JOINT_MARGIN).any()):
                    continue
                self.sim.reset_joints(q)
                if not self.sim.obstacle_ids:
                    clear = True
                elif solid:
                    clear = self.sim.min_clearance(0.05) >= CONTACT_CLEARANCE
                else:
                    clear = self.sim.min_clearance(0.05) > 0.005
                if clear and self.clear_of_floor_and_self(q):
                    return q
        return None


    def goal_in_torus(self, rng: np.random.Generator, q_start: np.ndarray) -> np.ndarray | None:
        """Returns the first of 32 half-torus points at least ``MIN_GOAL_DISTANCE`` from x_e at q(0), or None."""
        x_start = self.kinematics.end_effector(q_start)
        for goal in self.sample_torus(rng, 32):
            if np.linalg.norm(goal - x_start) >= MIN_GOAL_DISTANCE:
                return goal
        return None


Draw = tuple[list[Obstacle], "np.ndarray | None"]
"""What a scenario returns: (obstacles, goal x*, or None to reject the draw)."""

Generator = Callable[[SceneContext, np.random.Generator, np.ndarray], Draw]
"""A scenario: (context, rng, q(0)) -> Draw."""

SCENARIOS: dict[str, Generator] = {}
"""Scenario name -> generator, in registration order: the one registry of scenarios."""


def scenario(name: str) -> Callable[[Generator], Generator]:
    """Returns a decorator that registers a generator as scenario ``name`` (ValueError if taken)."""
    def register(generate: Generator) -> Generator:
        if not isinstance(name, str) or not name or name in SCENARIOS:
            raise ValueError(f"scenario name must be a new non-empty string, got {name!r} "
                             f"(registered: {list(SCENARIOS)})")
        SCENARIOS[name] = generate
        return generate
    return register


@scenario("empty")
def _empty(ctx: SceneContext, rng: np.random.Generator, q_start: np.ndarray) -> Draw:
    return [], ctx.goal_in_torus(rng, q_start)


@scenario("sparse")
def _sparse(ctx: SceneContext, rng: np.random.Generator, q_start: np.ndarray) -> Draw:
    goal = ctx.goal_in_torus(rng, q_start)
    centres = ctx.sample_torus(rng, 3)
    radii = rng.uniform(0.05, 0.10, size=3)
    return [sphere(c, r) for c, r in zip(centres, radii)], goal


def _random_primitive(rng: np.random.Generator, centre: np.ndarray) -> Obstacle:
    if rng.random() < 0.5:
        return sphere(centre, rng.uniform(0.04, 0.08))
    return box(centre, rng.uniform(0.03, 0.07, size=3), yaw=rng.uniform(-np.pi, np.pi))


@scenario("cluttered")
def _cluttered(ctx: SceneContext, rng: np.random.Generator, q_start: np.ndarray) -> Draw:
    goal = ctx.goal_in_torus(rng, q_start)
    if goal is None:
        return [], None
    x_start = ctx.kinematics.end_effector(q_start)
    count = int(rng.integers(8, 13))
    on_path = int(rng.integers(3, 5))
    start_points = ctx.skeleton(q_start)
    obstacles: list[Obstacle] = []
    direction = goal - x_start
    for k in range(count):
        for _ in range(30):
            if k < on_path:
                offset = rng.normal(size=3)
                offset -= offset @ direction / (direction @ direction) * direction
                offset *= rng.uniform(0.0, 0.1) / max(np.linalg.norm(offset), 1e-9)
                centre = x_start + rng.uniform(0.3, 0.7) * direction + offset
            else:
                centre = ctx.sample_torus(rng, 1)[0]
            candidate = _random_primitive(rng, centre)
            if (distance_to_point([candidate], goal)[0] >= ctx.config.sensor_range_min + GOAL_MARGIN
                    and distance_to_point([candidate], start_points).min() >= START_CLEARANCE + ARM_RADIUS):
                obstacles.append(candidate)
                break
    return obstacles, goal


@scenario("shelf")
def _shelf(ctx: SceneContext, rng: np.random.Generator, q_start: np.ndarray) -> Draw:
    # The shelf stands 0.7-1.2 rad of base yaw to one side of the start, its open front turned
    # 0.5-0.9 rad away from the start side: the straight line from the start end-effector to
    # the goal runs into its back or side wall.
    side = rng.choice([-1.0, 1.0])
    azimuth = float(q_start[0] + side * rng.uniform(0.7, 1.2))
    facing = azimuth - side * rng.uniform(0.5, 0.9)  # direction from the open front into the shelf
    distance = rng.uniform(0.40, 0.50)  # of the open front's centre from the base axis
    depth, half_w, half_h, t = 0.32, 0.20, 0.20, 0.01
    height = ctx.torus_center[2] + rng.uniform(-0.1, 0.1)
    front = np.array([distance * np.cos(azimuth), distance * np.sin(azimuth)])
    c, s = np.cos(facing), np.sin(facing)

    def world(u: float, v: float, z: float) -> np.ndarray:
        return np.array([front[0] + c * u - s * v, front[1] + s * u + c * v, z])

    mid = depth / 2
    walls = [
        box(world(depth + t, 0.0, height), (t, half_w + 2 * t, half_h + 2 * t), facing),
        box(world(mid, 0.0, height + half_h + t), (mid, half_w + 2 * t, t), facing),
        box(world(mid, 0.0, height - half_h - t), (mid, half_w + 2 * t, t), facing),
        box(world(mid, half_w + t, height), (mid, t, half_h), facing),
        box(world(mid, -half_w - t, height), (mid, t, half_h), facing),
    ]
    goal = world(rng.uniform(0.12, 0.16), rng.uniform(-0.03, 0.03), height + rng.uniform(-0.03, 0.03))
    return walls, goal


def sample_scene(rng: np.random.Generator, config: EnvConfig, kinematics: KinematicModel,
                 sim: Simulation, workspace_center: np.ndarray, checker: CollisionChecker | None = None) -> Scene:
    """Returns a feasible scene for ``config.scenario`` (``SCENARIOS``) around ``workspace_center`` x_w,
    the centre of the scenarios' half-torus; ``sim`` must hold the robot and no obstacles; ``checker``
    (v2) holds the robot and the floor, and checks q(0) and the goal witness against both.

    Leaves the accepted obstacles in ``sim``. Raises RuntimeError if no feasible scene is found
    in ``MAX_ATTEMPTS`` draws (which does not happen at the default settings).
    """
    ctx = SceneContext(config, kinematics, sim, workspace_center, checker)
    generate = SCENARIOS[config.scenario]
    margin = config.sensor_range_min + GOAL_MARGIN
    for _ in range(MAX_ATTEMPTS):
        q_start = ctx.sample_start(rng)
        if ctx.skeleton(q_start)[:, 2].min() < 0.05:  # keep the arm above the floor plane z = 0
            continue
        if not ctx.clear_of_floor_and_self(q_start):
            continue
        obstacles, goal = generate(ctx, rng, q_start)
        if goal is None or np.linalg.norm(goal - kinematics.end_effector(q_start)) < MIN_GOAL_DISTANCE:
            continue
        if obstacles and distance_to_point(obstacles, goal)[0] < margin:
            continue
        sim.add_obstacles(obstacles)
        sim.reset_joints(q_start)
        if sim.obstacle_ids and sim.min_clearance(START_CLEARANCE + 0.05) < START_CLEARANCE:
            sim.remove_obstacles()
            continue
        facing = ctx.home.copy()
        facing[0] = np.arctan2(goal[1] - workspace_center[1], goal[0] - workspace_center[0])
        seeds = [facing, ctx.home, q_start] + [facing + rng.uniform(-1.0, 1.0, size=facing.shape) for _ in range(6)]
        q_goal = ctx.reach(goal, seeds)
        if q_goal is not None:
            sim.reset_joints(q_start)
            return Scene(obstacles, q_start, goal, q_goal)
        sim.remove_obstacles()
    raise RuntimeError(f"no feasible {config.scenario!r} scene found in {MAX_ATTEMPTS} attempts")
