"""The study's report: summary.json (one record per setting and method, the bar's checks), table.md, curves.

Everything is read back from the study folder (the tasks' episodes.csv and curve.csv), so the
report of a partly finished study covers what is done and names what is missing. Pooled rates
and their 95 % Wilson intervals are :func:`nav_gym.reporting.aggregate`'s over every held-out
episode of a method (all its training seeds); they treat episodes as independent and do not
hold the seed-to-seed spread, which the per-seed success rates show.

Against the reference, each method's episodes are paired with the reference's on the same held-out
seed (pooled over training seeds): gains (the method succeeds, the reference does not), losses (the
converse) and the exact McNemar p-values (:func:`nav_gym.reporting.statistics.exact_mcnemar`, two-sided
and one-sided "greater"). Every record names the ceiling: the share of its setting's held-out episodes the
privileged oracle planner solves (``solvable``, from the certified suite,
:func:`nav_gym.evaluation.certificates.find_certificate`) and the method's success among them. A residual
run reports its shipped model (the one its selection chose on the validation seeds) and, beside it, its
final model (``final``), both on the same held-out episodes.

The bar (:func:`bar_checks`), each check named in ``summary.json`` when it fails:

* ``cluttered_residual_above_reference``: on ``cluttered``, a learned residual's pooled success interval
  lies above the reference's (no overlap), with a collision rate at most 1 percentage point above the
  reference's;
* ``sparse_default_residual_holds``: on ``sparse``, the default residual's pooled success is at least the
  reference's - 2 percentage points;
* ``one_commit``: every task of the study is finished and all ran at one commit of clean code;
* ``oracle_row``: the oracle (privileged) is evaluated on every setting;
* ``pooled_episodes``: the bar's residuals hold every episode (seeds x held-out episodes).

Sample efficiency: the env steps from which a method's learning curve (mean over seeds) reaches the
reference's held-out success rate and stays there until the end of the budget ("never within budget"
otherwise).

Stability (:mod:`agents.study.stability`, a residual method's ``stability``): each seed's lowest validation
point after the actor's release against its step-0 point, the reference on the same validation episodes;
it is reported, not one of the bar's checks (the bar is the study issue's; stability is the residual go/no-go's).
"""

from __future__ import annotations

import collections
import dataclasses
import datetime
import json
import math
import shlex
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from agents.study.config import METHODS, StudyConfig, env_kwargs, plan, read_json, write_json_atomic
from agents.study.curves import mean_curve, plot_learning_curves
from agents.study.stability import method_stability
from agents.study.stalls import CLOSER, stall_escapes
from agents.study.tasks import FINAL
from agents.study.videos import replaced_runs, video_status
from nav_gym.evaluation.certificates import find_certificate
from nav_gym.evaluation.suites import SETTINGS
from nav_gym.reporting import aggregate
from nav_gym.reporting.statistics import exact_mcnemar

__all__ = ["write_report", "load_records", "study_episodes", "pooled_rows", "paired", "bar_checks",
           "steps_to_reach", "steps_to_reach_reference", "study_walls", "source_commit", "task_commits",
           "commits_by_task", "stale_tasks", "DEFAULT_RESIDUAL", "BASELINE"]

BASELINE = "reference"
DEFAULT_RESIDUAL = "residual_sac"
BAR_CLUTTERED, BAR_SPARSE = "cluttered", "sparse"
COLLISION_MARGIN = 0.01
"""A residual that beats the reference on cluttered may collide at most this much more often."""
SPARSE_MARGIN = 0.02
"""On sparse the default residual's pooled success may fall at most this much below the reference's."""
ORACLE = "oracle"
REPO = Path(__file__).resolve().parents[2]
SOURCE_FOLDERS = ("nav_gym", "baselines", "agents", "train.py", "pyproject.toml")
"""What a task runs: a change here that is not committed makes the recorded commit "-dirty"."""


def load_records(path: Path, setting: str, method: str, seed: int | None) -> pd.DataFrame:
    """Returns the episodes of one episodes.csv, labelled with the setting and method (the file's policy kept as file_policy)."""
    frame = pd.read_csv(path)
    return frame.assign(file_policy=frame["policy"], policy=method, scenario=setting, train_seed=seed)


