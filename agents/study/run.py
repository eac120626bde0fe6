"""Runs a study: plan, skip what is done, estimate the cost, schedule the rest on Ray, render, report.

Stop it at any moment (Ctrl-C, SIGTERM, a killed process): every task that finished is in the
study folder already, whole; the next invocation with the same study plans again and runs only
what is missing (an interrupted run starts over).

The study writes results; it never commits them: version control of the study folder is the
user's.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from agents.study import scheduling
from agents.study.config import (METHODS, StudyConfig, Task, append_event, comparable, env_kwargs, is_done, plan,
                                 read_json)
from agents.study.report import source_commit, stale_tasks, write_report
from agents.study.tasks import commit, execute
from agents.study.videos import NotReproduced, land_video, models_to_restore, replace_run, restore_model, video_jobs
from agents.training.signals import interrupt_on_stop_signals
from nav_gym.evaluation.certificates import find_certificate
from nav_gym.evaluation.output import check_writable_folder
from nav_gym.evaluation.suites import SETTINGS

__all__ = ["run_study", "estimate", "run_seconds_model", "portable_command", "DEFAULT_TRAIN_STEPS_PER_SECOND", "DEFAULT_EVAL_SECONDS_PER_EPISODE"]

DEFAULT_TRAIN_STEPS_PER_SECOND = 100.0
"""Env steps per second of a default residual SAC run on one core of the 2-core development machine
(``python scripts/bench_training.py``: 127/s learning alone, 137/s each for two side by side; the
go/no-go run averaged about 55/s over 5e4 steps with its periodic evaluations and two other jobs
on the machine). The estimate uses it until this study has a finished run of its own."""

DEFAULT_EVAL_SECONDS_PER_EPISODE = 1.0
"""Seconds per held-out episode of the reference (250 steps at 3.5-4.4 ms), until measured here."""

def _log(out: Path, event: dict[str, Any]) -> None:
    """Appends one event to log.jsonl (the study's history: tasks done, attempts failed, invocations)."""
    append_event(out / "log.jsonl", event)


def portable_command(command: Sequence[str], root: Path | None = None) -> list[str]:
    """Returns `command` with every absolute path under `root` (default: the working directory)
    written relative to it, so that committed logs and reports hold no path of the machine that
    made them; other arguments are kept as given."""
    root = Path.cwd() if root is None else Path(root)
    portable = []
    for arg in command:
        path = Path(arg)
        if path.is_absolute() and path.resolve().is_relative_to(root.resolve()):
            arg = os.path.relpath(path.resolve(), root.resolve())
        portable.append(arg)
    return portable


_ABSOLUTE_PATH = re.compile(r"(?<![\w.~])/(?:[^\s'\"/:]+/)*([^\s'\"/:]+)")


def portable_failure(failure: dict[str, Any]) -> dict[str, Any]:
    """Returns a failed attempt as the committed log keeps it: without its traceback, and every absolute
    path of the error written as ``.../<its last part>``, so that the log holds no path of the machine."""
    return {**{k: v for k, v in failure.items() if k != "traceback"},
            "error": _ABSOLUTE_PATH.sub(r".../\1", failure["error"])}


def _hours(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


SELECTED_MODELS = 2
"""Models a selection is modelled to play on the validation seeds before a run is measured: the step-0 model and
one candidate that beat it on its curve point (the others are screened out by the curve, agents.training.selection)."""


def _episodes_per_run(config: StudyConfig, method: str) -> int:
    """Returns the episodes one learned task plays besides training: the curve's, the selection's, the held-out
    ones (twice with a selection: the shipped and the final model)."""
    points = config.timesteps // config.curve_every + 1
    selecting = METHODS[method].residual and config.select_episodes > 0
    return (points * config.curve_episodes + (SELECTED_MODELS * config.select_episodes if selecting else 0)
            + config.eval_episodes * (2 if selecting else 1))


def _default_run_seconds(config: StudyConfig, method: str, per_episode: float) -> float:
    """Returns the modelled seconds of one learned task: training and its episodes (:func:`_episodes_per_run`)."""
    return config.timesteps / DEFAULT_TRAIN_STEPS_PER_SECOND + _episodes_per_run(config, method) * per_episode


def run_seconds_model(walls: dict[tuple[str, str], list[float]]) -> Callable[[str, str], float | None]:
    """Returns seconds(method, setting) of one run, from the finished runs' walls per (method, setting).

    A (method, setting) with finished runs is their median. Any other is a multiplicative fit,
    wall = method's time x setting's factor (Tukey's median polish on log wall), so that pure SAC
    measured on ``cluttered`` only is scaled by how much longer every method's ``shelf`` runs took;
    a setting without finished runs gets the median factor. None: the method has no finished run.
    """
    logs = {cell: [math.log(w) for w in values] for cell, values in walls.items() if values}
    methods = {m: 0.0 for m, _ in logs}
    settings = {s: 0.0 for _, s in logs}
    for _ in range(20):
        for m in methods:
            methods[m] = statistics.median(x - settings[s] for (mm, s), xs in logs.items() if mm == m for x in xs)
        for s in settings:
            settings[s] = statistics.median(x - methods[m] for (m, ss), xs in logs.items() if ss == s for x in xs)

    def seconds(method: str, setting: str) -> float | None:
        if walls.get((method, setting)):
            return statistics.median(walls[(method, setting)])
        if method not in methods:
            return None
        factor = settings[setting] if setting in settings else statistics.median(settings.values())
        return math.exp(methods[method] + factor)

    return seconds


def _plan_seconds(config: StudyConfig) -> float:
    """Returns the median planning time of the oracle over the study's certified suites (0 without any)."""
    times = []
    for setting in config.settings:
        certificate = find_certificate(config.env_id, config.robot, SETTINGS[setting][0], env_kwargs(config, setting))
        if certificate is not None and certificate.data.get("plan_time_median_s") is not None:
            times.append(float(certificate.data["plan_time_median_s"]))
    return statistics.median(times) if times else 0.0


def estimate(out: Path, config: StudyConfig, todo: Sequence[Task], cpus: int) -> list[str]:
    """Returns the lines of the cost estimate of `todo`: one per method and setting, evaluations, wall.

    A learned task's time is its whole wall (the 1-step run, training, the curve's and the held-out
    episodes), from every finished run in `out` with this study's budget, planned or not
    (:func:`run_seconds_model`); a method without any is scaled from the same algorithm's, else
    modelled from DEFAULT_TRAIN_STEPS_PER_SECOND.
    """
    walls: dict[tuple[str, str], list[float]] = {}
    episode_seconds: list[float] = []
    builtin_seconds: dict[str, list[float]] = {}
    # Evidence is every finished task of this study's folder, not only the planned methods and settings:
    # `--methods pure_sac` still learns from residual SAC's runs how much longer a shelf run takes.
    everything = dataclasses.replace(config, methods=tuple(METHODS), settings=tuple(SETTINGS))
    for task in plan(everything):
        result = read_json(out / task.directory / "result.json")
        if result is None or comparable(result.get("spec")) != comparable(task.spec):
            continue
        if task.seed is not None:
            walls.setdefault((task.method, task.setting), []).append(result["wall"])
        else:
            builtin_seconds.setdefault(task.method, []).append(result["wall"] / max(result["episodes"], 1))
            if not METHODS[task.method].privileged:  # the oracle's planning is no measure of a learned policy's episode
                episode_seconds.append(result["wall"] / max(result["episodes"], 1))
    per_episode = statistics.median(episode_seconds) if episode_seconds else DEFAULT_EVAL_SECONDS_PER_EPISODE
    model = run_seconds_model(walls)
    lines, total = [], 0.0
    for method in config.learned:
        for setting in config.settings:
            runs = [t for t in todo if t.method == method and t.setting == setting]
            if not runs:
                continue
            run_seconds = model(method, setting)
            measured = len(walls.get((method, setting), []))
            source = f"measured on {measured} finished run(s)" if measured else "fitted on the finished runs"
            if run_seconds is None:
                same_algo = [model(m, setting) for m in config.learned
                             if METHODS[m].algo == METHODS[method].algo and model(m, setting) is not None]
                if same_algo:
                    run_seconds, source = statistics.median(same_algo), f"{METHODS[method].algo}'s other runs"
                else:
                    run_seconds = _default_run_seconds(config, method, per_episode)
                    source = (f"modelled: {DEFAULT_TRAIN_STEPS_PER_SECOND:.0f} training steps/s plus "
                              f"{_episodes_per_run(config, method)} episodes at {per_episode:.2f} s")
            total += len(runs) * run_seconds
            lines.append(f"  {method} on {setting}: {len(runs)} run(s) x ~{_hours(run_seconds)} ({source}; "
                         f"{config.timesteps / run_seconds:.1f} env steps/s) = {_hours(len(runs) * run_seconds)} "
                         "of one core")
    for method in config.methods:
        builtins = [t for t in todo if t.seed is None and t.method == method]
        if not builtins:
            continue
        measured = builtin_seconds.get(method)
        if measured:
            each, source = statistics.median(measured), "measured"
        elif METHODS[method].privileged:
            each, source = per_episode + _plan_seconds(config), "an episode plus the certified suites' median plan time"
        else:
            each, source = per_episode, "measured on the other built-ins" if episode_seconds else "modelled"
        seconds = len(builtins) * config.eval_episodes * each
        total += seconds
        lines.append(f"  {METHODS[method].label} evaluations: {len(builtins)} x {config.eval_episodes} episodes x "
                     f"{each:.2f} s ({source}) = {_hours(seconds)}")
    wall = total / cpus
    lines.append(f"  total {_hours(total)} of compute on {cpus} CPU(s): ~{_hours(wall)} wall")
    return lines


def run_study(config: StudyConfig, out: Path, *, command: Sequence[str], address: str | None = None,
              num_cpus: int | None = None, dry_run: bool = False, attempts: int = 2,
              replace_unreproduced: bool = False, rerun_other_commits: bool = False) -> int:
    """Runs (or, with `dry_run`, plans and costs) the study in `out`; returns the number of failed tasks.

    A run whose model a video needs is rerun (:mod:`agents.study.videos`); with `replace_unreproduced`
    a rerun that does not reproduce it replaces it, else it is a failure.

    The bar needs every task at one commit: a finished task that ran at another commit than the code that
    runs now is listed ("rerun"); with `rerun_other_commits` it is run again and its results replaced.

    Raises ValueError if `out` holds a finished task of a different study (see agents.study.config.is_done), or,
    unless `dry_run`, if `out` cannot be written or Ray cannot be imported (checked before anything starts).
    """
    out = Path(out)
    if not dry_run:
        check_writable_folder(out, "--out")
        scheduling.require_ray()
    command = portable_command(command)
    tasks = plan(config)
    done = [t for t in tasks if is_done(out, t)]
    code = source_commit()
    stale = stale_tasks(out, config, code) if done else {}
    todo = [t for t in tasks if t not in done]
    print(f"study in {out} on {config.env_id}: {len(tasks)} task(s), {len(done)} done (skipped), {len(todo)} to run"
          + (f", {len(stale)} done at another commit than the code's {str(code)[:12]}" if stale else ""))
    for task in tasks:
        if task.label in stale:
            ran = str(stale[task.label] or "an unrecorded commit")[:12]
            print(f"  rerun {task.label}: ran at {ran}; the one-commit bar needs it rerun"
                  + (" (it will be)" if rerun_other_commits else " (--rerun-other-commits)"))
        else:
            print(f"  {'done ' if task in done else 'to do'} {task.label}")
    if rerun_other_commits:
        todo = [t for t in tasks if t not in done or t.label in stale]
    restores = models_to_restore(out, config) if config.video else []
    for task in restores:
        print(f"  rerun {task.label}: a video needs its model, which is not on this machine (models stay out of git); "
              + ("a rerun that differs replaces it" if replace_unreproduced else "a rerun that differs is a failure"))
    if dry_run:
        _print_estimate(out, config, todo + restores, num_cpus or os.cpu_count() or 1)
        return 0
    started = scheduling.connect(address, num_cpus)
    try:
        # After connecting: Ray's driver installs a SIGTERM handler of its own that aborts the process and
        # leaves the running tasks behind as orphaned workers. Ours raises instead, so that the running tasks
        # are cancelled, the stop is logged and the local Ray instance is shut down (below).
        with interrupt_on_stop_signals():
            _print_estimate(out, config, todo + restores, scheduling.cluster_cpus())
            return _run(out, config, command, todo, attempts, replace_unreproduced, set(stale) & {t.label for t in todo})
    finally:
        if started:
            import ray

            ray.shutdown()


def _print_estimate(out: Path, config: StudyConfig, todo: list[Task], cpus: int) -> None:
    print("cost estimate (runs x time per run, then shared over the CPUs):")
    for line in estimate(out, config, todo, cpus):
        print(line)


def _run(out: Path, config: StudyConfig, command: list[str], todo: list[Task], attempts: int,
         replace_unreproduced: bool, reruns: set[str] = frozenset()) -> int:
    """Schedules `todo` (then the videos) on the connected Ray cluster, reports; returns the failed tasks."""
    out.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(out / ".staging", ignore_errors=True)  # what an interrupted invocation was writing
    start = time.perf_counter()
    code = source_commit()
    _log(out, {"event": "start", "command": list(command), "todo": [t.label for t in todo],
               "cpus": scheduling.cluster_cpus(), "git_commit": code})

    def on_failure(failure: dict[str, Any]) -> None:
        again = "retrying" if failure["retried"] else "giving up"
        print(f"FAILED {failure['label']} (attempt {failure['attempt']}): {failure['error']}; {again}", flush=True)
        if not failure["retried"]:
            print(failure["traceback"], flush=True)  # the console's, with this machine's paths; not the log's
        _log(out, {"event": "failed", **portable_failure(failure)})

    def with_commit(files: dict[str, bytes]) -> tuple[dict[str, bytes], dict[str, Any]]:
        result = {**json.loads(files["result.json"]), "git_commit": code}  # the driver's: workers may lack git
        return {**files, "result.json": (json.dumps(result, indent=2, allow_nan=False) + "\n").encode()}, result

    def on_result(label: str, files: dict[str, bytes]) -> None:
        task = next(t for t in todo if t.label == label)
        files, result = with_commit(files)
        commit(out, task.directory, files, replace=label in reruns)
        print(f"done {label} in {_hours(result['wall'])}: {result['successes']}/{result['episodes']} successes, "
              f"{result['collisions']} collisions", flush=True)
        _log(out, {"event": "done", "label": label, "wall": result["wall"]})

    def on_restored(label: str, files: dict[str, bytes]) -> None:
        task = next(t for t in restores if t.label == label)
        try:
            restore_model(out, task, files)  # raises if the rerun is not the reported run
        except NotReproduced as error:
            if not replace_unreproduced:
                raise  # a failure, reported
            files, _ = with_commit(files)
            result = replace_run(out, task, files, str(error))
            old = result["replaces"]
            print(f"replaced {label} by its rerun: {result['successes']}/{result['episodes']} successes, "
                  f"{result['collisions']} collisions (the replaced run: {old['successes']}/{old['episodes']}, "
                  f"{old['collisions']})", flush=True)
            _log(out, {"event": "replaced", "label": label, "wall": result["wall"],
                       "successes": result["successes"], "replaced_successes": old["successes"]})
            return
        print(f"restored the model of {label}: its rerun reproduced the committed held-out episodes", flush=True)
        _log(out, {"event": "restored", "label": label, "wall": json.loads(files["result.json"])["wall"]})

    def on_video(name: str, files: dict[str, bytes]) -> None:
        print(land_video(out, name, files), flush=True)

    failures: list[dict[str, Any]] = []
    try:
        jobs = [(t.label, (t.label, t.directory, t.spec)) for t in todo]
        failures += scheduling.schedule(execute, jobs, on_result, on_failure, attempts)
        if config.video:
            restores = models_to_restore(out, config)
            failures += scheduling.schedule(execute, [(t.label, (t.label, t.directory, t.spec)) for t in restores],
                                           on_restored, on_failure, attempts)
            failures += scheduling.schedule(execute, video_jobs(out, config), on_video, on_failure, attempts)
    except KeyboardInterrupt:
        _log(out, {"event": "interrupted", "wall": time.perf_counter() - start})
        raise
    finally:
        shutil.rmtree(out / ".staging", ignore_errors=True)
    wall = time.perf_counter() - start
    _log(out, {"event": "end", "wall": wall, "failed": [f["label"] for f in failures]})
    write_report(out, config, command, [portable_failure(f) for f in failures])
    for failure in failures:
        print(f"not done: {failure['label']}: {failure['error']}")
    return len(failures)
