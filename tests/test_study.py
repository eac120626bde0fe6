"""The comparison study: its definition, atomic landing of results, the go/no-go checks, and Ray runs.

Ray tests share one local instance of 2 CPUs (shut down after the module) and tiny budgets.
"""

from __future__ import annotations

import dataclasses
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

from agents.study.config import METHODS, StudyConfig, Task, is_done, plan
from agents.study.report import (NO_REFERENCE_SUCCESS, bar_checks, source_commit, steps_to_reach,
                                 steps_to_reach_reference)
from agents.study.tasks import WORK_PREFIX, commit, curve_rows, execute
import nav_gym
from nav_gym.evaluation.evaluator import DEFAULT_SEED
from nav_gym.reporting.statistics import wilson_interval

TINY = dict(settings=("sparse",), methods=("reference", "residual_sac"), seeds=(0,), timesteps=120,
            eval_episodes=2, curve_every=60, curve_episodes=1, select_episodes=0, max_episode_steps=10,
            train_args="--learning-starts 60 --batch-size 16 --net-arch 16 16", video=False)


# ---------------------------------------------------------------------------------------------- the study as data


def test_the_default_study_and_its_runs_typed_settings():
    from agents.training.settings import settings_from_json

    config = StudyConfig()
    assert config.env_id == nav_gym.ENV_ID == "NavGym/RedundantArmNav-v2"
    tasks = plan(config)
    builtins = [t for t in tasks if t.seed is None]
    runs = [t for t in tasks if t.seed is not None]
    settings = ("sparse", "cluttered", "shelf")
    assert {(t.setting, t.method) for t in builtins} == {
        (s, m) for s in settings for m in ("reference", "no_null_space", "no_obstacles", "oracle")}
    assert METHODS["oracle"].privileged and not METHODS["oracle"].learned
    assert METHODS["oracle"].label == "oracle (privileged)"
    # The built-in evaluations first, then the go/no-go's runs (the default residual on sparse, the set-point
    # residual and the default residual on cluttered), then the other runs method by method.
    assert tasks[:len(builtins)] == builtins
    first = [("sparse", "residual_sac"), ("cluttered", "residual_sac_setpoint"), ("cluttered", "residual_sac")]
    rest = [(s, m) for m in ("residual_sac", "residual_sac_setpoint", "pure_sac") for s in settings
            if (s, m) not in first]
    assert [t.label for t in runs] == [f"{s}/{m}/seed{k}" for s, m in first + rest for k in (0, 1, 2)]
    for task in tasks:
        assert task.spec["env_id"] == "NavGym/RedundantArmNav-v2" and task.spec["robot"] == "kuka_iiwa"
        assert (task.spec["eval_episodes"], task.spec["eval_seed"]) == (100, DEFAULT_SEED)  # the same 100 for all
    families = {}
    for task in runs:
        args = settings_from_json(task.spec["train"])
        method = METHODS[task.method]
        assert (args.algo, args.residual, args.seed, args.scenario) == (method.algo, method.residual, task.seed,
                                                                         task.setting)
        assert args.total_timesteps == task.spec["timesteps"] == 100_000
        assert not args.save_replay_buffer and args.checkpoint_freq == 0
        assert args.buffer_size == 100_000  # never more than the run's transitions
        # A curve from step 0 on >= 50 validation episodes a point; residuals ship the model chosen on 200 more.
        assert (args.eval_freq, args.eval_episodes) == (10_000, 50)
        assert args.select_episodes == (200 if method.residual else 0)
        # The residual learner's own defaults (no override of its levers).
        assert (args.actor_l2_weight, args.actor_learning_rate_factor) == (None, None)
        families[task.method] = args.residual_family
    assert families == {"residual_sac": "velocity", "residual_sac_setpoint": "setpoint", "pure_sac": "velocity"}


def test_the_v1_study_plans_on_its_own_id_with_its_learner():
    from agents.study.config import LEGACY_LEARNER, V1_STUDY
    from agents.training.settings import settings_from_json

    tasks = plan(V1_STUDY)
    assert len(tasks) == 36 and {t.spec["env_id"] for t in tasks} == {"NavGym/RedundantArmNav-v1"}
    for task in tasks:  # training and evaluation make the current id: the v1 settings are spelled out
        assert task.spec["env_kwargs"]["floor_collision"] is False and task.spec["env_kwargs"]["self_collision"] is False
    run = next(t for t in tasks if t.label == "cluttered/residual_sac/seed0")
    settings = settings_from_json(run.spec["train"])
    assert "floor_collision=false" in settings.env and settings.select_episodes == 0
    assert (settings.actor_l2_weight, settings.actor_learning_rate_factor) == tuple(LEGACY_LEARNER.values())
    pure = settings_from_json(next(t for t in tasks if t.label == "cluttered/pure_sac/seed0").spec["train"])
    assert pure.actor_l2_weight is None  # the legacy learner is the residual's


