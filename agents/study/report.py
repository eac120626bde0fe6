"""The study's report: summary.json (one record per setting and method, the go/no-go checks), table.md, curves.

Everything is read back from the study folder (the tasks' episodes.csv and curve.csv), so the
report of a partly finished study covers what is done and names what is missing. Pooled rates
and their 95 % Wilson intervals are :func:`nav_gym.reporting.aggregate`'s over every held-out
episode of a method (all its training seeds); they treat episodes as independent and do not
hold the seed-to-seed spread, which the per-seed success rates show.

The bar: on ``cluttered``, residual SAC's pooled success interval lies above the
reference's (no overlap) over all its episodes (3 seeds x 100), with a collision rate no more
than 1 percentage point above the reference's. Sample efficiency: the env steps from which a
method's learning curve (mean over seeds) reaches the reference's held-out success rate and
stays there until the end of the budget ("never within budget" otherwise).
"""

from __future__ import annotations

import collections
import dataclasses
import datetime
import json
import shlex
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import nav_gym
from agents.study.config import METHODS, StudyConfig, plan, read_json, write_json_atomic
from agents.study.curves import mean_curve, plot_learning_curves
from agents.study.videos import replaced_runs, video_status
from nav_gym.evaluation.suites import SETTINGS
from nav_gym.reporting import aggregate

__all__ = ["write_report", "load_records", "pooled_rows", "go_no_go", "steps_to_reach", "steps_to_reach_reference",
           "study_walls", "source_commit", "task_commits"]

BAR_SETTING, BAR_METHOD, BAR_BASELINE = "cluttered", "residual_sac", "reference"
COLLISION_MARGIN = 0.01
REPO = Path(__file__).resolve().parents[2]
SOURCE_FOLDERS = ("nav_gym", "baselines", "agents", "train.py", "pyproject.toml")
"""What a task runs: a change here that is not committed makes the recorded commit "-dirty"."""


def load_records(path: Path, setting: str, method: str, seed: int | None) -> pd.DataFrame:
    """Returns the episodes of one episodes.csv, labelled with the setting and method (the file's policy kept as file_policy)."""
    frame = pd.read_csv(path)
    return frame.assign(file_policy=frame["policy"], policy=method, scenario=setting, train_seed=seed)


def pooled_rows(out: Path, config: StudyConfig) -> list[dict[str, Any]]:
    """Returns one aggregate row per (setting, method) with results, with its seeds, per-seed success and outcomes."""
    frames = [load_records(out / task.directory / "episodes.csv", task.setting, task.method, task.seed)
              for task in plan(config) if (out / task.directory / "result.json").is_file()
              and (out / task.directory / "episodes.csv").is_file()]
    if not frames:
        return []
    episodes = pd.concat(frames, ignore_index=True)
    rows = aggregate(episodes)
    for row in rows:
        group = episodes[(episodes["policy"] == row["policy"]) & (episodes["scenario"] == row["scenario"])]
        per_seed = group.groupby("train_seed")["success"].mean() if METHODS[row["policy"]].learned else None
        row["seeds"] = None if per_seed is None else [int(seed) for seed in per_seed.index]
        row["per_seed_success"] = None if per_seed is None else {str(int(s)): float(v) for s, v in per_seed.items()}
        row["outcomes"] = group["outcome"].value_counts().sort_index().to_dict()
    return rows


def steps_to_reach(steps: np.ndarray, success: np.ndarray, target: float) -> int | None:
    """Returns the first step from which the mean over seeds stays at or above `target`, None if none does.

    "Stays": every later point of the curve too, so a residual method (the reference at step 0 by
    construction) that falls below the reference later has not reached it.
    """
    below = np.flatnonzero(success.mean(axis=0) < target)
    first = 0 if below.size == 0 else below[-1] + 1
    return int(steps[first]) if first < len(steps) else None


NO_REFERENCE_SUCCESS = "n/a (the reference succeeds in no episode)"


def steps_to_reach_reference(steps: np.ndarray, success: np.ndarray, reference: float) -> int | str:
    """Returns the summary's "steps to reach the reference": :func:`steps_to_reach`'s step, "never within
    budget", or :data:`NO_REFERENCE_SUCCESS` when the reference's success is 0 (every curve "reaches" 0 %
    at step 0, which says nothing)."""
    if reference <= 0.0:
        return NO_REFERENCE_SUCCESS
    reached = steps_to_reach(steps, success, reference)
    return "never within budget" if reached is None else reached


def _interval(row: dict[str, Any], key: str) -> list[float]:
    return [row[f"{key}_rate_low"], row[f"{key}_rate_high"]]


