"""``nav-gym bench``: control steps per second of the environment, alone or under a policy.

Prints, for one process and for each ``--processes`` count of processes stepping their own
environments at once (started together behind a barrier):

* the steps/s of ``env.step`` alone (resets and the policy excluded), by wall clock and by process
  CPU time, and the ratio to one process (the scaling), with the load average measured under (the
  machine may be shared: figures taken above a load of one per core are inflated);
* the mean reset time (wall and CPU) over the resets of the episodes that end during the timed steps, and
  more after them up to ``MIN_RESETS`` per process (timed apart from the steps), and, under a policy, the
  mean time of its ``predict``;
* where a step's time goes, from a cProfile of one process summed by module: physics (PyBullet's
  calls, ``nav_gym.sim.simulation`` and its client wrapper), actuation (``nav_gym.control.actuation``, ``nav_gym.control.modes``), sensing (kinematics and
  the ray fan), the policy (``baselines``, ``agents``, SB3, torch) and the rest (observation,
  reward, metrics, glue). Profiling adds a cost per Python
  call, so the shares of Python-heavy parts are overstated; the steps/s above are measured without it.

Without ``--policy`` the actions are uniformly random (the environment's own cost); with it, the
policy's (a built-in name or a saved model), so a step's cost is what an evaluation pays.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import time
from typing import Annotated, Any

import numpy as np
import tyro

from nav_gym import evaluation
from nav_gym.cli.settings import CommandError, EnvSettings, env_settings
from nav_gym.validation import positive_int

__all__ = ["Bench", "measure", "random_policy", "MIN_RESETS"]

_MODULE_PARTS = (
    ("physics", ("sim/bullet_client.py", "sim/simulation.py")),
    ("actuation", ("control/actuation.py", "control/modes.py")),
    ("sensing", ("sensing/", "kinematics/")),
)
"""nav_gym's modules (paths below nav_gym/, a folder for all of its modules) by part of a step (physics also
PyBullet's own calls; policy: the packages below)."""
_POLICY_PACKAGES = ("baselines", "agents", "stable_baselines3", "torch")
_PARTS = ("physics", "actuation", "sensing", "policy", "rest")
_WARM_UP_STEPS = 20  # numba's first calls compile; they are not what a step costs
MIN_RESETS = 5
"""Resets timed per process at least: those of the episodes that end during the timed steps, then more."""
_STEPS_HELP = (f"Control steps timed per process; resets are timed apart: those of the episodes that end, then "
               f"more up to {MIN_RESETS} per process.")