def _solvable(config: StudyConfig, setting: str) -> dict[int, bool] | None:
    """Returns held-out seed -> solvable of the setting's certified suite, None if no certificate covers it."""
    certificate = find_certificate(config.env_id, config.robot, SETTINGS[setting][0], env_kwargs(config, setting))
    return None if certificate is None else certificate.solvable


def study_episodes(out: Path, config: StudyConfig, final: bool = False) -> pd.DataFrame | None:
    """Returns every held-out episode of the finished tasks, labelled by setting and method, with ``solvable``
    from the setting's certificate (None: no certificate covers the episode); None if there is none.

    ``final``: the final models of the learned methods of which some run shipped a chosen model (its
    ``final/episodes.csv``; a run without one shipped its final model, its ``episodes.csv``)."""
    frames = []
    tasks = plan(config)
    selected = {(t.setting, t.method) for t in tasks if (out / t.directory / FINAL / "episodes.csv").is_file()}
    for task in tasks:
        folder = out / task.directory
        if final and (task.setting, task.method) not in selected:
            continue
        path = folder / FINAL / "episodes.csv" if final and (folder / FINAL / "episodes.csv").is_file() \
            else folder / "episodes.csv"
        if (folder / "result.json").is_file() and path.is_file():
            frames.append(load_records(path, task.setting, task.method, task.seed))
    if not frames:
        return None
    episodes = pd.concat(frames, ignore_index=True)
    certified = {setting: _solvable(config, setting) for setting in config.settings}
    episodes["solvable"] = [None if certified.get(setting) is None else certified[setting].get(int(seed))
                            for setting, seed in zip(episodes["scenario"], episodes["seed"])]
    return episodes


def pooled_rows(out: Path, config: StudyConfig, final: bool = False,
                episodes: pd.DataFrame | None = None) -> list[dict[str, Any]]:
    """Returns one aggregate row per (setting, method) with results, with its seeds, per-seed success and outcomes."""
    episodes = study_episodes(out, config, final) if episodes is None else episodes
    if episodes is None:
        return []
    rows = aggregate(episodes)
    for row in rows:
        group = episodes[(episodes["policy"] == row["policy"]) & (episodes["scenario"] == row["scenario"])]
        per_seed = group.groupby("train_seed")["success"].mean() if METHODS[row["policy"]].learned else None
        row["seeds"] = None if per_seed is None else [int(seed) for seed in per_seed.index]
        row["per_seed_success"] = None if per_seed is None else {str(int(s)): float(v) for s, v in per_seed.items()}
        row["outcomes"] = group["outcome"].value_counts().sort_index().to_dict()
    return rows


def paired(episodes: pd.DataFrame, setting: str, method: str, baseline: str = BASELINE) -> dict[str, Any] | None:
    """Returns `method` against `baseline` on `setting`, episode by episode on the same held-out seeds (every
    training seed's episode paired with the baseline's episode of that seed): gains, losses, both exact
    McNemar p-values and the pairs; None if either has no episodes."""
    here = episodes[episodes["scenario"] == setting]
    base = here[here["policy"] == baseline].set_index("seed")["success"]
    mine = here[here["policy"] == method]
    if base.empty or mine.empty:
        return None
    mine = mine[mine["seed"].isin(base.index)]
    theirs = base.loc[mine["seed"]].to_numpy(dtype=bool)
    ours = mine["success"].to_numpy(dtype=bool)
    gains, losses = int((ours & ~theirs).sum()), int((~ours & theirs).sum())
    return {"against": baseline, "pairs": int(len(ours)), "gains": gains, "losses": losses,
            "mcnemar_p_two_sided": exact_mcnemar(gains, losses),
            "mcnemar_p_greater": exact_mcnemar(gains, losses, "greater")}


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


def _unmeasured(detail: str) -> dict[str, Any]:
    return {"passed": None, "detail": f"not measured: {detail}"}


