"""Policy-agnostic evaluation: roll a policy out on a fixed suite of seeded episodes and report.

A *policy* is anything with the stable-baselines3 predictor protocol,
``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``, on raw
observations of ``NavGym/RedundantArmNav-v0``. Policies that expose the attributes ``phi`` (8)
and ``y_a`` (14) after each call (the reference controller and its ablations) have them recorded
in the episode traces.

Every metric comes from the environment's ``info`` and observations (ground truth), never from
the policy, so the reference controller, its ablations and learned policies are measured alike:

=========================  ===================================================================
record key                 definition
=========================  ===================================================================
success                    ``info["is_success"]`` at the last step and no collision at any step
collision                  ``info["collision"]`` at any step
boundary_violation         ``info["boundary_violation"]`` at any step
joint_limit_violation      ``info["joint_limit_violation"]`` at any step
sim_unstable               ``info["sim_unstable"]`` at any step
time_to_goal               control period * steps if success, else None (s)
path_length                sum over steps of |x_e(t+1) - x_e(t)|, x_e from ``achieved_goal`` (m)
min_clearance              min over steps of ``info["min_clearance"]`` (m; the environment caps it
                           at 0.5 m), +inf in a scene without obstacles
control_effort             sum of ``info["control_effort"]`` (sum of |tau|^2 dt, N^2 m^2 s)
rms_tracking_error         sqrt(sum ``info["squared_tracking_error"]`` / (n * substeps * steps))
                           (rad), the RMS of q_d - q over joints and physics steps; None in torque
                           mode, where there is no q_d
steps, return              control steps taken, sum of rewards
final_distance             ``info["distance_to_goal"]`` at the last step (m)
outcome                    "success", "collision", "unstable", "timeout" (time limit) or
                           "terminated" (any other termination)
=========================  ===================================================================

The suite is fixed: episode i of every scenario resets with seed ``seed + i``, so two policies
evaluated with the same ``seed`` meet the same scenes and the same dynamics draws. Episodes are
independent of each other (the environment rebuilds its world at every reset), which is why
``workers > 1`` (one process per worker, each with its own environment and policy) gives records
identical to ``workers=1``.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

import nav_gym
from nav_gym.config import SCENARIOS, EnvConfig
from nav_gym.robots import ROBOTS

__all__ = [
    "DEFAULT_SEED",
    "DEFAULT_EPISODES",
    "DEFAULT_SUITE",
    "SetupError",
    "Policy",
    "PolicySpec",
    "builtin_policy_names",
    "resolve_policy",
    "resolve_scenarios",
    "make_env",
    "open_runner",
    "run_episode",
    "evaluate",
]

DEFAULT_SEED = 100_000
"""First reset seed of the evaluation suite. Training draws its seeds below this number, so a
trained policy is never evaluated on an episode it was trained on."""

DEFAULT_EPISODES = 100
"""Episodes per scenario of the default suite."""

DEFAULT_SUITE: tuple[str, ...] = ("sparse",)
"""Scenarios of the default suite (``nav-gym evaluate`` without ``--scenario``)."""

_TRAINED_ONLY_KWARGS = ("render_mode",)  # gym.make keywords never taken from a saved model


class Policy(Protocol):
    """The stable-baselines3 predictor protocol that every evaluated policy implements."""

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Returns (action, state) for one observation."""


class SetupError(ValueError):
    """An evaluation that cannot start: unknown policy, scenario or robot, missing model, bad setting.

    The message is one line that names what exists (the command line prints it as it is).
    """


# --------------------------------------------------------------------------- resolving the inputs


def builtin_policy_names() -> list[str]:
    """Returns the names of the built-in policies (``baselines.POLICIES``), empty if it cannot be imported."""
    try:
        from baselines import POLICIES
    except ImportError:
        return []
    return list(POLICIES)


def _policy_choices() -> str:
    names = builtin_policy_names()
    listed = ", ".join(names) if names else "(none: baselines.POLICIES is not importable)"
    return f"choose one of {listed}, or a path to a saved model"


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """A resolved ``--policy``: a built-in name, a saved model, or a picklable factory ``env -> policy``.

    Attributes:
        label: the ``policy`` group label written into the records.
        kind: "builtin", "saved" or "factory".
        target: the built-in name, the model path (str), or the factory.
    """

    label: str
    kind: str
    target: str | Callable[[gym.Env], Policy]