@pytest.mark.parametrize("field, value", [
    ("robot", "ur5"), ("settings", ()), ("settings", ("moon",)), ("methods", ("dqn",)), ("seeds", (0, 0)),
    ("seeds", (-1,)), ("seeds", (DEFAULT_SEED - 10_001,)), ("timesteps", 0), ("eval_episodes", 0),
    ("curve_every", 0), ("max_episode_steps", True), ("curve_episodes", 201), ("select_episodes", -1),
    ("env_id", "NavGym/RedundantArmNav-v9"),
])
def test_a_bad_study_field_is_a_value_error_naming_it(field, value):
    with pytest.raises(ValueError, match=field):
        StudyConfig(**{field: value})


def test_train_arguments_that_train_cannot_parse_are_refused_when_the_study_is_made():
    with pytest.raises(ValueError, match="train_args: train.py rejects them: Unrecognized options: --no-such-option"):
        StudyConfig(**{**TINY, "train_args": "--no-such-option 3"})


def test_train_args_override_the_planned_settings_and_add_environment_settings():
    from agents.training.settings import settings_from_json

    config = StudyConfig(**{**TINY, "settings": ("cluttered_noisy",),
                            "train_args": "--eval-freq 10000 --no-normalize --env n_sensors=6 --buffer-size 77"})
    (run,) = [t for t in plan(config) if t.seed is not None]
    settings = settings_from_json(run.spec["train"])
    assert (settings.eval_freq, settings.normalize, settings.buffer_size) == (10000, False, 77)
    assert settings.env == ("n_sensors=6", "sensor_dropout=0.05", "sensor_noise_std=0.01")
    assert (settings.learning_starts, settings.batch_size) == (None, None)  # not named: the algorithm's defaults


def test_commit_lands_a_task_at_once_and_never_overwrites_results(tmp_path):
    leftover = tmp_path / "runs" / "sparse" / "reference"
    leftover.mkdir(parents=True)
    (leftover / "episodes.csv").write_text("half written")
    files = {"episodes.csv": b"a,b\n1,2\n", "result.json": b"{}\n", "sub/curve.csv": b"t\n0\n"}
    target = commit(tmp_path, "runs/sparse/reference", files)
    assert target == leftover
    assert {str(p.relative_to(target)) for p in target.rglob("*") if p.is_file()} == set(files)
    assert (target / "episodes.csv").read_bytes() == files["episodes.csv"]
    assert not any((tmp_path / ".staging").iterdir())
    with pytest.raises(RuntimeError, match="already holds results"):
        commit(tmp_path, "runs/sparse/reference", {"result.json": b"{}\n"})
    commit(tmp_path, "runs/sparse/reference", {"result.json": b'{"new": 1}\n'}, replace=True)  # only when asked
    assert [p.name for p in target.iterdir()] == ["result.json"] and (target / "result.json").read_bytes() == b'{"new": 1}\n'
    assert not any((tmp_path / ".staging").iterdir())


def test_a_task_clears_the_work_folders_of_killed_workers_and_keeps_live_ones(tmp_path, monkeypatch):
    import subprocess
    import sys
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # gettempdir() and mkdtemp() use it
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # reaped: its pid names no process
    orphan = tmp_path / f"{WORK_PREFIX}{gone.pid}_abc"
    (orphan / "run").mkdir(parents=True)
    live = tmp_path / f"{WORK_PREFIX}{os.getpid()}_def"
    live.mkdir()
    unnamed = tmp_path / f"{WORK_PREFIX}xyz_ghi"
    unnamed.mkdir()
    with pytest.raises(ValueError, match=r"spec\['kind'\] must be train, evaluate or video"):
        execute("x", "runs/x", {"kind": "nonsense"})
    # The killed worker's folder is gone, the live one and one without a pid stay, the task's own is removed.
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, unnamed.name])


