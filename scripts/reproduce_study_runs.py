"""Reruns finished runs of a study and says whether each reproduces its committed held-out episodes.

Usage: python scripts/reproduce_study_runs.py cluttered/residual_sac/seed1 [LABEL ...]
       [--out results/comparison] [--cpus 2] [--no-record]

Each label is a finished task of the default study (``nav-gym compare --dry-run`` lists them).
Each rerun is one Ray task of one CPU (the same ``agents.study.tasks.execute`` as the study), in a
temporary folder: the study's runs do not change. For each run the script prints one JSON line:
the label, whether the rerun's ``episodes.csv`` is byte for byte the committed one, the success
and collision counts of both (committed first), the first held-out episode whose row differs,
the commit the committed run and the rerun ran at, and the rerun's wall time. The same line is
appended, as each rerun lands, to ``<out>/reproductions.jsonl`` with the time, the command and
the env id (``--no-record``: print only). Exit status 0 if every run reproduced, 1 if some did
not, 2 for an unknown label.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import tyro

import nav_gym
from agents.study import scheduling
from agents.study.config import StudyConfig, append_event, is_done, plan, read_json
from agents.study.report import source_commit
from agents.study.run import portable_command
from agents.study.tasks import execute
from agents.study.videos import compare_episodes


@dataclasses.dataclass(frozen=True)
class Args:
    labels: tyro.conf.Positional[tuple[str, ...]]
    """Finished runs to rerun, e.g. cluttered/residual_sac/seed1."""
    out: Path = Path("results/comparison")
    """The study folder holding their committed results."""
    cpus: int | None = None
    """CPUs of the local Ray instance (default: every core)."""
    record: bool = True
    """Append each comparison to <out>/reproductions.jsonl."""


def compare(label: str, committed: bytes, rerun: bytes) -> dict:
    """Returns how a rerun's episodes.csv compares with the committed one (agents.study.videos.compare_episodes)."""
    return {"label": label, **compare_episodes(committed, rerun)}


def main(args: Args) -> int:
    tasks = {t.label: t for t in plan(StudyConfig()) if t.seed is not None}
    if not args.labels:
        print("labels: name at least one finished run, e.g. cluttered/residual_sac/seed1", file=sys.stderr)
        return 2
    unknown = [label for label in args.labels if label not in tasks or not is_done(args.out, tasks[label])]
    if unknown:
        print(f"labels must name finished runs of the default study in {args.out}; not: {', '.join(unknown)}",
              file=sys.stderr)
        return 2
    failed = []
    code = source_commit()
    command = portable_command(["python", "scripts/reproduce_study_runs.py", *sys.argv[1:]])

    def on_result(label: str, files: dict[str, bytes]) -> None:
        folder = args.out / tasks[label].directory
        line = compare(label, (folder / "episodes.csv").read_bytes(), files["episodes.csv"])
        line["git_commit"] = [read_json(folder / "result.json").get("git_commit"), code]
        line["wall"] = json.loads(files["result.json"])["wall"]
        print(json.dumps(line), flush=True)
        if args.record:
            append_event(args.out / "reproductions.jsonl", {"command": command, "env_id": nav_gym.ENV_ID, **line})
        if not line["reproduced"]:
            failed.append(label)

    def on_failure(failure: dict) -> None:
        print(f"FAILED {failure['label']} (attempt {failure['attempt']}): {failure['error']}", flush=True)

    started = scheduling.connect(None, args.cpus)
    try:
        errors = scheduling.schedule(execute, [(label, (label, tasks[label].directory, tasks[label].spec))
                                              for label in args.labels], on_result, on_failure, attempts=1)
    finally:
        if started:
            import ray

            ray.shutdown()
    return 1 if failed or errors else 0


if __name__ == "__main__":
    sys.exit(main(tyro.cli(Args)))
