"""The stability check of a residual method: no validation point after the actor's release far below the reference's.

A residual run's learning curve (its ``curve.csv``: success on the validation seeds 50000 + i,
``curve_episodes`` episodes a point, from step 0) starts with the reference itself: an untrained
residual is exactly the reference, in both families (tests/test_residual_families.py), so the step-0
point is the reference's rate on those very episodes. The actor is held at zero until the critic burn-in
ends (``critic_burn_in_until`` of the run's hyperparameters, in env steps); from then on the residual
acts. The check fails when any point after that release lies more than :data:`TOLERANCE` below the
step-0 point; a method passes when every one of its finished seeds does.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

__all__ = ["TOLERANCE", "run_stability", "method_stability"]

TOLERANCE = 0.10
"""The largest drop of a validation point after the release below the step-0 point (a rate, 10 pp) that passes."""


def run_stability(curve: pd.DataFrame, release: int, tolerance: float = TOLERANCE) -> dict[str, Any] | None:
    """Returns the check of one run from its curve (``timesteps``, ``success_rate``) and its release step.

    Keys: ``reference`` (the step-0 rate), ``release``, ``points`` (how many points lie after the release),
    ``lowest`` and ``lowest_at`` (the lowest of them and its step), ``drop`` (reference - lowest, in rate
    units) and ``passed`` (drop <= tolerance). None if the curve has no step-0 point or no point after the release.
    """
    curve = curve.dropna(subset=["success_rate"])
    start = curve[curve["timesteps"] == 0]
    after = curve[curve["timesteps"] > release]
    if start.empty or after.empty:
        return None
    reference = float(start["success_rate"].iloc[0])
    lowest_row = after.loc[after["success_rate"].idxmin()]
    drop = reference - float(lowest_row["success_rate"])
    return {"reference": reference, "release": int(release), "points": int(len(after)),
            "lowest": float(lowest_row["success_rate"]), "lowest_at": int(lowest_row["timesteps"]),
            "drop": round(drop, 10), "passed": bool(round(drop, 10) <= tolerance)}


def method_stability(out: Path, setting: str, method: str, seeds: Sequence[int],
                     tolerance: float = TOLERANCE) -> dict[str, Any] | None:
    """Returns the check of a residual method on ``setting`` over its finished seeds in the study folder ``out``.

    Keys: ``tolerance``, ``passed`` (every seed passes), ``worst_drop`` and ``seeds`` (seed -> the
    :func:`run_stability` of its run). None if no seed has finished with a curve.
    """
    per_seed = {}
    for seed in seeds:
        run = out / "runs" / setting / method / f"seed{seed}"
        if not ((run / "result.json").is_file() and (run / "curve.csv").is_file() and (run / "config.json").is_file()):
            continue
        # a run without a critic burn-in (or whose config predates it) releases its actor from the start
        release = json.loads((run / "config.json").read_text()).get("hyperparameters", {}).get("critic_burn_in_until") or 0
        check = run_stability(pd.read_csv(run / "curve.csv"), int(release), tolerance)
        if check is not None:
            per_seed[seed] = check
    if not per_seed:
        return None
    return {"tolerance": tolerance, "passed": all(c["passed"] for c in per_seed.values()),
            "worst_drop": max(c["drop"] for c in per_seed.values()), "seeds": per_seed}
