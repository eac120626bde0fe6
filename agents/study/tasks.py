"""What one study task does, and how its results land: plain functions, run by a Ray worker or by hand.

A task works in a temporary folder of the machine it runs on and returns the files it keeps as
``{relative path: bytes}``; the driver writes them into a staging folder of the study and renames
that folder onto the task's directory (:func:`commit`). A run therefore lands at once, with its
``result.json`` among the files, or not at all, and the same code runs on one machine or on a
cluster whose nodes share no file system.

A learned task: (1) the run, :func:`agents.training.run.train`, whose periodic evaluation (``eval/curve.csv``,
:mod:`agents.training.periodic_evaluation`) starts at step 0 with the untrained policy (for a residual
method, exactly the reference) and, for a residual run with ``select_episodes`` > 0, ends with the model
selection on the validation seeds (``selection.json``, :mod:`agents.training.selection`); (2) the shipped
model (the run directory: the selection's choice, else the final model) on the held-out episodes
(``episodes.csv``); (3) with a selection, the final model on the same episodes (``final/episodes.csv``), so
the report puts the two side by side. A built-in task is (2) only.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import shutil
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

from agents.rl.run_files import SELECTION_NAME, run_files
from agents.study import adapter
from agents.training.periodic_evaluation import read_curve
from agents.training.settings import TrainSettings, command_line, settings_from_json
from nav_gym.reporting import write_csv

__all__ = ["execute", "commit", "curve_rows", "remove_orphaned_work_folders", "KEPT_RUN_FILES", "WORK_PREFIX",
           "FINAL"]

KEPT_RUN_FILES = ("model.zip", "vecnormalize.pkl", "config.json", SELECTION_NAME)
"""Files of a run directory that a study keeps (no replay buffer, no checkpoints, no best model); with a
selection also the chosen model and its statistics (:func:`_chosen_files`)."""

FINAL = "final"
"""Subfolder of a run's task with the final model's held-out episodes, when the run shipped a chosen model."""


def curve_rows(curve_csv: Path) -> list[dict[str, Any]]:
    """Returns the learning curve of a run (rows: timesteps, success_rate, mean_return, episodes) from step 0."""
    return [{"timesteps": int(r["timesteps"]), "success_rate": r["success_rate"], "mean_return": r["mean_return"],
             "episodes": int(r["episodes"])} for r in read_curve(str(curve_csv))]


def _scrub_config(path: Path, directory: str, settings: TrainSettings) -> None:
    """Rewrites the run's config.json without the machine's paths: the run's folder relative to the study's,
    and as its command the ``nav-gym train`` options that ask for its settings."""
    config = json.loads(path.read_text(encoding="utf-8"))
    config["command"] = ["nav-gym", "train", *command_line(dataclasses.replace(settings, out_dir=directory))]
    if isinstance(config.get("args"), dict):
        config["args"]["out_dir"] = directory
    config.get("versions", {}).pop("git_commit", None)  # the worker's checkout, not necessarily the study's
    path.write_text(json.dumps(config, indent=2) + "\n", encoding="utf-8")


def _summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(records)
    return {"episodes": n, "successes": sum(bool(r["success"]) for r in records),
            "collisions": sum(bool(r["collision"]) for r in records)}


def _read_files(folder: Path, names: list[str]) -> dict[str, bytes]:
    return {name: (folder / name).read_bytes() for name in names if (folder / name).is_file()}


def _chosen_files(run: Path) -> dict[str, bytes]:
    """Returns the files of the model the run's selection chose (relative to the run), if it is not model.zip."""
    if not (run / SELECTION_NAME).is_file():
        return {}
    files = run_files(run)
    return {os.path.relpath(path, run): Path(path).read_bytes() for path in (files.model, files.vecnormalize)
            if Path(path).is_file() and Path(path).parent != run}


def _chosen(run: Path) -> dict[str, Any] | None:
    """Returns what selection.json says of the chosen model (model, steps, reason), None without a selection."""
    if not (run / SELECTION_NAME).is_file():
        return None
    chosen = json.loads((run / SELECTION_NAME).read_text(encoding="utf-8"))["chosen"]
    return {key: chosen.get(key) for key in ("model", "steps", "reason")}


def _evaluate(spec: dict[str, Any], policy: str, model: Path | None, work: Path,
              prefix: str = "") -> tuple[dict[str, bytes], dict]:
    """Plays the held-out episodes; returns the files to keep (under `prefix`) and the facts of result.json."""
    start = time.perf_counter()
    folder = work / f"eval{prefix.replace('/', '_')}"
    records = adapter.held_out_episodes(policy, model, spec["scenario"], spec["robot"], spec["eval_episodes"],
                                                spec["eval_seed"], spec["env_kwargs"], folder)
    files = {prefix + name: content for name, content in _read_files(folder, ["episodes.csv", "summary.csv"]).items()}
    if (folder / "config.json").is_file():
        files[prefix + "eval_config.json"] = (folder / "config.json").read_bytes()
    steps = sum(int(r["steps"]) for r in records)
    return files, {"eval_wall": time.perf_counter() - start, "eval_env_steps": steps, **_summary(records)}


