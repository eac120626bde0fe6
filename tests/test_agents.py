"""Tests of agents/ (residual wrapper, SB3 construction, loading) and of train.py end to end.

The training runs are tiny (a few hundred steps, 20-step episodes, 32-unit networks): they check
the plumbing (files, loading, resuming, Ctrl-C), not learning.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import nav_gym
from agents.loading import TrainedPolicy, load_trained_policy, run_files
from agents.residual import REFERENCE_KEY, ResidualActionWrapper, combine_actions

REPO = Path(__file__).resolve().parents[1]
N = 7
EPISODE_STEPS = 20
TINY = ["--max-episode-steps", str(EPISODE_STEPS), "--net-arch", "32", "32", "--batch-size", "32",
        "--learning-starts", "50", "--buffer-size", "2000", "--no-progress-bar", "--verbose", "0"]


def _python_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONWARNINGS"] = "ignore"
    return env


def _error_lines(stderr: str) -> list[str]:
    """Returns the lines of stderr without PyBullet's import banner ("pybullet build time: ...")."""
    return [line for line in stderr.splitlines() if line.strip() and not line.startswith("pybullet build time")]


def _train(*argv: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "train.py"), *argv], capture_output=True, text=True,
                          env=_python_env(), cwd=REPO, timeout=timeout)


# ---------------------------------------------------------------------------------------------- stubs
class _StubEnv(gym.Env):
    """A goal env without physics: obs["observation"][:7] is set by the test; records the actions it gets."""

    def __init__(self) -> None:
        box = spaces.Box(-5.0, 5.0, (3,), np.float32)
        self.observation_space = spaces.Dict({"observation": spaces.Box(-10.0, 10.0, (N + 2,), np.float32),
                                              "achieved_goal": box, "desired_goal": box})
        self.action_space = spaces.Box(-1.0, 1.0, (N,), np.float32)
        self.received: list[np.ndarray] = []
        self.t = 0

    def _obs(self) -> dict[str, np.ndarray]:
        flat = np.zeros(N + 2, np.float32)
        flat[:N] = 0.1 * self.t  # the stub reference returns these entries, so a_ref changes every step
        return {"observation": flat, "achieved_goal": np.zeros(3, np.float32),
                "desired_goal": np.ones(3, np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.received.append(np.array(action, copy=True))
        self.t += 1
        return self._obs(), 0.0, False, False, {"is_success": False}

    def compute_reward(self, achieved_goal, desired_goal, info):
        return -np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)


class _StubReference:
    """a_ref = obs["observation"][:7] + offset (per observation; batches allowed)."""

    def __init__(self, offset: np.ndarray) -> None:
        self.offset = np.asarray(offset, np.float32)
        self.calls = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        return (np.asarray(observation["observation"])[..., :N] + self.offset).astype(np.float32), state


OFFSET = np.array([0.2, -0.5, 0.9, -0.9, 0.0, 0.6, -1.0], np.float32)


# ---------------------------------------------------------------------------------------------- wrapper
def test_wrapper_applies_clip_of_reference_plus_scaled_residual():
    env = ResidualActionWrapper(_StubEnv(), scale=0.5, reference=_StubReference(OFFSET))
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs[REFERENCE_KEY], OFFSET)  # t = 0: a_ref = offset
    residual = np.array([1.0, 1.0, 1.0, -1.0, 0.5, 1.0, -1.0], np.float32)
    a_ref = env.reference_action
    obs, _, _, _, info = env.step(residual)
    # by hand: 0.2+0.5, -0.5+0.5, 0.9+0.5 -> 1, -0.9-0.5 -> -1, 0+0.25, 0.6+0.5 -> 1, -1-0.5 -> -1
    expected = np.array([0.7, 0.0, 1.0, -1.0, 0.25, 1.0, -1.0], np.float32)
    np.testing.assert_allclose(env.unwrapped.received[0], expected, atol=1e-7)
    np.testing.assert_allclose(env.last_applied_action, expected, atol=1e-7)
    np.testing.assert_array_equal(a_ref, OFFSET)
    applied = info.pop("applied_action")  # the env's info, plus the applied action (HER relabelling reads it)
    np.testing.assert_array_equal(applied, env.last_applied_action)
    assert info == {"is_success": False}
    # a_ref is recomputed from the new observation (t = 1: 0.1 + offset, clipped into [-1, 1])
    np.testing.assert_allclose(obs[REFERENCE_KEY], np.clip(0.1 + OFFSET, -1, 1), atol=1e-7)
    # second step: scale 0.5 of a zero residual -> exactly the (new) reference action
    env.step(np.zeros(N, np.float32))
    np.testing.assert_allclose(env.unwrapped.received[1], np.clip(0.1 + OFFSET, -1, 1), atol=1e-7)


