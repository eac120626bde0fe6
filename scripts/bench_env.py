"""Benchmark: environment steps per second at default settings, and where a step's time goes.

Usage: python scripts/bench_env.py [--robot kuka_iiwa] [--scenario sparse] [--steps 2000]

Prints steps/s with random actions (resets included and excluded), then the time split of a
step into physics (stepSimulation and joint-state reads), actuation (trajectory generator and
RISE), sensing (kinematics and the ray batch), and observation/metrics (clearance, contacts,
reward), measured by timing wrappers around those calls (the wrappers add ~1 us per call).
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import gymnasium as gym
import numpy as np

import nav_gym


def _timed(totals: dict, key: str, fn):
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[key] += time.perf_counter() - t0
    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="kuka_iiwa")
    parser.add_argument("--scenario", default="sparse")
    parser.add_argument("--control-mode", default="velocity")
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()

    env = gym.make(nav_gym.ENV_ID, robot=args.robot, scenario=args.scenario, control_mode=args.control_mode)
    u = env.unwrapped
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    # Warm-up, then the plain measurement.
    for _ in range(20):
        env.step(rng.uniform(-1, 1, 7).astype(np.float32))
    n_resets, reset_time, step_time = 0, 0.0, 0.0
    for _ in range(args.steps):
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 7).astype(np.float32))
        step_time += time.perf_counter() - t0
        if terminated or truncated:
            t0 = time.perf_counter()
            env.reset()
            reset_time += time.perf_counter() - t0
            n_resets += 1

    rays = u.config.n_sensors * u.config.rays_per_sensor
    print(f"robot={args.robot} scenario={args.scenario} control_mode={args.control_mode} "
          f"rays={rays} physics={u.config.physics_frequency:.0f} Hz control={u.config.control_frequency:.0f} Hz")
    print(f"steps/s (step only):      {args.steps / step_time:8.1f}   ({step_time / args.steps * 1e3:.3f} ms/step)")
    print(f"steps/s (with resets):    {args.steps / (step_time + reset_time):8.1f}   "
          f"({n_resets} resets, {reset_time / max(n_resets, 1) * 1e3:.1f} ms each)")

    # Time split, with timing wrappers installed on the instances.
    totals: dict[str, float] = defaultdict(float)
    sim = u.sim
    sim.step = _timed(totals, "physics", sim.step)
    sim.joint_state = _timed(totals, "physics", sim.joint_state)
    sim.in_contact = _timed(totals, "observation+metrics", sim.in_contact)
    u.trajectory.block = _timed(totals, "actuation", u.trajectory.block)
    u.inner_loop.torque = _timed(totals, "actuation", u.inner_loop.torque)
    u._sense = _timed(totals, "sensing", u._sense)
    u._metrics = _timed(totals, "observation+metrics", u._metrics)
    u._observation = _timed(totals, "observation+metrics", u._observation)
    steps = min(args.steps, 500)
    env.reset(seed=1)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 7).astype(np.float32))
        if terminated or truncated:
            saved = dict(totals)
            t_reset = time.perf_counter()
            env.reset()
            t0 += time.perf_counter() - t_reset  # resets excluded, from the total and the split
            totals.clear()
            totals.update(saved)
    total = time.perf_counter() - t0
    accounted = sum(totals.values())
    print(f"time split over {steps} steps ({total / steps * 1e3:.3f} ms/step with wrappers):")
    for key in ("physics", "actuation", "sensing", "observation+metrics"):
        print(f"  {key:22s} {totals[key] / steps * 1e6:8.1f} us/step  {100 * totals[key] / total:5.1f} %")
    print(f"  {'other (Python glue)':22s} {(total - accounted) / steps * 1e6:8.1f} us/step  "
          f"{100 * (total - accounted) / total:5.1f} %")
    env.close()


if __name__ == "__main__":
    main()
