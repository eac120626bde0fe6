"""The layout of a training run's directory, in one place (train.py, agents.rl.loading and the comparison read it).

A run directory written by ``train.py`` holds::

    config.json                              the whole config (algorithm, residual, scale, env id and kwargs, args)
    model.zip, vecnormalize.pkl              final model and observation statistics
    replay_buffer.pkl                        final replay buffer (SAC/TD3)
    best/best_model.zip, best/vecnormalize.pkl               best model by periodic evaluation
    checkpoints/model_<N>_steps.zip, model_vecnormalize_<N>_steps.pkl, model_replay_buffer_<N>_steps.pkl
    eval/curve.csv, eval/episodes.csv        periodic evaluation on the validation seeds (agents.training.periodic_evaluation)
    eval/models/model_<N>_steps.zip          the model of every curve point (N = 0: the reference)
    selection.json, selection/               the model selection (agents.training.selection): the chosen model and why
    tb/                                      TensorBoard logs

A run directory given as a policy (:func:`run_files`) means the model that ``selection.json`` chose
(the reference's step-0 model unless a candidate beat it on the validation seeds), or ``model.zip``
when the run has no selection; ``<run>/model.zip`` always names the final model.

A saved model is the set (model .zip, VecNormalize statistics, optional replay buffer) that
:class:`RunFiles` names. Checkpoints are written file by file to a temporary name and renamed
(:mod:`agents.training.checkpoints`), the model last, so a model file that exists is complete and its
statistics exist beside it. :func:`resume_candidates` lists a run's saved models newest first;
:func:`describe_unresumable` gives the one-line reason a directory cannot be resumed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import zipfile

__all__ = ["SELECTION_NAME", "SELECTION", "selected_model", "CONFIG_NAME", "MODEL_NAME", "VECNORMALIZE_NAME", "REPLAY_BUFFER_NAME", "CHECKPOINTS", "BEST", "BEST_MODEL_NAME", "EVAL",
           "TENSORBOARD", "RUN_MARKERS", "RunFiles", "run_files", "final_files", "checkpoint_files",
           "model_steps", "resume_candidates", "read_config", "describe_unresumable", "holds_run",
           "is_temporary", "EXPECTED_FILES", "default_run_dir"]

CONFIG_NAME = "config.json"
MODEL_NAME = "model.zip"
VECNORMALIZE_NAME = "vecnormalize.pkl"
REPLAY_BUFFER_NAME = "replay_buffer.pkl"
CHECKPOINTS = "checkpoints"
BEST = "best"
BEST_MODEL_NAME = "best_model.zip"
EVAL = "eval"
SELECTION_NAME = "selection.json"
SELECTION = "selection"
TENSORBOARD = "tb"
RUN_MARKERS = (CONFIG_NAME, MODEL_NAME, CHECKPOINTS, BEST)
"""A directory holding any of these holds a run."""

_CHECKPOINT_STEM = re.compile(r"^(?P<prefix>.+)_(?P<steps>\d+)_steps$")
_CHECKPOINT_MODEL = re.compile(r"^model_(\d+)_steps\.zip$")
_TEMPORARY = re.compile(r"^\..+\.tmp-\d+(\.\w+)?$")

EXPECTED_FILES = (f"expected a run directory with {CONFIG_NAME} and {MODEL_NAME} (plus {VECNORMALIZE_NAME} if it was "
             f"trained with normalize), or a model .zip inside it (best/best_model.zip, "
             f"checkpoints/model_<N>_steps.zip)")


@dataclasses.dataclass(frozen=True)
class RunFiles:
    """The files that belong to one saved model of a run (paths; the optional ones may not exist)."""

    config: str
    model: str
    vecnormalize: str
    replay_buffer: str


def default_run_dir(algo: str, residual: bool, scenario: str, robot: str, seed: int) -> str:
    """Returns the run directory train uses without --out-dir: ``runs/<algo>_<residual|pure>_<scenario>_<robot>_seed<seed>``."""
    return os.path.join("runs", f"{algo}_{'residual' if residual else 'pure'}_{scenario}_{robot}_seed{seed}")


def is_temporary(name: str) -> bool:
    """Returns True for the name of a temporary file of an atomic write (``.<name>.tmp-<pid>[.ext]``)."""
    return bool(_TEMPORARY.match(name))


def _sibling(model_path: str, kind: str, default_name: str) -> str:
    """Returns the path of the ``kind`` file saved with ``model_path`` (checkpoint naming or the default name)."""
    folder, name = os.path.split(model_path)
    stem = name[:-4] if name.endswith(".zip") else name
    match = _CHECKPOINT_STEM.match(stem)
    if match:
        return os.path.join(folder, f"{match['prefix']}_{kind}_{match['steps']}_steps.pkl")
    return os.path.join(folder, default_name)


def _find_config(model_path: str) -> str | None:
    """Returns the config.json next to the model or up to two folders above it (best/, checkpoints/)."""
    folder = os.path.dirname(os.path.abspath(model_path))
    for _ in range(3):
        candidate = os.path.join(folder, CONFIG_NAME)
        if os.path.isfile(candidate):
            return candidate
        folder = os.path.dirname(folder)
    return None


def selected_model(run_dir: str) -> str | None:
    """Returns the path of the model ``run_dir/selection.json`` chose (agents.training.selection), None without a selection."""
    path = os.path.join(run_dir, SELECTION_NAME)
    if not os.path.isfile(path):
        return None
    try:
        with open(path) as handle:
            chosen = json.load(handle)["chosen"]["model"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{path} cannot be read ({type(error).__name__}: {error}); rerun nav-gym select") from None
    return os.path.join(run_dir, chosen)


def run_files(path: str | os.PathLike) -> RunFiles:
    """Returns the files of the model at ``path`` (a run directory -> the model its selection.json chose, else its
    model.zip; or a model .zip).

    Raises FileNotFoundError (one line, saying what is expected) when the model or config.json is missing.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        model = selected_model(path) or os.path.join(path, MODEL_NAME)
    elif not path.endswith(".zip") and os.path.isfile(path + ".zip"):
        model = path + ".zip"
    else:
        model = path
    if not os.path.isfile(model):
        raise FileNotFoundError(f"no model at {model!r}: {EXPECTED_FILES}")
    config = _find_config(model)
    if config is None:
        raise FileNotFoundError(f"no {CONFIG_NAME} next to {model!r} or in its parent folders: {EXPECTED_FILES}")
    return RunFiles(config=config, model=model, vecnormalize=_sibling(model, "vecnormalize", VECNORMALIZE_NAME),
                    replay_buffer=_sibling(model, "replay_buffer", REPLAY_BUFFER_NAME))


