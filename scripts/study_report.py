"""Write the report of a study folder from the tasks it holds, while the study runs or after it was cut short.

``nav-gym compare`` writes ``summary.json``, ``table.md`` and the learning curves when its invocation ends;
a study stopped mid-way (by SIGINT or SIGTERM, or a machine that shuts down) leaves finished tasks without a
report. This script writes the same report (``agents.study.report.write_report``) from what the folder
holds: the command is the one its last ``start`` event in ``log.jsonl`` recorded, the study is the one the
folder's report records (``agents.study.config.study_of``) or, before its first report, the one that command
names, and the report names the tasks that are missing (its ``one_commit`` check fails until every task is
done). It runs no task and starts no Ray.

    python scripts/study_report.py                          # results/comparison
    python scripts/study_report.py --out results/comparison --quiet
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import tyro

from agents.study.config import StudyConfig, study_of
from agents.study.report import write_report


@dataclasses.dataclass(frozen=True)
class Args:
    """Write the report of a study folder from the tasks it holds."""

    out: Path = Path("results/comparison")
    """The study folder."""
    quiet: bool = False
    """Print only the bar's checks, not table.md."""


def recorded_command(out: Path) -> list[str]:
    """Returns the command of the last ``start`` event of ``out/log.jsonl``."""
    command = None
    log = out / "log.jsonl"
    for line in log.read_text(encoding="utf-8").splitlines() if log.is_file() else []:
        event = json.loads(line)
        if event.get("event") == "start":
            command = event["command"]
    if command is None:
        raise SystemExit(f"{out} holds no study log with a start event (log.jsonl): run nav-gym compare --out {out}")
    return list(command)


def recorded_study(out: Path, command: list[str]) -> StudyConfig:
    """Returns the study of ``out``: the one its report records (``agents.study.config.study_of``), else, for a
    folder stopped before its first report, the one its recorded ``nav-gym compare`` command names."""
    if (out / "summary.json").is_file():
        return study_of(out)
    from agents.study.compare import Compare

    return tyro.cli(Compare, args=command[2:], prog="nav-gym compare").study


def main(args: Args) -> None:
    command = recorded_command(args.out)
    summary = write_report(args.out, recorded_study(args.out, command), command, [])
    if not args.quiet:
        print((args.out / "table.md").read_text(encoding="utf-8"))
    for name, check in summary["bar"]["checks"].items():  # agents.study.report.bar_checks
        print(f"{name}: {check['passed']} ({check['detail']})")


if __name__ == "__main__":
    main(tyro.cli(Args))
