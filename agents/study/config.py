"""The comparison study as data, and its plan: which tasks exist, which are done, where each one lands.

A study is a :class:`StudyConfig` (robot, settings, methods, seeds, budget, evaluation). Its plan
is a list of :class:`Task`: one per (setting, learned method, seed), which trains and then
evaluates, and one per (setting, built-in method), which only evaluates. A task's results land
at once in its directory under the study's folder (see :mod:`agents.study.tasks`), with a
``result.json`` that holds the task's spec; a task is *done* when that file exists with the
same spec, so a stopped study resumes by planning again and running what is not done.

Layout of a study folder (paths relative to it)::

    runs/<setting>/<method>/seed<k>/   a learned run: model.zip, config.json (train.py's; vecnormalize.pkl if the run normalised),
                                       curve.csv, episodes.csv, summary.csv, result.json
    runs/<setting>/<method>/           a built-in method's evaluation: episodes.csv, summary.csv, result.json
    videos/<setting>-<method>.mp4      every method on the same held-out episode (videos/index.json)
    log.jsonl                          one line per event (task done, attempt failed, invocation)
    summary.json, table.md             the report (agents.study.report)
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import io
import json
import os
from pathlib import Path
from typing import Any

import nav_gym
from agents.rl.validation import VALIDATION_SEED
from agents.training.settings import (TrainSettings, canonical_env, settings_json, settings_of,
                                      train_overrides)
from nav_gym.cli.settings import env_settings
from nav_gym.envs.env import DEFAULT_MAX_EPISODE_STEPS
from nav_gym.evaluation.runner import DEFAULT_EPISODES, DEFAULT_SEED
from nav_gym.evaluation.suites import REFERENCE_POLICIES, SETTINGS
from nav_gym.reporting import write_json
from nav_gym.robots import ROBOTS
from nav_gym.validation import integer, non_negative_int

__all__ = ["Method", "METHODS", "StudyConfig", "Task", "plan", "train_settings", "comparable", "is_done", "read_json",
           "write_json_atomic", "append_event"]


@dataclasses.dataclass(frozen=True)
class Method:
    """A compared method: a built-in policy (``algo`` None) or an SB3 algorithm, residual or pure."""

    name: str
    algo: str | None = None
    residual: bool = False

    @property
    def learned(self) -> bool:
        return self.algo is not None


METHODS: dict[str, Method] = {
    "residual_sac": Method("residual_sac", "sac", True),
    "pure_sac": Method("pure_sac", "sac", False),
    "residual_td3": Method("residual_td3", "td3", True),
    "pure_td3": Method("pure_td3", "td3", False),
    **{name: Method(name) for name in REFERENCE_POLICIES},
}
"""Every method the study knows, by name."""

DEFAULT_METHODS = ("residual_sac", "pure_sac", "residual_td3") + REFERENCE_POLICIES


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """The study: every learned method is trained on the setting it is evaluated on.

    The default study: the iiwa on cluttered, shelf and sparse; residual SAC, pure
    SAC, residual TD3, the reference and its two ablations; 3 training seeds of 1e5 env steps;
    100 held-out episodes per policy; a learning curve from step 0 (``curve_every`` steps, each
    point ``curve_episodes`` episodes on the training run's own evaluation env, the validation seeds 50000 + i).
    """

    robot: str = "kuka_iiwa"
    """Robot (nav_gym.robots.ROBOTS)."""
    settings: tuple[str, ...] = ("cluttered", "shelf", "sparse")
    """Settings (nav_gym.evaluation.suites.SETTINGS): a scenario, possibly with changed environment settings."""
    methods: tuple[str, ...] = DEFAULT_METHODS
    """Methods (agents.study.config.METHODS)."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Training seeds of every learned method."""
    timesteps: int = 100_000
    """Env steps per training run."""
    eval_episodes: int = DEFAULT_EPISODES
    """Held-out evaluation episodes per policy (per training seed of a learned method)."""
    eval_seed: int = DEFAULT_SEED
    """Reset seed of held-out episode 0 (episode i: eval_seed + i)."""
    curve_every: int = 10_000
    """Env steps between two points of a learning curve."""
    curve_episodes: int = 20
    """Episodes per learning-curve point."""
    max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS
    """Time limit of an episode (control steps), training and evaluation alike."""
    train_args: str = ""
    """Further nav-gym train options of every learned run, one string, e.g. --train-args='--learning-starts 500'."""
    video: bool = True
    """Render every method on the same held-out episode of each setting."""

    def __post_init__(self) -> None:
        if self.robot not in ROBOTS:
            raise ValueError(f"robot must be one of {sorted(ROBOTS)}, got {self.robot!r}")
        for name, values in (("settings", self.settings), ("methods", self.methods), ("seeds", self.seeds)):
            if len(values) == 0 or len(set(values)) != len(values):
                raise ValueError(f"{name} must be a non-empty list without repeats, got {list(values)}")
        for name in self.settings:
            if name not in SETTINGS:
                raise ValueError(f"settings must be drawn from {list(SETTINGS)}, got {name!r}")
        for name in self.methods:
            if name not in METHODS:
                raise ValueError(f"methods must be drawn from {list(METHODS)}, got {name!r}")
        for name, lowest in (("timesteps", 1), ("eval_episodes", 1), ("curve_every", 1), ("curve_episodes", 1),
                             ("max_episode_steps", 1), ("eval_seed", 0)):
            integer(name, getattr(self, name), at_least=lowest)
        for seed in self.seeds:
            non_negative_int("seeds", seed)
            if seed >= min(VALIDATION_SEED, self.eval_seed) - 1:
                raise ValueError(f"seeds must be < {min(VALIDATION_SEED, self.eval_seed) - 1} (a run trains below the "
                                 f"validation seeds, {VALIDATION_SEED} + i, and the held-out ones), got {seed}")
        train_overrides(self.train_args)  # raises ValueError naming train_args for options train does not take

    @property
    def learned(self) -> tuple[str, ...]:
        return tuple(m for m in self.methods if METHODS[m].learned)


@dataclasses.dataclass(frozen=True)
class Task:
    """One unit of work: train (learned) then evaluate, or evaluate only (built-in)."""

    setting: str
    method: str
    seed: int | None
    spec: dict[str, Any]

    @property
    def label(self) -> str:
        return f"{self.setting}/{self.method}" + ("" if self.seed is None else f"/seed{self.seed}")

    @property
    def directory(self) -> str:
        """The task's folder relative to the study's."""
        return f"runs/{self.label}"


def env_kwargs(config: StudyConfig, name: str) -> dict[str, Any]:
    """Returns the gym.make keywords of setting `name` without scenario and robot (EnvConfig fields + time limit)."""
    _, fields = SETTINGS[name]
    return {**fields, "max_episode_steps": config.max_episode_steps}


def train_settings(config: StudyConfig, name: str, method: Method, seed: int) -> TrainSettings:
    """Returns the settings of one run, without its run directory (the task chooses it)."""
    from agents.rl.hyperparameters import HYPERPARAMETERS  # torch: loaded when a study plans, not for --help

    scenario, fields = SETTINGS[name]
    settings = TrainSettings(
        algo=str(method.algo), residual=method.residual, scenario=scenario, robot=config.robot,
        max_episode_steps=config.max_episode_steps, env=canonical_env(fields), total_timesteps=config.timesteps,
        seed=seed, eval_freq=config.curve_every, eval_episodes=config.curve_episodes,
        # A study keeps what it reports: no checkpoints, no replay buffer, no TensorBoard logs.
        checkpoint_freq=0, save_replay_buffer=False, tensorboard=False, progress_bar=False,
        # It reports the final model on held-out seeds: no model selection on the validation seeds.
        select_episodes=0,
        # The buffer never holds more than timesteps transitions: that size trains identically, in less memory.
        buffer_size=min(HYPERPARAMETERS[str(method.algo)]().buffer_size, config.timesteps))
    overrides = train_overrides(config.train_args)
    if "env" in overrides:
        overrides["env"] = canonical_env({**env_settings(settings.env), **env_settings(overrides["env"])})
    return dataclasses.replace(settings, **overrides)


def plan(config: StudyConfig) -> list[Task]:
    """Returns the study's tasks: built-in evaluations first (videos need the reference's), then the runs."""
    tasks: list[Task] = []
    for name in config.settings:
        scenario, _ = SETTINGS[name]
        common = {"env_id": nav_gym.ENV_ID, "robot": config.robot, "scenario": scenario,
                  "env_kwargs": env_kwargs(config, name), "eval_episodes": config.eval_episodes,
                  "eval_seed": config.eval_seed}
        for method_name in config.methods:
            method = METHODS[method_name]
            if not method.learned:
                tasks.append(Task(name, method_name, None, {"kind": "evaluate", "policy": method_name, **common}))
    # Runs method by method, in the order of config.methods (the residual SAC of the bar first): Ray starts
    # tasks in the order they are submitted, so a study cut short holds whole methods, not whole settings.
    for method_name in config.learned:
        method = METHODS[method_name]
        for name in config.settings:
            scenario, _ = SETTINGS[name]
            for seed in config.seeds:
                spec = {"kind": "train", "algo": method.algo, "residual": method.residual, "seed": seed,
                        "timesteps": config.timesteps,
                        "train": settings_json(train_settings(config, name, method, seed)),
                        "env_id": nav_gym.ENV_ID, "robot": config.robot, "scenario": scenario,
                        "env_kwargs": env_kwargs(config, name), "eval_episodes": config.eval_episodes,
                        "eval_seed": config.eval_seed}
                tasks.append(Task(name, method_name, seed, spec))
    return tasks


def read_json(path: Path) -> Any:
    """Returns the JSON content of `path`, or None if it is missing or unreadable."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError):
        return None


def write_json_atomic(obj: Any, path: Path) -> None:
    """Writes `obj` as strict JSON to `path` through a temporary file and os.replace."""
    tmp = path.with_name(f".{path.name}.tmp")
    write_json(obj, tmp)
    os.replace(tmp, path)


def append_event(path: Path, event: dict[str, Any]) -> None:
    """Appends `event`, stamped with the UTC time ("at"), as one JSON line to `path`."""
    event = {"at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"), **event}
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(event) + "\n")


POST_TRAINING_FIELDS = ("select_episodes",)
"""Train settings that act after the final model is saved, so they do not make two runs different."""


def comparable(spec: Any) -> Any:
    """Returns a task spec as JSON types, a spec recorded with ``train_argv`` (the run's ``nav-gym train``
    arguments, as studies recorded them before they recorded the settings) with the settings those ask for
    instead (:func:`agents.training.settings.settings_of`), so that it compares equal to a planned spec with
    the same settings, whatever their spelling (``--env-kwargs '{}'`` before ``--env KEY=VALUE``, options in
    another order), and without :data:`POST_TRAINING_FIELDS`."""
    spec = json.loads(json.dumps(spec))
    if isinstance(spec, dict) and isinstance(spec.get("train_argv"), list):
        try:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                settings = settings_of(spec["train_argv"])
        except (SystemExit, ValueError):  # arguments train does not take: not the same run as any planned one
            return spec
        spec = {("train" if key == "train_argv" else key): (settings if key == "train_argv" else value)
                for key, value in spec.items()}
    if isinstance(spec, dict) and isinstance(spec.get("train"), dict):
        # What happens after training (the model selection on the validation seeds) does not change the run the
        # study evaluates (its final model.zip): it does not make two runs different.
        spec["train"] = {k: v for k, v in spec["train"].items() if k not in POST_TRAINING_FIELDS}
    return spec


def is_done(out: Path, task: Task) -> bool:
    """Returns True if `task`'s results are in `out` with the same spec.

    Raises ValueError if its folder holds the results of a different spec (another budget or
    other arguments): those are never overwritten; choose another study folder.
    """
    saved = read_json(out / task.directory / "result.json")
    if saved is None:
        return False
    if comparable(saved.get("spec")) != comparable(task.spec):
        raise ValueError(f"{out / task.directory} holds a finished {task.label} made with other settings "
                         f"(its result.json spec differs from the planned one); study folders must hold one study: "
                         "choose another --out, or move that folder away")
    return True
