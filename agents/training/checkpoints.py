"""Checkpoints that survive any stop: atomic writes, one replay buffer on disk, a warm-up when it is missing.

Every file of a saved model is written to a temporary name in its own folder
(``.<name>.tmp-<pid><ext>``), flushed to disk and renamed over the final name with
``os.replace``, which is atomic on POSIX: a reader, or a resume after SIGKILL, sees the old file or
the new one, never a truncated one. The replay buffer and the VecNormalize statistics are written
before the model, so a model file that exists has its statistics beside it (the layout is
:mod:`agents.rl.run_files`'s). Signals that arrive during a save are deferred until it is done
(:class:`agents.training.signals.StopSignals`).

A replay buffer is saved cut to the transitions it holds (:func:`filled_part`) and gets its capacity
back when loaded (:func:`read_replay_buffer`). Only the newest checkpoint keeps a replay buffer: writing
a new one deletes the older checkpoints' buffers, so repeated Ctrl-C or periodic buffer checkpoints do
not pile up gigabytes. A checkpoint resumed without its buffer refills it first (:func:`warm_up_without_buffer`).
"""

from __future__ import annotations

import copy
import os
import re
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.save_util import save_to_pkl

from agents.rl.run_files import CHECKPOINTS, RunFiles, checkpoint_files, final_files, is_temporary

__all__ = ["atomic_write", "atomic_write_json", "filled_part", "restore_capacity", "write_replay_buffer",
           "read_replay_buffer", "SAVED_CAPACITY", "save_model_files", "save_checkpoint", "AtomicCheckpointCallback",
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


SAVED_CAPACITY = "saved_capacity"
"""The attribute of a saved replay buffer cut to its filled part that holds the capacity it had (and gets back)."""


def _rows(value: Any, length: int) -> bool:
    """Returns True for one of a replay buffer's per-transition arrays (shape (length, n_envs, ...))."""
    return isinstance(value, np.ndarray) and value.ndim >= 2 and value.shape[0] == length


def filled_part(buffer: Any) -> Any:
    """Returns ``buffer`` itself when full, else a shallow copy whose per-transition arrays hold only the stored
    transitions (views, nothing copied), so that a checkpoint weighs what the run collected, not the capacity
    SB3 allocates up front (a run to 1e12 steps stopped after 2,560 wrote 698 MB).

    The copy is a valid full buffer of that many transitions, with the capacity it had in ``saved_capacity``;
    :func:`restore_capacity` gives it back its capacity and position after loading.
    """
    capacity, filled = buffer.buffer_size, buffer.size()
    if buffer.full or filled >= capacity:
        return buffer
    cut = copy.copy(buffer)  # HerReplayBuffer's pickling state (without its env) is what copy uses
    for name, value in vars(buffer).items():
        if _rows(value, capacity):
            setattr(cut, name, value[:filled])
        elif isinstance(value, dict) and value and all(_rows(v, capacity) for v in value.values()):
            setattr(cut, name, {key: v[:filled] for key, v in value.items()})
    cut.buffer_size, cut.pos, cut.full = filled, 0, filled > 0
    setattr(cut, SAVED_CAPACITY, capacity)
    return cut


def restore_capacity(buffer: Any) -> Any:
    """Returns a buffer that :func:`filled_part` cut (as loaded) with its capacity, position and arrays back, the
    rest of them zero as SB3 allocates them; any other buffer as it is."""
    capacity = getattr(buffer, SAVED_CAPACITY, None)
    if capacity is None:
        return buffer
    filled = buffer.buffer_size

    def grown(array: np.ndarray) -> np.ndarray:
        out = np.zeros((capacity, *array.shape[1:]), dtype=array.dtype)
        out[:filled] = array
        return out

    for name, value in list(vars(buffer).items()):
        if _rows(value, filled):
            setattr(buffer, name, grown(value))
        elif isinstance(value, dict) and value and all(_rows(v, filled) for v in value.values()):
            setattr(buffer, name, {key: grown(v) for key, v in value.items()})
    buffer.buffer_size, buffer.pos, buffer.full = capacity, filled % capacity, filled == capacity
    delattr(buffer, SAVED_CAPACITY)
    return buffer


def write_replay_buffer(model: Any, path: str) -> None:
    """Pickles the filled part of ``model``'s replay buffer to ``path`` (:func:`filled_part`)."""
    save_to_pkl(path, filled_part(model.replay_buffer))


def read_replay_buffer(model: Any, path: str) -> None:
    """Loads a replay buffer written by :func:`write_replay_buffer` (or SB3's own) into ``model``, its capacity
    restored; a HER buffer's last episode is then closed, as SB3's own load does."""
    model.load_replay_buffer(path, truncate_last_traj=False)
    restore_capacity(model.replay_buffer)
    if isinstance(model.replay_buffer, HerReplayBuffer):
        model.replay_buffer.truncate_last_trajectory()


def save_model_files(model: Any, files: RunFiles, *, save_replay_buffer: bool) -> None:
    """Writes the replay buffer (if asked and present; its filled part), the VecNormalize statistics, then the
    model, each atomically."""
    if save_replay_buffer and getattr(model, "replay_buffer", None) is not None:
        atomic_write(files.replay_buffer, lambda tmp: write_replay_buffer(model, tmp))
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