def _train(spec: dict[str, Any], directory: str, work: Path) -> tuple[dict[str, bytes], dict]:
    settings = settings_from_json(spec["train"])
    log = work / "train.log"
    start = time.perf_counter()
    run = work / "run"
    adapter.train(dataclasses.replace(settings, out_dir=str(run)), log)
    train_wall = time.perf_counter() - start
    if not (run / "model.zip").is_file():
        raise RuntimeError(f"training finished without writing {run / 'model.zip'}")
    _scrub_config(run / "config.json", directory, settings)
    files = {**_read_files(run, list(KEPT_RUN_FILES)), **_chosen_files(run)}
    rows = curve_rows(run / "eval" / "curve.csv")
    write_csv(rows, work / "curve.csv")
    files["curve.csv"] = (work / "curve.csv").read_bytes()
    chosen = _chosen(run)
    timing = {"train_wall": train_wall,
              "train_env_steps_per_second": spec["timesteps"] / train_wall}
    if chosen is None:  # no selection: the final model is the one reported
        eval_files, evaluation = _evaluate(spec, f"{directory}/model.zip", run / "model.zip", work)
        files.update(eval_files)
        files["train.log"] = log.read_bytes()
        return files, {**timing, **evaluation}
    eval_files, evaluation = _evaluate(spec, directory, run, work)  # the run directory: the chosen model
    final_files, final = _evaluate(spec, f"{directory}/model.zip", run / "model.zip", work, prefix=f"{FINAL}/")
    files.update(eval_files)
    files.update(final_files)
    files["train.log"] = log.read_bytes()
    return files, {**timing, **evaluation, "chosen": chosen,
                   "final": {key: final[key] for key in ("episodes", "successes", "collisions", "eval_wall")}}


def _video(spec: dict[str, Any], model_files: dict[str, bytes] | None, work: Path) -> tuple[dict[str, bytes], dict]:
    model = None
    if model_files is not None:
        for name, content in model_files.items():
            (work / "model" / name).parent.mkdir(parents=True, exist_ok=True)
            (work / "model" / name).write_bytes(content)
        model = work / "model" if SELECTION_NAME in model_files else work / "model" / "model.zip"
    record, frames, fps = adapter.render_episode(spec["policy"], model, spec["scenario"], spec["robot"],
                                                       spec["reset_seed"], spec["env_kwargs"])
    path = adapter.write_video(frames, work / "video.mp4", fps)
    return {path.name: path.read_bytes()}, {"outcome": record["outcome"], "steps": record["steps"],
                                            "frames": len(frames)}


WORK_PREFIX = "nav_gym_study_"
"""A task's temporary folder is ``<tempdir>/nav_gym_study_<pid>_<random>``, `pid` its worker's."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def remove_orphaned_work_folders(tempdir: Path) -> list[Path]:
    """Removes the temporary folders of tasks whose worker process no longer exists; returns them.

    A task cancelled with ``ray.cancel(force=True)`` (a stopped study) dies without its
    ``finally``, so its folder is left on the node it ran on; the next task on that node clears
    it. A folder whose worker still runs, or whose name holds no pid, is kept.
    """
    removed = []
    for folder in tempdir.glob(WORK_PREFIX + "*_*"):
        pid = folder.name[len(WORK_PREFIX):].split("_", 1)[0]
        if folder.is_dir() and pid.isdigit() and not _pid_alive(int(pid)):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


def execute(label: str, directory: str, spec: dict[str, Any], model_files: dict[str, bytes] | None = None
            ) -> dict[str, bytes]:
    """Runs one task in a temporary folder; returns the files it keeps, ``result.json`` included.

    The folder is removed when the task ends, and before it starts so are those of killed tasks
    (:func:`remove_orphaned_work_folders`).

    `spec["kind"]` is "train" (train, then evaluate), "evaluate" (a built-in policy) or "video"
    (render one episode; a learned policy's files in `model_files`). Exceptions propagate: the
    scheduler reports and retries.
    """
    start = time.perf_counter()
    remove_orphaned_work_folders(Path(tempfile.gettempdir()))
    work = Path(tempfile.mkdtemp(prefix=f"{WORK_PREFIX}{os.getpid()}_"))
    try:
        if spec["kind"] == "train":
            files, facts = _train(spec, directory, work)
        elif spec["kind"] == "evaluate":
            files, facts = _evaluate(spec, spec["policy"], None, work)
        elif spec["kind"] == "video":
            files, facts = _video(spec, model_files, work)
        else:
            raise ValueError(f"spec['kind'] must be train, evaluate or video, got {spec['kind']!r}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    result = {"label": label, "directory": directory, "spec": spec, "wall": time.perf_counter() - start,
              "finished": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"), **facts}
    files["result.json"] = (json.dumps(result, indent=2, allow_nan=False) + "\n").encode()
    return files


def commit(out: Path, directory: str, files: dict[str, bytes], replace: bool = False) -> Path:
    """Writes `files` into a staging folder of `out`, then renames it onto ``out / directory`` at once.

    A folder already there without a result.json (not written by a commit) is replaced; one with
    a result.json is overwritten only with `replace` (else RuntimeError). Replacing moves the old
    folder into the staging area first: a crash between the two renames leaves no folder, so the
    task counts as not done (its old results are still in git).
    """
    target = out / directory
    if (target / "result.json").exists() and not replace:
        raise RuntimeError(f"{target} already holds results; not overwriting them")
    staging = out / ".staging" / uuid.uuid4().hex
    staging.mkdir(parents=True)
    for name, content in files.items():
        (staging / name).parent.mkdir(parents=True, exist_ok=True)
        (staging / name).write_bytes(content)
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.exists():
        old = out / ".staging" / f"{uuid.uuid4().hex}-replaced"
        os.rename(target, old)
        shutil.rmtree(old)
    os.rename(staging, target)
    return target