def resolve_policy(spec: str | Callable[[gym.Env], Policy] | PolicySpec) -> PolicySpec:
    """Returns the PolicySpec of `spec`: a name in ``baselines.POLICIES``, else an existing path, else an error.

    A callable `spec` is a factory called with each environment (it must be picklable, i.e. a
    module-level function, for ``workers > 1``). Raises SetupError for an unknown name or a path
    that does not exist, listing the built-in names.
    """
    if isinstance(spec, PolicySpec):
        return spec
    if callable(spec):
        return PolicySpec(getattr(spec, "__name__", type(spec).__name__), "factory", spec)
    if not isinstance(spec, str) or not spec:
        raise SetupError(f"policy must be a non-empty string, got {spec!r}; {_policy_choices()}")
    if spec in builtin_policy_names():
        return PolicySpec(spec, "builtin", spec)
    if Path(spec).exists() or Path(spec + ".zip").exists():
        return PolicySpec(spec, "saved", spec)
    if os.sep in spec or "/" in spec or Path(spec).suffix:
        raise SetupError(f"no saved model at {spec!r}; {_policy_choices()}")
    raise SetupError(f"unknown policy {spec!r}; {_policy_choices()}")


def resolve_scenarios(scenario: str | Sequence[str] | None) -> tuple[str, ...]:
    """Returns the scenarios of a suite: None -> DEFAULT_SUITE, "all" -> every scenario, else the names given.

    Raises SetupError naming the scenarios that exist if a name is unknown or the list is empty.
    """
    if scenario is None:
        return DEFAULT_SUITE
    names = [scenario] if isinstance(scenario, str) else list(scenario)
    if not names:
        raise SetupError(f"no scenario given; choose from {', '.join(SCENARIOS)}, or all")
    if "all" in names:
        return tuple(SCENARIOS)
    for name in names:
        if name not in SCENARIOS:
            raise SetupError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}, or all")
    return tuple(dict.fromkeys(names))


def _check_robot(robot: str) -> None:
    if robot not in ROBOTS:
        raise SetupError(f"unknown robot {robot!r}; choose from {', '.join(sorted(ROBOTS))}")


def make_env(scenario: str, env_kwargs: Mapping[str, Any] | None = None,
             render_mode: str | None = "rgb_array") -> gym.Env:
    """Returns ``gym.make(ENV_ID, scenario=scenario, render_mode=render_mode, **env_kwargs)``.

    ``env_kwargs`` are keywords of :class:`nav_gym.config.EnvConfig` and of ``gym.make``
    (e.g. ``max_episode_steps``). The default render mode "rgb_array" costs nothing until
    ``render()`` is called, and rendering changes no result.
    """
    kwargs = {key: value for key, value in dict(env_kwargs or {}).items() if key not in _TRAINED_ONLY_KWARGS}
    kwargs["scenario"] = scenario
    return gym.make(nav_gym.ENV_ID, render_mode=render_mode, **kwargs)


class _Runner:
    """Builds and caches one environment and one policy per scenario; runs episodes with them.

    Each worker process owns one; with ``workers=1`` the calling process does.
    """

    def __init__(self, spec: PolicySpec, env_kwargs: Mapping[str, Any]) -> None:
        self.spec = spec
        self.env_kwargs = dict(env_kwargs)
        self._trained: Policy | None = None
        self._pairs: dict[str, tuple[gym.Env, Policy]] = {}

    def trained_env_kwargs(self) -> dict[str, Any]:
        """Returns the gym.make keywords a saved model was trained with ({} for other policies)."""
        if self.spec.kind != "saved":
            return {}
        return dict(getattr(self._load_trained(), "env_kwargs", None) or {})

    def _load_trained(self) -> Policy:
        if self._trained is None:
            from agents.loading import load_trained_policy

            try:
                self._trained = load_trained_policy(self.spec.target)
            except FileNotFoundError as error:
                raise SetupError(f"no saved model at {self.spec.target!r} ({error}); {_policy_choices()}") from None
            except ValueError as error:
                raise SetupError(f"the model at {self.spec.target!r} cannot be loaded: {error}") from None
        return self._trained

    def pair(self, scenario: str) -> tuple[gym.Env, Policy]:
        """Returns the (environment, policy) of `scenario`, building them on first use."""
        if scenario not in self._pairs:
            env = make_env(scenario, self.env_kwargs)
            if self.spec.kind == "saved":
                policy = self._load_trained()
            elif self.spec.kind == "builtin":
                from baselines import POLICIES

                policy = POLICIES[self.spec.target].from_env(env)
            else:
                policy = self.spec.target(env)
            self._pairs[scenario] = (env, policy)
        return self._pairs[scenario]

    def run(self, scenario: str, index: int, seed: int, record_trace: bool, render: bool):
        """Returns (index, record, trace, frames) of episode `index` of `scenario`."""
        env, policy = self.pair(scenario)
        record, trace, frames = run_episode(env, policy, seed, record_trace=record_trace, render=render,
                                            policy_name=self.spec.label)
        record = {**{key: record.pop(key) for key in ("policy", "scenario", "robot")}, "episode": index, **record}
        return index, record, trace, frames

    def close(self) -> None:
        """Closes every environment."""
        for env, _ in self._pairs.values():
            env.close()
        self._pairs.clear()


