"""A replay buffer that draws fixed shares of every batch from the reference's own and the demonstrations' transitions.

Two kinds of row are marked as they are stored:

* the reference's own: the stored residual is exactly 0 (the warm-up's zero episodes of :mod:`agents.rl.algorithms`,
  the steps progressive exploration switched off, a set-point decision at the true goal);
* a demonstration: a row that :func:`agents.rl.demonstrations.add_to_replay_buffer` stored (the oracle's guidance as
  set-point actions), marked by :meth:`BatchShareBuffer.mark_demonstrations`.

With shares rho_ref and rho_demo, each batch of B rows draws round(rho_ref B) rows uniformly from the reference's
rows and round(rho_demo B) uniformly from the demonstrations (each while the buffer holds any), and the rest
uniformly from the whole buffer, as SB3 does. However far the learner's own data moves, the critic keeps being
trained on the reference's returns and on what guidance is worth: RLPD's symmetric sampling (Ball et al. 2023) with
a fixed part of the batch from prior data, as DDPGfD and Nair et al. (2018) keep a fixed demonstration share where a
plain buffer's share of demonstrations shrinks as the run's own steps pile up. The n-step returns are SB3's
(:class:`NStepReplayBuffer`; n = 1 is the one-step target), and SB3's global random stream draws the rows, so a
seeded run stays deterministic.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.buffers import NStepReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from nav_gym.validation import fraction

__all__ = ["BatchShareBuffer"]


class BatchShareBuffer(NStepReplayBuffer):
    """SB3's n-step replay buffer whose batches hold ``reference_share`` of reference-only rows and
    ``demonstration_share`` of demonstration rows (module docstring). One training env only (a row is one position
    of the buffer)."""

    def __init__(self, *args: Any, reference_share: float = 0.0, demonstration_share: float = 0.0,
                 **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.n_envs != 1:
            raise ValueError(f"the batch shares are drawn from the buffer of one training env, got n_envs={self.n_envs}")
        self.reference_share = fraction("reference_share", reference_share, open_at_zero=False)
        self.demonstration_share = fraction("demonstration_share", demonstration_share, open_at_zero=False)
        if reference_share + demonstration_share > 1:
            raise ValueError(f"reference_share + demonstration_share must be <= 1, got {reference_share} + "
                             f"{demonstration_share}")
        self.reference_only = np.zeros(self.buffer_size, dtype=bool)
        """Whether the transition at each position is the reference's own (its stored residual exactly 0)."""
        self.demonstration = np.zeros(self.buffer_size, dtype=bool)
        """Whether the transition at each position is a demonstration's."""

    def add(self, obs: Any, next_obs: Any, action: np.ndarray, reward: np.ndarray, done: np.ndarray,
            infos: list[dict[str, Any]]) -> None:
        """Stores the transition (SB3) and whether it is the reference's own; a new row is no demonstration."""
        self.reference_only[self.pos] = not np.any(np.asarray(action))
        self.demonstration[self.pos] = False
        super().add(obs, next_obs, action, reward, done, infos)

    def mark_demonstrations(self, start: int, stop: int) -> None:
        """Marks the rows stored at positions ``start`` to ``stop`` - 1 as demonstrations (they must not wrap)."""
        if not 0 <= start <= stop <= self.buffer_size:
            raise ValueError(f"demonstration rows must satisfy 0 <= start <= stop <= buffer_size={self.buffer_size}, "
                             f"got {start} and {stop}")
        self.demonstration[start:stop] = True

    def sample(self, batch_size: int, env: Any = None) -> ReplayBufferSamples:
        """Returns a batch with ``round(share * batch_size)`` rows of each marked kind that is stored, the rest
        uniform."""
        upper = self.buffer_size if self.full else self.pos
        marked = []  # (rows of a kind, how many to draw from them)
        for share, kind in ((self.reference_share, self.reference_only), (self.demonstration_share, self.demonstration)):
            n = int(round(share * batch_size))
            rows = np.flatnonzero(kind[:upper]) if n else np.empty(0, dtype=np.int64)
            if rows.size:
                marked.append((rows, n))
        if not marked:
            return super().sample(batch_size, env=env)
        uniform = np.random.randint(0, upper, size=batch_size - sum(n for _, n in marked))
        drawn = [rows[np.random.randint(0, rows.size, size=n)] for rows, n in marked]
        return self._get_samples(np.concatenate([uniform, *drawn]), env=env)