def test_a_folder_with_another_specs_results_is_refused(tmp_path):
    task = Task("sparse", "reference", None, {"kind": "evaluate", "eval_episodes": 100})
    assert not is_done(tmp_path, task)
    commit(tmp_path, task.directory, {"result.json": json.dumps({"spec": task.spec}).encode()})
    assert is_done(tmp_path, task)
    other = Task("sparse", "reference", None, {"kind": "evaluate", "eval_episodes": 50})
    with pytest.raises(ValueError, match="other settings"):
        is_done(tmp_path, other)


def test_curve_is_the_run_s_periodic_evaluation_from_step_0(tmp_path):
    (tmp_path / "curve.csv").write_text(
        "timesteps,episodes,success_rate,collision_rate,boundary_rate,mean_return,mean_final_distance\n"
        "0,2,0.5,0.0,0.0,-4.0,0.3\n50,2,1.0,0.0,0.0,-1.5,0.01\n100,2,0.5,0.5,0.0,0.0,0.2\n")
    rows = curve_rows(tmp_path / "curve.csv")
    assert [(r["timesteps"], r["success_rate"], r["mean_return"], r["episodes"]) for r in rows] == [
        (0, 0.5, -4.0, 2), (50, 1.0, -1.5, 2), (100, 0.5, 0.0, 2)]


def test_steps_to_reach_the_reference_is_where_the_seed_mean_gets_there_and_stays():
    steps = np.array([0, 10, 20, 30])
    success = np.array([[0.4, 0.2, 0.4, 0.2], [0.4, 0.0, 0.2, 0.6]])  # means 0.4, 0.1, 0.3, 0.4
    assert steps_to_reach(steps, success, 0.3) == 20
    assert steps_to_reach(steps, success, 0.1) == 0
    assert steps_to_reach(steps, success, 0.4) == 30
    assert steps_to_reach(steps, success, 0.41) is None
    assert steps_to_reach_reference(steps, success, 0.3) == 20
    assert steps_to_reach_reference(steps, success, 0.41) == "never within budget"
    # A reference that never succeeds (shelf) is "reached" by any curve at step 0: the summary says so instead.
    assert steps_to_reach_reference(steps, success, 0.0) == NO_REFERENCE_SUCCESS


def _row(successes: int, collisions: int, n: int) -> dict:
    row = {"n": n, "success_rate": successes / n, "collision_rate": collisions / n}
    row["success_rate_low"], row["success_rate_high"] = wilson_interval(successes, n)
    row["collision_rate_low"], row["collision_rate_high"] = wilson_interval(collisions, n)
    return row


def test_bar_checks_against_hand_computed_intervals(tmp_path):
    config = StudyConfig()
    reference = _row(23, 1, 100)  # Wilson [15.8 %, 32.2 %]
    sparse = {("sparse", "reference"): _row(87, 0, 100), ("sparse", "residual_sac"): _row(255, 3, 300)}  # 85 >= 87 - 2
    oracle = {(s, "oracle"): _row(95, 0, 100) for s in config.settings}
    passing = {("cluttered", "reference"): reference, ("cluttered", "residual_sac"): _row(120, 6, 300), **sparse,
               **oracle}
    checks = bar_checks(tmp_path, config, passing, missing=[])  # 40 % [34.6, 45.6] above 32.2; 2 % <= 1 % + 1 pp
    assert [checks[k]["passed"] for k in ("cluttered_residual_above_reference", "sparse_default_residual_holds",
                                          "oracle_row", "pooled_episodes")] == [True] * 4
    assert checks["one_commit"]["passed"] is False  # nothing ran: no commit at all
    # The set-point residual alone above the reference is enough; 84 % on sparse is 3 pp below 87 %.
    other = {**passing, ("cluttered", "residual_sac"): _row(30, 0, 300), ("cluttered", "residual_sac_setpoint"):
             _row(120, 6, 300), ("sparse", "residual_sac"): _row(252, 0, 300)}
    checks = bar_checks(tmp_path, config, other, missing=[])
    assert checks["cluttered_residual_above_reference"]["passed"] is True
    assert checks["cluttered_residual_above_reference"]["methods"]["residual_sac"]["passed"] is False
    assert checks["sparse_default_residual_holds"]["passed"] is False
    assert "floor is the reference's 87.0 % - 2 pp" in checks["sparse_default_residual_holds"]["detail"]

    failing = {**passing, ("cluttered", "residual_sac"): _row(100, 7, 200)}
    del failing[("shelf", "oracle")]
    checks = bar_checks(tmp_path, config, failing, missing=[])  # 50 % is above, but 3.5 % > 2 % and 200 < 300
    assert [checks[k]["passed"] for k in ("cluttered_residual_above_reference", "oracle_row", "pooled_episodes")] == [
        False, False, False]
    assert "shelf" in checks["oracle_row"]["detail"]
    overlapping = {("cluttered", "reference"): reference, ("cluttered", "residual_sac"): _row(30, 0, 100)}
    check = bar_checks(tmp_path, StudyConfig(seeds=(0,)), overlapping, missing=[])["cluttered_residual_above_reference"]
    low = wilson_interval(30, 100)[0]
    assert check["passed"] is False and f"{100 * (reference['success_rate_high'] - low):.1f} pp short" in check["detail"]
    unmeasured = bar_checks(tmp_path, config, {("cluttered", "reference"): reference}, missing=[])
    assert all(unmeasured[k]["passed"] is None for k in ("cluttered_residual_above_reference",
                                                         "sparse_default_residual_holds", "pooled_episodes"))
    # What is missing is named, and the remedy is to resume, not to rerun: the reference on cluttered ran.
    detail = unmeasured["cluttered_residual_above_reference"]["detail"]
    assert "cluttered/residual_sac and cluttered/residual_sac_setpoint not finished yet" in detail
    assert "cluttered/reference" not in detail
    assert unmeasured["sparse_default_residual_holds"]["detail"] == (
        "not measured: sparse/reference and sparse/residual_sac not finished yet (the same nav-gym compare resumes "
        "the study)")


