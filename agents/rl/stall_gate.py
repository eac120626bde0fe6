"""The stall gate: the residual acts only once the reference has stalled, so it is zero wherever the reference makes progress.

With d_t = |x_e - x*| at control step t, the gate opens at the first t >= W with

    d_{t-W} - d_t <= epsilon   and   d_t > r_goal,

(the distance has not decreased by more than ``epsilon`` over the last ``W`` control steps, away from
the goal gate's radius r_goal) and then stays open for the rest of the episode. Before it opens the
applied action is the reference's exactly, whatever the residual, so every episode that the
reference finishes without stalling is the reference's by construction; after it opens the residual
has the whole remaining episode to leave the stall (a gate that closed again on the first progress
would hand control back to the reference at the edge of the same local minimum).

The gate is part of the state: the observation carries ``stall_gate`` (0 or 1) and
``stall_progress`` = clip((d_{t-W} - d_t) / PROGRESS_SCALE, -1, 1) (the window's progress so far,
from d_0 while fewer than W steps have passed), so the critic can tell an open gate, on which its
action acts, from a closed one, on which it does not. The one thing the observation does not carry
is the rest of the window's history, which only matters for when a closed gate will open.
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np
from gymnasium import spaces

from nav_gym.validation import integer, number

__all__ = ["StallGateSettings", "StallGate", "STALL_GATE_KEY", "STALL_PROGRESS_KEY", "PROGRESS_SCALE",
           "stall_observation_spaces"]

STALL_GATE_KEY = "stall_gate"
STALL_PROGRESS_KEY = "stall_progress"
PROGRESS_SCALE = 0.1
"""Metres of window progress that map to 1 in ``stall_progress``."""


@dataclasses.dataclass(frozen=True)
class StallGateSettings:
    """W (control steps) and epsilon (m) of the stall test; validated here."""

    window: int = 50
    """W: control steps over which progress is measured (50 = 2 s at the env's 25 Hz; at 25 the gate opened in 12 of
    the reference's 13 cluttered validation successes, at 50 in 8, and in 0 of 42 sparse ones: docs/residual-levers.md)."""
    min_progress: float = 0.01
    """epsilon (m): the reference has stalled when d fell by at most this much over the window."""

    def __post_init__(self) -> None:
        integer("stall window (control steps)", self.window, at_least=1, at_most=10_000)
        number("stall min_progress (m)", self.min_progress, at_least=0, at_most=1)


def stall_observation_spaces() -> dict[str, spaces.Box]:
    """Returns the observation keys the stall gate adds, with their spaces."""
    return {STALL_GATE_KEY: spaces.Box(0.0, 1.0, (1,), np.float32),
            STALL_PROGRESS_KEY: spaces.Box(-1.0, 1.0, (1,), np.float32)}


class StallGate:
    """The gate of one episode: :meth:`reset` with d_0, :meth:`update` with each new d_t (module docstring)."""

    def __init__(self, settings: StallGateSettings, goal_radius: float) -> None:
        self.settings = settings
        self.goal_radius = float(goal_radius)
        self._distances: collections.deque[float] = collections.deque(maxlen=settings.window + 1)
        self.open = False
        self.opened_at: int | None = None
        self._t = 0

    def reset(self, distance: float) -> None:
        """Starts an episode at distance d_0 (closed gate)."""
        self._distances.clear()
        self._distances.append(float(distance))
        self.open = False
        self.opened_at = None
        self._t = 0

    def update(self, distance: float) -> None:
        """Takes d_t of the next control step; opens the gate (for good) if the reference has stalled."""
        self._distances.append(float(distance))
        self._t += 1
        if not self.open and len(self._distances) == self._distances.maxlen \
                and self._distances[0] - distance <= self.settings.min_progress and distance > self.goal_radius:
            self.open = True
            self.opened_at = self._t

    @property
    def value(self) -> float:
        """Returns 1.0 once the gate is open, else 0.0."""
        return 1.0 if self.open else 0.0

    def observation(self) -> dict[str, np.ndarray]:
        """Returns the keys the gate adds to the observation (module docstring)."""
        progress = (self._distances[0] - self._distances[-1]) / PROGRESS_SCALE
        return {STALL_GATE_KEY: np.array([self.value], np.float32),
                STALL_PROGRESS_KEY: np.array([np.clip(progress, -1.0, 1.0)], np.float32)}
