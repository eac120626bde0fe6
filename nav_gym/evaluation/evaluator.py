"""Policy-agnostic evaluation: roll a policy out on a fixed suite of seeded episodes and report.

A *policy* is anything with the stable-baselines3 predictor protocol,
``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``, on raw
observations. It is given as a factory ``env -> policy``, as the name of a registered policy
(:mod:`nav_gym.evaluation.policies`, entry points imported on use: this package imports none of the
packages built on it) or as the path of a saved one. A saved policy that declares ``env_id``
and ``env_kwargs`` (a training run does) is evaluated on that id with those settings: by
default on its own scenario, and an override that would change its observation or action
space, or its control mode, is refused up front, naming the setting. Episode metrics are
defined in :mod:`nav_gym.evaluation.episode`.

The suite is fixed: episode i of every scenario resets with seed ``seed + i``, so two policies
evaluated with the same ``seed`` meet the same scenes and the same dynamics draws. Episodes are
independent of each other (the environment rebuilds its world at every reset), which is why
``workers > 1`` (spawned processes, each with its own environment and policy) gives records
identical to ``workers=1``, and why a plot or video can replay an episode after the fact.

Where a certificate of the suite exists (:mod:`nav_gym.evaluation.certificates`: which episodes
the privileged planner solved), every record gains ``solvable`` and the summary the success among
the solvable episodes; where the floor and the arm are solid (v2), the records count each kind of
collision.

With an output folder (:mod:`nav_gym.evaluation.output`) every finished episode is appended to
episodes.csv at once; an interruption (Ctrl-C) leaves a valid partial result with its summary,
and the same call again resumes it. Inputs are resolved and checked by :mod:`nav_gym.evaluation.runner`
(re-exported here).
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import gymnasium as gym

import nav_gym
from nav_gym import reporting
from nav_gym.evaluation.certificates import Certificate, find_certificate
from nav_gym.evaluation.episode import record_keys
from nav_gym.evaluation.output import EvaluationOutput, OutputError
from nav_gym.evaluation.policies import PRIVILEGED_POLICIES
from nav_gym.evaluation.progress import Progress
from nav_gym.evaluation.runner import (DEFAULT_EPISODES, DEFAULT_SEED, DEFAULT_SUITE, RECORD_KEYS, Interrupted, Policy,
                                       PolicySpec, SetupError, _check_count, _init_worker, _run_in_worker, _Runner,
                                       builtin_policy_names, default_workers, make_env, open_runner, resolve_policy,
                                       resolve_scenarios, run_episode)

__all__ = ["DEFAULT_SEED", "DEFAULT_EPISODES", "DEFAULT_SUITE", "SetupError", "Interrupted", "Policy", "PolicySpec",
           "builtin_policy_names", "resolve_policy", "resolve_scenarios", "default_workers", "make_env",
           "open_runner", "run_episode", "evaluate", "default_out_dir", "RECORD_KEYS"]


def default_out_dir(policy: str, scenarios: Sequence[str]) -> Path:
    """Returns ``runs/eval-<policy>-<scenarios>``, unique per policy: a saved model is named by its run
    folder, its file stem and a hash of its absolute path, so two ``.../model.zip`` never share a folder."""
    path = Path(policy)
    if policy in builtin_policy_names() or not (path.exists() or Path(policy + ".zip").exists()):
        label = policy
    else:
        resolved = path.resolve()
        digest = hashlib.sha1(str(resolved).encode()).hexdigest()[:8]
        label = f"{resolved.name}-{digest}" if resolved.is_dir() else f"{resolved.parent.name}-{resolved.stem}-{digest}"
    label = re.sub(r"[^A-Za-z0-9_.+-]+", "_", label) or "policy"
    return Path("runs") / f"eval-{label}-{'-'.join(scenarios)}"


def _mp_context() -> multiprocessing.context.BaseContext:
    """Returns a start-method context that never forks a process holding PyBullet clients or threads."""
    return multiprocessing.get_context("spawn")


def _settings(spec: PolicySpec, scenarios: Sequence[str], runner: _Runner, episodes: int, seed: int,
              out_dir: str | Path, certified: Mapping[str, Certificate | None]) -> dict:
    """Returns what defines an evaluation's records (a rerun with the same settings resumes); a saved
    model is named by its path relative to the output folder, so results carry no machine paths."""
    target = os.path.relpath(Path(spec.target).resolve(), Path(out_dir).resolve()) if spec.kind == "saved" else (
        spec.target if isinstance(spec.target, str) else f"{getattr(spec.target, '__module__', '')}."
                                                         f"{getattr(spec.target, '__qualname__', spec.label)}")
    return {"policy": spec.label, "policy_kind": spec.kind, "policy_target": target, "scenarios": list(scenarios),
            "robot": runner.env_kwargs["robot"], "episodes": episodes, "seeds": [seed, seed + episodes - 1],
            "env_id": runner.env_id, "env_kwargs": dict(runner.env_kwargs), "nav_gym_version": nav_gym.__version__,
            **({"certificates": {name: {"path": c.relative, "sha1": c.digest} for name, c in certified.items() if c}}
               if any(certified.values()) else {})}


def _play(runner: _Runner, spec: PolicySpec, tasks: list[tuple[str, int, int]], workers: int,
          keep: Callable[[dict[str, Any]], None]) -> None:
    """Plays ``tasks`` (scenario, index, seed) and passes each record to ``keep`` as soon as it is done."""
    if workers == 1 or len(tasks) <= 1:
        for task in tasks:
            keep(runner.run(*task)[0])
        return
    pool = ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=_mp_context(),
                               initializer=_init_worker, initargs=(spec, runner.env_kwargs, runner.env_id))
    futures = [pool.submit(_run_in_worker, *task) for task in tasks]
    try:
        for future in as_completed(futures):
            keep(future.result())
    finally:  # on Ctrl-C: drop what has not started, let the running episodes end (the workers ignore SIGINT)
        pool.shutdown(wait=True, cancel_futures=True)


def _illustrate(runner: _Runner, output: EvaluationOutput, records: list[dict[str, Any]], scenarios: Sequence[str],
                video: bool, plots: bool) -> None:
    """Replays episode 0 of each scenario for its video and its first success and first failure for plots.

    Replays are exact (an episode depends on its seed only), so each one is checked against its record.
    """
    for name in scenarios:
        ordered = [r for r in records if r["scenario"] == name]
        if not ordered:
            continue
        picked = set()
        if plots:
            picked = {next((r["episode"] for r in ordered if r["success"]), None),
                      next((r["episode"] for r in ordered if not r["success"]), None)} - {None}
        wanted = sorted(picked | ({ordered[0]["episode"]} if video else set()))
        fps = float(runner.pair(name)[0].unwrapped.config.control_frequency)
        for record in (r for r in ordered if r["episode"] in wanted):
            index = record["episode"]
            render = video and index == ordered[0]["episode"]
            video_path = output.folder / "videos" / f"{name}-episode{index}.mp4"
            plot_path = output.folder / "plots" / f"{name}-episode{index}-{record['outcome']}.png"
            have = [p for p in (video_path, plot_path) if p.exists()]
            if (not render or any(p.parent.name == "videos" for p in have)) and (index not in picked or plot_path in have):
                for path in have:  # a resumed, complete evaluation: already illustrated
                    output.note(path)
                continue
            replay, trace, frames = runner.run(name, index, record["seed"], record_trace=index in picked,
                                               render=render)
            if {k: replay[k] for k in RECORD_KEYS} != {k: record[k] for k in RECORD_KEYS}:
                print(f"warning: the replay of {name} episode {index} differs from its record", file=sys.stderr)
            if frames:
                output.note(reporting.write_video(frames, video_path, fps=fps))
            if trace is not None:
                title = (f"{record['policy']} / {name} / {record['robot']}: episode {index} (seed {record['seed']}), "
                         f"{record['outcome']} after {record['steps']} steps")
                output.note(reporting.plot_episode(trace, plot_path, title=title))


def _summarise(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Returns the summary rows of ``records`` (``nav_gym.reporting.aggregate``), each marked ``privileged`` if its
    policy read the true scene (:data:`nav_gym.evaluation.policies.PRIVILEGED_POLICIES`)."""
    return [{**row, "privileged": row["policy"] in PRIVILEGED_POLICIES} for row in reporting.aggregate(records)]


