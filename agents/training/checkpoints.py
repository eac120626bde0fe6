"""Checkpoints that survive any stop: atomic writes, one replay buffer on disk, a warm-up when it is missing.

Every file of a saved model is written to a temporary name in its own folder
(``.<name>.tmp-<pid><ext>``), flushed to disk and renamed over the final name with
``os.replace``, which is atomic on POSIX: a reader, or a resume after SIGKILL, sees the old file or
the new one, never a truncated one. The replay buffer and the VecNormalize statistics are written
before the model, so a model file that exists has its statistics beside it (the layout is
:mod:`agents.rl.run_files`'s). Signals that arrive during a save are deferred until it is done
(:class:`agents.training.signals.StopSignals`).

Only the newest checkpoint keeps a replay buffer: writing a new one deletes the older
checkpoints' buffers, so repeated Ctrl-C or periodic buffer checkpoints do not pile up
gigabytes. A checkpoint resumed without its buffer refills it first (:func:`warm_up_without_buffer`).
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from agents.rl.run_files import CHECKPOINTS, RunFiles, checkpoint_files, final_files, is_temporary

__all__ = ["atomic_write", "atomic_write_json", "save_model_files", "save_checkpoint", "AtomicCheckpointCallback",
           "remove_temporaries", "warm_up_without_buffer", "buffer_bytes_per_transition"]

_BUFFER = re.compile(r"^model_replay_buffer_(\d+)_steps\.pkl$")


def atomic_write(path: str, write: Callable[[str], Any]) -> None:
    """Calls ``write(tmp)`` with a temporary path beside ``path`` (same extension), then renames it to ``path``.

    The temporary file is fsynced before the rename and removed if ``write`` fails.
    """
    folder, name = os.path.split(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    stem, ext = os.path.splitext(name)
    tmp = os.path.join(folder, f".{stem}.tmp-{os.getpid()}{ext}")
    try:
        write(tmp)
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def atomic_write_json(path: str, data: Any) -> None:
    """Writes ``data`` as indented JSON to ``path`` atomically."""
    import json

    def write(tmp: str) -> None:
        with open(tmp, "w") as handle:
            json.dump(data, handle, indent=2)

    atomic_write(path, write)


def save_model_files(model: Any, files: RunFiles, *, save_replay_buffer: bool) -> None:
    """Writes the replay buffer (if asked and present), the VecNormalize statistics, then the model, each atomically."""
    if save_replay_buffer and getattr(model, "replay_buffer", None) is not None:
        atomic_write(files.replay_buffer, model.save_replay_buffer)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        atomic_write(files.vecnormalize, vec_normalize.save)
    atomic_write(files.model, model.save)


def _prune_buffers(run_dir: str, keep: str) -> None:
    """Deletes every checkpoint replay buffer of ``run_dir`` except ``keep``."""
    folder = os.path.join(run_dir, CHECKPOINTS)
    if not os.path.isdir(folder):
        return
    for name in os.listdir(folder):
        path = os.path.join(folder, name)
        if _BUFFER.match(name) and os.path.abspath(path) != os.path.abspath(keep):
            os.remove(path)


def save_checkpoint(model: Any, run_dir: str, *, final: bool, save_replay_buffer: bool) -> RunFiles:
    """Saves ``model`` as the run's final model or as checkpoint ``model_<N>_steps`` and returns its files.

    With a replay buffer written into a checkpoint, the older checkpoints' buffers are deleted.
    """
    files = final_files(run_dir) if final else checkpoint_files(run_dir, model.num_timesteps)
    save_model_files(model, files, save_replay_buffer=save_replay_buffer)
    if not final and save_replay_buffer and os.path.isfile(files.replay_buffer):
        _prune_buffers(run_dir, keep=files.replay_buffer)
    return files


class AtomicCheckpointCallback(BaseCallback):
    """Saves a checkpoint every ``save_freq`` calls (env steps / n_envs), atomically, signals deferred.

    The same file names as SB3's CheckpointCallback with ``name_prefix="model"``.
    """

    def __init__(self, run_dir: str, save_freq: int, *, save_replay_buffer: bool, shield: Any = None,
                 verbose: int = 0) -> None:
        super().__init__(verbose)
        if isinstance(save_freq, bool) or not isinstance(save_freq, int) or save_freq < 1:
            raise ValueError(f"save_freq must be an integer >= 1, got {save_freq!r}")
        self.run_dir = run_dir
        self.save_freq = save_freq
        self.save_replay_buffer = save_replay_buffer
        self.shield = shield

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            if self.shield is not None:
                with self.shield.deferred():
                    files = save_checkpoint(self.model, self.run_dir, final=False,
                                            save_replay_buffer=self.save_replay_buffer)
            else:
                files = save_checkpoint(self.model, self.run_dir, final=False,
                                        save_replay_buffer=self.save_replay_buffer)
            if self.verbose:
                print(f"saved checkpoint {files.model}")
        return True


def remove_temporaries(run_dir: str) -> list[str]:
    """Deletes the temporary files an interrupted atomic write left in ``run_dir`` (and its checkpoints/, best/)."""
    removed = []
    for folder in (run_dir, os.path.join(run_dir, CHECKPOINTS), os.path.join(run_dir, "best")):
        if os.path.isdir(folder):
            for name in os.listdir(folder):
                if is_temporary(name):
                    os.remove(os.path.join(folder, name))
                    removed.append(name)
    return removed


def warm_up_without_buffer(model: Any, warm_up_steps: int) -> int:
    """Makes a model resumed without its replay buffer refill it for ``warm_up_steps`` env steps before training.

    SB3 trains once ``num_timesteps > learning_starts``; an empty HER buffer cannot be sampled
    before the end of the first episode ("Unable to sample ..."), and a near-empty plain one
    would overfit its first batch. Setting ``learning_starts = num_timesteps + warm_up_steps``
    makes the resumed run collect that many steps first, as SB3's own warm-up at the start of a
    run does (uniformly random actions, i.e. random residuals around the reference), and leaves
    the trained weights untouched until then. Returns the new ``learning_starts``.
    """
    model.learning_starts = int(model.num_timesteps + warm_up_steps)
    return model.learning_starts


def buffer_bytes_per_transition(buffer: Any) -> int:
    """Returns the bytes the replay buffer's arrays hold per stored transition (observations, next
    observations, actions, rewards, dones, timeouts; per env slot)."""
    import numpy as np

    total = 0
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        value = getattr(buffer, name, None)
        arrays = value.values() if isinstance(value, dict) else [value]
        for array in arrays:
            if isinstance(array, np.ndarray) and array.dtype != object:
                total += array.dtype.itemsize * int(np.prod(array.shape[2:], dtype=np.int64))
    return total
