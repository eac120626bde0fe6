"""Collects results/reference_suite/<version>/<robot>/<policy>/summary.csv into one markdown table.

Usage: python scripts/suite_table.py [results/reference_suite/v1]  (writes table.md there and prints it)

The env id of each run comes from its run.json (written by scripts/reference_suite.sh); runs
without one are labelled with their version directory's name.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import pandas as pd
import tyro

from nav_gym.reporting.result_files import write_text_atomic

HEADER = ("| env | robot | policy | scenario | n | success % | collision % | boundary % | joint limit % | time to goal s |\n"
          "|---|---|---|---|---|---|---|---|---|---|\n")


def _interval(row: pd.Series, column: str, scale: float, places: int) -> str:
    value, low, high = (scale * row[f"{column}{suffix}"] for suffix in ("", "_low", "_high"))
    return "-" if pd.isna(value) else f"{value:.{places}f} [{low:.{places}f}, {high:.{places}f}]"


def table(root: Path) -> str:
    """Returns the markdown table of every summary.csv under `root`/<robot>/<policy>/."""
    lines = [HEADER]
    for summary in sorted(root.glob("*/*/summary.csv")):
        meta = summary.parent / "run.json"
        env_id = json.loads(meta.read_text())["env_id"] if meta.exists() else root.name
        for _, row in pd.read_csv(summary).iterrows():
            rates = " | ".join(_interval(row, f"{key}_rate", 100.0, 0)
                               for key in ("success", "collision", "boundary_violation", "joint_limit_violation"))
            lines.append(f"| {env_id.rsplit('-', 1)[-1]} | {row['robot']} | {row['policy']} | {row['scenario']} | "
                         f"{row['n']} | {rates} | {_interval(row, 'time_to_goal_mean', 1.0, 2)} |\n")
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
