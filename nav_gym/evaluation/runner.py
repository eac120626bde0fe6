"""The inputs of an evaluation, resolved and checked, and the runner that plays its episodes.

:func:`resolve_policy` and :func:`resolve_scenarios` turn names into what runs; :func:`open_runner`
builds the environment and policy of a scenario, so that every bad input (unknown policy,
scenario or robot, missing model, bad setting, an override a saved policy was not trained for)
is a one-line SetupError before the first episode. :mod:`nav_gym.evaluation.evaluator` runs the suite.
"""

from __future__ import annotations

import dataclasses
import os
import signal
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym

import nav_gym
from nav_gym.envs.config import SCENARIOS, EnvConfig
from nav_gym.evaluation import policies
from nav_gym.evaluation.episode import RECORD_KEYS, run_episode
from nav_gym.evaluation.policies import Policy
from nav_gym.evaluation.suites import DEFAULT_SUITE
from nav_gym.robots import ROBOTS
from nav_gym.validation import integer

__all__ = ["DEFAULT_SEED", "DEFAULT_EPISODES", "DEFAULT_SUITE", "SetupError", "Interrupted", "Policy", "PolicySpec",
           "builtin_policy_names", "resolve_policy", "resolve_scenarios", "default_workers", "make_env",
           "open_runner", "run_episode", "RECORD_KEYS"]

DEFAULT_SEED = 100_000
"""First reset seed of the evaluation suite. Training draws its seeds below this number, so a
trained policy is never evaluated on an episode it was trained on."""

DEFAULT_EPISODES = 100
"""Episodes per scenario of the default suite."""

_NOT_INHERITED = ("render_mode",)
"""gym.make keywords a saved policy's settings never pass on to the evaluation's environment."""


class SetupError(ValueError):
    """An evaluation that cannot start: unknown policy, scenario or robot, missing model, bad setting or
    output folder. The message is one line that names what exists."""


class Interrupted(KeyboardInterrupt):
    """An evaluation stopped by Ctrl-C: ``done`` of ``total`` episodes are kept in ``out_dir`` (if any)."""

    def __init__(self, done: int, total: int, out_dir: Path | None) -> None:
        super().__init__(f"interrupted after {done} of {total} episodes")
        self.done, self.total, self.out_dir = done, total, out_dir


# --------------------------------------------------------------------------- resolving the inputs


def builtin_policy_names() -> list[str]:
    """Returns the names of the registered policies (:data:`nav_gym.evaluation.policies.POLICY_ENTRY_POINTS`)."""
    return list(policies.POLICY_ENTRY_POINTS)


def _policy_choices() -> str:
    return f"choose one of {', '.join(builtin_policy_names())}, or a path to a saved model"


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """A resolved policy: a registered name, a saved model, or a picklable factory ``env -> policy``.

    Attributes: ``label`` (the ``policy`` label of the records), ``kind`` ("builtin", "saved" or
    "factory"), ``target`` (the name, the model path, or the factory).
    """

    label: str
    kind: str
    target: str | Callable[[gym.Env], Policy]


def resolve_policy(spec: str | Callable[[gym.Env], Policy] | PolicySpec) -> PolicySpec:
    """Returns the PolicySpec of `spec`: a registered name, else an existing path, else a SetupError.

    A callable `spec` is a factory called with each environment (it must be picklable, i.e. a
    module-level function, for ``workers > 1``).
    """
    if isinstance(spec, PolicySpec):
        return spec
    if callable(spec):
        return PolicySpec(getattr(spec, "__name__", type(spec).__name__), "factory", spec)
    if not isinstance(spec, str) or not spec:
        raise SetupError(f"policy must be a non-empty string, got {spec!r}; {_policy_choices()}")
    if spec in policies.POLICY_ENTRY_POINTS:
        return PolicySpec(spec, "builtin", spec)
    if Path(spec).exists() or Path(spec + ".zip").exists():
        return PolicySpec(spec, "saved", spec)
    if os.sep in spec or "/" in spec or Path(spec).suffix:
        raise SetupError(f"no saved model at {spec!r}; {_policy_choices()}")
    raise SetupError(f"unknown policy {spec!r}; {_policy_choices()}")


