"""train.py end to end (files, loading, the evaluate CLI on a run, bad arguments, resume, Ctrl-C).

The training runs are tiny (a few hundred steps, 20-step episodes, 32-unit networks): they check
the plumbing, not learning.
"""

from __future__ import annotations


import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import nav_gym
from agents.rl.loading import load_trained_policy, run_files
from subprocess_env import REPO, default_sigint, python_env

N = 7
EPISODE_STEPS = 20
TINY = ["--max-episode-steps", str(EPISODE_STEPS), "--net-arch", "32", "32", "--batch-size", "32",
        "--learning-starts", "50", "--buffer-size", "2000", "--no-progress-bar", "--verbose", "0"]


def _error_lines(stderr: str) -> list[str]:
    """Returns the lines of stderr without PyBullet's import banner ("pybullet build time: ...")."""
    return [line for line in stderr.splitlines() if line.strip() and not line.startswith("pybullet build time")]


def _train(*argv: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "train.py"), *argv], capture_output=True, text=True,
                          env=python_env(), cwd=REPO, timeout=timeout)


# ---------------------------------------------------------------------------------------------- train.py
@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    """Returns the run directory of a 300-step, 2-env SAC residual training run (train.py as a subprocess)."""
    out = tmp_path_factory.mktemp("train") / "run"
    result = _train("--total-timesteps", "300", "--n-envs", "2", "--eval-freq", "200", "--eval-episodes", "1",
                    "--checkpoint-freq", "200", "--select-episodes", "3", "--out-dir", str(out), *TINY)
    assert result.returncode == 0, result.stderr[-3000:]
    return out, result


def test_train_writes_its_files(trained_run):
    out, result = trained_run
    for name in ("config.json", "model.zip", "replay_buffer.pkl", "best/best_model.zip", "eval/curve.csv",
                 "checkpoints/model_200_steps.zip"):
        assert (out / name).is_file(), name
    assert not (out / "vecnormalize.pkl").exists()  # the flat observation is scaled by its bounds
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    config = json.loads((out / "config.json").read_text())
    assert config["algorithm"] == "sac" and config["residual"] is True and config["normalize"] is False
    assert config["observation"] == "flat" and config["env_id"] == f"nav_gym:{nav_gym.ENV_ID}"
    assert config["env_kwargs"] == {"robot": "kuka_iiwa", "scenario": "sparse", "max_episode_steps": EPISODE_STEPS}
    assert config["hyperparameters"]["net_arch"] == [32, 32] and config["args"]["n_envs"] == 2
    assert '"algorithm": "sac"' in result.stdout  # the config is printed


def test_load_trained_policy_predicts_on_raw_observations(trained_run, make_env):
    out, _ = trained_run
    chosen = json.loads((out / "selection.json").read_text())["chosen"]["model"]
    assert load_trained_policy(out).files.model == str(out / chosen)  # the run directory means the chosen model
    policy = load_trained_policy(out / "model.zip")
    assert policy.env_kwargs["max_episode_steps"] == EPISODE_STEPS and policy.residual and policy.scale == 0.2
    assert policy.goal_gate_radius == 0.1
    assert 300 <= policy.model.num_timesteps < 300 + 4 * 2  # SB3 collects train_freq steps per env at a time
    env = make_env(**policy.env_kwargs)
    obs, _ = env.reset(seed=5)
    action, state = policy.predict(obs)
    assert action.shape == (N,) and action.dtype == np.float32 and np.all(np.abs(action) <= 1.0)
    np.testing.assert_array_equal(action, policy.predict(obs)[0])  # deterministic
    a_ref = policy.reference.predict(obs)[0]
    assert np.all(np.abs(action - a_ref) <= policy.scale + 1e-6)
    batch = {k: np.stack([v, v, v]) for k, v in obs.items()}
    np.testing.assert_allclose(policy.predict(batch)[0], np.stack([action] * 3), atol=1e-6)
    obs, *_ = env.step(action)
    for path in (out / "model.zip", out / "best" / "best_model.zip", out / "checkpoints" / "model_200_steps.zip"):
        assert load_trained_policy(path).predict(obs)[0].shape == (N,)


def test_load_trained_policy_missing_files(trained_run, tmp_path):
    out, _ = trained_run
    with pytest.raises(FileNotFoundError, match="expected a run directory") as err:
        load_trained_policy(tmp_path / "nothing")
    assert "\n" not in str(err.value)
    partial = tmp_path / "partial"
    partial.mkdir()
    shutil.copy(out / "config.json", partial / "config.json")
    with pytest.raises(FileNotFoundError, match="model.zip"):
        load_trained_policy(partial)
    shutil.copy(out / "model.zip", partial / "model.zip")
    config = json.loads((out / "config.json").read_text())
    (partial / "config.json").write_text(json.dumps({**config, "normalize": True}))  # a run that normalised
    with pytest.raises(FileNotFoundError, match="vecnormalize.pkl"):
        load_trained_policy(partial)
    lonely = tmp_path / "lonely"
    lonely.mkdir()
    shutil.copy(out / "model.zip", lonely / "model.zip")
    with pytest.raises(FileNotFoundError, match="config.json"):
        load_trained_policy(lonely / "model.zip")
    assert run_files(out / "checkpoints" / "model_200_steps.zip").vecnormalize.endswith(
        "model_vecnormalize_200_steps.pkl")