# ---------------------------------------------------------------------------------------------- on Ray


@pytest.fixture(scope="module")
def ray_two_cpus():
    import ray

    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning", log_to_driver=False)
    yield
    ray.shutdown()


def _text_files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.suffix in (".json", ".csv", ".md", ".jsonl") and p.is_file()]


def test_two_run_study_lands_its_results_and_a_resume_skips_the_finished_run(ray_two_cpus, tmp_path, capsys):
    from agents.study.run import run_study

    out = tmp_path / "study"
    config = StudyConfig(**{**TINY, "video": True})
    assert run_study(config, out, command=["nav-gym-compare", "--out", "study"]) == 0
    run = out / "runs" / "sparse" / "residual_sac" / "seed0"
    assert {"model.zip", "config.json", "curve.csv", "episodes.csv", "result.json"} <= {
        p.name for p in run.iterdir()}
    assert not list(run.rglob("*replay_buffer*")) and not (run / "checkpoints").exists()
    policies = {line.split(",")[0] for line in (run / "episodes.csv").read_text().splitlines()[1:]}
    assert policies == {"runs/sparse/residual_sac/seed0/model.zip"}
    assert (run / "curve.csv").read_text().splitlines()[1].startswith("0,")
    for path in _text_files(out):  # committed results hold no path of this machine
        assert str(tmp_path) not in path.read_text(), path
    summary = json.loads((out / "summary.json").read_text())
    records = {r["method"]: r for r in summary["records"]}
    assert set(records) == {"reference", "residual_sac"}
    for record in records.values():
        assert record["n_episodes"] == 2 and record["env_id"] == nav_gym.ENV_ID
        assert record["success_ci95"][0] <= record["success_rate"] <= record["success_ci95"][1]
    assert records["residual_sac"]["seeds"] == [0] and records["residual_sac"]["env_steps_per_run"] == 120
    assert summary["bar"]["reached"] is False and summary["missing_tasks"] == []
    code = source_commit()  # each task records the commit its code ran at
    assert json.loads((run / "result.json").read_text())["git_commit"] == code
    assert summary["task_commits"] == {"sparse/reference": code, "sparse/residual_sac/seed0": code}
    start = json.loads((out / "log.jsonl").read_text().splitlines()[0])
    assert start["event"] == "start" and start["git_commit"] == code
    assert sorted(p.stem for p in (out / "videos").glob("*.mp4")) == ["sparse-reference", "sparse-residual_sac"]
    assert set(summary["videos"]) == {"sparse-reference", "sparse-residual_sac"} and summary["missing_videos"] == []
    assert "[sparse-residual_sac](videos/sparse-residual_sac.mp4)" in (out / "table.md").read_text()
    assert (out / "learning_curves_sparse.png").read_bytes()[:4] == b"\x89PNG"

    stamp = (run / "model.zip").stat().st_mtime_ns
    (reference := out / "runs" / "sparse" / "reference" / "result.json").unlink()  # as if stopped before it landed
    capsys.readouterr()
    assert run_study(config, out, command=["nav-gym-compare", "--out", "study"]) == 0
    printed = capsys.readouterr().out
    assert "1 done (skipped), 1 to run" in printed and "done  sparse/residual_sac/seed0" in printed
    assert "done sparse/reference" in printed and "done sparse/residual_sac/seed0 in" not in printed
    assert (run / "model.zip").stat().st_mtime_ns == stamp and reference.is_file()
    assert "video " not in printed  # the same episode of the same policies: the videos are kept

    # Another machine: results and videos are in git, models are not. A missing video whose model is gone
    # reruns that run, keeps its model since the rerun reproduces the committed episodes, and renders.
    policy = zipfile.ZipFile(run / "model.zip").read("policy.pth")
    (run / "model.zip").unlink()
    (out / "videos" / "sparse-residual_sac.mp4").unlink()
    assert run_study(config, out, command=["nav-gym-compare", "--out", "study"]) == 0
    printed = capsys.readouterr().out
    assert "rerun sparse/residual_sac/seed0: a video needs its model" in printed
    assert "restored the model of sparse/residual_sac/seed0" in printed and "video videos/sparse-residual_sac" in printed
    assert zipfile.ZipFile(run / "model.zip").read("policy.pth") == policy  # training is deterministic under its seed
    assert "video videos/sparse-reference" not in printed
    # A rerun that does not reproduce the committed episodes is not the reported run: no model, no video, a failure.
    (run / "model.zip").unlink()
    (out / "videos" / "sparse-residual_sac.mp4").unlink()
    episodes = (run / "episodes.csv").read_text().replace("sparse,kuka_iiwa,0,", "sparse,kuka_iiwa,7,", 1)
    (run / "episodes.csv").write_text(episodes)
    assert run_study(config, out, command=["nav-gym-compare", "--out", "study"]) == 1
    assert "did not reproduce its committed held-out episodes" in capsys.readouterr().out
    assert not (run / "model.zip").exists() and not (out / "videos" / "sparse-residual_sac.mp4").exists()
    assert json.loads((out / "summary.json").read_text())["missing_videos"] == ["sparse-residual_sac"]
    assert "Videos not rendered: sparse-residual_sac." in (out / "table.md").read_text()
    # With --replace-unreproduced that rerun replaces the run: the table reports it, the video shows it,
    # and its result.json keeps the replaced run's figures.
    tampered = json.loads((run / "result.json").read_text())
    assert run_study(config, out, command=["nav-gym-compare", "--out", "study"], replace_unreproduced=True) == 0
    printed = capsys.readouterr().out
    assert "rerun sparse/residual_sac/seed0: a video needs its model" in printed and "differs replaces it" in printed
    assert "replaced sparse/residual_sac/seed0 by its rerun" in printed and "video videos/sparse-residual_sac" in printed
    assert (run / "episodes.csv").read_text() != episodes and "sparse,kuka_iiwa,7," not in (run / "episodes.csv").read_text()
    assert zipfile.ZipFile(run / "model.zip").read("policy.pth") == policy
    result = json.loads((run / "result.json").read_text())
    assert result["git_commit"] == code and result["replaces"]["finished"] == tampered["finished"]
    assert result["replaces"]["successes"] == tampered["successes"]
    assert "did not reproduce" in result["replaces"]["why"] and not (out / ".staging").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["missing_videos"] == [] and set(summary["replaced_runs"]) == {"sparse/residual_sac/seed0"}
    assert summary["replaced_runs"]["sparse/residual_sac/seed0"]["successes_now"] == result["successes"]
    assert "Runs replaced by a rerun" in (out / "table.md").read_text()
    assert [json.loads(line)["event"] for line in (out / "log.jsonl").read_text().splitlines()].count("replaced") == 1
    # Replaced once, it is the run: the next invocation has nothing to do.
    assert run_study(config, out, command=["nav-gym-compare", "--out", "study"], replace_unreproduced=True) == 0
    assert "rerun " not in capsys.readouterr().out


