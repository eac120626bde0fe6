"""Tests for nav_gym.evaluation.evaluator and the nav-gym command: metrics against the infos, worker
independence of the records, one-line errors, and the files of an evaluation."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nav_gym import cli, evaluation
from nav_gym.envs.config import SCENARIOS
from nav_gym.evaluation.evaluator import SetupError, evaluate, make_env, run_episode

REPO = Path(__file__).resolve().parents[1]
SHORT = {"max_episode_steps": 10}


class ConstantPolicy:
    """Returns the same action every step and reports a step counter as ``phi`` in its diagnostics (no ``y_a``)."""

    def __init__(self, value: float = 0.3, n: int = 7, signals: bool = True) -> None:
        self.action = np.full(n, value, dtype=np.float32)
        self.signals = signals
        self.calls = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            self.calls = 0
        if self.signals:
            self.phi = float(self.calls)
        self.calls += 1
        return self.action.copy(), state

    def diagnostics(self):
        """Reports the step counter as ``phi`` (the protocol of nav_gym.evaluation.policies.Diagnosed)."""
        return {"phi": self.phi} if self.signals else {}


def zero_policy(env):
    """Returns a policy that never moves (a module-level factory, picklable for workers)."""
    return ConstantPolicy(0.0, env.action_space.shape[0], signals=False)


def _have_builtin() -> bool:
    return "reference" in evaluation.builtin_policy_names()


@pytest.fixture
def short_env():
    env = make_env("sparse", SHORT)
    yield env
    env.close()


def _replay(env, policy, seed):
    """Returns the step infos, rewards and end-effector positions of one episode, stepped here."""
    obs, _ = env.reset(seed=seed)
    xs, infos, rewards = [np.asarray(obs["achieved_goal"], dtype=np.float64)], [], []
    done = False
    first = True
    while not done:
        action, _ = policy.predict(obs, episode_start=np.array([first]))
        first = False
        obs, reward, terminated, truncated, info = env.step(action)
        xs.append(np.asarray(obs["achieved_goal"], dtype=np.float64))
        infos.append(info)
        rewards.append(reward)
        done = terminated or truncated
    return np.stack(xs), infos, rewards


def test_run_episode_metrics_agree_with_the_infos(short_env):
    seed = 123
    record, trace, frames = run_episode(short_env, ConstantPolicy(0.3), seed, record_trace=True)
    xs, infos, rewards = _replay(short_env, ConstantPolicy(0.3), seed)
    cfg = short_env.unwrapped.config
    assert record["steps"] == len(infos) == 10
    assert record["seed"] == seed and record["scenario"] == "sparse" and record["robot"] == cfg.robot
    assert record["path_length"] == pytest.approx(np.linalg.norm(np.diff(xs, axis=0), axis=1).sum(), rel=1e-12)
    assert record["path_length"] > 0.0
    assert record["min_clearance"] == pytest.approx(min(i["min_clearance"] for i in infos), rel=1e-12)
    assert record["control_effort"] == pytest.approx(sum(i["control_effort"] for i in infos), rel=1e-12)
    n_samples = 7 * cfg.substeps * len(infos)
    rms = math.sqrt(sum(i["squared_tracking_error"] for i in infos) / n_samples)
    assert record["rms_tracking_error"] == pytest.approx(rms, rel=1e-12)
    assert record["return"] == pytest.approx(sum(rewards), rel=1e-12)
    assert record["final_distance"] == infos[-1]["distance_to_goal"]
    for key in ("collision", "boundary_violation", "joint_limit_violation", "sim_unstable"):
        assert record[key] == any(i[key] for i in infos)
    assert record["success"] is False and record["time_to_goal"] is None and record["outcome"] == "timeout"
    assert frames == []
    # The trace: T + 1 samples, consistent with the record.
    assert trace["x_ee"].shape == (11, 3) and trace["time"].shape == (11,)
    assert trace["time"][-1] == pytest.approx(10 * cfg.control_dt)
    np.testing.assert_allclose(trace["x_ee"], xs)
    assert np.linalg.norm(np.diff(trace["x_ee"], axis=0), axis=1).sum() == pytest.approx(record["path_length"])
    assert np.isnan(trace["min_clearance"][0]) and np.nanmin(trace["min_clearance"]) == record["min_clearance"]
    np.testing.assert_array_equal(trace["distance_to_goal"][1:], [i["distance_to_goal"] for i in infos])
    np.testing.assert_array_equal(trace["phi"][:-1], np.arange(10.0))  # read after every predict
    assert np.isnan(trace["phi"][-1]) and np.all(np.isnan(trace["y_a"]))
    assert len(trace["obstacles"]) > 0 and trace["goal"].shape == (3,)


def test_policy_without_signals_has_no_phi_in_trace_and_empty_scene_has_infinite_clearance():
    env = make_env("empty", {"max_episode_steps": 5})
    try:
        record, trace, _ = run_episode(env, ConstantPolicy(0.0, signals=False), 7, record_trace=True)
    finally:
        env.close()
    assert "phi" not in trace and "y_a" not in trace
    assert record["min_clearance"] == math.inf and np.all(np.isinf(trace["min_clearance"][1:]))
    assert trace["obstacles"] == []


def test_successful_episode_has_time_to_goal():
    pytest.importorskip("baselines.reference.policy")
    from baselines.reference.policy import ReferencePolicy

    env = make_env("empty", {"max_episode_steps": 250})
    try:
        policy = ReferencePolicy.from_env(env)
        for seed in range(100_000, 100_010):  # the reference reaches the goal in most empty scenes
            record, trace, _ = run_episode(env, policy, seed, record_trace=True)
            if record["success"]:
                break
    finally:
        env.close()
    assert record["success"], "the reference policy reached no goal in 10 empty scenes"
    assert record["outcome"] == "success" and not record["collision"]
    assert record["time_to_goal"] == pytest.approx(record["steps"] * env.unwrapped.config.control_dt)
    assert record["final_distance"] <= env.unwrapped.config.goal_tolerance
    assert np.all(np.isfinite(trace["phi"][:-1])) and np.all(np.isfinite(trace["y_a"][:-1]))


def test_rendering_changes_no_result(short_env):
    plain, _, _ = run_episode(short_env, ConstantPolicy(-0.4), 5)
    rendered, _, frames = run_episode(short_env, ConstantPolicy(-0.4), 5, render=True)
    assert rendered == plain
    assert len(frames) == plain["steps"] + 1
    assert frames[0].dtype == np.uint8 and frames[0].ndim == 3 and frames[0].shape[2] == 3


def test_workers_give_records_identical_to_one_process():
    policy = "reference" if _have_builtin() else zero_policy
    kwargs = dict(episodes=3, seed=4242, env_kwargs={"max_episode_steps": 25}, progress=False)
    one, rows_one = evaluate(policy, ["sparse", "cluttered"], workers=1, **kwargs)
    two, rows_two = evaluate(policy, ["sparse", "cluttered"], workers=2, **kwargs)
    assert one == two
    assert rows_one == rows_two
    assert [(r["scenario"], r["episode"], r["seed"]) for r in one] == [
        (s, i, 4242 + i) for s in ("sparse", "cluttered") for i in range(3)]
    assert [row["scenario"] for row in rows_one] == ["sparse", "cluttered"]
    assert all(row["n"] == 3 for row in rows_one)


def test_setup_errors_name_what_exists(tmp_path):
    with pytest.raises(SetupError, match="empty, sparse, cluttered, shelf"):
        evaluate(zero_policy, "moon", progress=False)
    with pytest.raises(SetupError, match="kuka_iiwa, panda"):
        evaluate(zero_policy, "sparse", robot="ur5", progress=False)
    with pytest.raises(SetupError, match="no saved model"):
        evaluate(str(tmp_path / "missing" / "model.zip"), "sparse", progress=False)
    with pytest.raises(SetupError, match="bad environment setting.*sensor_noise_std"):
        evaluate(zero_policy, "sparse", env_kwargs={"sensor_noise_std": -1.0}, progress=False)
    with pytest.raises(SetupError, match="episodes"):
        evaluate(zero_policy, "sparse", episodes=0, progress=False)
    assert evaluation.resolve_scenarios("all") == tuple(SCENARIOS)
    assert evaluation.resolve_scenarios(None) == evaluation.DEFAULT_SUITE


def test_saved_model_runs_with_its_training_settings(tmp_path):
    pytest.importorskip("agents.rl.loading")
    from stable_baselines3 import PPO

    run = tmp_path / "run"
    run.mkdir()
    trained_kwargs = {"robot": "panda", "scenario": "empty", "max_episode_steps": 6, "n_sensors": 4,
                      "rays_per_sensor": 8}
    env = make_env("empty", trained_kwargs)
    try:
        PPO("MultiInputPolicy", env, n_steps=8, batch_size=8, device="cpu", seed=0).save(run / "model.zip")
    finally:
        env.close()
    (run / "config.json").write_text(json.dumps({
        "algorithm": "ppo", "residual": False, "residual_scale": 0.0, "env_kwargs": trained_kwargs,
        "normalize": False}))
    records, rows = evaluate(str(run), "sparse", episodes=2, progress=False)
    assert [r["robot"] for r in records] == ["panda", "panda"]  # the robot it was trained on
    assert [r["scenario"] for r in records] == ["sparse", "sparse"]  # the evaluation's scenario wins
    assert all(r["steps"] <= 6 for r in records) and records[0]["policy"] == str(run)
    assert rows[0]["n"] == 2
    with pytest.raises(SetupError, match="no saved model"):
        evaluate(str(tmp_path), "sparse", episodes=1, progress=False)  # a folder without model.zip


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--policy", "nope"], "unknown policy 'nope'; choose one of"),
        (["--scenario", "moon"], "unknown scenario 'moon'; choose from empty, sparse, cluttered, shelf, or all"),
        (["--robot", "ur5"], "unknown robot 'ur5'; choose from kuka_iiwa, panda"),
        (["--policy", "runs/missing/model.zip"], "no saved model at 'runs/missing/model.zip'"),
        (["--env", "no_such_setting=1"], "bad environment setting"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_code_2(argv, expected, capsys, tmp_path):
    if argv[0] in ("--robot", "--env") and not _have_builtin():
        pytest.skip("the default policy needs baselines.POLICIES, not importable yet")
    status = cli.main(["evaluate", "--episodes", "1", "--quiet", "--out", str(tmp_path / "out"), *argv])
    captured = capsys.readouterr()
    assert status == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("nav-gym evaluate: error: ") and expected in lines[0]
    if argv[0] == "--policy":
        assert "or a path to a saved model" in lines[0]
        if _have_builtin():
            assert "reference, reference_as_printed, no_null_space, no_obstacles" in lines[0]
    assert "Traceback" not in captured.err
    assert not (tmp_path / "out").exists()


def test_cli_parses_env_settings():
    assert cli.parse_env_setting("sensor_noise_std=0.01") == ("sensor_noise_std", 0.01)
    assert cli.parse_env_setting("mass_scale_range=[0.9, 1.1]") == ("mass_scale_range", (0.9, 1.1))
    assert cli.parse_env_setting("robot=panda") == ("robot", "panda")
    with pytest.raises(Exception):
        cli.parse_env_setting("no-equals-sign")


def test_cli_evaluate_writes_tables_and_files(tmp_path):
    if not _have_builtin():
        pytest.skip("baselines.POLICIES is not importable yet")
    out = tmp_path / "eval"
    result = subprocess.run(
        [sys.executable, "-m", "nav_gym.cli", "evaluate", "--episodes", "2", "--env", "max_episode_steps=15",
         "--out", str(out), "--quiet"],
        cwd=REPO, capture_output=True, text=True, timeout=300,
        env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "COLUMNS": "200"},
    )
    assert result.returncode == 0, result.stderr
    assert "Episode outcomes" in result.stdout and "Performance" in result.stdout
    assert str(out) in result.stdout
    with (out / "episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    assert len(episodes) == 2 * len(evaluation.DEFAULT_SUITE)
    assert [int(e["seed"]) for e in episodes[:2]] == [evaluation.DEFAULT_SEED, evaluation.DEFAULT_SEED + 1]
    assert all(e["policy"] == "reference" for e in episodes)
    summary = json.loads((out / "summary.json").read_text())
    assert [row["scenario"] for row in summary] == list(evaluation.DEFAULT_SUITE)
    assert (out / "summary.csv").stat().st_size > 0
    assert json.loads((out / "config.json").read_text())["env_kwargs"]["max_episode_steps"] == 15
    pngs = list((out / "plots").glob("*.png"))
    assert pngs and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    videos = list((out / "videos").glob("*.mp4")) + list((out / "videos").glob("*.gif"))
    assert len(videos) == len(evaluation.DEFAULT_SUITE) and all(v.stat().st_size > 0 for v in videos)
