"""The study's only contact with training and evaluation: re-point these functions when those interfaces move.

Training is ``agents.training.run.main(argv)`` (``nav-gym train``, ``python train.py``) called in the
task's own process: every study task runs in a fresh Ray worker process (``max_calls=1``), which
already gives the isolation a subprocess would (a crash or an out-of-memory kill ends that worker
only, and Ray reports it), without a second interpreter start and with train's exceptions reaching
the task as exceptions.

Evaluation uses the public functions of :mod:`nav_gym.evaluation.evaluator`: ``evaluate`` for the held-out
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

__all__ = ["check_train_argv", "train", "held_out_episodes", "render_episode", "write_video"]


def check_train_argv(argv: list[str]) -> None:
    """Raises ValueError if train.py's parser rejects `argv` (an unknown option, a bad type), before any run starts."""
    import io

    import tyro

    from agents.training.settings import Train

    stream = io.StringIO()
    try:
        with contextlib.redirect_stdout(stream), contextlib.redirect_stderr(stream):
            tyro.cli(Train, args=list(argv))  # as train parses them: the older spellings are refused
    except SystemExit:
        raise ValueError(f"train_args: train.py rejects them: {_message(stream.getvalue())}") from None


def _message(text: str) -> str:
    """Returns the last line of train.py's output that says something before tyro's "For full helptext" hint
    (which wraps over several lines when the program's path is long), box drawing dropped."""
    lines = [line.strip(" \t│╭╮╰╯─-") for line in text.splitlines()]
    hint = next((i for i, line in enumerate(lines) if line.startswith("For full helptext")), len(lines))
    lines = [line for line in lines[:hint] if line]
    return lines[-1] if lines else "(no output)"


def train(argv: list[str], log: Path) -> None:
    """Runs ``agents.training.run.main(argv)`` with its output appended to `log`; raises RuntimeError on a non-zero exit.

    The error's message ends with the last line train.py wrote (its error for a bad argument).
    """
    from agents.training.run import main

    with open(log, "a", encoding="utf-8") as stream, contextlib.redirect_stdout(stream), \
            contextlib.redirect_stderr(stream):
        try:
            code = main(list(argv))
        except SystemExit as exit_:  # tyro rejects an argument with sys.exit: a failure of this run, not of the worker
            code = exit_.code if isinstance(exit_.code, int) else 2
    if code != 0:
        raise RuntimeError(f"train.py exited with {code}: {_message(log.read_text(encoding='utf-8', errors='replace'))}")


def _policy_spec(policy: str, model: Path | None) -> Any:
    """Returns what nav_gym.evaluation.evaluator takes: a built-in name, or the saved `model` labelled `policy`."""
    if model is None:
        return policy
    from nav_gym.evaluation.evaluator import PolicySpec

    return PolicySpec(label=policy, kind="saved", target=str(model))


def held_out_episodes(policy: str, model: Path | None, scenario: str, robot: str, episodes: int, seed: int,
                      env_kwargs: Mapping[str, Any], out_dir: Path) -> list[dict[str, Any]]:
    """Returns the records of episodes seed, ..., seed + episodes - 1, which ``nav_gym.evaluation.evaluator.evaluate``
    plays and writes into `out_dir` (episodes.csv, summary.csv and summary.json).

    `policy` is a built-in name (`model` None) or the label of the saved `model`.
    """
    from nav_gym.evaluation.evaluator import evaluate

    records, _ = evaluate(_policy_spec(policy, model), scenario, robot, episodes=episodes, seed=seed, workers=1,
                          env_kwargs=dict(env_kwargs), out_dir=out_dir, video=False, plots=False, progress=False)
    return records


def render_episode(policy: str, model: Path | None, scenario: str, robot: str, seed: int,
                   env_kwargs: Mapping[str, Any]) -> tuple[dict[str, Any], list[np.ndarray], float]:
    """Returns (record, frames, fps) of one rendered episode reset with `seed`."""
    from nav_gym.evaluation.evaluator import open_runner, run_episode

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
    from nav_gym.reporting import write_video as write

    return write(frames, path, fps=fps)
