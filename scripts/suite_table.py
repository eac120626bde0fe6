"""Collects results/reference_suite/<robot>/<policy>/summary.csv into one markdown table.

Usage: python scripts/suite_table.py [results/reference_suite]  (writes table.md there and prints it)
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path


def _rate(row: dict, key: str) -> str:
    v, lo, hi = (float(row[f"{key}_rate{s}"]) * 100 for s in ("", "_low", "_high"))
    return f"{v:.0f} [{lo:.0f}, {hi:.0f}]"


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "results/reference_suite")
    lines = ["| robot | policy | scenario | n | success % | collision % | boundary % | joint limit % | time to goal s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for summary in sorted(root.glob("*/*/summary.csv")):
        with open(summary) as f:
            for row in csv.DictReader(f):
                ttg = row["time_to_goal_mean"]
                ttg = (f"{float(ttg):.2f} [{float(row['time_to_goal_mean_low']):.2f}, "
                       f"{float(row['time_to_goal_mean_high']):.2f}]") if ttg not in ("", "nan") else "-"
                lines.append(f"| {row['robot']} | {row['policy']} | {row['scenario']} | {row['n']} | "
                             f"{_rate(row, 'success')} | {_rate(row, 'collision')} | "
                             f"{_rate(row, 'boundary_violation')} | {_rate(row, 'joint_limit_violation')} | {ttg} |")
    text = "\n".join(lines) + "\n"
    (root / "table.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
