"""The study's only contact with training and evaluation: re-point these functions when those interfaces move.

Training is :func:`agents.training.run.train` called with the task's typed settings in the task's own
process: every study task runs in a fresh Ray worker process (``max_calls=1``), which already gives
the isolation a subprocess would (a crash or an out-of-memory kill ends that worker only, and Ray
reports it), without a second interpreter start and with training's exceptions reaching the task as
exceptions.

Evaluation uses the public functions of :mod:`nav_gym.evaluation`: ``evaluate`` for the held-out
episodes (:func:`held_out_episodes`), ``open_runner`` + ``run_episode`` to render one episode, and
``PolicySpec`` to label a saved model with its path relative to the study folder (the ``policy``
column of episodes.csv).
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agents.training.settings import TrainSettings
from nav_gym.cli.settings import CommandError
from nav_gym.evaluation import PolicySpec, evaluate, open_runner, run_episode
from nav_gym.reporting import write_video as write

__all__ = ["train", "held_out_episodes", "render_episode", "write_video"]


def train(settings: TrainSettings, log: Path) -> None:
    """Trains with `settings` (:func:`agents.training.run.train`), its output appended to `log`; raises
    RuntimeError naming the exit status and the error if the run does not end with status 0."""
    from agents.training.run import train as run  # SB3 and torch: in the worker that trains

    with open(log, "a", encoding="utf-8") as stream, contextlib.redirect_stdout(stream), \
            contextlib.redirect_stderr(stream):
        try:
            code, error = run(settings), ""
        except CommandError as refused:  # settings training refuses: a failure of this run, not of the worker
            code, error = 2, " ".join(str(refused).split())
            print(f"nav-gym train: error: {error}")
    if code != 0:
        raise RuntimeError(f"training exited with {code}" + (f": {error}" if error else f" (see {log.name})"))


def _policy_spec(policy: str, model: Path | None) -> Any:
    """Returns what nav_gym.evaluation takes: a built-in name, or the saved `model` labelled `policy`."""
    if model is None:
        return policy
    return PolicySpec(label=policy, kind="saved", target=str(model))


def held_out_episodes(policy: str, model: Path | None, scenario: str, robot: str, episodes: int, seed: int,
                      env_kwargs: Mapping[str, Any], out_dir: Path) -> list[dict[str, Any]]:
    """Returns the records of episodes seed, ..., seed + episodes - 1, which ``nav_gym.evaluation.evaluate``
    plays and writes into `out_dir` (episodes.csv, summary.csv and summary.json).

    `policy` is a built-in name (`model` None) or the label of the saved `model`.
    """
    records, _ = evaluate(_policy_spec(policy, model), scenario, robot, episodes=episodes, seed=seed, workers=1,
                          env_kwargs=dict(env_kwargs), out_dir=out_dir, video=False, plots=False, progress=False)
    return records


def render_episode(policy: str, model: Path | None, scenario: str, robot: str, seed: int,
                   env_kwargs: Mapping[str, Any]) -> tuple[dict[str, Any], list[np.ndarray], float]:
    """Returns (record, frames, fps) of one rendered episode reset with `seed`."""
    runner = open_runner(_policy_spec(policy, model), scenario, robot, dict(env_kwargs))
    try:
        env, loaded = runner.pair(scenario)
        fps = float(env.unwrapped.config.control_frequency)
        record, _, frames = run_episode(env, loaded, seed, render=True, policy_name=policy)
    finally:
        runner.close()
    return record, frames, fps


def write_video(frames: list[np.ndarray], path: Path, fps: float) -> Path:
    """Writes the frames as an MP4; returns the path written."""
    return write(frames, path, fps=fps)
