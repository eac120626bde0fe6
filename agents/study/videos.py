"""The study's videos: every method on the same held-out episode of a setting, and the models they need.

The episode of a setting is the first held-out episode the reference fails (episode 0 if it fails
none). A learned method is rendered from its first finished seed: its shipped model (the one its
``selection.json`` chose, else the final model). Models stay out of git (they
are megabytes each), so a study resumed on another machine may hold a run's results without its
model: such a model is *restored* by running the same task again and keeping its model only if
the rerun reproduces the committed held-out episodes byte for byte (training is deterministic
under its seed on one machine, ``tests/test_study.py``); a rerun that differs is reported as a
failure and that video is not rendered, so a video always shows the policy the table reports.

A rerun that differs is still a whole run of the same task (same budget, seed and settings, on
the code that runs now). With ``nav-gym compare --replace-unreproduced`` it *replaces* the run it
could not reproduce (:func:`replace_run`): the table then reports the rerun, whose model the
video shows, and its ``result.json`` keeps the replaced run's figures and commit under
``"replaces"``. Choose that before seeing the reruns, for every such run, so that no result is
picked by its outcome.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from agents.rl.run_files import SELECTION_NAME, run_files
from agents.training.checkpoints import atomic_write
from agents.study.config import METHODS, StudyConfig, Task, env_kwargs, plan, read_json, write_json_atomic
from agents.study.tasks import KEPT_RUN_FILES, commit
from nav_gym.evaluation.suites import SETTINGS

__all__ = ["reference_failure", "video_jobs", "models_to_restore", "restore_model", "compare_episodes", "replace_run",
           "replaced_runs",
           "land_video", "video_status", "NotReproduced", "MODEL_FILES"]

MODEL_FILES = tuple(name for name in KEPT_RUN_FILES if name not in ("config.json", SELECTION_NAME))
"""The kept files of a run that git does not hold (.gitignore) and a video needs; config.json and selection.json
are committed. A chosen model lies in the run's ``eval/models/`` (:data:`CHOSEN_MODELS`)."""

CHOSEN_MODELS = "eval/models"
"""Where a run's kept candidate models lie (agents.training.periodic_evaluation), the chosen one among them."""


def _selected(run: Path) -> bool:
    return (run / SELECTION_NAME).is_file()


def _model_files(run: Path) -> list[str]:
    """Returns the files (relative to `run`) a video of its shipped model needs, those present."""
    names = [n for n in KEPT_RUN_FILES if (run / n).is_file()]
    if (run / CHOSEN_MODELS).is_dir():
        names += sorted(str(p.relative_to(run)) for p in (run / CHOSEN_MODELS).iterdir() if p.is_file())
    return names


def _has_model(run: Path) -> bool:
    """True if this machine holds the shipped model of `run` (the chosen one, else model.zip)."""
    if not _selected(run):
        return (run / "model.zip").is_file()
    try:
        return Path(run_files(run).model).is_file()
    except (FileNotFoundError, ValueError):
        return False


def reference_failure(out: Path, setting: str) -> tuple[int, str]:
    """Returns (held-out episode index, why): the first episode the reference fails, else episode 0."""
    path = out / "runs" / setting / "reference" / "episodes.csv"
    if not path.is_file():
        return 0, "episode 0 (the reference is not evaluated)"
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            if row["success"] != "True":
                return int(row["episode"]), f"the first held-out episode the reference fails ({row['outcome']})"
    return 0, "episode 0 (the reference fails none of its held-out episodes)"


def _wanted(out: Path, config: StudyConfig) -> list[tuple[str, dict[str, Any], str | None]]:
    """Returns the videos the study wants as (name, render spec, the run folder of a learned method).

    A learned method is rendered from its first finished seed; one with no finished run has none.
    """
    wanted = []
    for setting in config.settings:
        episode, why = reference_failure(out, setting)
        for method in config.methods:
            model = None
            if METHODS[method].learned:
                done = [s for s in config.seeds
                        if (out / "runs" / setting / method / f"seed{s}" / "result.json").is_file()]
                if not done:
                    continue
                model = f"runs/{setting}/{method}/seed{done[0]}"
            policy = method if model is None else (model if _selected(out / model) else f"{model}/model.zip")
            spec = {"kind": "video", "policy": policy,
                    "scenario": SETTINGS[setting][0], "robot": config.robot, "env_kwargs": env_kwargs(config, setting),
                    "episode": episode, "reset_seed": config.eval_seed + episode, "chosen": why}
            wanted.append((f"{setting}-{method}", spec, model))
    return wanted


def _is_kept(out: Path, index: dict[str, Any], name: str, spec: dict[str, Any]) -> bool:
    """True if video `name` is rendered already, of the same policy on the same episode."""
    old = index.get(name)
    return bool(old) and (out / old["file"]).is_file() and old.get("spec") == json.loads(json.dumps(spec))


def _read_index(out: Path) -> dict[str, Any]:
    return read_json(out / "videos" / "index.json") or {}


def models_to_restore(out: Path, config: StudyConfig) -> list[Task]:
    """Returns the finished runs whose model a video still to render needs and this machine does not hold."""
    tasks = {t.directory: t for t in plan(config)}
    index = _read_index(out)
    return [tasks[model] for name, spec, model in _wanted(out, config)
            if model is not None and not _is_kept(out, index, name, spec) and not _has_model(out / model)]


