"""Resuming a training run: which saved model to continue, loading it, and its replay buffer.

A run directory is resumable when it has a readable config.json (:func:`agents.rl.run_files.describe_unresumable`
says why not otherwise, in one line). :func:`resume_source` returns its saved models newest first;
:func:`load_newest` loads the first one that loads (a damaged file falls back to the next older
model, with a note); :func:`restore_buffer` loads the replay buffer saved with it, or schedules a
warm-up that refills it (:func:`agents.training.checkpoints.warm_up_without_buffer`). Nothing here
writes to the run directory: ``train.py`` writes only once the resume has succeeded.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import platform
import subprocess
import sys
from importlib.metadata import version
from typing import Any

import gymnasium
import stable_baselines3
import torch
from stable_baselines3.common.vec_env import VecNormalize

import nav_gym
from agents.rl import run_files as layout
from agents.training.checkpoints import read_replay_buffer, warm_up_without_buffer
from agents.training.sb3 import algorithm_class, folderless_logger

__all__ = ["ResumeError", "NEVER_ADOPTED", "adopt_saved", "resume_source", "load_newest", "restore_buffer", "versions", "run_config"]


class ResumeError(ValueError):
    """A run that cannot be resumed; the message is one line."""


def resume_source(path: str) -> tuple[str, dict[str, Any], list[tuple[int, str]]]:
    """Returns (run dir, saved config, saved models newest first) of ``--resume PATH`` (a run dir or a model .zip).

    The list is empty when the run stopped before its first checkpoint (it restarts from step 0).
    Raises ResumeError with the one-line reason when the run cannot be resumed.
    """
    if os.path.isfile(path):
        try:
            files = layout.run_files(path)
            run = os.path.dirname(os.path.abspath(files.config))
            return run, layout.read_config(run), [(-1, files.model)]
        except (FileNotFoundError, ValueError) as e:
            raise ResumeError(f"--resume: {e}") from None
    reason = layout.describe_unresumable(path)
    if reason is not None:
        raise ResumeError(f"--resume: {reason}")
    run = os.path.abspath(path)
    return run, layout.read_config(run), layout.resume_candidates(run)


def _jsonable(value: Any) -> Any:
    """Returns ``value`` as it reads back from JSON (tuples become lists)."""
    return json.loads(json.dumps(value))


NEVER_ADOPTED = ("resume", "out_dir", "total_timesteps")
"""Settings a resume never takes from the saved run as they are (``out_dir`` is the resumed run's own folder,
``total_timesteps`` its target unless another is given)."""


def adopt_saved(args: Any, saved: dict[str, Any], defaults: Any, run_fields: tuple[str, ...]) -> Any:
    """Returns the dataclass ``args`` with every setting left at its default (``defaults``) taken from the saved
    run's ``saved`` arguments: the ``run_fields`` (given with another value than the saved one they are a
    ResumeError), the others (evaluation, checkpoints, seed, logging: given, they apply to the resumed part),
    and the run's own ``total_timesteps`` unless another is given."""
    changes: dict[str, Any] = {}
    for name in run_fields:
        if name not in saved:
            continue
        current, saved_value = _jsonable(getattr(args, name)), saved[name]
        if current == saved_value:
            continue
        if current == _jsonable(getattr(defaults, name)):
            changes[name] = tuple(saved_value) if isinstance(saved_value, list) else saved_value
        else:
            raise ResumeError(f"--resume: --{name.replace('_', '-')} is {current!r} but the saved run has "
                              f"{saved_value!r}; resume with the run's settings")
    for field in dataclasses.fields(args):
        name = field.name
        if name in run_fields or name in NEVER_ADOPTED or name not in saved:
            continue
        if _jsonable(getattr(args, name)) == _jsonable(getattr(defaults, name)) != saved[name]:
            changes[name] = tuple(saved[name]) if isinstance(saved[name], list) else saved[name]
    if "total_timesteps" in saved and args.total_timesteps == defaults.total_timesteps:
        changes["total_timesteps"] = saved["total_timesteps"]  # continue to the run's own target
    return dataclasses.replace(args, **changes)