def go_no_go(config: StudyConfig, by: dict[tuple[str, str], dict[str, Any]]) -> dict[str, Any]:
    """Returns the study's go/no-go checks on the bar setting: each with passed (True, False, or None: not measured) and detail."""
    learned, base = by.get((BAR_SETTING, BAR_METHOD)), by.get((BAR_SETTING, BAR_BASELINE))
    expected = len(config.seeds) * config.eval_episodes
    if learned is None or base is None:
        missing = [m for m, row in ((BAR_METHOD, learned), (BAR_BASELINE, base)) if row is None]
        detail = f"not measured: {BAR_SETTING}/{' and '.join(missing)} {'has' if len(missing) == 1 else 'have'} no results in this study"
        return {name: {"passed": None, "detail": detail} for name in ("success_above_reference", "collisions",
                                                                      "pooled_episodes")}
    low, high = learned["success_rate_low"], base["success_rate_high"]
    above = {"passed": bool(low > high), "residual_sac": _interval(learned, "success"),
             "reference": _interval(base, "success"),
             "detail": (f"{BAR_METHOD}'s 95 % lower bound {100 * low:.1f} % "
                        + (f"is above the reference's upper bound {100 * high:.1f} %" if low > high else
                           f"is {100 * (high - low):.1f} pp short of the reference's upper bound {100 * high:.1f} %: "
                           "a higher success rate or more episodes (a narrower interval) would move it"))}
    limit = base["collision_rate"] + COLLISION_MARGIN
    collisions = {"passed": bool(learned["collision_rate"] <= limit + 1e-12),
                  "residual_sac": learned["collision_rate"], "limit": limit,
                  "detail": f"{BAR_METHOD} collides in {100 * learned['collision_rate']:.1f} % of its episodes, the "
                            f"limit is the reference's {100 * base['collision_rate']:.1f} % + 1 pp"}
    pooled = {"passed": learned["n"] == expected, "episodes": learned["n"], "expected": expected,
              "detail": f"{learned['n']} of {expected} episodes ({len(config.seeds)} seeds x {config.eval_episodes})"}
    return {"success_above_reference": above, "collisions": collisions, "pooled_episodes": pooled}


