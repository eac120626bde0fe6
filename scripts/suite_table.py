"""Collects results/reference_suite/<version>/<robot>/<policy>/summary.csv into one markdown table.

Usage: python scripts/suite_table.py [results/reference_suite/v1]  (writes table.md there and prints it)

The env id of each run comes from its run.json (written by scripts/reference_suite.sh); runs
without one are labelled with their version directory's name. Where the runs have them (v2), the
table shows the kinds of collision (floor, self) and, from the suite's certificates
(``nav_gym.evaluation.certificates``), the share of episodes the privileged planner solved
("solvable") and each policy's success among those; the oracle's rows say "(privileged)". Rows
are ordered by robot, scenario, then policy (the oracle last: the ceiling under its scenario).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import pandas as pd
import tyro

from nav_gym.evaluation.policies import PRIVILEGED_POLICIES
from nav_gym.reporting.result_files import write_text_atomic

COLUMNS = (("success", "success %"), ("success_of_solvable", "success of solvable %"), ("solvable", "solvable %"),
           ("collision", "collision %"), ("collision_floor", "floor %"), ("collision_self", "self %"),
           ("boundary_violation", "boundary %"), ("joint_limit_violation", "joint limit %"))
"""The rate columns (summary key without ``_rate``, header), each shown where some run has it."""


def _interval(row: pd.Series, column: str, scale: float, places: int) -> str:
    value, low, high = (scale * row[f"{column}{suffix}"] for suffix in ("", "_low", "_high"))
    return "-" if pd.isna(value) else f"{value:.{places}f} [{low:.{places}f}, {high:.{places}f}]"


def _policy(row: pd.Series) -> str:
    privileged = bool(row["privileged"]) if "privileged" in row and not pd.isna(row["privileged"]) else \
        row["policy"] in PRIVILEGED_POLICIES
    return f"{row['policy']} (privileged)" if privileged else str(row["policy"])


def table(root: Path) -> str:
    """Returns the markdown table of every summary.csv under `root`/<robot>/<policy>/."""
    rows = []
    for summary in sorted(root.glob("*/*/summary.csv")):
        meta = summary.parent / "run.json"
        env_id = json.loads(meta.read_text())["env_id"] if meta.exists() else root.name
        frame = pd.read_csv(summary)
        frame["env"] = env_id.rsplit("-", 1)[-1]
        rows.append(frame)
    if not rows:
        return ""
    frame = pd.concat(rows, ignore_index=True)
    columns = [(key, header) for key, header in COLUMNS if f"{key}_rate" in frame.columns]
    frame["_last"] = frame["policy"].isin(PRIVILEGED_POLICIES)
    frame["_scenario"] = frame.groupby("scenario", sort=False).ngroup()
    frame = frame.sort_values(["robot", "_scenario", "_last"], kind="stable")
    lines = ["| env | robot | policy | scenario | n | " + " | ".join(h for _, h in columns) + " | time to goal s |\n",
             "|---|---|---|---|---|" + "---|" * len(columns) + "---|\n"]
    for _, row in frame.iterrows():
        rates = " | ".join(_interval(row, f"{key}_rate", 100.0, 0) if f"{key}_rate" in row else "-"
                           for key, _ in columns)
        lines.append(f"| {row['env']} | {row['robot']} | {_policy(row)} | {row['scenario']} | {row['n']} | {rates} | "
                     f"{_interval(row, 'time_to_goal_mean', 1.0, 2)} |\n")
    return "".join(lines)


def main(root: Annotated[Path, tyro.conf.Positional] = Path("results/reference_suite/v1")) -> None:
    """Collects <root>/<robot>/<policy>/summary.csv into <root>/table.md and prints it.

    Args:
        root: The suite's folder (scripts/reference_suite.sh's output for one env version).
    """
    text = table(root)
    write_text_atomic(root / "table.md", text)
    print(text)


if __name__ == "__main__":
    tyro.cli(main)