def _cluttered(config: StudyConfig, by: dict[tuple[str, str], dict[str, Any]]) -> dict[str, Any]:
    residuals = [m for m in config.learned if METHODS[m].residual]
    base = by.get((BAR_CLUTTERED, BASELINE))
    measured = {m: by[(BAR_CLUTTERED, m)] for m in residuals if (BAR_CLUTTERED, m) in by}
    if BAR_CLUTTERED not in config.settings:
        return _unmeasured(f"the study has no {BAR_CLUTTERED} setting")
    if base is None or not measured:
        absent = ([f"{BAR_CLUTTERED}/{BASELINE}"] if base is None else []) + \
            ([f"{BAR_CLUTTERED}/{m}" for m in residuals] if not measured else [])
        return _unmeasured(f"{' and '.join(absent)} not finished yet (the same nav-gym compare resumes the study)")
    limit = base["collision_rate"] + COLLISION_MARGIN
    per_method, parts = {}, []
    for method, row in measured.items():
        above = bool(row["success_rate_low"] > base["success_rate_high"])
        safe = bool(row["collision_rate"] <= limit + 1e-12)
        per_method[method] = {"passed": above and safe, "success_ci95": _interval(row, "success"),
                              "collision_rate": row["collision_rate"]}
        parts.append(f"{method}'s 95 % lower bound {100 * row['success_rate_low']:.1f} % is "
                     + ("above" if above else f"{100 * (base['success_rate_high'] - row['success_rate_low']):.1f} pp "
                        "short of") + f" the reference's upper bound {100 * base['success_rate_high']:.1f} %, "
                     f"collisions {100 * row['collision_rate']:.1f} % against the limit {100 * limit:.1f} %")
    passed = any(check["passed"] for check in per_method.values())
    return {"passed": passed, "reference": {"success_ci95": _interval(base, "success"),
                                            "collision_rate": base["collision_rate"], "collision_limit": limit},
            "methods": per_method, "detail": "; ".join(parts) + ("" if passed else
            ": a higher success rate, fewer collisions or more episodes (a narrower interval) would move it")}


def _sparse(config: StudyConfig, by: dict[tuple[str, str], dict[str, Any]]) -> dict[str, Any]:
    row, base = by.get((BAR_SPARSE, DEFAULT_RESIDUAL)), by.get((BAR_SPARSE, BASELINE))
    if BAR_SPARSE not in config.settings:
        return _unmeasured(f"the study has no {BAR_SPARSE} setting")
    if row is None or base is None:
        absent = [f"{BAR_SPARSE}/{m}" for m, r in ((BASELINE, base), (DEFAULT_RESIDUAL, row)) if r is None]
        return _unmeasured(f"{' and '.join(absent)} not finished yet (the same nav-gym compare resumes the study)")
    floor = base["success_rate"] - SPARSE_MARGIN
    passed = bool(row["success_rate"] >= floor - 1e-12)
    return {"passed": passed, DEFAULT_RESIDUAL: row["success_rate"], "reference": base["success_rate"],
            "floor": floor, "detail": f"{DEFAULT_RESIDUAL} succeeds in {100 * row['success_rate']:.1f} % of its "
                                      f"episodes, the floor is the reference's {100 * base['success_rate']:.1f} % - 2 pp"}


def commits_by_task(out: Path, config: StudyConfig) -> dict[str, list[str]]:
    """Returns {commit: the labels of the finished tasks that ran at it} ("not recorded" for a task without one)."""
    grouped: dict[str, list[str]] = {}
    for label, commit in task_commits(out, config).items():
        grouped.setdefault(commit or "not recorded", []).append(label)
    return grouped


def _one_commit(out: Path, config: StudyConfig, missing: Sequence[str]) -> dict[str, Any]:
    grouped = commits_by_task(out, config)
    clean = [c for c in grouped if c != "not recorded" and not c.endswith("-dirty")]
    passed = not missing and len(grouped) == 1 and len(clean) == 1
    if passed:
        detail = f"every task ran at {clean[0][:12]}"
    else:
        parts = [f"{len(labels)} task(s) at {commit[:12] if commit != 'not recorded' else commit}"
                 + (" (uncommitted changes)" if commit.endswith("-dirty") else "")
                 for commit, labels in grouped.items()]
        if missing:
            parts.append(f"{len(missing)} task(s) not finished")
        remedies = []
        if len(grouped) > 1 or not clean:
            remedies.append("rerun the tasks not at one commit (nav-gym compare --rerun-other-commits)")
        if missing:
            remedies.append("finish the others (the same nav-gym compare resumes the study)")
        detail = "; ".join(parts) + ": " + " and ".join(remedies)
    return {"passed": passed, "commits": sorted(grouped), "detail": detail}