def load_newest(candidates: list[tuple[int, str]], venv: Any, *, algorithm: str, residual: bool, normalize: bool,
                normalize_reward: bool, tensorboard_log: str | None, verbose: int) -> tuple[Any, Any, Any]:
    """Returns (model, its RunFiles, venv as wrapped) of the first saved model of ``candidates`` that loads.

    With ``normalize`` the model's VecNormalize statistics wrap ``venv`` (training on, reward
    normalisation as the algorithm's). Raises ResumeError listing every failure if none loads.
    """
    failures = []
    for _, path in candidates:
        try:
            files = layout.run_files(path)
            wrapped = venv
            if normalize:
                if not os.path.isfile(files.vecnormalize):
                    raise FileNotFoundError(f"missing VecNormalize statistics {files.vecnormalize}")
                wrapped = VecNormalize.load(files.vecnormalize, venv)
                wrapped.training, wrapped.norm_reward = True, normalize_reward
            model = algorithm_class(algorithm, residual).load(files.model, env=wrapped, device="cpu",
                                               tensorboard_log=tensorboard_log, verbose=verbose)
            if tensorboard_log is None:
                model.set_logger(folderless_logger(verbose))
            return model, files, wrapped
        except Exception as e:  # noqa: BLE001  (a damaged file: try the next older model)
            failures.append(f"{os.path.basename(path)}: {' '.join(str(e).split())[:200]}")
            print(f"cannot resume from {path}: {failures[-1]}", file=sys.stderr)
    raise ResumeError(f"--resume: no saved model of the run can be loaded ({'; '.join(failures)})")


def restore_buffer(model: Any, files: Any, warm_up_steps: int) -> None:
    """Loads the replay buffer saved with ``files`` into ``model``, or makes it refill the buffer for
    ``warm_up_steps`` env steps first (off-policy models only)."""
    if not hasattr(model, "replay_buffer"):
        return
    if os.path.isfile(files.replay_buffer):
        try:
            read_replay_buffer(model, files.replay_buffer)
            print(f"loaded replay buffer {files.replay_buffer} ({model.replay_buffer.size()} transitions)")
            return
        except Exception as e:  # noqa: BLE001
            print(f"cannot load the replay buffer {files.replay_buffer} ({e})", file=sys.stderr)
    until = warm_up_without_buffer(model, warm_up_steps)
    print(f"no replay buffer saved with {files.model}: warm-up, refilling it until step {until} before training")


def versions() -> dict[str, str]:
    """Returns the versions of Python and the libraries, and the git commit of the code (for config.json)."""
    out = {"python": platform.python_version(), "nav_gym": nav_gym.__version__,
           "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
           "gymnasium": gymnasium.__version__}
    try:
        out["pybullet"] = version("pybullet")
    except Exception:  # noqa: BLE001
        pass
    try:
        here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the checkout
        out["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                                           timeout=5).stdout.strip()
    except Exception:  # noqa: BLE001
        pass
    return out


def run_config(args: Any, env_kwargs: dict[str, Any], hyperparameters: Any, saved_config: dict[str, Any] | None,
               resumed_from: str | None, same_run: bool, env_id: str) -> dict[str, Any]:
    """Returns the content of a run's config.json (JSON types): the settings of ``train.py``'s ``args``,
    the env id and kwargs, the hyperparameters, versions; a resumed run keeps its start time and
    lists its resumes."""
    now = datetime.datetime.now().isoformat(timespec="seconds")
    arguments = dataclasses.asdict(args)
    config = {
        "algorithm": args.algo, "residual": args.residual, "residual_scale": args.residual_scale,
        "normalize": args.normalize, "env_id": env_id, "env_kwargs": env_kwargs,
        "hyperparameters": dataclasses.asdict(hyperparameters), "args": arguments, "command": sys.argv,
        "started": now, "versions": versions(), "resumes": [],
    }
    if saved_config is not None:
        config["started"] = saved_config.get("started", now)
        config["resumes"] = list(saved_config.get("resumes", [])) + [{"from": resumed_from, "at": now,
                                                                        "args": arguments}]
        if not same_run:
            config["resumed_from"] = resumed_from
    return json.loads(json.dumps(config))
