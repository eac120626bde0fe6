"""Reruns finished runs of a study and says whether each reproduces its committed held-out episodes.

Usage: python scripts/reproduce_study_runs.py cluttered/residual_sac/seed1 [LABEL ...]
       [--study-dir results/comparison] [--cpus 2] [--no-record]

Each label is a finished run of the study in ``--study-dir`` (``--out`` is the same option): the study its
``summary.json`` records, ``agents.study.config.V1_STUDY`` for ``results/comparison_v1`` (its env id, budget and
learner), the default study for a folder without a report (``nav-gym compare --dry-run`` lists its tasks).
Each rerun is one Ray task of one CPU (the same ``agents.study.tasks.execute`` as the study), in a
temporary folder: the study's runs do not change. For each run the script prints one JSON line:
the label, whether the rerun's ``episodes.csv`` is byte for byte the committed one, the success
and collision counts of both (committed first), the first held-out episode whose row differs,
the commit the committed run and the rerun ran at, and the rerun's wall time. The same line is
appended, as each rerun lands, to ``<study-dir>/reproductions.jsonl`` with the time, the command and
the env id (``--no-record``: print only). Exit status 0 if every run reproduced, 1 if some did
not, 2 for an unknown label.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from typing import Annotated

import tyro

from agents.study import scheduling
from agents.study.config import append_event, is_done, plan, read_json, study_of
from agents.study.report import source_commit
from agents.study.run import portable_command
from agents.study.tasks import execute
from agents.study.videos import compare_episodes


@dataclasses.dataclass(frozen=True)
class Args:
    labels: tyro.conf.Positional[tuple[str, ...]]
    """Finished runs to rerun, e.g. cluttered/residual_sac/seed1."""
    study_dir: Annotated[Path, tyro.conf.arg(aliases=("--out",))] = Path("results/comparison")
    """The study folder holding their committed results (e.g. results/comparison_v1)."""
    cpus: int | None = None
    """CPUs of the local Ray instance (default: every core)."""
    record: bool = True
    """Append each comparison to <study-dir>/reproductions.jsonl."""


def compare(label: str, committed: bytes, rerun: bytes) -> dict:
    """Returns how a rerun's episodes.csv compares with the committed one (agents.study.videos.compare_episodes)."""
    return {"label": label, **compare_episodes(committed, rerun)}


def main(args: Args) -> int:
    study = study_of(args.study_dir)
    tasks = {t.label: t for t in plan(study) if t.seed is not None}
    if not args.labels:
        print("labels: name at least one finished run, e.g. cluttered/residual_sac/seed1", file=sys.stderr)
        return 2
    unknown = [label for label in args.labels if label not in tasks or not is_done(args.study_dir, tasks[label])]
    if unknown:
        print(f"labels must name finished runs of the study in {args.study_dir} (on {study.env_id}); not: "
              f"{', '.join(unknown)}", file=sys.stderr)
        return 2
    failed = []
    code = source_commit()
    command = portable_command(["python", "scripts/reproduce_study_runs.py", *sys.argv[1:]])

    def on_result(label: str, files: dict[str, bytes]) -> None:
        folder = args.study_dir / tasks[label].directory
        line = compare(label, (folder / "episodes.csv").read_bytes(), files["episodes.csv"])
        line["git_commit"] = [read_json(folder / "result.json").get("git_commit"), code]
        line["wall"] = json.loads(files["result.json"])["wall"]
        print(json.dumps(line), flush=True)
        if args.record:
            append_event(args.study_dir / "reproductions.jsonl", {"command": command, "env_id": study.env_id, **line})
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