def _oracle(config: StudyConfig, by: dict[tuple[str, str], dict[str, Any]]) -> dict[str, Any]:
    if ORACLE not in config.methods:
        return {"passed": False, "detail": f"the study has no {ORACLE} method"}
    absent = [s for s in config.settings if (s, ORACLE) not in by]
    return {"passed": not absent, "detail": (f"{ORACLE} (privileged) has no results on {', '.join(absent)}" if absent
                                             else f"{ORACLE} (privileged) is evaluated on every setting")}


def _pooled(config: StudyConfig, by: dict[tuple[str, str], dict[str, Any]]) -> dict[str, Any]:
    expected = len(config.seeds) * config.eval_episodes
    rows = {f"{s}/{m}": by[(s, m)]["n"] for s in (BAR_CLUTTERED, BAR_SPARSE) for m in config.learned
            if METHODS[m].residual and (s, m) in by}
    if not rows:
        return _unmeasured("no learned residual on the bar's settings has results")
    short = {label: n for label, n in rows.items() if n != expected}
    return {"passed": not short, "expected": expected, "episodes": rows,
            "detail": f"{expected} episodes each ({len(config.seeds)} seeds x {config.eval_episodes})"
                      + (f"; short: {', '.join(f'{k} {v}' for k, v in short.items())}" if short else "")}