def evaluate(
    policy_spec: str | Callable[[gym.Env], Policy] | PolicySpec = "reference",
    scenario: str | Sequence[str] | None = None,
    robot: str | None = None,
    episodes: int = DEFAULT_EPISODES,
    seed: int = DEFAULT_SEED,
    workers: int | None = 1,
    env_kwargs: Mapping[str, Any] | None = None,
    out_dir: str | Path | None = None,
    video: bool = True,
    plots: bool = True,
    progress: bool = True,
    overwrite: bool = False,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Returns (records, rows): one record per episode (scenario-major, then episode index) and
    the summary rows of :func:`nav_gym.reporting.aggregate`.

    `policy_spec` is resolved by :func:`resolve_policy`; `scenario` by :func:`resolve_scenarios`
    (one name, several, "all", or None: a saved policy's own scenario, else DEFAULT_SUITE). `robot`
    None takes the robot a saved policy was trained with, else EnvConfig's default. `env_kwargs`
    (EnvConfig and gym.make keywords) override a saved policy's settings, except those that change
    its spaces or control mode. Episode i of each scenario resets with seed ``seed + i``;
    ``workers > 1`` runs episodes in that many spawned processes (None: :func:`default_workers`),
    with identical records.

    With `out_dir` (checked before the first episode, see :mod:`nav_gym.evaluation.output`), each
    episode is appended to episodes.csv when it ends; at the end episodes.csv is sorted and
    summary.csv, summary.json and config.json are written; if `plots`,
    ``plots/<scenario>-episode<i>-<outcome>.png`` for the first successful and the first failed
    episode of each scenario; if `video`, ``videos/<scenario>-episode0.mp4`` (replayed). A folder
    holding an evaluation with the same settings is resumed; one with others is refused unless
    `overwrite`. Ctrl-C raises :class:`Interrupted` after writing the partial summary.

    Raises SetupError (before any episode runs) for an unknown policy, scenario or robot, a
    missing model, bad counts, a bad setting or output folder.
    """
    spec = resolve_policy(policy_spec)
    if scenario is not None:
        resolve_scenarios(scenario)
    episodes = _check_count("episodes", episodes, 1)
    seed = _check_count("seed", seed, 0)
    workers = default_workers() if workers is None else _check_count("workers", workers, 1)
    first = None if scenario is None else resolve_scenarios(scenario)[0]
    runner = open_runner(spec, first, robot, env_kwargs)
    try:
        default = (runner.trained_scenario,) if runner.trained_scenario else DEFAULT_SUITE
        scenarios = resolve_scenarios(scenario, default=default)
        order = [(name, i) for name in scenarios for i in range(episodes)]
        certified = {name: find_certificate(runner.env_id, runner.env_kwargs["robot"], name, runner.env_kwargs)
                     for name in scenarios}
        solvable = {name: c.solvable for name, c in certified.items() if c is not None}
        columns = record_keys(runner.pair(scenarios[0])[0].unwrapped.config.solid_world, bool(solvable))
        output = None
        if out_dir is not None:
            try:
                output = EvaluationOutput.open(out_dir, _settings(spec, scenarios, runner, episodes, seed, out_dir,
                                                                  certified), overwrite, columns)
            except OutputError as error:
                raise SetupError(str(error)) from None
        done = output.finished() if output is not None else set()
        results: dict[tuple[str, int], dict[str, Any]] = {}
        tasks = [(name, i, seed + i) for name, i in order if (name, i) not in done]
        bar = Progress(len(order), f"{spec.label} on {', '.join(scenarios)} ({runner.env_kwargs['robot']})",
                       done=len(order) - len(tasks), enabled=progress)

        def keep(record: dict[str, Any]) -> None:
            if solvable:
                record["solvable"] = solvable.get(record["scenario"], {}).get(record["seed"])
            results[(record["scenario"], record["episode"])] = record
            if output is not None:
                output.append(record)
            bar.advance()

        try:
            _play(runner, spec, tasks, workers, keep)
        except KeyboardInterrupt:
            bar.close()
            if output is not None:
                partial = output.sort_records(order)
                output.write_summary(_summarise(partial) if partial else [])
                output.write_config(complete=False)
            finished = len(output.done) if output is not None else len(results)
            raise Interrupted(finished, len(order), output.folder if output is not None else None) from None
        bar.close()
        if output is None:
            records = [results[key] for key in order]
            return records, _summarise(records)
        records = output.sort_records(order)
        rows = _summarise(records)
        output.write_summary(rows)
        if video or plots:
            _illustrate(runner, output, records, scenarios, video, plots)
        output.write_config(complete=True)
        return records, rows
    finally:
        runner.close()