def test_wrapper_scale_two_and_negative_residual():
    env = ResidualActionWrapper(_StubEnv(), scale=2.0, reference=_StubReference(np.zeros(N)))
    env.reset(seed=0)
    env.step(np.array([0.1, -0.1, 0.3, -0.3, 0.6, -0.6, 0.0], np.float32))
    np.testing.assert_allclose(env.unwrapped.received[0], [0.2, -0.2, 0.6, -0.6, 1.0, -1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(combine_actions([0.5, -0.5], [[1.0, 1.0], [-1.0, -1.0]], 0.25),
                               [[0.75, -0.25], [0.25, -0.75]], atol=1e-7)


@pytest.mark.parametrize("scale", [0, -0.1, float("nan"), float("inf"), True, "0.5"])
def test_wrapper_rejects_bad_scale(scale):
    with pytest.raises(ValueError, match="scale"):
        ResidualActionWrapper(_StubEnv(), scale=scale, reference=_StubReference(OFFSET))


def test_wrapper_rejects_bad_residual_and_step_before_reset():
    env = ResidualActionWrapper(_StubEnv(), scale=0.5, reference=_StubReference(OFFSET))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(N))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(N + 1))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(N, np.nan))


def test_wrapper_compute_reward_passes_through():
    env = ResidualActionWrapper(_StubEnv(), scale=0.5, reference=_StubReference(OFFSET))
    achieved, desired = np.zeros((4, 3)), np.ones((4, 3))
    np.testing.assert_allclose(env.compute_reward(achieved, desired, [{}] * 4), -np.sqrt(3.0) * np.ones(4))


def test_augmented_observation_space_on_the_real_env(make_env):
    base = make_env(max_episode_steps=EPISODE_STEPS)
    env = ResidualActionWrapper(base, scale=0.3)  # the real ReferencePolicy
    space = env.observation_space
    assert set(space.spaces) == {"observation", "achieved_goal", "desired_goal", REFERENCE_KEY}
    for key in ("observation", "achieved_goal", "desired_goal"):
        assert space[key] == base.observation_space[key]
    ref_space = space[REFERENCE_KEY]
    assert ref_space.shape == (N,) and ref_space.dtype == np.float32
    np.testing.assert_array_equal(ref_space.low, -1.0)
    np.testing.assert_array_equal(ref_space.high, 1.0)
    obs, _ = env.reset(seed=1)
    assert space.contains(obs)
    for _ in range(3):
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert space.contains(obs)
        # the reference action in the observation is the real reference's for the raw observation
        raw = {k: v for k, v in obs.items() if k != REFERENCE_KEY}
        np.testing.assert_array_equal(obs[REFERENCE_KEY], env.reference.predict(raw)[0])
        if terminated or truncated:
            break
    # the reward of a step is what compute_reward says for its goals (up to float32 goals)
    assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == pytest.approx(
        base.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))


# ---------------------------------------------------------------------------------------------- zero residual
@pytest.fixture(scope="module")
def observation_batch():
    """Returns (raw observation batch, reference policy, env kwargs) from a few real resets and steps."""
    from baselines.reference import ReferencePolicy

    env = gym.make(nav_gym.ENV_ID, max_episode_steps=EPISODE_STEPS)
    reference = ReferencePolicy.from_env(env)
    rng = np.random.default_rng(0)
    observations = []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        observations.append(obs)
        for _ in range(2):
            obs, *_ = env.step(rng.uniform(-0.5, 0.5, N).astype(np.float32))
            observations.append(obs)
    env.close()
    batch = {k: np.stack([o[k] for o in observations]) for k in observations[0]}
    return batch, reference


def _residual_venv(scale: float):
    from stable_baselines3.common.env_util import make_vec_env

    from agents.loading import make_env_id

    return make_vec_env(make_env_id(), n_envs=1, seed=0, env_kwargs={"max_episode_steps": EPISODE_STEPS},
                        wrapper_class=ResidualActionWrapper, wrapper_kwargs={"scale": scale})