class NotReproduced(RuntimeError):
    """A rerun of a finished run whose held-out episodes differ from the committed ones."""


def compare_episodes(committed: bytes, rerun: bytes) -> dict[str, Any]:
    """Returns how a rerun's held-out ``episodes.csv`` compares with the committed one: reproduced
    (byte for byte), successes and collisions ([committed, rerun]), the first episode whose row differs."""
    old, new = (list(csv.DictReader(content.decode().splitlines())) for content in (committed, rerun))
    return {"reproduced": committed == rerun,
            "successes": [sum(r["success"] == "True" for r in rows) for rows in (old, new)],
            "collisions": [sum(r["collision"] == "True" for r in rows) for rows in (old, new)],
            "first_differing_episode": next((int(a["episode"]) for a, b in zip(old, new) if a != b), None)}


def restore_model(out: Path, task: Task, files: dict[str, bytes]) -> None:
    """Writes the model files of a rerun of `task` into its run folder if the rerun reproduced it.

    Raises NotReproduced (nothing written) if the rerun's held-out ``episodes.csv`` differs from
    the committed one: its model is then not the one whose results the study reports.
    """
    folder = out / task.directory
    comparison = compare_episodes((folder / "episodes.csv").read_bytes(), files.get("episodes.csv", b""))
    if not comparison["reproduced"]:
        committed, rerun = comparison["successes"]
        raise NotReproduced(f"the rerun of {task.label} did not reproduce its committed held-out episodes "
                            f"({rerun} successes against {committed}): its model is not the reported one, "
                            "so it is not kept")
    for name, content in files.items():
        if name in MODEL_FILES or name.startswith(CHOSEN_MODELS + "/"):
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            atomic_write(str(folder / name), lambda tmp, content=content: Path(tmp).write_bytes(content))


def replace_run(out: Path, task: Task, files: dict[str, bytes], why: str) -> dict[str, Any]:
    """Replaces the finished run of `task` with the files of a rerun that did not reproduce it; returns its result.

    `files` are the rerun's, ``result.json`` included (with the commit its code ran at). The new
    ``result.json`` records the replaced run under ``"replaces"``: its commit, finish time,
    successes, collisions and episodes, and `why`.
    """
    old = read_json(out / task.directory / "result.json")
    result = json.loads(files["result.json"])
    result["replaces"] = {key: old.get(key) for key in ("git_commit", "finished", "successes", "collisions", "episodes")}
    result["replaces"]["why"] = why
    files = {**files, "result.json": (json.dumps(result, indent=2, allow_nan=False) + "\n").encode()}
    commit(out, task.directory, files, replace=True)
    return result


def replaced_runs(out: Path, config: StudyConfig) -> dict[str, dict[str, Any]]:
    """Returns {task label: what its result.json says it replaced} of the study's runs that replaced another."""
    replaced = {}
    for task in plan(config):
        result = read_json(out / task.directory / "result.json")
        if result is not None and "replaces" in result:
            replaced[task.label] = {**result["replaces"], "successes_now": result["successes"],
                                    "collisions_now": result["collisions"]}
    return replaced


def video_jobs(out: Path, config: StudyConfig) -> list[tuple[str, tuple]]:
    """Returns the render jobs ``(name, execute's arguments)`` of the videos not rendered yet.

    A learned method whose run has no model on this machine is left out (:func:`models_to_restore`
    lists those runs, to be restored first).
    """
    index = _read_index(out)
    jobs = []
    for name, spec, model in _wanted(out, config):
        if _is_kept(out, index, name, spec) or (model is not None and not _has_model(out / model)):
            continue
        files = None if model is None else {n: (out / model / n).read_bytes() for n in _model_files(out / model)}
        jobs.append((name, (name, "videos", spec, files)))
    return jobs


def video_status(out: Path, config: StudyConfig) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """Returns (the rendered videos the study wants: file, episode, outcome, steps; the names of those missing); a
    study run with ``--no-video`` wants none."""
    if not config.video:
        return {}, []
    index = _read_index(out)
    rendered, missing = {}, []
    for name, spec, _ in _wanted(out, config):
        if _is_kept(out, index, name, spec):
            rendered[name] = {"file": index[name]["file"], "episode": spec["episode"],
                              "outcome": index[name]["outcome"], "steps": index[name]["steps"]}
        else:
            missing.append(name)
    return rendered, missing


def land_video(out: Path, name: str, files: dict[str, bytes]) -> str:
    """Writes a rendered video into ``videos/`` (atomically) and its entry into ``videos/index.json``; returns a line."""
    (video_name, content), = [(k, v) for k, v in files.items() if k != "result.json"]
    result = json.loads(files["result.json"])
    target = out / "videos" / f"{name}{Path(video_name).suffix}"
    atomic_write(str(target), lambda tmp: Path(tmp).write_bytes(content))
    index = _read_index(out)
    index[name] = {"file": str(target.relative_to(out)), "outcome": result["outcome"],
                   "steps": result["steps"], "spec": result["spec"]}
    write_json_atomic(index, out / "videos" / "index.json")
    return f"video {target.relative_to(out)}: {result['outcome']} after {result['steps']} steps"