def final_files(run_dir: str) -> RunFiles:
    """Returns the paths of the final model of ``run_dir`` (they need not exist)."""
    return RunFiles(os.path.join(run_dir, CONFIG_NAME), os.path.join(run_dir, MODEL_NAME),
                    os.path.join(run_dir, VECNORMALIZE_NAME), os.path.join(run_dir, REPLAY_BUFFER_NAME))


def checkpoint_files(run_dir: str, steps: int) -> RunFiles:
    """Returns the paths of the checkpoint of ``run_dir`` at ``steps`` env steps (they need not exist)."""
    folder = os.path.join(run_dir, CHECKPOINTS)
    return RunFiles(os.path.join(run_dir, CONFIG_NAME), os.path.join(folder, f"model_{steps}_steps.zip"),
                    os.path.join(folder, f"model_vecnormalize_{steps}_steps.pkl"),
                    os.path.join(folder, f"model_replay_buffer_{steps}_steps.pkl"))


def model_steps(model_path: str) -> int:
    """Returns the env steps a saved SB3 model was trained for (``num_timesteps`` of its zip's data).

    Raises ValueError (one line) if the file is not an SB3 model zip.
    """
    try:
        with zipfile.ZipFile(model_path) as archive:
            data = json.loads(archive.read("data"))
        return int(data["num_timesteps"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as error:
        raise ValueError(f"{model_path} is not a readable SB3 model ({type(error).__name__}: {error})") from None


def resume_candidates(run_dir: str) -> list[tuple[int, str]]:
    """Returns (steps, model path) of every saved model of ``run_dir`` (final and checkpoints), newest first.

    Steps of a checkpoint come from its name, of model.zip from its contents; an unreadable
    model.zip is listed last (steps -1) so that a readable checkpoint is preferred.
    """
    found: list[tuple[int, str]] = []
    final = os.path.join(run_dir, MODEL_NAME)
    if os.path.isfile(final):
        try:
            found.append((model_steps(final), final))
        except ValueError:
            found.append((-1, final))
    folder = os.path.join(run_dir, CHECKPOINTS)
    if os.path.isdir(folder):
        for name in os.listdir(folder):
            match = _CHECKPOINT_MODEL.match(name)
            if match:
                found.append((int(match[1]), os.path.join(folder, name)))
    # Newest first; at equal steps the final model before a checkpoint.
    return sorted(found, key=lambda item: (item[0], item[1] == final), reverse=True)


def read_config(run_dir: str) -> dict:
    """Returns the parsed config.json of ``run_dir``; raises ValueError (one line) if it is missing or unreadable."""
    path = os.path.join(run_dir, CONFIG_NAME)
    if not os.path.isfile(path):
        raise ValueError(f"{run_dir!r} holds no {CONFIG_NAME}, so its settings are unknown")
    try:
        with open(path) as handle:
            config = json.load(handle)
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"{path} cannot be read ({error})") from None
    if not isinstance(config, dict) or not isinstance(config.get("args"), dict):
        raise ValueError(f"{path} has no 'args' object (not written by train.py)")
    return config


def holds_run(path: str) -> bool:
    """Returns True if ``path`` is a directory that holds (part of) a run."""
    return os.path.isdir(path) and any(os.path.exists(os.path.join(path, m)) for m in RUN_MARKERS)


def describe_unresumable(run_dir: str) -> str | None:
    """Returns the one-line reason ``run_dir`` cannot be resumed, or None if it can.

    A directory with a readable config.json can always be resumed: from its newest saved model,
    or from step 0 with its saved settings if it stopped before the first checkpoint.
    """
    if not os.path.exists(run_dir):
        return f"no such run directory: {run_dir!r}"
    if not os.path.isdir(run_dir):
        return f"{run_dir!r} is a file, not a run directory"
    try:
        read_config(run_dir)
    except ValueError as error:
        if resume_candidates(run_dir):
            return f"{error}: it holds models but cannot be continued without the settings they were trained with"
        return f"{error}: not a run directory written by train.py"
    return None
