"""Benchmark and gain sweep of the reference policy (baselines.reference.policy).

Usage::

    python scripts/bench_reference.py bench [--robot kuka_iiwa] [--calls 2000] [--env-id ID]
    python scripts/bench_reference.py sweep --episodes 20 --gains '{"K_e": 0.35}' \
        [--env sensor_layout=axis] [--scenarios sparse cluttered]

``bench`` prints the CPU time (process time, best of repeats) per ``predict()`` call on single observations at the default
settings (observations recorded along a real episode of the "sparse" scenario, so some carry
ray hits), with and without hits, the part spent in the policy's kinematics
(``KinematicModel.points_and_jacobians``), the cost of the environment's sensing geometry (those
and every ray direction, ``RayFans.directions``), the load average (the machine is shared: figures measured above a load of
one per core are inflated), and a cProfile summary of where the time goes.

``sweep`` rolls the policy out for ``--episodes`` episodes per (robot, scenario), seeds
``--seed`` onwards, and prints successes, collisions, the mean steps of successful episodes,
the smallest true clearance and the seeds that failed: the measurement behind the defaults of
:class:`baselines.reference.policy.ReferenceConfig`.
"""

from __future__ import annotations

import cProfile
import dataclasses
import io
import json
import os
import pstats
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import tyro

import nav_gym
from baselines import POLICIES
from nav_gym.cli.settings import EnvSettings, env_settings


def record_observations(robot: str, count: int, seed: int, env_kwargs: dict | None = None,
                        env_id: str = nav_gym.ENV_ID) -> tuple[gym.Env, list[dict]]:
    """Returns the env and ``count`` observations along reference-policy episodes of "sparse"."""
    env = gym.make(env_id, scenario="sparse", robot=robot, **(env_kwargs or {}))
    policy = POLICIES["reference"].from_env(env)
    observations: list[dict] = []
    obs, _ = env.reset(seed=seed)
    while len(observations) < count:
        observations.append(obs)
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            seed += 1
            obs, _ = env.reset(seed=seed)
    return env, observations


STARTUP = """
import time
t0 = time.perf_counter()
import numba
t1 = time.perf_counter()
import gymnasium as gym, numpy as np, nav_gym
from baselines import ReferencePolicy
env = gym.make(nav_gym.ENV_ID, scenario="sparse")
obs, _ = env.reset(seed=0)
policy = ReferencePolicy.from_env(env)
t2 = time.perf_counter()
policy.predict(obs)
t3 = time.perf_counter()
print(f"{t1 - t0:.2f} {t3 - t2:.2f}")
"""


def startup_cost() -> tuple[float, float]:
    """Returns (import numba, first predict: the compiled kernels' load or compile) in seconds, in a
    fresh interpreter (the cost every new process pays once)."""
    import subprocess
    out = subprocess.run([sys.executable, "-c", STARTUP], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    numba_import, first_call = (float(v) for v in out.stdout.split()[-2:])
    return numba_import, first_call


def bench(args: Bench) -> None:
    """Prints microseconds per predict() (single observation) and a profile summary."""
    env, observations = record_observations(args.robot, args.observations, args.seed, env_settings(args.env), args.env_id)
    policy = POLICIES["reference"].from_env(env, **json.loads(args.gains))
    layout = env.unwrapped.observation_layout
    hits = [int(np.count_nonzero(o["observation"][layout["ranges"]] < 1.0)) for o in observations]
    model = env.unwrapped.kinematic_model
    fans = env.unwrapped.sensor_geometry["ranges"]
    qs = [o["observation"][layout["q"]].astype(np.float64) for o in observations]

    def per_call(fn, items) -> float:
        """Returns the best (over repeats) CPU time per call in us: process CPU time, so that other
        processes competing for the cores inflate it far less than wall time."""
        for item in items[:50]:  # warm-up
            fn(item)
        best = np.inf
        for _ in range(args.repeats):
            start = time.process_time()
            for k in range(args.calls):
                fn(items[k % len(items)])
            best = min(best, (time.process_time() - start) / args.calls)
        return best * 1e6

    t_predict = per_call(policy.predict, observations)
    t_kinematics = per_call(model.points_and_jacobians, qs)
    t_kinematics_rays = per_call(lambda q: fans.directions(model.points_and_jacobians(q)[2]), qs)
    with_hits = [o for o, h in zip(observations, hits) if h > 0]
    without_hits = [o for o, h in zip(observations, hits) if h == 0]
    t_hits = per_call(policy.predict, with_hits) if with_hits else float("nan")
    t_free = per_call(policy.predict, without_hits) if without_hits else float("nan")
    print(f"robot={args.robot} n_sensors={model.n_sensors} rays_per_sensor={fans.rays_per_sensor} "
          f"observations={len(observations)} (ray hits per observation: mean {np.mean(hits):.1f}, "
          f"max {max(hits)}, with hits {np.mean(np.array(hits) > 0):.0%})")
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores "
          f"(figures are inflated when it exceeds the core count); env {args.env_id} {' '.join(args.env)}")
    print(f"predict(single obs): {t_predict:.1f} us of CPU per call (best of {args.repeats} x {args.calls} calls)")
    print(f"  on observations with ray hits: {t_hits:.1f} us, without: {t_free:.1f} us")
    print(f"  of which KinematicModel.points_and_jacobians (the policy's kinematics): {t_kinematics:.1f} us per call")
    print(f"  controller without kinematics: {t_predict - t_kinematics:.1f} us per call")
    print(f"  points, Jacobians and every ray direction (what the environment's sensing computes): "
          f"{t_kinematics_rays:.1f} us per call")
    numba_import, first_call = startup_cost()
    print(f"once per process: import numba {numba_import:.2f} s, first predict (loading the cached "
          f"compiled kernels, or compiling them the first time) {first_call:.2f} s")

    profiler = cProfile.Profile()
    profiler.enable()
    for k in range(args.calls):
        policy.predict(observations[k % len(observations)])
    profiler.disable()
    stream = io.StringIO()
    pstats.Stats(profiler, stream=stream).strip_dirs().sort_stats("tottime").print_stats(args.top)
    print(f"\ncProfile of {args.calls} predict() calls, top {args.top} by own time:")
    print(stream.getvalue())
    env.close()


