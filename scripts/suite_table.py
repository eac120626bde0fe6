"""Collects results/reference_suite/<version>/<robot>/<policy>/summary.csv into one markdown table.

Usage: python scripts/suite_table.py [results/reference_suite/v1]  (writes table.md there and prints it)

The env id of each run comes from its run.json (written by scripts/reference_suite.sh); runs
without one are labelled with their version directory's name.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Annotated

import tyro


def _rate(row: dict, key: str) -> str:
    v, lo, hi = (float(row[f"{key}_rate{s}"]) * 100 for s in ("", "_low", "_high"))
    return f"{v:.0f} [{lo:.0f}, {hi:.0f}]"


def _env_id(run: Path, root: Path) -> str:
    meta = run / "run.json"
    return json.loads(meta.read_text())["env_id"] if meta.exists() else root.name


def main(root: Annotated[Path, tyro.conf.Positional] = Path("results/reference_suite/v1")) -> None:
    """Collects <root>/<robot>/<policy>/summary.csv into <root>/table.md and prints it.

    Args:
        root: The suite's folder (scripts/reference_suite.sh's output for one env version).
    """
    lines = ["| env | robot | policy | scenario | n | success % | collision % | boundary % | joint limit % | time to goal s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for summary in sorted(root.glob("*/*/summary.csv")):
        env_id = _env_id(summary.parent, root)
        with open(summary) as f:
            for row in csv.DictReader(f):
                ttg = row["time_to_goal_mean"]
                ttg = (f"{float(ttg):.2f} [{float(row['time_to_goal_mean_low']):.2f}, "
                       f"{float(row['time_to_goal_mean_high']):.2f}]") if ttg not in ("", "nan") else "-"
                lines.append(f"| {env_id.rsplit('-', 1)[-1]} | {row['robot']} | {row['policy']} | {row['scenario']} | "
                             f"{row['n']} | {_rate(row, 'success')} | {_rate(row, 'collision')} | "
                             f"{_rate(row, 'boundary_violation')} | {_rate(row, 'joint_limit_violation')} | {ttg} |")
    text = "\n".join(lines) + "\n"
    tmp = root / "table.md.tmp"
    tmp.write_text(text)
    os.replace(tmp, root / "table.md")
    print(text)


if __name__ == "__main__":
    tyro.cli(main)