def test_a_failing_task_is_retried_once_reported_and_the_study_goes_on(ray_two_cpus, tmp_path, capsys):
    from agents.study.run import run_study

    out = tmp_path / "study"
    config = StudyConfig(**{**TINY, "train_args": "--learning-starts 60 --learning-rate -1"})
    assert run_study(config, out, command=["nav-gym-compare"]) == 1
    assert (out / "runs" / "sparse" / "reference" / "episodes.csv").is_file() and (out / "summary.json").is_file()
    events = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    failed = [e for e in events if e["event"] == "failed"]
    assert [(e["label"], e["attempt"], e["retried"]) for e in failed] == [
        ("sparse/residual_sac/seed0", 1, True), ("sparse/residual_sac/seed0", 2, False)]
    assert all("training exited with 2: hyperparameters: learning_rate" in e["error"] for e in failed)
    assert [e["label"] for e in events if e["event"] == "done"] == ["sparse/reference"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["missing_tasks"] == ["sparse/residual_sac/seed0"]
    assert [f["label"] for f in summary["failed_tasks"]] == ["sparse/residual_sac/seed0"]
    assert [r["method"] for r in summary["records"]] == ["reference"]
    assert not (out / "runs" / "sparse" / "residual_sac").exists()
    printed = capsys.readouterr().out
    assert "FAILED sparse/residual_sac/seed0 (attempt 1)" in printed and "Traceback" in printed
    for path in _text_files(out):  # the log and summary keep the error, not the tracebacks with this machine's paths
        assert "Traceback" not in path.read_text() and str(tmp_path) not in path.read_text(), path


def test_a_failure_is_logged_without_its_traceback_and_machine_paths():
    from agents.study.run import portable_failure

    failure = {"label": "a/b", "attempt": 2, "retried": False, "traceback": "Traceback ... /srv/x.py",
               "error": "SetupError: no saved model at '/tmp/nav_gym_study_1_x/model/model.zip' (see /a/b.txt); 2/3"}
    assert portable_failure(failure) == {"label": "a/b", "attempt": 2, "retried": False,
                                         "error": "SetupError: no saved model at '.../model.zip' (see .../b.txt); 2/3"}


def test_a_task_that_fails_once_succeeds_on_its_retry(ray_two_cpus, tmp_path):
    from agents.study.scheduling import schedule

    marker = tmp_path / "attempted"

    def flaky(value: int) -> int:  # a closure: Ray ships it by value to the worker
        if not marker.exists():
            marker.write_text("1")
            raise OSError("the first attempt fails")
        return value * 2

    results, failures = {}, []
    final = schedule(flaky, [("x", (21,))], results.__setitem__, failures.append)
    assert final == [] and results == {"x": 42}
    assert [(f["label"], f["attempt"], f["retried"]) for f in failures] == [("x", 1, True)]
    assert "OSError: the first attempt fails" in failures[0]["error"]
    assert os.path.exists(marker)


def test_portable_command_writes_paths_under_the_root_relative_and_keeps_the_rest(tmp_path):
    from agents.study.run import portable_command

    inside = tmp_path / "results" / "comparison"
    outside = Path("/elsewhere/study")
    command = ["nav-gym-compare", "--out", str(inside), "--cpus", "2", "--address", str(outside)]
    assert portable_command(command, root=tmp_path) == [
        "nav-gym-compare", "--out", "results/comparison", "--cpus", "2", "--address", "/elsewhere/study"]


def test_study_walls_counts_a_killed_invocation_up_to_its_last_event(tmp_path):
    from agents.study.report import study_walls

    events = [
        {"at": "2026-01-01T10:00:00+00:00", "event": "start"},
        {"at": "2026-01-01T10:20:00+00:00", "event": "done", "wall": 600.0},
        {"at": "2026-01-01T10:30:00+00:00", "event": "done", "wall": 900.0},  # then killed: no end event
        {"at": "2026-01-01T12:00:00+00:00", "event": "start"},
        {"at": "2026-01-01T12:10:00+00:00", "event": "done", "wall": 300.0},
        {"at": "2026-01-01T12:12:00+00:00", "event": "failed", "label": "x", "attempt": 1},
        {"at": "2026-01-01T12:14:00+00:00", "event": "restored", "wall": 100.0},  # a rerun for a video: compute
        {"at": "2026-01-01T12:15:00+00:00", "event": "end", "wall": 1000.0},
    ]
    (tmp_path / "log.jsonl").write_text("".join(json.dumps(e) + "\n" for e in events))
    assert study_walls(tmp_path) == (30 * 60 + 1000.0, 1900.0)


def test_source_commit_is_the_last_code_commit_marked_dirty_only_by_uncommitted_source(tmp_path, monkeypatch):
    import subprocess

    from agents.study import report as study_report

    def git(*args):
        subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=tmp_path, check=True,
                       capture_output=True)

    monkeypatch.setattr(study_report, "REPO", tmp_path)
    assert source_commit() is None  # not a git checkout
    git("init", "-q")
    (tmp_path / "nav_gym").mkdir()
    (tmp_path / "nav_gym" / "env.py").write_text("x = 1\n")
    (tmp_path / "README.md").write_text("text\n")
    git("add", "-A")
    git("commit", "-q", "-m", "first")
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=tmp_path, capture_output=True, text=True).stdout.strip()
    assert source_commit() == head and len(head) == 40
    (tmp_path / "README.md").write_text("other text\n")  # not code: the commit stays exact
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "new.csv").write_text("1\n")
    assert source_commit() == head
    git("add", "-A")
    git("commit", "-q", "-m", "a study result")  # no code: the code's commit is still the first
    assert source_commit() == head
    (tmp_path / "nav_gym" / "env.py").write_text("x = 2\n")
    assert source_commit() == head + "-dirty"
    git("commit", "-q", "-am", "code")
    assert source_commit() == subprocess.run(["git", "rev-parse", "HEAD"], cwd=tmp_path, capture_output=True,
                                             text=True).stdout.strip() != head


