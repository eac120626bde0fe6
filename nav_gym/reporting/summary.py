"""Summary rows of an evaluation (one per policy, scenario and robot) and their terminal tables.

:func:`aggregate` groups the episode records with pandas and puts a confidence interval on every
rate and mean (:mod:`nav_gym.reporting.statistics`); :func:`print_table` shows its rows as two rich tables.
The record keys read here are listed in :mod:`nav_gym.reporting`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from rich.console import Console
from rich.table import Table
from rich.text import Text

from nav_gym.reporting.statistics import bootstrap_mean_interval, wilson_interval

__all__ = ["GROUP_KEYS", "RATE_KEYS", "OPTIONAL_RATE_KEYS", "MEAN_KEYS", "aggregate", "print_table", "policy_label"]

GROUP_KEYS: tuple[str, ...] = ("policy", "scenario", "robot")
"""Record keys that define one summary row."""

RATE_KEYS: tuple[str, ...] = ("success", "collision", "boundary_violation", "joint_limit_violation", "sim_unstable")
"""Boolean record keys summarised as rates with Wilson intervals."""

OPTIONAL_RATE_KEYS: tuple[str, ...] = ("collision_obstacle", "collision_floor", "collision_self")
"""Boolean record keys summarised like RATE_KEYS where the records have them (v2's kinds of collision)."""

MEAN_KEYS: tuple[str, ...] = ("time_to_goal", "path_length", "min_clearance", "control_effort", "rms_tracking_error")
"""Real-valued record keys summarised as means with percentile-bootstrap intervals."""

_RATE_HEADERS = ("Success", "Collision", "Boundary", "Joint limit", "Unstable")
_OPTIONAL_HEADERS = {"collision_floor": "Floor", "collision_self": "Self", "solvable": "Solvable",
                     "success_of_solvable": "Success of solvable"}


def policy_label(row: Mapping[str, Any]) -> str:
    """Returns how results show a summary row's policy: one that read the true scene (``row["privileged"]``, set
    by the evaluation from ``nav_gym.evaluation.policies.PRIVILEGED_POLICIES``) says so."""
    return f"{row['policy']} (privileged)" if row.get("privileged") else str(row["policy"])
_MEAN_HEADERS = ("To goal [s]", "Path [m]", "Clearance [m]", "Effort", "Tracking [rad]")


def aggregate(
    records: Sequence[Mapping[str, Any]] | pd.DataFrame,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    rng: np.random.Generator | int = 0,
) -> list[dict[str, Any]]:
    """Returns one summary row per (policy, scenario, robot), in order of first appearance in `records`.

    Each row holds the group labels, ``n`` (episodes in the group) and ``confidence``, then for
    every rate key k ``k_rate``, ``k_rate_low``, ``k_rate_high`` (Wilson interval of the count of
    True) and for every mean key m ``m_mean``, ``m_mean_low``, ``m_mean_high`` (percentile
    bootstrap with `n_resamples` and `rng`) and ``m_n`` (episodes the mean is over).

    Where the records have them, the kinds of collision (:data:`OPTIONAL_RATE_KEYS`) are rates too, and
    a ``solvable`` column (True, False, or None where no certificate covers the episode) gives
    ``certified_n`` (episodes with a certificate), ``solvable_n`` and ``solvable_rate`` (its share of
    the certified ones, Wilson interval) and ``success_of_solvable_rate`` (successes among the
    solvable episodes over their number, Wilson interval; NaN if none is solvable).

    Time to goal is averaged over successful episodes only; min clearance skips +inf (no obstacle
    in the scene); every mean skips None / NaN. A mean with no defined value is NaN with ``m_n`` = 0.
    With an integer `rng` every mean is bootstrapped from a fresh Generator of that seed, so a
    mean's interval depends on its own values only.

    Raises ValueError naming the keys if the records lack one of the keys above, or naming the
    rate key whose values are not all booleans.
    """
    frame = pd.DataFrame(records)
    if frame.empty:
        return []
    missing = [key for key in GROUP_KEYS + RATE_KEYS + MEAN_KEYS if key not in frame.columns]
    if missing:
        raise ValueError(f"records must hold the keys {missing} (see nav_gym.reporting for the record format)")
    for key in RATE_KEYS:
        if frame[key].dtype != bool:
            raise ValueError(f"records' {key!r} must be True or False in every episode, got {frame[key].unique()!r}")
    means = frame[list(MEAN_KEYS)].apply(pd.to_numeric)
    means["time_to_goal"] = means["time_to_goal"].where(frame["success"])
    means["min_clearance"] = means["min_clearance"].replace(math.inf, math.nan)

    rate_keys = RATE_KEYS + tuple(key for key in OPTIONAL_RATE_KEYS if key in frame.columns)
    for key in rate_keys[len(RATE_KEYS):]:
        if frame[key].dtype != bool:
            raise ValueError(f"records' {key!r} must be True or False in every episode, got {frame[key].unique()!r}")
    rows: list[dict[str, Any]] = []
    for labels, group in frame.groupby(list(GROUP_KEYS), sort=False):
        n = len(group)
        row: dict[str, Any] = {**dict(zip(GROUP_KEYS, labels)), "n": n, "confidence": float(confidence)}
        if "solvable" in frame.columns:
            certified = group["solvable"].notna()
            solvable = group["solvable"].where(certified, False).astype(bool)
            row["certified_n"], row["solvable_n"] = int(certified.sum()), int(solvable.sum())
            row["solvable_rate"] = row["solvable_n"] / row["certified_n"] if row["certified_n"] else math.nan
            row["solvable_rate_low"], row["solvable_rate_high"] = (
                wilson_interval(row["solvable_n"], row["certified_n"], confidence) if row["certified_n"]
                else (math.nan, math.nan))
            solved = int((group["success"] & solvable).sum())
            row["success_of_solvable_rate"] = solved / row["solvable_n"] if row["solvable_n"] else math.nan
            row["success_of_solvable_rate_low"], row["success_of_solvable_rate_high"] = (
                wilson_interval(solved, row["solvable_n"], confidence) if row["solvable_n"] else (math.nan, math.nan))
        for key in rate_keys:
            successes = int(group[key].sum())
            row[f"{key}_rate"] = successes / n
            row[f"{key}_rate_low"], row[f"{key}_rate_high"] = wilson_interval(successes, n, confidence)
        for key in MEAN_KEYS:
            defined = means.loc[group.index, key].dropna().to_numpy()
            interval = (
                bootstrap_mean_interval(defined, confidence, n_resamples, rng) if defined.size else (math.nan,) * 3
            )
            row[f"{key}_mean"], row[f"{key}_mean_low"], row[f"{key}_mean_high"] = interval
            row[f"{key}_n"] = int(defined.size)
        rows.append(row)
    return rows


def _interval_cell(value: float, low: float, high: float, scale: float, decimals: int | None) -> Text:
    """Returns a two-line cell "value" / "[low, high]" (times `scale`), or "-" if the value is undefined.

    With `decimals` None the three numbers share the decimals that show the largest with three
    significant digits.
    """
    if not math.isfinite(value):
        return Text("-", style="dim")
    shown = [value * scale, low * scale, high * scale]
    if decimals is None:
        largest = max((abs(x) for x in shown if math.isfinite(x) and x != 0.0), default=0.0)
        decimals = 2 if largest == 0.0 else max(0, 2 - math.floor(math.log10(largest)))
    value_text, low_text, high_text = (f"{x:.{decimals}f}" for x in shown)
    cell = Text(value_text)
    cell.append(f"\n[{low_text}, {high_text}]", style="dim")
    return cell


def print_table(rows: Sequence[Mapping[str, Any]], console: Console | None = None) -> list[Table]:
    """Returns the two rich Tables (outcome rates, performance means) of `rows` after printing them to `console`.

    `rows` come from :func:`aggregate`. Each cell is "value" over "[low, high]": rates in percent
    with one decimal, means with three significant digits; an undefined mean is shown as "-".
    `console` defaults to a new rich Console on standard output.
    """
    levels = {row["confidence"] for row in rows}
    level = f"{100 * levels.pop():g}%" if len(levels) == 1 else "mixed-level"

    def new_table(title: str, caption: str, headers: Sequence[str]) -> Table:
        table = Table(title=Text(title), caption=Text(caption), header_style="bold", pad_edge=False)
        table.add_column(Text("Policy\nscenario\nrobot"), overflow="fold")
        table.add_column(Text("n"), justify="right")
        for header in headers:
            table.add_column(Text(header), justify="right")
        return table

    extra = [key for key in _OPTIONAL_HEADERS if any(f"{key}_rate" in row for row in rows)]
    outcomes = new_table(
        "Episode outcomes [% of episodes]", f"value [low, high]: {level} Wilson score intervals"
        + ("; solvable: share of the certified episodes the privileged planner solved, success of solvable: "
           "successes among those" if "solvable" in extra else ""),
        _RATE_HEADERS + tuple(_OPTIONAL_HEADERS[key] for key in extra))
    performance = new_table(
        "Performance [means]",
        f"value [low, high]: {level} percentile-bootstrap intervals; time to goal over successful episodes",
        _MEAN_HEADERS,
    )
    for row in rows:
        group = Text(policy_label(row), style="bold")
        group.append(f"\n{row['scenario']}\n{row['robot']}", style="dim")
        labels = [group, Text(str(row["n"]))]
        outcomes.add_row(*labels, *(
            _interval_cell(row.get(f"{k}_rate", math.nan), row.get(f"{k}_rate_low", math.nan),
                           row.get(f"{k}_rate_high", math.nan), 100.0, 1) for k in RATE_KEYS + tuple(extra)
        ))
        performance.add_row(*labels, *(
            _interval_cell(row[f"{k}_mean"], row[f"{k}_mean_low"], row[f"{k}_mean_high"], 1.0, None) for k in MEAN_KEYS
        ))
    target = console if console is not None else Console()
    target.print(outcomes)
    target.print(performance)
    return [outcomes, performance]