def resolve_scenarios(scenario: str | Sequence[str] | None, default: Sequence[str] = DEFAULT_SUITE) -> tuple[str, ...]:
    """Returns the scenarios of a suite: None -> `default`, "all" -> every scenario, else the names given.

    Raises SetupError naming the scenarios that exist if a name is unknown or the list is empty.
    """
    if scenario is None:
        return tuple(default)
    names = [scenario] if isinstance(scenario, str) else list(scenario)
    if not names:
        raise SetupError(f"no scenario given; choose from {', '.join(SCENARIOS)}, or all")
    if "all" in names:
        return tuple(SCENARIOS)
    for name in names:
        if name not in SCENARIOS:
            raise SetupError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}, or all")
    return tuple(dict.fromkeys(names))


def default_workers() -> int:
    """Returns the worker processes used by default: every core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def make_env(scenario: str, env_kwargs: Mapping[str, Any] | None = None, render_mode: str | None = "rgb_array",
             env_id: str = nav_gym.ENV_ID) -> gym.Env:
    """Returns ``gym.make(env_id, scenario=scenario, render_mode=render_mode, **env_kwargs)``.

    ``env_kwargs`` are keywords of :class:`nav_gym.envs.config.EnvConfig` and of ``gym.make``
    (e.g. ``max_episode_steps``). The default render mode "rgb_array" costs nothing until
    ``render()`` is called, and rendering changes no result.
    """
    kwargs = {key: value for key, value in dict(env_kwargs or {}).items() if key not in _NOT_INHERITED}
    kwargs["scenario"] = scenario
    return gym.make(env_id, render_mode=render_mode, **kwargs)


class _Runner:
    """Builds and caches one environment and one policy per scenario; runs episodes with them.

    Each worker process owns one; with ``workers=1`` the calling process does.
    """

    def __init__(self, spec: PolicySpec, env_kwargs: Mapping[str, Any], env_id: str = nav_gym.ENV_ID) -> None:
        self.spec = spec
        self.env_kwargs = dict(env_kwargs)
        self.env_id = env_id
        self.trained_scenario: str | None = None
        self._saved: Policy | None = None
        self._pairs: dict[str, tuple[gym.Env, Policy]] = {}

    def saved_policy(self) -> Policy | None:
        """Returns the loaded saved policy (None for other kinds), loading it on first use."""
        if self.spec.kind != "saved":
            return None
        if self._saved is None:
            try:
                self._saved = policies.load_saved_policy(self.spec.target)
            except FileNotFoundError as error:
                raise SetupError(f"no saved model at {self.spec.target!r} ({error}); {_policy_choices()}") from None
            except (ImportError, ValueError) as error:
                raise SetupError(f"the model at {self.spec.target!r} cannot be loaded: {error}") from None
        return self._saved

    def pair(self, scenario: str) -> tuple[gym.Env, Policy]:
        """Returns the (environment, policy) of `scenario`, building them on first use."""
        if scenario not in self._pairs:
            env = make_env(scenario, self.env_kwargs, env_id=self.env_id)
            try:
                if self.spec.kind == "saved":
                    policy = self.saved_policy()
                elif self.spec.kind == "builtin":
                    try:
                        policy = policies.load_policy_factory(self.spec.target)(env)
                    except ImportError as error:  # an optional extra it needs is missing (the oracle's OMPL)
                        raise SetupError(f"policy {self.spec.target!r} cannot be built: {error}") from None
                else:
                    policy = self.spec.target(env)
            except BaseException:
                env.close()
                raise
            self._pairs[scenario] = (env, policy)
        return self._pairs[scenario]

    def run(self, scenario: str, index: int, seed: int, record_trace: bool = False, render: bool = False):
        """Returns (record, trace, frames) of episode `index` of `scenario`."""
        env, policy = self.pair(scenario)
        record, trace, frames = run_episode(env, policy, seed, record_trace=record_trace, render=render,
                                            policy_name=self.spec.label)
        record = {**{key: record.pop(key) for key in ("policy", "scenario", "robot")}, "episode": index, **record}
        return record, trace, frames

    def close(self) -> None:
        """Closes every environment."""
        for env, _ in self._pairs.values():
            env.close()
        self._pairs.clear()


_MISSING = object()


def _spaces(env_id: str, kwargs: Mapping[str, Any]) -> tuple[Any, Any, str]:
    """Returns (observation space, action space, control mode) of the environment ``kwargs`` make."""
    env = make_env(kwargs.get("scenario", "empty"), {k: v for k, v in kwargs.items() if k != "scenario"},
                   render_mode=None, env_id=env_id)
    try:
        return env.observation_space, env.action_space, env.unwrapped.config.control_mode
    finally:
        env.close()


def _check_overrides(env_id: str, trained: Mapping[str, Any], final: Mapping[str, Any]) -> None:
    """Raises SetupError naming each setting of ``final`` that changes the spaces or the control mode of
    the environment a saved policy was trained with (``trained``)."""
    changed = [key for key in final if key != "scenario" and final[key] != trained.get(key, _MISSING)]
    if not changed:
        return
    reference = _spaces(env_id, trained)
    culprits = []
    for key in changed:
        if _spaces(env_id, {**trained, key: final[key]}) != reference:
            culprits.append(f"{key}={final[key]!r} (trained with {trained.get(key, 'the default')!r})")
    if culprits:
        raise SetupError(f"the saved policy was trained on other spaces or another control mode: "
                         f"{', '.join(culprits)} would change them; leave these settings as they were trained")



def open_runner(policy_spec: str | Callable[[gym.Env], Policy] | PolicySpec, scenario: str | None,
                robot: str | None = None, env_kwargs: Mapping[str, Any] | None = None) -> _Runner:
    """Returns a runner whose environment and policy for `scenario` are built, so every input is checked.

    The runner's ``env_id`` and ``env_kwargs`` are those a saved policy was trained with (without
    its scenario), overridden by `env_kwargs`, with ``robot`` set: `robot`, else the saved
    policy's, else EnvConfig's default. `scenario` None is the saved policy's own scenario (else
    the default suite's first). Raises SetupError for an unknown policy or robot, a missing model,
    a bad setting or an override that contradicts the saved policy.
    """
    spec = resolve_policy(policy_spec)
    user_kwargs = dict(env_kwargs or {})
    for key in ("scenario", "robot"):
        if key in user_kwargs:
            raise SetupError(f"pass {key} as its own argument, not in env_kwargs")
    runner = _Runner(spec, {})
    try:
        saved = runner.saved_policy()
        trained = dict(getattr(saved, "env_kwargs", None) or {})
        trained = {key: value for key, value in trained.items() if key not in _NOT_INHERITED}
        runner.env_id = str(getattr(saved, "env_id", None) or nav_gym.ENV_ID)
        runner.trained_scenario = trained.pop("scenario", None)
        base_kwargs = {**trained, **user_kwargs}
        robot = robot if robot is not None else base_kwargs.get("robot", EnvConfig.robot)
        if robot not in ROBOTS:
            raise SetupError(f"unknown robot {robot!r}; choose from {', '.join(sorted(ROBOTS))}")
        base_kwargs["robot"] = robot
        runner.env_kwargs = base_kwargs
        if scenario is None:
            scenario = runner.trained_scenario or DEFAULT_SUITE[0]
        try:
            if saved is not None and trained:
                _check_overrides(runner.env_id, trained, base_kwargs)
            runner.pair(scenario)
        except SetupError:
            raise
        except (TypeError, ValueError) as error:
            raise SetupError(f"bad environment setting: {' '.join(str(error).split())}") from None
    except BaseException:
        runner.close()
        raise
    return runner


# --------------------------------------------------------------------------- worker processes

_WORKER_RUNNER: _Runner | None = None


def _init_worker(spec: PolicySpec, env_kwargs: dict[str, Any], env_id: str) -> None:
    global _WORKER_RUNNER
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle
    _WORKER_RUNNER = _Runner(spec, env_kwargs, env_id)


def _run_in_worker(scenario: str, index: int, seed: int):
    assert _WORKER_RUNNER is not None, "worker not initialised"
    return _WORKER_RUNNER.run(scenario, index, seed)[0]


def _check_count(name: str, value: Any, lowest: int) -> int:
    """Returns `value` as an int (:func:`nav_gym.validation.integer`); its error is a SetupError."""
    try:
        return integer(name, value, at_least=lowest)
    except ValueError as error:
        raise SetupError(str(error)) from None