def test_run_time_model_keeps_measured_cells_and_scales_the_rest_by_method_and_setting():
    from agents.study.run import run_seconds_model

    # Exactly multiplicative walls: sac runs take 100 s on a and 200 s on b, td3 300 s on a.
    seconds = run_seconds_model({("sac", "a"): [90.0, 100.0, 110.0], ("sac", "b"): [200.0], ("td3", "a"): [300.0]})
    assert seconds("sac", "a") == 100.0 and seconds("td3", "a") == 300.0  # measured: their median
    assert seconds("td3", "b") == pytest.approx(600.0)  # td3's 3x of sac, b's 2x of a
    assert seconds("sac", "c") == pytest.approx(100.0 * 2 ** 0.5)  # no run on c: the median setting factor
    assert seconds("ppo", "a") is None


def test_estimate_prints_one_line_per_method_and_setting_from_the_finished_runs(tmp_path):
    from agents.study.run import estimate

    config = StudyConfig(**{**TINY, "settings": ("sparse", "cluttered"), "methods": ("residual_sac", "pure_sac"),
                            "timesteps": 3600})
    walls = {"sparse/residual_sac/seed0": 60.0, "cluttered/residual_sac/seed0": 120.0, "sparse/pure_sac/seed0": 1800.0}
    tasks = plan(config)
    for task in tasks:
        if task.label in walls:
            (tmp_path / task.directory).mkdir(parents=True)
            (tmp_path / task.directory / "result.json").write_text(
                json.dumps({"spec": task.spec, "wall": walls[task.label], "episodes": 2}))
    todo = [t for t in tasks if t.label not in walls]
    assert [t.label for t in todo] == ["cluttered/pure_sac/seed0"]
    lines = estimate(tmp_path, config, todo, cpus=2)  # pure SAC is 30x residual SAC, cluttered 2x sparse
    assert lines == ["  pure_sac on cluttered: 1 run(s) x ~60 min (fitted on the finished runs; 1.0 env steps/s) "
                     "= 60 min of one core",
                     "  total 60 min of compute on 2 CPU(s): ~30 min wall"]
    # A study restricted to pure SAC on cluttered still scales by residual SAC's runs, which it does not plan.
    only = dataclasses.replace(config, methods=("pure_sac",), settings=("cluttered",))
    assert estimate(tmp_path, only, todo, cpus=2) == lines
    # A finished run of another budget is not evidence of this one's cost.
    other = dataclasses.replace(config, timesteps=7200)
    slow = next(t for t in plan(other) if t.label == "cluttered/residual_sac/seed0")
    (tmp_path / slow.directory / "result.json").write_text(json.dumps({"spec": slow.spec, "wall": 1e6, "episodes": 2}))
    assert estimate(tmp_path, only, todo, cpus=2)[0] == ("  pure_sac on cluttered: 1 run(s) x ~30 min (fitted on the "
                                                         "finished runs; 2.0 env steps/s) = 30 min of one core")