def open_runner(policy_spec: str | Callable[[gym.Env], Policy] | PolicySpec, scenario: str, robot: str | None = None,
                env_kwargs: Mapping[str, Any] | None = None) -> _Runner:
    """Returns a runner whose environment and policy for `scenario` are built, so every input is checked.

    The runner's ``env_kwargs`` are those a saved model was trained with (without its scenario),
    overridden by `env_kwargs`, with ``robot`` set: `robot`, else the saved model's, else
    EnvConfig's default. ``runner.pair(scenario)`` returns (env, policy); close it when done.
    Raises SetupError for an unknown policy or robot, a missing model or a bad setting.
    """
    spec = resolve_policy(policy_spec)
    user_kwargs = dict(env_kwargs or {})
    for key in ("scenario", "robot"):
        if key in user_kwargs:
            raise SetupError(f"pass {key} as its own argument, not in env_kwargs")
    runner = _Runner(spec, {})
    try:
        trained = {key: value for key, value in runner.trained_env_kwargs().items()
                   if key not in ("scenario",) + _TRAINED_ONLY_KWARGS}
        base_kwargs = {**trained, **user_kwargs}
        if robot is None:
            robot = base_kwargs.get("robot", EnvConfig.robot)
        _check_robot(robot)
        base_kwargs["robot"] = robot
        runner.env_kwargs = base_kwargs
        try:
            runner.pair(scenario)
        except SetupError:
            raise
        except (TypeError, ValueError) as error:
            raise SetupError(f"bad environment setting: {error}") from None
    except BaseException:
        runner.close()
        raise
    return runner


# --------------------------------------------------------------------------- one episode


def _scalar_or_nan(value: Any) -> float:
    """Returns `value` as a float (a size-1 array is unpacked), NaN if it is None or not a number."""
    if value is None:
        return math.nan
    try:
        return float(np.asarray(value, dtype=np.float64).reshape(()))
    except (TypeError, ValueError):
        return math.nan