def _tiny_hyperparameters(algo: str, **overrides):
    from agents.sb3 import HYPERPARAMETERS

    if algo == "ppo":
        return HYPERPARAMETERS[algo](net_arch=(32, 32), n_steps=16, batch_size=16)
    settings = dict(net_arch=(32, 32), buffer_size=200, batch_size=16, learning_starts=EPISODE_STEPS + 5,
                    observation="goal_dict", n_step_return=1)
    return HYPERPARAMETERS[algo](**{**settings, **overrides})


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_zero_initialised_residual_reproduces_the_reference(algo, observation_batch):
    import torch as th

    from agents.sb3 import make_model, make_vec_normalize

    batch, reference = observation_batch
    scale = 0.5
    venv = make_vec_normalize(_residual_venv(scale), normalize_reward=False, gamma=0.95)
    venv.reset()
    for _ in range(5):  # non-trivial normalisation statistics
        venv.step(np.array([venv.action_space.sample()]))
    venv.training = False
    try:
        for zero in (True, False):
            model = make_model(algo, venv, _tiny_hyperparameters(algo), residual=zero, seed=0)
            policy = TrainedPolicy(model, algorithm=algo, residual=True, scale=scale, env_kwargs={},
                                   reference=reference, vec_normalize=venv)
            actions, _ = policy.predict(batch, deterministic=True)
            a_ref, _ = reference.predict(batch)
            a_res = policy.residual_action(batch)
            if zero:
                assert actions.shape == a_ref.shape == (len(batch["observation"]), N)
                np.testing.assert_array_equal(a_res, 0.0)
                np.testing.assert_array_equal(actions, a_ref)
                # one observation at a time, too
                single = {k: v[0] for k, v in batch.items()}
                np.testing.assert_array_equal(policy.predict(single)[0], a_ref[0])
                if algo == "td3":
                    obs_t = model.policy.obs_to_tensor(venv.normalize_obs({**batch, REFERENCE_KEY: a_ref}))[0]
                    with th.no_grad():
                        np.testing.assert_array_equal(model.actor_target(obs_t).numpy(), 0.0)
            else:  # the same network without the zeroing does move away from the reference
                assert np.abs(a_res).max() > 1e-3
                assert not np.array_equal(actions, a_ref)
    finally:
        venv.close()


# ---------------------------------------------------------------------------------------------- train.py
@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    """Returns the run directory of a 300-step, 2-env SAC residual training run (train.py as a subprocess)."""
    out = tmp_path_factory.mktemp("train") / "run"
    result = _train("--total-timesteps", "300", "--n-envs", "2", "--eval-freq", "200", "--eval-episodes", "1",
                    "--checkpoint-freq", "200", "--out-dir", str(out), *TINY)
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
    policy = load_trained_policy(out)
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
    if not (REPO / "nav_gym" / "cli.py").exists():
        pytest.skip("nav_gym/cli.py (the nav-gym command) does not exist yet")
    out, _ = trained_run
    result = subprocess.run([sys.executable, "-m", "nav_gym.cli", "evaluate", "--policy", str(out), "--episodes", "1",
                             "--scenario", "sparse", "--no-video", "--no-plots", "--quiet", "--out",
                             str(tmp_path / "eval")], capture_output=True, text=True, env=_python_env(),
                            cwd=tmp_path, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]


@pytest.mark.parametrize("argv, message", [
    (["--algo", "dqn"], "--algo must be one of"),
    (["--scenario", "maze"], "--scenario must be one of"),
    (["--robot", "ur5"], "--robot must be one of"),
    (["--total-timesteps", "0"], "--total-timesteps must be > 0"),
    (["--n-envs", "-1"], "--n-envs must be > 0"),
    (["--residual-scale", "0"], "--residual-scale must be"),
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
        env=_python_env(), cwd=REPO, start_new_session=True)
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
    from agents.hyperparameters import HYPERPARAMETERS, PURE_RL_DEFAULTS, pure_rl_hyperparameters

    for name, cls in HYPERPARAMETERS.items():
        pure = pure_rl_hyperparameters(name)
        expected = {**{k: v for k, v in PURE_RL_DEFAULTS.items() if hasattr(pure, k)}, **cls.pure_rl_overrides}
        assert {k: getattr(pure, k) for k in expected} == expected, name
    assert HYPERPARAMETERS["sac"].pure_rl_overrides == {"log_std_init": None, "ent_coef": "auto"}
    assert [n for n, c in HYPERPARAMETERS.items() if c.off_policy] == ["sac", "td3"]
