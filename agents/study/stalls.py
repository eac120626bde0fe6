"""The reference's stalls and how a method's episodes on the same held-out seeds end.

A stall is a held-out episode that the reference ends by the time limit (``outcome == "timeout"``):
it neither reached the goal nor collided, so it stopped short, at a local minimum of the navigation
function (8) or held by the obstacle term's repulsion (on ``shelf``, in every episode, at the opening).
Each method's episode on the same seed (every training seed's, pooled) is paired with that stall and
counted by how it ends: **escaped** (it reaches the goal), collided, or stalled too; and, of those that
stalled too, how many ended at least :data:`CLOSER` nearer the goal than the reference.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

__all__ = ["CLOSER", "stall_escapes"]

CLOSER = 0.05
"""Metres: a paired episode that stalls this much nearer the goal than the reference got past its stall in part."""


def stall_escapes(episodes: pd.DataFrame, setting: str, method: str, baseline: str = "reference") -> dict[str, Any] | None:
    """Returns how ``method``'s episodes end on the seeds where ``baseline`` stalled on ``setting``.

    Keys: ``stalls`` (the baseline's timeouts), ``pairs`` (the method's episodes on those seeds, one per
    training seed), ``escaped``, ``collided``, ``stalled`` (timeouts too), ``other`` (an episode ended by
    another stop: joint limit, boundary, instability), ``closer`` (stalled too, yet at least :data:`CLOSER` m
    nearer the goal) and the median final distance of the baseline's stalls and of the
    method's paired episodes; None if either has no episodes on ``setting``.
    """
    here = episodes[episodes["scenario"] == setting]
    base = here[here["policy"] == baseline].set_index("seed")
    mine = here[here["policy"] == method]
    if base.empty or mine.empty:
        return None
    stalled_seeds = base.index[base["outcome"] == "timeout"]
    paired = mine[mine["seed"].isin(stalled_seeds)]
    outcome = paired["outcome"].to_numpy()
    final = paired["final_distance"].to_numpy(dtype=float)
    reference_final = base.loc[paired["seed"], "final_distance"].to_numpy(dtype=float)
    escaped = outcome == "success"
    counts = {"escaped": int(escaped.sum()), "collided": int((outcome == "collision").sum()),
              "stalled": int((outcome == "timeout").sum())}
    return {"against": baseline, "stalls": int(len(stalled_seeds)), "pairs": int(len(paired)), **counts,
            "other": int(len(paired) - sum(counts.values())),
            "closer": int(((final <= reference_final - CLOSER) & (outcome == "timeout")).sum()),
            "median_final_distance_reference": _median(base.loc[stalled_seeds, "final_distance"]),
            "median_final_distance": _median(final)}


def _median(values: Any) -> float | None:
    values = np.asarray(values, dtype=float)
    return float(np.median(values)) if values.size else None