class _RandomActions:
    """Uniformly random actions in the action space, seeded."""

    def __init__(self, env: Any, seed: int = 0) -> None:
        self.shape = env.action_space.shape
        self.rng = np.random.default_rng(seed)

    def predict(self, obs: Any, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return self.rng.uniform(-1.0, 1.0, self.shape).astype(np.float32), None


def random_policy(env: Any) -> _RandomActions:
    """Returns a uniformly random policy for `env` (a picklable factory for :func:`nav_gym.evaluation.evaluator.open_runner`)."""
    return _RandomActions(env)


@dataclasses.dataclass(frozen=True)
class Bench:
    """Measure control steps per second of the environment (1 and more processes), its reset time and where a
    step's time goes; with --policy, under that policy."""

    policy: Annotated[str | None, tyro.conf.arg(metavar="POLICY")] = None
    """A built-in policy or the path of a saved model (default: uniformly random actions, the environment alone)."""
    scenario: str = "sparse"
    """Scenario (nav_gym.envs.config.SCENARIOS)."""
    robot: Annotated[str | None, tyro.conf.arg(metavar="ROBOT")] = None
    """Robot (nav_gym.robots.ROBOTS; default: a saved model's robot, else kuka_iiwa)."""
    steps: Annotated[int, tyro.conf.arg(help=_STEPS_HELP)] = 2000
    processes: tuple[int, ...] = (1, 2)
    """Numbers of processes stepping at once, each measured in turn."""
    split: bool = True
    """Profile one process and print where a step's time goes."""
    env: EnvSettings = ()
    """An environment setting KEY=VALUE (an EnvConfig field, or max_episode_steps >= 1), repeatable; a pair as
    "mass_scale_range=(0.8,1.1)" or [0.8,1.1]."""

    def run(self, process: bool = False) -> int:
        """Runs the benchmark; prints its figures. Raises CommandError for a bad argument."""

        try:
            positive_int("--steps", self.steps)
        except ValueError as error:
            raise CommandError(str(error)) from None
        if not self.processes or min(self.processes) < 1:
            raise CommandError(f"--processes must be integers >= 1, got {list(self.processes)}")
        (scenario,) = evaluation.resolve_scenarios(self.scenario)
        runner = evaluation.open_runner(self._policy(), scenario, self.robot, env_settings(self.env))
        try:
            env, _ = runner.pair(scenario)
            cfg = env.unwrapped.config
            print(f"{runner.env_id} {self._label()} robot={cfg.robot} scenario={scenario} "
                  f"control_mode={cfg.control_mode} rays={cfg.n_sensors * cfg.rays_per_sensor} "
                  f"inner_loop={cfg.inner_loop} physics={cfg.physics_frequency:.0f} Hz "
                  f"control={cfg.control_frequency:.0f} Hz; {os.cpu_count()} cores")
            control_frequency = cfg.control_frequency
        finally:
            runner.close()
        single = None
        for n in self.processes:
            load = os.getloadavg()[0]
            results = [measure(self, 0)] if n == 1 else _in_parallel(self, n)
            wall = sum(self.steps / r["wall"] for r in results)
            cpu = sum(self.steps / r["cpu"] for r in results)
            resets = sum(r["resets"] for r in results)
            single = single or wall
            predict = "" if self.policy is None else \
                f"; predict {1e3 * sum(r['predict'] for r in results) / (n * self.steps):.2f} ms"
            print(f"{n} process{'es' if n > 1 else '  '}: {wall:8.1f} steps/s (wall, "
                  f"{wall / n / control_frequency:.1f}x real time each), {cpu:8.1f} (CPU); x{wall / single:.2f} of "
                  f"one process; reset {1e3 * sum(r['reset_wall'] for r in results) / max(resets, 1):.1f} ms wall, "
                  f"{1e3 * sum(r['reset_cpu'] for r in results) / max(resets, 1):.1f} ms CPU ({resets} resets)"
                  f"{predict}; load average before {load:.2f}")
        if self.split:
            _print_split(self)
        return 0

    def _policy(self) -> Any:
        return random_policy if self.policy is None else self.policy

    def _label(self) -> str:
        return "random actions" if self.policy is None else f"policy={self.policy}"


def measure(bench: Bench, seed: int, start: Any = None, profile: Any = None) -> dict[str, float]:
    """Returns the step, reset and predict times of ``bench.steps`` steps (after ``start.wait()`` if given;
    with ``profile``, a cProfile.Profile enabled around the steps only)."""

    runner = evaluation.open_runner(bench._policy(), bench.scenario, bench.robot, env_settings(bench.env))
    try:
        env, policy = runner.pair(bench.scenario)
        obs, _ = env.reset(seed=seed)
        for _ in range(_WARM_UP_STEPS):
            obs, _, terminated, truncated, _ = env.step(policy.predict(obs, deterministic=True)[0])
            if terminated or truncated:
                obs, _ = env.reset()
        if start is not None:
            start.wait()
        out = {"wall": 0.0, "cpu": 0.0, "predict": 0.0, "reset_wall": 0.0, "reset_cpu": 0.0, "resets": 0}
        if profile is not None:
            profile.enable()
        for _ in range(bench.steps):
            t0 = time.perf_counter()
            action, _ = policy.predict(obs, deterministic=True)
            t1, c1 = time.perf_counter(), time.process_time()
            obs, _, terminated, truncated, _ = env.step(action)
            out["wall"] += time.perf_counter() - t1
            out["cpu"] += time.process_time() - c1
            out["predict"] += t1 - t0
            if terminated or truncated:
                t0, c0 = time.perf_counter(), time.process_time()
                obs, _ = env.reset()
                out["reset_wall"] += time.perf_counter() - t0
                out["reset_cpu"] += time.process_time() - c0
                out["resets"] += 1
        if profile is not None:
            profile.disable()
        for _ in range(MIN_RESETS - out["resets"]):  # short runs end few episodes: time resets of their own
            t0, c0 = time.perf_counter(), time.process_time()
            env.reset()
            out["reset_wall"] += time.perf_counter() - t0
            out["reset_cpu"] += time.process_time() - c0
            out["resets"] += 1
    finally:
        runner.close()
    return out


def _worker(bench: Bench, seed: int, start: Any, queue: Any) -> None:
    queue.put(measure(bench, seed, start))


def _in_parallel(bench: Bench, n: int) -> list[dict[str, float]]:
    """Returns the timings of ``n`` processes stepping at the same time (started together)."""
    ctx = mp.get_context("spawn")
    start, queue = ctx.Barrier(n), ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(bench, seed, start, queue)) for seed in range(n)]
    for proc in procs:
        proc.start()
    results = [queue.get() for _ in procs]
    for proc in procs:
        proc.join()
    return results


def _part(filename: str, name: str) -> str:
    """Returns the part of a step a profiled function belongs to ("rest" when none)."""
    if filename == "~" and "pybullet" in name:
        return "physics"
    path = filename.replace(os.sep, "/")
    if any(f"/{package}/" in path for package in _POLICY_PACKAGES):
        return "policy"
    if "/nav_gym/" in path:
        inside = path.rpartition("/nav_gym/")[2]
        for part, modules in _MODULE_PARTS:
            if any(inside == module or (module.endswith("/") and inside.startswith(module)) for module in modules):
                return part
    return "rest"


def _print_split(bench: Bench) -> None:
    """Prints where a step's time goes: one profiled process's own time per function, summed by module."""
    import cProfile
    import pstats

    profile = cProfile.Profile()
    steps = min(bench.steps, 1000)
    measure(dataclasses.replace(bench, steps=steps), 1, profile=profile)
    stats = pstats.Stats(profile).stats  # (file, line, name) -> (calls, primitive calls, own time, cumulative, callers)
    totals = dict.fromkeys(_PARTS, 0.0)
    for (filename, _, name), (_, _, own, _, _) in stats.items():
        totals[_part(filename, name)] += own
    total = sum(totals.values())
    print(f"time split over {steps} profiled steps ({1e3 * total / steps:.3f} ms per step under cProfile):")
    for part in _PARTS:
        if part == "policy" and bench.policy is None:
            continue
        label = "rest (obs, reward, metrics, glue)" if part == "rest" else part
        print(f"  {label:34s} {totals[part] / steps * 1e6:8.1f} us/step  {100 * totals[part] / total:5.1f} %")
