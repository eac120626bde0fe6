"""Benchmark: what the solid floor and the solid arm of ``NavGym/RedundantArmNav-v2`` cost per step.

Usage: python scripts/bench_collision.py [--robots kuka_iiwa panda] [--scenario sparse] [--rounds 10] [--steps 100]

Prints, per robot:

* ``env.step`` CPU time (ms; steadier than the wall clock on a shared machine) on v1 and v2 with
  uniformly random actions, the two environments taking
  turns ``--steps`` steps at a time for ``--rounds`` rounds in one process (so both see the same
  load); resets are excluded, and an episode that ends is reset off the clock;
* on the arm configurations that rollout visited (no obstacles): a physics step (the same in v1
  and v2), v2's floor and self-contact query once per control step
  (``Simulation.solid_contacts``: bounding boxes, then ``getClosestPoints`` on the pairs whose boxes
  touch), and the alternative v2 did not take: PyBullet's own self-collision (ACM pairs filtered
  out) and a colliding floor plane, which every physics step pays for, with its contacts read by
  ``getContactPoints``.

A control step runs ``physics_frequency / control_frequency`` physics steps (20 at the defaults).
"""

from __future__ import annotations

import dataclasses
import time

import gymnasium as gym
import numpy as np
import tyro

import pybullet as p

import nav_gym
from nav_gym.sim.bullet_client import BulletClient
from nav_gym.sim.collision import allowed_pairs, floor_allowed_links
from nav_gym.versions import ENV_ID_V1


@dataclasses.dataclass(frozen=True)
class Args:
    """What the solid floor and arm of v2 cost per step."""

    robots: tuple[str, ...] = ("kuka_iiwa", "panda")
    """Robots to measure."""
    scenario: str = "sparse"
    """Scenario of the rollouts."""
    rounds: int = 10
    """Turns each environment takes."""
    steps: int = 100
    """Steps per turn."""
    seed: int = 0
    """Seed of the actions and the resets."""


def _turn(env: gym.Env, rng: np.random.Generator, steps: int, poses: list | None) -> float:
    """Returns the CPU seconds ``steps`` random steps of ``env`` took (resets excluded); appends q to ``poses``."""
    spent = 0.0
    shape = env.action_space.shape
    for _ in range(steps):
        action = rng.uniform(-1.0, 1.0, shape).astype(np.float32)
        start = time.process_time()
        obs, _, terminated, truncated, _ = env.step(action)
        spent += time.process_time() - start
        if poses is not None:
            poses.append(env.unwrapped.sim.joint_state()[0])
        if terminated or truncated:
            env.reset(seed=int(rng.integers(1 << 31)))
    return spent


def _per_call(function, poses: list, set_pose, repeat: int = 20) -> float:
    """Returns the mean CPU microseconds of ``function(q)`` over ``poses`` (each set with ``set_pose`` first)."""
    spent = 0.0
    for q in poses:
        set_pose(q)
        start = time.process_time()
        for _ in range(repeat):
            function(q)
        spent += time.process_time() - start
    return 1e6 * spent / (len(poses) * repeat)


def _physics_alternative(robot, physics_dt: float) -> BulletClient:
    """Returns a world where the physics itself finds floor and self contacts: the arm (body 0) loaded with
    PyBullet's self-collision, the ACM pairs filtered out, and a colliding plane z = 0 that its base may touch."""
    c = BulletClient(p.DIRECT)
    c.setPhysicsEngineParameter(fixedTimeStep=physics_dt, deterministicOverlappingPairs=1)
    body = c.loadURDF(str(robot.urdf_path), useFixedBase=True, flags=p.URDF_USE_SELF_COLLISION)
    plane = c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=c.createCollisionShape(p.GEOM_PLANE))
    for a, b in sorted(allowed_pairs(c, body, robot)):
        c.setCollisionFilterPair(body, body, a, b, 0)
    for link in floor_allowed_links(c, body, robot):
        c.setCollisionFilterPair(plane, body, -1, link, 0)
    c.setJointMotorControlArray(body, list(robot.arm_joints), p.VELOCITY_CONTROL, forces=[0.0] * robot.n_joints)
    return c


def measure(robot: str, args: Args) -> None:
    envs = {"v1": gym.make(ENV_ID_V1, robot=robot, scenario=args.scenario),
            "v2": gym.make(nav_gym.ENV_ID, robot=robot, scenario=args.scenario)}
    rngs = {name: np.random.default_rng(args.seed) for name in envs}
    for name, env in envs.items():
        env.reset(seed=args.seed)
        _turn(env, rngs[name], 20, None)  # warm-up: numba compiles on first calls
    spent = {name: 0.0 for name in envs}
    poses: list[np.ndarray] = []
    for k in range(args.rounds):
        order = list(envs) if k % 2 == 0 else list(envs)[::-1]
        for name in order:
            spent[name] += _turn(envs[name], rngs[name], args.steps, poses if name == "v2" else None)
    n = args.rounds * args.steps
    v1, v2 = (1e3 * spent[name] / n for name in ("v1", "v2"))
    substeps = envs["v2"].unwrapped.config.substeps
    print(f"{robot} / {args.scenario}: env.step v1 {v1:.3f} ms, v2 {v2:.3f} ms "
          f"(+{v2 - v1:.3f} ms, {100 * (v2 - v1) / v1:+.1f} %; {substeps} physics steps per step)")

    poses = poses[:: max(1, len(poses) // 500)]
    sim = envs["v2"].unwrapped.sim
    envs["v2"].reset(seed=args.seed)
    sim.remove_obstacles()  # the arm alone, at the configurations the rollout visited
    physics = _physics_alternative(envs["v2"].unwrapped.robot, sim.physics_dt)
    set_physics = lambda q: [physics.resetJointState(0, j, float(v)) for j, v in zip(sim.robot.arm_joints, q)]
    times = {
        "v1 and v2: stepSimulation (physics step)": (_per_call(lambda q: sim.client.stepSimulation(), poses, sim.reset_joints),
                                                    substeps),
        "v2: floor and self contacts (solid_contacts, control step)": (_per_call(sim.solid_contacts, poses,
                                                                                 sim.reset_joints), 1),
        "alternative: stepSimulation, colliding plane + self-collision": (_per_call(lambda q: physics.stepSimulation(),
                                                                                    poses, set_physics), substeps),
        "alternative: reading its contacts (getContactPoints)": (_per_call(lambda q: physics.getContactPoints(0),
                                                                           poses, set_physics), substeps),
    }
    physics.disconnect()
    for label, (us, per_step) in times.items():
        print(f"  {label:64s} {us:7.1f} us x {per_step:2d} = {us * per_step / 1e3:6.3f} ms per control step")
    for env in envs.values():
        env.close()


def main(args: Args) -> None:
    for robot in args.robots:
        measure(robot, args)


if __name__ == "__main__":
    main(tyro.cli(Args))