def run_episode(env: gym.Env, policy: Policy, seed: int, record_trace: bool = False, render: bool = False,
                policy_name: str | None = None) -> tuple[dict[str, Any], dict[str, Any] | None, list[np.ndarray]]:
    """Returns (record, trace or None, frames) of one episode of `policy` in `env` reset with `seed`.

    The record's keys are defined in the module docstring; its ``policy`` label is `policy_name`
    (default: the policy's class name). The trace (if `record_trace`) follows the contract of
    :mod:`nav_gym.reporting` with T + 1 samples at t = 0, dt, ..., T dt: ``x_ee`` and the goal
    from the observations, ``distance_to_goal`` and ``min_clearance`` from the step infos (NaN
    clearance at t = 0, where no info exists; +inf in a scene without obstacles), ``phi`` and
    ``y_a`` read from the policy (or from its ``reference`` attribute, as a residual policy
    holds it) after each ``predict`` (NaN at t = T; absent if the policy has none), and the obstacles of the reset info. `frames` holds ``env.render()`` after the reset
    and after every step if `render` (the environment needs ``render_mode="rgb_array"``), else
    is empty.
    """
    unwrapped = env.unwrapped
    cfg: EnvConfig = unwrapped.config
    obs, reset_info = env.reset(seed=int(seed))
    has_obstacles = len(reset_info["obstacles"]) > 0
    x_prev = np.asarray(obs["achieved_goal"], dtype=np.float64)
    frames: list[np.ndarray] = []
    if render:
        frames.append(env.render())
    xs = [x_prev]
    distances = [float(np.linalg.norm(np.asarray(obs["desired_goal"], dtype=np.float64) - x_prev))]
    clearances = [math.nan]
    phis: list[float] = []
    y_as: list[float] = []
    signals = False

    steps = 0
    total_reward = 0.0
    path_length = 0.0
    min_clearance = math.inf
    effort = 0.0
    squared_error = 0.0
    collision = boundary = joint_limit = unstable = False
    state = None
    inner = getattr(policy, "reference", None)  # a residual policy's reference computes phi and y_a
    terminated = truncated = False
    info: dict[str, Any] = {}
    while not (terminated or truncated):
        action, state = policy.predict(obs, state=state, episode_start=np.array([steps == 0]), deterministic=True)
        phi, y_a = getattr(policy, "phi", None), getattr(policy, "y_a", None)
        if phi is None and y_a is None and inner is not None:
            phi, y_a = getattr(inner, "phi", None), getattr(inner, "y_a", None)
        signals = signals or phi is not None or y_a is not None
        phis.append(_scalar_or_nan(phi))
        y_as.append(_scalar_or_nan(y_a))
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        total_reward += float(reward)
        x_e = np.asarray(obs["achieved_goal"], dtype=np.float64)
        path_length += float(np.linalg.norm(x_e - x_prev))
        x_prev = x_e
        if has_obstacles:
            min_clearance = min(min_clearance, float(info["min_clearance"]))
        effort += float(info["control_effort"])
        squared_error += float(info["squared_tracking_error"])
        collision = collision or bool(info["collision"])
        boundary = boundary or bool(info["boundary_violation"])
        joint_limit = joint_limit or bool(info["joint_limit_violation"])
        unstable = unstable or bool(info["sim_unstable"])
        if record_trace:
            xs.append(x_e)
            distances.append(float(info["distance_to_goal"]))
            clearances.append(float(info["min_clearance"]) if has_obstacles else math.inf)
        if render:
            frames.append(env.render())

    success = bool(info["is_success"]) and not collision
    if success:
        outcome = "success"
    elif collision:
        outcome = "collision"
    elif unstable:
        outcome = "unstable"
    elif truncated:
        outcome = "timeout"
    else:
        outcome = "terminated"
    if cfg.control_mode == "torque":
        rms_tracking_error = None
    else:
        rms_tracking_error = math.sqrt(squared_error / (unwrapped.robot.n_joints * cfg.substeps * steps))
    record: dict[str, Any] = {
        "policy": policy_name if policy_name is not None else type(policy).__name__,
        "scenario": cfg.scenario,
        "robot": cfg.robot,
        "seed": int(seed),
        "success": success,
        "collision": collision,
        "boundary_violation": boundary,
        "joint_limit_violation": joint_limit,
        "sim_unstable": unstable,
        "time_to_goal": cfg.control_dt * steps if success else None,
        "path_length": path_length,
        "min_clearance": min_clearance,
        "control_effort": effort,
        "rms_tracking_error": rms_tracking_error,
        "steps": steps,
        "return": total_reward,
        "final_distance": float(info["distance_to_goal"]),
        "outcome": outcome,
    }
    trace = None
    if record_trace:
        trace = {
            "time": cfg.control_dt * np.arange(steps + 1, dtype=np.float64),
            "x_ee": np.stack(xs),
            "goal": np.asarray(reset_info["goal"], dtype=np.float64),
            "distance_to_goal": np.asarray(distances),
            "min_clearance": np.asarray(clearances),
            "obstacles": list(reset_info["obstacles"]),
        }
        if signals:
            trace["phi"] = np.asarray(phis + [math.nan])
            trace["y_a"] = np.asarray(y_as + [math.nan])
    return record, trace, frames


# --------------------------------------------------------------------------- worker processes

_WORKER_RUNNER: _Runner | None = None


def _init_worker(spec: PolicySpec, env_kwargs: dict[str, Any]) -> None:
    global _WORKER_RUNNER
    _WORKER_RUNNER = _Runner(spec, env_kwargs)


def _run_in_worker(scenario: str, index: int, seed: int, record_trace: bool, render: bool):
    assert _WORKER_RUNNER is not None, "worker not initialised"
    return scenario, _WORKER_RUNNER.run(scenario, index, seed, record_trace, render)


def _mp_context() -> multiprocessing.context.BaseContext:
    """Returns a start-method context that never forks a process holding PyBullet clients or threads."""
    return multiprocessing.get_context("spawn")


# --------------------------------------------------------------------------- the suite


def _check_count(name: str, value: Any, lowest: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lowest:
        raise SetupError(f"{name} must be an integer >= {lowest}, got {value!r}")
    return int(value)


def _progress(enabled: bool, total: int, description: str):
    """Returns a started rich progress bar on stderr (or None), advanced once per episode."""
    if not enabled:
        return None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                   TimeRemainingColumn(), console=Console(stderr=True))
    bar.add_task(description, total=total)
    bar.start()
    return bar