def rollout_stats(policy_name: str, robot: str, scenario: str, seeds: range, gains: dict,
                  env_kwargs: dict | None = None, env_id: str = nav_gym.ENV_ID) -> dict:
    """Returns the sweep figures of ``policy_name`` over ``seeds`` of (robot, scenario)."""
    env = gym.make(env_id, scenario=scenario, robot=robot, **(env_kwargs or {}))
    policy = POLICIES[policy_name].from_env(env, **gains)
    out = {"success": 0, "collision": [], "failed": [], "steps": [], "min_clearance": np.inf, "singular": 0}
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        joint_limit = False
        for step in range(1, 100_000):
            action, _ = policy.predict(obs)
            out["singular"] += int(policy.diagnostics()["sigma_min"] < policy.config.delta)  # Remark 4
            obs, _, terminated, truncated, info = env.step(action)
            out["min_clearance"] = min(out["min_clearance"], info["min_clearance"])
            joint_limit |= info["joint_limit_violation"]
            if terminated or truncated:
                break
        if info["is_success"]:
            out["success"] += 1
            out["steps"].append(step)
        elif info["collision"]:
            out["collision"].append(seed)
        else:
            out["failed"].append((seed, round(info["distance_to_goal"], 2), "joint limit" if joint_limit else ""))
    env.close()
    return out


def sweep(args: Sweep) -> None:
    """Prints one line of figures per (robot, scenario) for the given gains."""
    gains = json.loads(args.gains)
    seeds = range(args.seed, args.seed + args.episodes)
    for robot in args.robots:
        for scenario in args.scenarios:
            start = time.perf_counter()
            o = rollout_stats(args.policy, robot, scenario, seeds, gains, env_settings(args.env), args.env_id)
            steps = f"{np.mean(o['steps']):.0f}" if o["steps"] else "-"
            print(f"{args.env_id} {' '.join(args.env)} {args.policy} {json.dumps(gains)} {robot}/{scenario} seeds {seeds.start}-{seeds.stop - 1}: "
                  f"success {o['success']}/{args.episodes} collision {len(o['collision'])} "
                  f"mean steps {steps} min clearance {o['min_clearance']:.3f} singular steps {o['singular']} "
                  f"collided {o['collision']} failed {o['failed']} [{time.perf_counter() - start:.0f} s]",
                  flush=True)


@dataclasses.dataclass(frozen=True)
class Bench:
    """Microseconds per predict() and a profile."""

    robot: str = "kuka_iiwa"
    observations: int = 200
    """Observations recorded to time on."""
    calls: int = 2000
    repeats: int = 3
    top: int = 20
    """Profile rows to print."""
    seed: int = 1000
    gains: str = "{}"
    """JSON dict of ReferenceConfig fields."""
    env: EnvSettings = ()
    """An environment setting KEY=VALUE, repeatable."""
    env_id: str = nav_gym.ENV_ID
    """Registered env id."""


@dataclasses.dataclass(frozen=True)
class Sweep:
    """Success and collision counts for one gain setting."""

    policy: str = "reference"
    """A built-in policy (baselines.POLICIES)."""
    gains: str = "{}"
    """JSON dict of ReferenceConfig fields."""
    env: EnvSettings = ()
    """An environment setting KEY=VALUE, repeatable."""
    env_id: str = nav_gym.ENV_ID
    """Registered env id."""
    episodes: int = 20
    seed: int = 1000
    robots: tuple[str, ...] = ("kuka_iiwa", "panda")
    scenarios: tuple[str, ...] = ("empty", "sparse")


def main() -> None:
    args = tyro.extras.subcommand_cli_from_dict({"bench": Bench, "sweep": Sweep},
                                                description=__doc__.split("\n\n")[0])
    if isinstance(args, Sweep) and args.policy not in POLICIES:
        raise SystemExit(f"--policy must be one of {sorted(POLICIES)}, got {args.policy!r}")
    (bench if isinstance(args, Bench) else sweep)(args)


if __name__ == "__main__":
    main()