def bar_checks(out: Path, config: StudyConfig, by: dict[tuple[str, str], dict[str, Any]],
               missing: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Returns the bar's checks, each with passed (True, False, or None: not measured) and detail (module docstring)."""
    return {"cluttered_residual_above_reference": _cluttered(config, by),
            "sparse_default_residual_holds": _sparse(config, by),
            "one_commit": _one_commit(out, config, missing),
            "oracle_row": _oracle(config, by),
            "pooled_episodes": _pooled(config, by)}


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


def stale_tasks(out: Path, config: StudyConfig, code: str | None) -> dict[str, str | None]:
    """Returns {label: its commit} of the finished tasks that did not run at `code` (the code that runs now): the
    reruns that put every task of the study at one commit ({} when `code` is not known: no git checkout)."""
    if code is None:
        return {}
    return {label: commit for label, commit in task_commits(out, config).items() if commit != code}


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
    if rate is None or (isinstance(rate, float) and math.isnan(rate)):
        return "-"
    return f"{100 * rate:.1f} [{100 * interval[0]:.1f}, {100 * interval[1]:.1f}]"


def _p(value: float) -> str:
    return f"{value:.2g}" if value >= 1e-4 else f"{value:.1e}"


def _vs(record: dict[str, Any], key: str = "vs_reference") -> str:
    pair = record.get(key)
    if not pair:
        return "-"
    return f"+{pair['gains']} / -{pair['losses']} (p = {_p(pair['mcnemar_p_two_sided'])})"


def _table(records: list[dict[str, Any]], command: str, wall: float, compute: float) -> str:
    lines = [f"Command: `{command}` (wall time so far {wall / 3600:.2f} h over every invocation; "
             f"{compute / 3600:.2f} h of task compute).", "",
             "Rates in % with 95 % Wilson intervals over every held-out episode of a method (seeds pooled). "
             "vs reference: episodes gained / lost against the reference on the same held-out seeds, with the "
             "two-sided exact McNemar p. solvable: the share of the setting's held-out episodes the privileged "
             "oracle planner solves (certified suite); success of solvable: the method's successes among them. "
             "A residual row reports its shipped model (chosen on the validation seeds); its final model is the "
             "row below it.", "",
             "| setting | method | success % [95 % CI] | collision % [95 % CI] | vs reference | solvable % | "
             "success of solvable % | n | seeds | env steps/run | success per seed % | steps to reach the reference |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def row(r: dict[str, Any], name: str, figures: dict[str, Any], pair: str) -> str:
        seeds = " ".join(map(str, r["seeds"])) if r["seeds"] else "-"
        per = figures.get("per_seed_success")
        per = ", ".join(f"{100 * v:.0f}" for v in per.values()) if per else "-"
        reach = figures.get("steps_to_reach_reference", "-")
        solvable = r.get("solvable")
        return (f"| {r['setting']} | {name} | {_pct(figures['success_rate'], figures['success_ci95'])} | "
                f"{_pct(figures['collision_rate'], figures['collision_ci95'])} | {pair} | "
                f"{_pct(solvable['rate'], solvable['ci95']) if solvable else 'not certified'} | "
                f"{_pct(figures['success_of_solvable_rate'], figures['success_of_solvable_ci95']) if solvable else '-'}"
                f" | {figures['n_episodes']} | {seeds} | {r['env_steps_per_run'] or '-'} | {per} | "
                f"{reach if reach is not None else '-'} |")

    for r in records:
        for name, figures in _models(r):
            lines.append(row(r, name, figures, _vs(figures)))
    return "\n".join(lines) + "\n" + _stalls_table(records) + _stability_table(records)


def _models(record: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """Returns the rows of a record's table lines: (name, figures) of its shipped model and, for a residual
    that shipped a chosen model, of its final model."""
    if not record.get("final"):
        return [(record["label"], record)]
    return [(record["label"] + " (shipped)", record), (record["label"] + " (final)", record["final"])]


def _stalls_table(records: list[dict[str, Any]]) -> str:
    """Returns the table of the reference's stalls (timeouts) and how each method's paired episodes end."""
    rows = []
    for r in records:
        for name, figures in _models(r):
            stalls = figures.get("reference_stalls")
            if not stalls or not stalls["stalls"]:
                continue
            rows.append(f"| {r['setting']} | {name} | {stalls['stalls']} | {stalls['pairs']} | {stalls['escaped']} | "
                        f"{stalls['collided']} | {stalls['stalled']} | {stalls['closer']} | "
                        f"{_metres(stalls['median_final_distance_reference'])} | "
                        f"{_metres(stalls['median_final_distance'])} |")
    if not rows:
        return ""
    return "\n".join([
        "", f"The reference's stalls (held-out episodes it ends by the time limit) and how each method's episodes on "
        f"the same seeds end (every training seed's: pairs = stalls x seeds); nearer: stalled too, yet "
        f">= {100 * CLOSER:.0f} cm nearer the goal than the reference (agents/study/stalls.py).", "",
        "| setting | method | reference stalls | pairs | escaped (success) | collided | stalled too | nearer | "
        "reference's final distance (median) | method's final distance (median) |",
        "|---|---|---|---|---|---|---|---|---|---|", *rows]) + "\n"


def _stability_table(records: list[dict[str, Any]]) -> str:
    """Returns the table of each residual method's stability check (agents/study/stability.py), one row a setting."""
    rows = []
    for r in records:
        check = r.get("stability")
        if not check:
            continue
        seeds = check["seeds"]
        lowest = ", ".join(f"{100 * c['lowest']:.0f} at {c['lowest_at']}" for c in seeds.values())
        start = sorted({f"{100 * c['reference']:.0f}" for c in seeds.values()})
        rows.append(f"| {r['setting']} | {r['label']} | {' '.join(map(str, seeds))} | {', '.join(start)} | {lowest} | "
                    f"{100 * check['worst_drop']:.0f} pp | {'passes' if check['passed'] else 'fails'} |")
    if not rows:
        return ""
    tolerance = next(r["stability"]["tolerance"] for r in records if r.get("stability"))
    return "\n".join([
        "", "Stability of the residual methods: each seed's lowest validation success after the actor's release "
        "(the critic burn-in's end) against its step-0 point, the reference on the same validation episodes; a seed "
        f"fails more than {100 * tolerance:.0f} pp below it (agents/study/stability.py; rates in %, steps in env steps).", "",
        "| setting | method | seeds | reference (step 0) | lowest after the release, per seed | worst drop | check |",
        "|---|---|---|---|---|---|---|", *rows]) + "\n"


def _metres(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f} m"


def _figures(row: dict[str, Any]) -> dict[str, Any]:
    """Returns the rates of a pooled row as a record holds them."""
    figures = {"success_rate": row["success_rate"], "success_ci95": _interval(row, "success"),
               "collision_rate": row["collision_rate"], "collision_ci95": _interval(row, "collision"),
               "n_episodes": row["n"], "per_seed_success": row["per_seed_success"]}
    if row.get("certified_n"):
        figures["success_of_solvable_rate"] = row["success_of_solvable_rate"]
        figures["success_of_solvable_ci95"] = _interval(row, "success_of_solvable")
    else:
        figures["success_of_solvable_rate"], figures["success_of_solvable_ci95"] = None, None
    return figures


def write_report(out: Path, config: StudyConfig, command: Sequence[str], failures: Sequence[dict[str, Any]]) -> dict:
    """Writes summary.json, table.md and learning_curves_<setting>.png into `out`; returns the summary."""
    episodes = study_episodes(out, config)
    finals = study_episodes(out, config, final=True)
    rows = pooled_rows(out, config, episodes=episodes)
    by = {(r["scenario"], r["policy"]): r for r in rows}
    final_by = {(r["scenario"], r["policy"]): r for r in pooled_rows(out, config, final=True, episodes=finals)}
    summary_records = []
    for setting in config.settings:
        base = by.get((setting, BASELINE))
        for method in config.methods:
            row = by.get((setting, method))
            if row is None:
                continue
            spec = METHODS[method]
            record = {"setting": setting, "scenario": SETTINGS[setting][0], "method": method, "label": spec.label,
                      "privileged": spec.privileged, "kind": "learned" if spec.learned else
                      ("privileged (evaluation only)" if spec.privileged else "built-in"),
                      "model": ("shipped (chosen on the validation seeds)" if (setting, method) in final_by else
                                "final") if spec.learned else None,
                      **_figures(row), "seeds": row["seeds"],
                      "env_steps_per_run": config.timesteps if spec.learned else None,
                      "env_id": config.env_id, "robot": config.robot, "outcomes": row["outcomes"],
                      "time_to_goal_mean": row["time_to_goal_mean"],
                      "solvable": ({"certified": row["certified_n"], "solvable": row["solvable_n"],
                                    "rate": row["solvable_rate"], "ci95": _interval(row, "solvable")}
                                   if row.get("certified_n") else None)}
            if method != BASELINE:
                record["vs_reference"] = paired(episodes, setting, method)
                record["reference_stalls"] = stall_escapes(episodes, setting, method)
            if spec.residual:
                record["stability"] = method_stability(out, setting, method, config.seeds)
            curve = mean_curve(out, setting, method, config.seeds) if spec.learned else None
            if curve is not None and base is not None:
                record["steps_to_reach_reference"] = steps_to_reach_reference(*curve, base["success_rate"])
            final = final_by.get((setting, method))
            if final is not None:
                combined = pd.concat([episodes[episodes["policy"] == BASELINE], finals], ignore_index=True)
                record["final"] = {**_figures(final), "vs_reference": paired(combined, setting, method),
                                   "reference_stalls": stall_escapes(combined, setting, method)}
            summary_records.append(record)
    missing = [t.label for t in plan(config) if not (out / t.directory / "result.json").is_file()]
    checks = bar_checks(out, config, by, missing)
    shelf = {r["method"]: {"success_rate": r["success_rate"], "outcomes": r["outcomes"],
                           "reference_stalls": r.get("reference_stalls")}
             for r in summary_records if r["setting"] == "shelf"}
    failed = [name for name, check in checks.items() if check["passed"] is not True]
    wall, compute = study_walls(out)
    commits = task_commits(out, config)
    line = shlex.join(command)
    summary = {
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "git_commit": source_commit(), "command": line, "wall_time_s": wall, "task_compute_s": compute,
        "env_id": config.env_id, "study": dataclasses.asdict(config), "records": summary_records,
        "bar": {"reached": not failed, "failed_checks": failed, "checks": checks},
        "shelf": shelf,  # the reference stalls at the wall there: how each method's episodes end
        "missing_tasks": missing, "failed_tasks": [{k: f[k] for k in ("label", "attempt", "error")} for f in failures],
        "commits": sorted(commits_by_task(out, config)), "task_commits": commits,
    }
    summary["videos"], summary["missing_videos"] = video_status(out, config)
    summary["replaced_runs"] = replaced_runs(out, config)
    write_json_atomic(summary, out / "summary.json")
    table = _table(summary_records, line, wall, compute)
    table += "\nBar: " + ("reached." if not failed else "not reached; failed checks: " + "; ".join(
        f"{name} ({checks[name]['detail']})" for name in failed) + ".") + "\n"
    counts = collections.Counter(commit[:12] if commit else "not recorded" for commit in commits.values())
    table += ("\nCode the tasks ran at (git commit: tasks): " + ", ".join(f"{c}: {n}" for c, n in counts.items())
              + f"; this report was written by the code at {str(summary['git_commit'])[:12]}.\n")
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