def evaluate(
    policy_spec: str | Callable[[gym.Env], Policy] | PolicySpec = "reference",
    scenario: str | Sequence[str] | None = None,
    robot: str | None = None,
    episodes: int = DEFAULT_EPISODES,
    seed: int = DEFAULT_SEED,
    workers: int = 1,
    env_kwargs: Mapping[str, Any] | None = None,
    out_dir: str | Path | None = None,
    video: bool = True,
    plots: bool = True,
    progress: bool = True,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Returns (records, rows): one record per episode (scenario-major, then episode index) and
    the summary rows of :func:`nav_gym.reporting.aggregate`.

    `policy_spec` is resolved by :func:`resolve_policy`; `scenario` by :func:`resolve_scenarios`
    (one name, several, "all", or None for DEFAULT_SUITE). `robot` None takes the robot a saved
    model was trained with, else EnvConfig's default. `env_kwargs` (EnvConfig and gym.make
    keywords) override those a saved model was trained with; `scenario` and `robot` override both.
    Episode i of each scenario resets with seed ``seed + i``; ``workers > 1`` runs episodes in
    that many spawned processes, with identical records.

    With `out_dir`, writes episodes.csv, summary.csv, summary.json (``reporting.write_results``)
    and config.json (the settings of this run); if `plots`, ``plots/<scenario>-episode<i>-<outcome>.png``
    for the first successful and the first failed episode of each scenario; if `video`,
    ``videos/<scenario>-episode0.mp4`` (a GIF without ffmpeg) of episode 0 of each scenario.

    Raises SetupError (before any episode runs) for an unknown policy, scenario or robot, a
    missing model, bad counts or an environment setting EnvConfig rejects.
    """
    from nav_gym import reporting

    spec = resolve_policy(policy_spec)
    scenarios = resolve_scenarios(scenario)
    episodes = _check_count("episodes", episodes, 1)
    seed = _check_count("seed", seed, 0)
    workers = _check_count("workers", workers, 1)
    runner = open_runner(spec, scenarios[0], robot, env_kwargs)
    robot, base_kwargs = runner.env_kwargs["robot"], runner.env_kwargs
    fps = float(runner.pair(scenarios[0])[0].unwrapped.config.control_frequency)
    try:
        record_traces = out_dir is not None and plots
        want_video = out_dir is not None and video
        tasks = [(name, i, seed + i, record_traces, want_video and i == 0)
                 for name in scenarios for i in range(episodes)]
        results: dict[tuple[str, int], tuple[dict, dict | None]] = {}
        bar = _progress(progress, len(tasks), f"{spec.label} on {', '.join(scenarios)} ({robot})")

        def store(name: str, index: int, record: dict, trace: dict | None, frames: list) -> None:
            results[(name, index)] = (record, trace)
            if frames:  # written at once, so at most one episode's frames are held
                reporting.write_video(frames, Path(out_dir) / "videos" / f"{name}-episode{index}.mp4", fps=fps)
            if bar is not None:
                bar.advance(bar.task_ids[0])

        try:
            if workers == 1 or len(tasks) == 1:
                for task in tasks:
                    store(task[0], *runner.run(*task))
            else:
                runner.close()  # the workers build their own
                with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=_mp_context(),
                                         initializer=_init_worker, initargs=(spec, base_kwargs)) as pool:
                    futures = [pool.submit(_run_in_worker, *task) for task in tasks]
                    try:
                        for future in as_completed(futures):
                            name, result = future.result()
                            store(name, *result)
                    except BaseException:
                        for future in futures:
                            future.cancel()
                        raise
        finally:
            if bar is not None:
                bar.stop()
    finally:
        runner.close()

    records = [results[(name, i)][0] for name in scenarios for i in range(episodes)]
    rows = reporting.aggregate(records)
    if out_dir is not None:
        out = Path(out_dir)
        reporting.write_results(out, records, rows)
        reporting.write_json({
            "policy": spec.label, "policy_kind": spec.kind, "scenarios": list(scenarios), "robot": robot,
            "episodes": episodes, "seeds": [seed, seed + episodes - 1], "env_kwargs": base_kwargs,
            "nav_gym_version": nav_gym.__version__,
        }, out / "config.json")
        for name in scenarios:
            ordered = [results[(name, i)] for i in range(episodes)]
            if record_traces:
                picked = [next((i for i, (r, _) in enumerate(ordered) if r["success"]), None),
                          next((i for i, (r, _) in enumerate(ordered) if not r["success"]), None)]
                for i in sorted(i for i in picked if i is not None):
                    record, trace = ordered[i]
                    title = (f"{spec.label} / {name} / {robot}: episode {i} (seed {record['seed']}), "
                             f"{record['outcome']} after {record['steps']} steps")
                    reporting.plot_episode(trace, out / "plots" / f"{name}-episode{i}-{record['outcome']}.png",
                                           title=title)
    return records, rows
