"""The options of ``env.reset(options=...)``, checked in one place before the episode starts.

A scene is either sampled by the scenario (no options) or given whole: "goal" (x*, 3
coordinates), with optionally "q_start" (q(0), within the joint limits; default the robot's home
pose) and "obstacles" (a list of :class:`nav_gym.sim.obstacles.Obstacle`; default none). Anything
else is a ValueError naming the key: an unknown key, or "q_start"/"obstacles" without "goal",
which a sampled scene would otherwise silently ignore.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nav_gym.sim.obstacles import Obstacle

__all__ = ["RESET_OPTIONS", "check_reset_options"]

RESET_OPTIONS = ("goal", "q_start", "obstacles")
"""The keys ``reset(options=...)`` takes."""


def check_reset_options(options: Any, joint_lower: np.ndarray, joint_upper: np.ndarray) -> dict | None:
    """Returns ``options`` if they describe a scene, None if there are none (sample one).

    Raises ValueError naming the key for an unknown key, a "q_start" or "obstacles" without
    "goal", or a bad value (q_start: n finite angles within [joint_lower, joint_upper]; goal: 3
    finite coordinates; obstacles: Obstacle instances).
    """
    if options is None:
        return None
    if not isinstance(options, dict):
        raise ValueError(f"options must be a dict with keys among {list(RESET_OPTIONS)} or None, "
                         f"got {type(options).__name__}")
    for key in options:
        if key not in RESET_OPTIONS:
            raise ValueError(f"options[{key!r}] is not a reset option; the keys are {list(RESET_OPTIONS)}")
    if not options:
        return None
    if "goal" not in options:
        raise ValueError(f"options[{next(iter(options))!r}] needs options['goal']: a scene is given whole (goal, "
                         "optionally q_start and obstacles) or sampled")
    n = len(joint_lower)
    if "q_start" in options:
        try:
            q_start = np.asarray(options["q_start"], dtype=np.float64)
        except (TypeError, ValueError):
            q_start = np.full(1, np.nan)
        if q_start.shape != (n,) or not np.all(np.isfinite(q_start)):
            raise ValueError(f"options['q_start'] must be {n} finite joint angles, got {options['q_start']!r}")
        if np.any(q_start < joint_lower) or np.any(q_start > joint_upper):
            raise ValueError(f"options['q_start'] must lie within the joint limits {np.round(joint_lower, 3).tolist()} "
                             f"to {np.round(joint_upper, 3).tolist()}, got {q_start.tolist()}")
    try:
        goal = np.asarray(options["goal"], dtype=np.float64)
    except (TypeError, ValueError):
        goal = np.full(1, np.nan)
    if goal.shape != (3,) or not np.all(np.isfinite(goal)):
        raise ValueError(f"options['goal'] must be 3 finite coordinates, got {options['goal']!r}")
    obstacles = options.get("obstacles", [])
    if (isinstance(obstacles, (str, bytes, dict)) or not isinstance(obstacles, (list, tuple))
            or not all(isinstance(ob, Obstacle) for ob in obstacles)):
        raise ValueError(f"options['obstacles'] must be a list of nav_gym.sim.obstacles.Obstacle, got {obstacles!r}")
    return options
