"""Evaluation writes as it goes: episodes land in episodes.csv at once, a real Ctrl-C / SIGTERM leaves a valid
partial result that the same command resumes, --out is checked first, folders are unique per policy and an
earlier run is never mixed in; a saved run keeps its training settings; nav_gym imports none of its consumers."""

from __future__ import annotations

import ast
import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from nav_gym import evaluation
from nav_gym.evaluation.output import EvaluationOutput, read_records
from nav_gym.evaluation.evaluator import SetupError, default_out_dir, evaluate, make_env
from nav_gym.evaluation.progress import LINES, Progress
from subprocess_env import REPO, default_sigint, python_env
SHORT = {"max_episode_steps": 8}
PLAYED: list[int] = []


class CountingPolicy:
    """Holds still and counts its predict calls in PLAYED (a picklable module-level factory builds it)."""

    def __init__(self, n: int) -> None:
        self.action = np.zeros(n, dtype=np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        PLAYED.append(1)
        return self.action.copy(), state


def counting_policy(env):
    return CountingPolicy(env.action_space.shape[0])


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


# ------------------------------------------------------------------------------------- real signals
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_stopped_evaluation_keeps_its_episodes_and_the_same_command_resumes(tmp_path, signum, code):
    out = tmp_path / "eval"
    argv = [sys.executable, "-m", "nav_gym.cli", "evaluate", "--episodes", "40", "--env", "max_episode_steps=30",
            "--workers", "2", "--no-video", "--no-plots", "--out", str(out)]
    process = subprocess.Popen(argv, cwd=tmp_path, env=python_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, start_new_session=True, preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 180
        while not ((out / "episodes.csv").exists() and len(_rows(out / "episodes.csv")) >= 3):
            assert process.poll() is None and time.monotonic() < deadline, process.stderr.read()[-3000:]
            time.sleep(0.1)
        if signum == signal.SIGINT:
            os.killpg(process.pid, signum)  # Ctrl-C reaches the whole group, workers included
        else:
            os.kill(process.pid, signum)
        _, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == code, err[-3000:]
    assert "interrupted after" in err and "the same command resumes" in err and "Traceback" not in err
    kept = read_records(out / "episodes.csv")
    assert 3 <= len(kept) < 40
    summary = json.loads((out / "summary.json").read_text())
    assert summary[0]["n"] == len(kept)
    config = json.loads((out / "config.json").read_text())
    assert config["complete"] is False and config["episodes_done"] == len(kept)

    result = subprocess.run(argv + ["--quiet"], cwd=tmp_path, env=python_env(), capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    records = read_records(out / "episodes.csv")
    assert [r["episode"] for r in records] == list(range(40))
    assert [r["seed"] for r in records] == [evaluation.DEFAULT_SEED + i for i in range(40)]
    by_index = {r["episode"]: r for r in records}
    assert all(by_index[r["episode"]] == r for r in kept)  # the kept episodes were not run again
    assert json.loads((out / "config.json").read_text())["complete"] is True
    assert json.loads((out / "summary.json").read_text())[0]["n"] == 40


def test_episodes_are_appended_as_they_finish(tmp_path):
    out = tmp_path / "eval"
    seen = []

    def watching_policy(env):
        policy = CountingPolicy(env.action_space.shape[0])
        original = policy.predict

        def predict(observation, state=None, episode_start=None, deterministic=True):
            if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
                seen.append(len(read_records(out / "episodes.csv")))
            return original(observation, state, episode_start, deterministic)

        policy.predict = predict
        return policy

    evaluate(watching_policy, "empty", episodes=3, env_kwargs=SHORT, out_dir=out, video=False, plots=False,
             progress=False)
    assert seen == [0, 1, 2]  # episode k starts with the k episodes before it on disk


def test_an_interrupt_during_an_append_keeps_the_episode(tmp_path, monkeypatch):
    # Ctrl-C between the row reaching the file and the fsync: the partial rewrite must still hold it.
    evaluate(counting_policy, "empty", episodes=1, env_kwargs=SHORT, out_dir=tmp_path / "src", video=False,
             plots=False, progress=False)
    records = read_records(tmp_path / "src" / "episodes.csv")
    output = EvaluationOutput.open(tmp_path / "eval", {"a": 1})

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        output.append(records[0])
    monkeypatch.undo()
    kept = output.sort_records([(records[0]["scenario"], records[0]["episode"])])
    assert kept == records[:1] and read_records(tmp_path / "eval" / "episodes.csv") == records[:1]


# ------------------------------------------------------------------------------------- the output folder
def test_a_bad_out_is_refused_before_the_first_episode(tmp_path):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    for bad, message in ((a_file, "is a file"), (a_file / "sub", "cannot write to --out")):
        PLAYED.clear()
        with pytest.raises(SetupError, match=message):
            evaluate(counting_policy, "empty", episodes=2, env_kwargs=SHORT, out_dir=bad, progress=False)
        assert PLAYED == []


def test_an_earlier_evaluation_is_refused_unless_overwrite_and_the_same_one_resumes(tmp_path):
    out = tmp_path / "eval"
    kwargs = dict(env_kwargs=SHORT, out_dir=out, video=False, plots=False, progress=False)
    first, _ = evaluate(counting_policy, "empty", episodes=2, **kwargs)
    (out / "notes.txt").write_text("mine")
    PLAYED.clear()
    again, _ = evaluate(counting_policy, "empty", episodes=2, **kwargs)
    assert again == first and PLAYED == []  # complete: nothing to play
    with pytest.raises(SetupError, match=r"other settings \(episodes, seeds\).*--overwrite"):
        evaluate(counting_policy, "empty", episodes=3, **kwargs)
    assert len(read_records(out / "episodes.csv")) == 2  # untouched
    third, _ = evaluate(counting_policy, "empty", episodes=3, overwrite=True, **kwargs)
    assert len(third) == 3 and (out / "notes.txt").read_text() == "mine"  # only our files replaced


def test_the_cli_lists_only_this_runs_files(tmp_path):
    out = tmp_path / "eval"
    out.mkdir()
    (out / "stale.png").write_text("not ours")
    result = subprocess.run([sys.executable, "-m", "nav_gym.cli", "evaluate", "--episodes", "1", "--quiet",
                             "--env", "max_episode_steps=5", "--no-video", "--no-plots", "--out", str(out)],
                            cwd=tmp_path, env=python_env(), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "episodes.csv" in result.stdout and "stale.png" not in result.stdout


def test_default_output_folders_are_unique_per_policy(tmp_path):
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "model.zip").write_bytes(b"")
    first = default_out_dir(str(tmp_path / "a" / "model.zip"), ["sparse"])
    second = default_out_dir(str(tmp_path / "b" / "model.zip"), ["sparse"])
    assert first != second and first.name.startswith("eval-a-model-") and second.name.startswith("eval-b-model-")
    assert default_out_dir("reference", ["sparse", "shelf"]) == Path("runs") / "eval-reference-sparse-shelf"


def test_progress_prints_plain_lines_when_not_a_terminal():
    stream = io.StringIO()
    bar = Progress(100, "reference on sparse", stream=stream)
    for _ in range(100):
        bar.advance()
    bar.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == LINES and lines[-1].startswith("reference on sparse: 100/100 (100 %)")
    assert "\r" not in stream.getvalue() and "\x1b" not in stream.getvalue()
    assert "s left" in lines[0]


# ------------------------------------------------------------------------------------- saved runs
@pytest.fixture
def saved_run(tmp_path):
    pytest.importorskip("agents.rl.loading")
    from stable_baselines3 import PPO

    run = tmp_path / "run"
    run.mkdir()
    trained = {"robot": "kuka_iiwa", "scenario": "empty", "max_episode_steps": 6, "n_sensors": 4, "rays_per_sensor": 8}
    env = make_env("empty", trained, env_id="NavGym/RedundantArmNav-v0")
    try:
        PPO("MultiInputPolicy", env, n_steps=8, batch_size=8, device="cpu", seed=0).save(run / "model.zip")
    finally:
        env.close()
    (run / "config.json").write_text(json.dumps({
        "algorithm": "ppo", "residual": False, "residual_scale": 0.0, "env_kwargs": trained, "normalize": False,
        "env_id": "nav_gym:NavGym/RedundantArmNav-v0"}))
    return run


def test_a_saved_run_is_evaluated_on_its_own_env_id_and_scenario(saved_run, tmp_path):
    records, _ = evaluate(str(saved_run), None, episodes=1, progress=False, out_dir=tmp_path / "eval",
                          video=False, plots=False)
    assert records[0]["scenario"] == "empty" and records[0]["steps"] <= 6
    config = json.loads((tmp_path / "eval" / "config.json").read_text())
    assert config["env_id"] == "nav_gym:NavGym/RedundantArmNav-v0" and config["env_kwargs"]["n_sensors"] == 4


@pytest.mark.parametrize("override, name", [({"n_sensors": 8}, "n_sensors"), ({"rays_per_sensor": 16}, "rays_per_sensor"),
                                            ({"control_mode": "torque"}, "control_mode")])
def test_an_override_that_contradicts_the_saved_run_is_refused_up_front(saved_run, tmp_path, override, name):
    with pytest.raises(SetupError, match=f"{name}=.*would change them"):
        evaluate(str(saved_run), None, episodes=1, env_kwargs=override, progress=False, out_dir=tmp_path / "eval")
    assert not (tmp_path / "eval").exists()
    evaluate(str(saved_run), None, episodes=1, env_kwargs={"sensor_noise_std": 0.01}, progress=False)  # harmless


# ------------------------------------------------------------------------------------- one-way dependencies
def test_nav_gym_never_imports_baselines_or_agents():
    for path in sorted((REPO / "nav_gym").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            for name in names:
                assert name.split(".")[0] not in ("baselines", "agents"), f"{path.name} imports {name}"
    code = ("import sys, nav_gym, nav_gym.evaluation.evaluator, nav_gym.cli, nav_gym.reporting, nav_gym.evaluation.policies; "
            "nav_gym.cli.dispatch.commands(); "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('baselines', 'agents')); "
            "print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], env=python_env(), capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_a_complete_evaluation_run_again_replays_nothing(tmp_path):
    out = tmp_path / "eval"
    kwargs = dict(env_kwargs=SHORT, out_dir=out, video=False, plots=True, progress=False)
    evaluate(counting_policy, "empty", episodes=2, **kwargs)
    plots = sorted(p.name for p in (out / "plots").iterdir())
    assert plots == ["empty-episode0-timeout.png"]  # the first failure (no success holding still)
    PLAYED.clear()
    evaluate(counting_policy, "empty", episodes=2, **kwargs)
    assert PLAYED == [] and sorted(p.name for p in (out / "plots").iterdir()) == plots