def source_commit() -> str | None:
    """Returns the git commit of the code that runs, with ``-dirty`` if its source folders have
    uncommitted changes, or None outside a git checkout.

    That is the last commit of HEAD's history that changed the source folders, not HEAD itself:
    commits of results alone (no code) may exist only in the clone that made them, and a recorded
    commit must resolve wherever the results are merged.
    """
    try:
        head = subprocess.run(["git", "rev-list", "-1", "HEAD", "--", *SOURCE_FOLDERS], cwd=REPO,
                              capture_output=True, text=True, timeout=5)
        if head.returncode != 0 or not head.stdout.strip():
            return None
        status = subprocess.run(["git", "status", "--porcelain", "--", *SOURCE_FOLDERS], cwd=REPO,
                                capture_output=True, text=True, timeout=5)
        return head.stdout.strip() + ("-dirty" if status.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def task_commits(out: Path, config: StudyConfig) -> dict[str, str | None]:
    """Returns {task label: the commit its code ran at} of the finished tasks (None: not recorded, the tasks
    finished before result.json carried it)."""
    commits = {}
    for task in plan(config):
        result = read_json(out / task.directory / "result.json")
        if result is not None:
            commits[task.label] = result.get("git_commit")
    return commits


def study_walls(out: Path) -> tuple[float, float]:
    """Returns (wall time of every invocation so far, compute time of every finished task and model restore) in seconds.

    An invocation's wall is what its "end" or "interrupted" event says; one that was killed logged
    neither, and counts from its "start" to the last event it logged.
    """
    wall = compute = 0.0
    path = out / "log.jsonl"
    started = last = None  # the open invocation's start, and the time of the last event logged since

    def close() -> float:
        return (last - started).total_seconds() if started is not None and last is not None else 0.0

    for line in (path.read_text(encoding="utf-8").splitlines() if path.is_file() else []):
        event = json.loads(line)
        at = datetime.datetime.fromisoformat(event["at"]) if "at" in event else None
        if event["event"] == "start":
            wall += close()
            started, last = at, at
            continue
        last = at if at is not None else last
        if event["event"] in ("end", "interrupted"):
            wall += event["wall"]
            started = last = None
        elif event["event"] in ("done", "restored", "replaced"):  # a task, or a rerun for a video's model
            compute += event["wall"]
    return wall + close(), compute


def _pct(rate: float, interval: Sequence[float]) -> str:
    return f"{100 * rate:.1f} [{100 * interval[0]:.1f}, {100 * interval[1]:.1f}]"


def _table(records: list[dict[str, Any]], command: str, wall: float, compute: float) -> str:
    lines = [f"Command: `{command}` (wall time so far {wall / 3600:.2f} h over every invocation; "
             f"{compute / 3600:.2f} h of task compute).", "",
             "| setting | method | success % [95 % CI] | collision % [95 % CI] | n | seeds | env steps/run | "
             "success per seed % | steps to reach the reference |", "|---|---|---|---|---|---|---|---|---|"]
    for r in records:
        seeds = " ".join(map(str, r["seeds"])) if r["seeds"] else "-"
        per = ", ".join(f"{100 * v:.0f}" for v in r["per_seed_success"].values()) if r["per_seed_success"] else "-"
        reach = r.get("steps_to_reach_reference", "-")
        lines.append(f"| {r['setting']} | {r['method']} | {_pct(r['success_rate'], r['success_ci95'])} | "
                     f"{_pct(r['collision_rate'], r['collision_ci95'])} | {r['n_episodes']} | {seeds} | "
                     f"{r['env_steps_per_run'] or '-'} | {per} | {reach if reach is not None else '-'} |")
    return "\n".join(lines) + "\n"


def write_report(out: Path, config: StudyConfig, command: Sequence[str], failures: Sequence[dict[str, Any]]) -> dict:
    """Writes summary.json, table.md and learning_curves_<setting>.png into `out`; returns the summary."""
    rows = pooled_rows(out, config)
    by = {(r["scenario"], r["policy"]): r for r in rows}
    summary_records = []
    for setting in config.settings:
        base = by.get((setting, BAR_BASELINE))
        for method in config.methods:
            row = by.get((setting, method))
            if row is None:
                continue
            record = {"setting": setting, "scenario": SETTINGS[setting][0], "method": method,
                      "success_rate": row["success_rate"], "success_ci95": _interval(row, "success"),
                      "collision_rate": row["collision_rate"], "collision_ci95": _interval(row, "collision"),
                      "n_episodes": row["n"], "seeds": row["seeds"],
                      "env_steps_per_run": config.timesteps if METHODS[method].learned else None,
                      "env_id": nav_gym.ENV_ID, "robot": config.robot, "outcomes": row["outcomes"],
                      "time_to_goal_mean": row["time_to_goal_mean"], "per_seed_success": row["per_seed_success"]}
            curve = mean_curve(out, setting, method, config.seeds) if METHODS[method].learned else None
            if curve is not None and base is not None:
                record["steps_to_reach_reference"] = steps_to_reach_reference(*curve, base["success_rate"])
            summary_records.append(record)
    checks = go_no_go(config, by)
    shelf = {r["method"]: {"success_rate": r["success_rate"], "outcomes": r["outcomes"]}
             for r in summary_records if r["setting"] == "shelf"}
    failed = [name for name, check in checks.items() if check["passed"] is not True]
    missing = [t.label for t in plan(config) if not (out / t.directory / "result.json").is_file()]
    wall, compute = study_walls(out)
    commits = task_commits(out, config)
    line = shlex.join(command)
    summary = {
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "git_commit": source_commit(), "command": line, "wall_time_s": wall, "task_compute_s": compute,
        "env_id": nav_gym.ENV_ID, "study": dataclasses.asdict(config), "records": summary_records,
        "bar": {"setting": BAR_SETTING, "reached": not failed, "failed_checks": failed, "checks": checks},
        "shelf": shelf,  # the reference stalls at the wall there: how each method's episodes end
        "missing_tasks": missing, "failed_tasks": [{k: f[k] for k in ("label", "attempt", "error")} for f in failures],
        "task_commits": commits,
    }
    summary["videos"], summary["missing_videos"] = video_status(out, config)
    summary["replaced_runs"] = replaced_runs(out, config)
    write_json_atomic(summary, out / "summary.json")
    table = _table(summary_records, line, wall, compute)
    table += "\nBar (" + BAR_SETTING + "): " + ("reached." if not failed else "not reached; failed checks: " + "; ".join(
        f"{name} ({checks[name]['detail']})" for name in failed) + ".") + "\n"
    counts = collections.Counter(commit[:12] if commit else "not recorded" for commit in commits.values())
    table += "\nCode the tasks ran at (git commit: tasks): " + ", ".join(f"{c}: {n}" for c, n in counts.items()) + ".\n"
    if summary["videos"]:
        table += "\nVideos (`videos/`; each setting's methods on the same held-out episode): " + ", ".join(
            f"[{name}]({video['file']}) (episode {video['episode']}, {video['outcome']})"
            for name, video in summary["videos"].items()) + ".\n"
    if summary["replaced_runs"]:
        table += ("\nRuns replaced by a rerun (their model was gone and a rerun did not reproduce them; "
                  "the table reports the rerun): " + "; ".join(
                      f"{label} {r['successes_now']}/{r['episodes']} successes, {r['collisions_now']} collisions "
                      f"(was {r['successes']}/{r['episodes']}, {r['collisions']}, at {str(r['git_commit'])[:12]})"
                      for label, r in summary["replaced_runs"].items()) + ".\n")
    if summary["missing_videos"]:
        table += f"\nVideos not rendered: {', '.join(summary['missing_videos'])}.\n"
    if missing:
        table += f"\nMissing ({len(missing)} task(s) not finished): {', '.join(missing)}.\n"
    tmp = out / ".table.md.tmp"
    tmp.write_text(table, encoding="utf-8")
    tmp.replace(out / "table.md")
    for setting in config.settings:
        plot_learning_curves(out, config, setting, by)
    return summary