def test_evaluate_cli_runs_a_trained_policy(trained_run, tmp_path):
    out, _ = trained_run
    result = subprocess.run([sys.executable, "-m", "nav_gym.cli", "evaluate", "--policy", str(out), "--episodes", "1",
                             "--scenario", "sparse", "--no-video", "--no-plots", "--quiet", "--out",
                             str(tmp_path / "eval")], capture_output=True, text=True, env=python_env(),
                            cwd=tmp_path, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]


@pytest.mark.parametrize("argv, message", [
    (["--algo", "dqn"], "--algo must be one of"),
    (["--scenario", "maze"], "--scenario must be one of"),
    (["--robot", "ur5"], "--robot must be one of"),
    (["--total-timesteps", "0"], "--total-timesteps must be an integer >= 1, got 0"),
    (["--n-envs", "-1"], "--n-envs must be an integer >= 1, got -1"),
    (["--residual-scale", "0"], "--residual-scale must be a finite number > 0, got 0.0"),
    (["--env", "n_sensors=0"], "n_sensors"),
    (["--env", "n_sensors"], "--env expects KEY=VALUE"),
    (["--env", "robot=panda"], "--env must not set 'robot': use --robot"),
    (["--algo", "ppo", "--buffer-size", "10"], "applies to sac and td3 only"),
])
def test_bad_arguments_exit_2_with_one_line(argv, message, capsys, tmp_path):
    import train

    assert train.main([*argv, "--out-dir", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(_error_lines(err)) == 1
    assert not (tmp_path / "x").exists()


def test_bad_argument_subprocess_and_out_dir_holding_a_run(trained_run):
    out, _ = trained_run
    result = _train("--algo", "a2c")
    assert result.returncode == 2 and "--algo must be one of ['sac', 'td3', 'ppo'], got 'a2c'" in result.stderr
    result = _train("--out-dir", str(out), *TINY)
    assert result.returncode == 2 and "already holds a run" in result.stderr
    assert len(_error_lines(result.stderr)) == 1


def test_resume_continues_the_step_count(trained_run, tmp_path):
    out, _ = trained_run
    run = tmp_path / "run"
    shutil.copytree(out, run)
    result = _train("--resume", str(run), "--total-timesteps", "400", "--eval-freq", "0", "--no-progress-bar",
                    "--verbose", "0")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "loaded replay buffer" in result.stdout
    policy = load_trained_policy(run)
    assert 400 <= policy.model.num_timesteps < 400 + 4 * 2
    config = json.loads((run / "config.json").read_text())
    assert len(config["resumes"]) == 1 and config["args"]["net_arch"] == [32, 32]  # adopted from the saved run
    # a conflicting run setting is refused
    result = _train("--resume", str(run), "--algo", "td3")
    assert result.returncode == 2 and "--algo is 'td3' but the saved run has 'sac'" in result.stderr


def test_ctrl_c_saves_a_loadable_checkpoint(tmp_path):
    out = tmp_path / "run"
    process = subprocess.Popen(
        [sys.executable, str(REPO / "train.py"), "--total-timesteps", "100000", "--n-envs", "2", "--eval-freq", "0",
         "--out-dir", str(out), *TINY], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=python_env(), cwd=REPO, start_new_session=True, preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "tb").rglob("events.out.tfevents.*")) and time.monotonic() < deadline:
            time.sleep(0.5)
        time.sleep(3.0)  # inside learn(), past the first steps
        os.killpg(process.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the whole process group
        _, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, err[-3000:]
    checkpoints = sorted((out / "checkpoints").glob("model_*_steps.zip"))
    assert checkpoints and "interrupted at" in err
    policy = load_trained_policy(checkpoints[-1])
    assert policy.model.num_timesteps > 0
    assert (out / "checkpoints" / checkpoints[-1].name.replace("model_", "model_replay_buffer_").replace(
        ".zip", ".pkl")).is_file()


def test_every_algorithm_of_the_registry_builds_from_its_dataclass_alone():
    """make_model and pure_rl_hyperparameters read the algorithm from its dataclass, no name switch."""
    from agents.rl.hyperparameters import HYPERPARAMETERS, PURE_RL_DEFAULTS, pure_rl_hyperparameters

    for name, cls in HYPERPARAMETERS.items():
        pure = pure_rl_hyperparameters(name)
        expected = {**{k: v for k, v in PURE_RL_DEFAULTS.items() if hasattr(pure, k)}, **cls.pure_rl_overrides}
        assert {k: getattr(pure, k) for k in expected} == expected, name
    assert HYPERPARAMETERS["sac"].pure_rl_overrides == {"log_std_init": None, "ent_coef": "auto"}
    assert [n for n, c in HYPERPARAMETERS.items() if c.off_policy] == ["sac", "td3"]
