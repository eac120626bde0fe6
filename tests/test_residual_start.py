"""An untrained residual agent is the reference, in training as in evaluation (agents.rl.algorithms, observation,
periodic_evaluation, relabelling, and train.py end to end)."""

from __future__ import annotations

import functools
import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import nav_gym
from agents.rl.loading import load_trained_policy, make_env_id
from agents.rl.observation import FlatObservation, ObservationFlattener
from agents.training.periodic_evaluation import PeriodicEvaluation, read_curve
from agents.rl.residual import APPLIED_ACTION_KEY, REFERENCE_KEY, ResidualActionWrapper
from agents.training.sb3 import SACHyperparameters, TD3Hyperparameters, actor_output_layers, learner_env, make_model

REPO = Path(__file__).resolve().parents[1]
STEPS = 20


def _venv(observation: str = "flat", residual: bool = True, seed: int = 0, **env_kwargs):
    wrapper = functools.partial(learner_env, residual=residual, scale=0.5, observation=observation)
    return make_vec_env(make_env_id(), n_envs=1, seed=seed, env_kwargs={"max_episode_steps": STEPS, **env_kwargs},
                        wrapper_class=wrapper)


def _tiny(cls=SACHyperparameters, **overrides):
    settings = dict(net_arch=(32, 32), buffer_size=500, batch_size=16, learning_starts=60, critic_burn_in_until=120,
                    train_freq=1)
    return cls(**{**settings, **overrides})


# ---------------------------------------------------------------------------------------------- the flat observation
def test_flattener_maps_bounds_to_plus_minus_one_by_hand():
    box = spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([2.0, 4.0], np.float32), dtype=np.float32)
    goal = spaces.Box(-1.0, 3.0, (3,), np.float32)
    space = spaces.Dict({"observation": box, "achieved_goal": goal, "desired_goal": goal,
                         REFERENCE_KEY: spaces.Box(-1.0, 1.0, (2,), np.float32)})
    flat = ObservationFlattener(space)
    obs = {"observation": np.array([-2.0, 3.0]), "achieved_goal": np.array([1.0, 3.0, -1.0]),
           "desired_goal": np.array([3.0, 1.0, -1.0]), REFERENCE_KEY: np.array([0.25, -1.0])}
    # observation: centre (0, 2), half (2, 2); goals: centre 1, half 2; offset (g - x) / 4; a_ref unchanged
    want = [-1.0, 0.5, 0.0, 1.0, -1.0, 1.0, 0.0, -1.0, 0.5, -0.5, 0.0, 0.25, -1.0]
    np.testing.assert_allclose(flat(obs), want, atol=1e-7)
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    np.testing.assert_allclose(flat(batch), [want, want], atol=1e-7)
    assert flat.space.shape == (13,)


def test_flat_observation_of_the_real_env_lies_in_its_space():
    env = FlatObservation(ResidualActionWrapper(gym.make(nav_gym.ENV_ID, scenario="cluttered", max_episode_steps=5)))
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        assert env.observation_space.contains(obs)
        obs, *_ = env.step(env.action_space.sample())
    env.close()


# ---------------------------------------------------------------------------------------------- the goal gate
def test_goal_gate_fades_the_residual_out_near_the_goal_and_loading_applies_it_too():
    from agents.rl.loading import TrainedPolicy
    from agents.rl.residual import goal_gate

    env = ResidualActionWrapper(gym.make(nav_gym.ENV_ID, scenario="empty", max_episode_steps=5), scale=0.2,
                                goal_gate_radius=0.1)
    obs, _ = env.reset(seed=0)
    x_e = obs["achieved_goal"].astype(np.float64)
    q0 = env.unwrapped.scene.q_start
    obs, _ = env.reset(seed=0, options={"goal": (x_e + np.array([0.0, 0.04, 0.03])).tolist(), "q_start": q0.tolist()})
    d = float(np.linalg.norm(obs["achieved_goal"].astype(np.float64) - obs["desired_goal"]))
    assert 0.03 < d < 0.07  # about 5 cm (the settle moves x_e a little)
    assert float(goal_gate(obs, 0.1)[0]) == pytest.approx(d / 0.1, rel=1e-6)
    residual = np.array([1.0, -1.0, 0.5, 0.0, 1.0, -0.5, 1.0], np.float32)
    a_ref = obs[REFERENCE_KEY].astype(np.float64)
    after, *_ = env.step(residual)
    np.testing.assert_allclose(env.last_applied_action, np.clip(a_ref + 0.2 * (d / 0.1) * residual, -1, 1), atol=1e-6)
    far = {"achieved_goal": np.zeros((2, 3)), "desired_goal": np.array([[0.3, 0, 0], [0.0, 0.02, 0]])}
    np.testing.assert_allclose(goal_gate(far, 0.1)[:, 0], [1.0, 0.2])
    np.testing.assert_array_equal(goal_gate(far, 0.0), 1.0)  # radius 0: no gate

    class _Constant:  # a "model" whose residual is always `residual`
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.broadcast_to(residual, np.shape(observation[REFERENCE_KEY])).copy(), state

    raw = {k: v for k, v in after.items() if k != REFERENCE_KEY}
    policy = TrainedPolicy(_Constant(), algorithm="sac", residual=True, scale=0.2, env_kwargs={},
                           reference=env.reference, goal_gate_radius=0.1)
    d = np.linalg.norm(raw["achieved_goal"].astype(np.float64) - raw["desired_goal"])
    a_ref_now = after[REFERENCE_KEY].astype(np.float64)
    np.testing.assert_allclose(policy.predict(raw)[0], np.clip(a_ref_now + 0.2 * min(1, d / 0.1) * residual, -1, 1),
                               atol=1e-6)
    env.close()


# ---------------------------------------------------------------------------------------------- the start
def test_sac_starts_small_and_at_zero():
    venv = _venv()
    try:
        model = make_model("sac", venv, _tiny(), residual=True, seed=0)
        obs = th.as_tensor(np.stack([venv.observation_space.sample() for _ in range(8)]))
        mean, log_std, _ = model.actor.get_action_dist_params(obs)
        np.testing.assert_array_equal(mean.detach().numpy(), 0.0)
        np.testing.assert_allclose(log_std.detach().numpy(), -2.3, atol=1e-6)
        assert float(th.exp(model.log_ent_coef.detach())) == pytest.approx(0.01)
        pure = make_model("sac", venv, None, residual=False, seed=0)
        assert float(th.exp(pure.log_ent_coef.detach())) == pytest.approx(1.0)  # pure RL keeps SB3's start
    finally:
        venv.close()


@pytest.mark.parametrize("cls", [SACHyperparameters, TD3Hyperparameters])
def test_warmup_residual_is_zero_or_small_gaussian_per_episode_never_uniform(cls):
    venv = _venv()
    try:
        model = make_model(cls.algorithm, venv, _tiny(cls, learning_starts=10 * STEPS, warmup_noise_std=0.1),
                           residual=True, seed=3)
        actions = []
        original = model._store_transition

        def record(replay_buffer, buffer_action, *rest):
            actions.append(np.array(buffer_action[0]))
            return original(replay_buffer, buffer_action, *rest)

        model._store_transition = record
        model.learn(10 * STEPS)
    finally:
        venv.close()
    episodes = np.array(actions).reshape(10, STEPS, -1)  # every episode lasts STEPS steps at most... and here exactly
    zero = [bool(np.all(e == 0.0)) for e in episodes]
    assert 0 < sum(zero) < 10  # both kinds occur (p = 0.5 each)
    noisy = np.concatenate([e for e, z in zip(episodes, zero) if not z])
    assert np.all(noisy != 0.0)
    assert noisy.std() == pytest.approx(0.1, rel=0.25) and np.abs(noisy).max() < 0.6  # uniform would reach ~1


def test_critic_burn_in_freezes_actor_and_entropy_coefficient_then_releases_them():
    venv = _venv()
    try:
        model = make_model("sac", venv, _tiny(learning_starts=40, critic_burn_in_until=100), residual=True, seed=0)
        actor0 = [p.detach().clone() for p in model.actor.parameters()]
        critic0 = [p.detach().clone() for p in model.critic.parameters()]
        ent0 = float(model.log_ent_coef.detach())
        model.learn(99)  # the gradient step taken at env step 100 is the first one that moves the actor
        assert all(np.array_equal(a.numpy(), b.detach().numpy()) for a, b in zip(actor0, model.actor.parameters()))
        assert float(model.log_ent_coef.detach()) == ent0
        assert any(not np.array_equal(a.numpy(), b.detach().numpy()) for a, b in zip(critic0, model.critic.parameters()))
        assert all(p.requires_grad for p in model.actor.parameters()) and model.ent_coef_optimizer is not None
        model.learn(61, reset_num_timesteps=False)
        assert float(actor_output_layers(model)[0].weight.detach().abs().max()) > 0.0
        actor_lr = model.actor.optimizer.param_groups[0]["lr"]
        factor = SACHyperparameters().actor_learning_rate_factor
        assert factor < 0.1 and actor_lr == pytest.approx(factor * model.critic.optimizer.param_groups[0]["lr"])
        assert float(model.log_ent_coef.detach()) != ent0
    finally:
        venv.close()


def test_a_measured_release_keeps_the_actor_frozen_until_the_critic_correlation_reaches_its_threshold(tmp_path):
    venv = _venv()
    try:
        model = make_model("sac", venv, _tiny(learning_starts=40, critic_burn_in_until=100, release_critic_corr=0.5),
                           residual=True, seed=0)
        actor0 = [p.detach().clone() for p in model.actor.parameters()]
        model.learn(60)
        assert model.actor_frozen and not model.observe_critic(0.9)  # inside the burn-in: no release
        model.learn(80, reset_num_timesteps=False)  # past critic_burn_in_until, no measurement yet
        assert model.num_timesteps == 140 and model.actor_frozen
        assert all(np.array_equal(a.numpy(), b.detach().numpy()) for a, b in zip(actor0, model.actor.parameters()))
        assert not model.observe_critic(0.3) and not model.observe_critic(float("nan")) and model.actor_frozen
        assert model.observe_critic(0.5) and model.released_at == 140 and not model.actor_frozen
        assert not model.observe_critic(0.9) and model.released_at == 140  # for good, once
        model.save(tmp_path / "model.zip")
        loaded = type(model).load(tmp_path / "model.zip", env=venv)
        assert loaded.released_at == 140 and not loaded.actor_frozen  # a resumed run stays released
        model.learn(40, reset_num_timesteps=False)
        assert any(not np.array_equal(a.numpy(), b.detach().numpy()) for a, b in zip(actor0, model.actor.parameters()))
        fixed = make_model("sac", venv, _tiny(learning_starts=40, critic_burn_in_until=100), residual=True, seed=0)
        fixed.learn(101)
        assert not fixed.actor_frozen and not fixed.observe_critic(1.0) and fixed.released_at is None
    finally:
        venv.close()
    with pytest.raises(ValueError, match=r"release_critic_corr must be a finite number in \[-1, 1\]"):
        SACHyperparameters(release_critic_corr=1.5)


def test_the_periodic_evaluation_releases_the_actor_on_its_measurement(tmp_path):
    """train.py end to end: a threshold no correlation reaches keeps the shipped policy the reference at every curve
    point (|a_res| = 0 after the burn-in too), and one every correlation reaches releases it at the first point
    after the burn-in."""
    curves = {}
    for threshold in ("1.0", "-1.0"):
        run = tmp_path / f"run{threshold}"
        result = subprocess.run([sys.executable, str(REPO / "train.py"), "--total-timesteps", "900", "--eval-freq",
                                 "300", "--eval-episodes", "2", "--learning-starts", "100", "--critic-burn-in-until",
                                 "200", "--release-critic-corr", threshold, "--select-episodes", "0",
                                 "--max-episode-steps", "40", "--out-dir", str(run), "--no-progress-bar",
                                 "--no-tensorboard", "--verbose", "1", "--checkpoint-freq", "0"],
                                capture_output=True, text=True, cwd=REPO, timeout=600)
        assert result.returncode == 0, result.stderr[-3000:]
        curves[threshold] = (read_curve(str(run / "eval" / "curve.csv")), result.stdout)
    never, stdout = curves["1.0"]
    assert [r["timesteps"] for r in never] == [0, 300, 600, 900]
    assert all(r["residual_norm_max"] == 0.0 for r in never) and "actor released" not in stdout
    at_once, stdout = curves["-1.0"]
    assert "actor released at 300 env steps" in stdout
    assert at_once[0]["residual_norm_max"] == 0.0 and at_once[-1]["residual_norm_max"] > 0.0
    from agents.training.run import _validate
    from agents.training.settings import parse_argv
    from nav_gym.cli.settings import CommandError

    for argv, message in ((["--release-critic-corr", "0.5", "--eval-freq", "0"], "needs the periodic evaluation"),
                          (["--release-critic-corr", "0.5", "--no-residual"], "apply to residual runs only")):
        with pytest.raises(CommandError, match=message):
            _validate(parse_argv(argv))


def _explored_residuals(horizon: int, steps: int = 140, learning_starts: int = 20) -> np.ndarray:
    """Returns the residual actions a tiny SAC stored after its warm-up, with progressive exploration over ``horizon``."""
    venv = _venv()
    try:
        model = make_model("sac", venv, _tiny(learning_starts=learning_starts, critic_burn_in_until=learning_starts,
                                              buffer_size=steps, progressive_exploration_steps=horizon),
                           residual=True, seed=0)
        model.learn(steps)
        return model.replay_buffer.actions[learning_starts:steps, 0].copy()
    finally:
        venv.close()


def test_progressive_exploration_switches_the_explored_residual_on_with_a_rising_probability():
    always = _explored_residuals(0)
    assert np.all(np.abs(always).max(axis=1) > 0)  # SAC's own exploration: never exactly the reference
    never = _explored_residuals(10**9)  # p = (t - learning_starts) / H stays ~0
    assert np.all(never == 0.0)
    rising = _explored_residuals(120)  # p rises from 0 to 1 over the 120 steps
    on = np.abs(rising).max(axis=1) > 0
    assert 0.3 < on.mean() < 0.7 and on[:60].mean() < on[60:].mean()
    np.testing.assert_array_equal(rising, _explored_residuals(120))  # deterministic under the seed
    from agents.rl.hyperparameters import SACHyperparameters as SAC
    from agents.training.run import learner_hyperparameters

    assert learner_hyperparameters(SAC(progressive_exploration_steps=10_000), 5).progressive_exploration_steps == 2000
    with pytest.raises(ValueError, match="progressive_exploration_steps must be an integer >= 0"):
        SAC(progressive_exploration_steps=-1)


def test_a_reference_batch_share_draws_that_share_of_every_batch_from_zero_residual_transitions():
    from stable_baselines3.common.buffers import NStepReplayBuffer

    from agents.rl.batch_shares import BatchShareBuffer

    observations, actions = spaces.Box(-1.0, 1.0, (2,), np.float32), spaces.Box(-1.0, 1.0, (3,), np.float32)
    buffers = {share: BatchShareBuffer(200, observations, actions, reference_share=share, n_steps=3, gamma=0.9)
               for share in (0.0, 0.5)}
    plain = NStepReplayBuffer(200, observations, actions, n_steps=3, gamma=0.9)
    for t in range(200):  # 20 reference-only rows (residual 0) among 200, episodes of 10
        action = np.zeros((1, 3), np.float32) if t % 10 == 0 else np.full((1, 3), 0.3, np.float32)
        for buffer in (*buffers.values(), plain):
            buffer.add(np.full((1, 2), t / 200, np.float32), np.full((1, 2), (t + 1) / 200, np.float32), action,
                       np.array([float(t)]), np.array([t % 10 == 9]), [{}])
    np.random.seed(0)
    half = buffers[0.5].sample(256)
    assert int(np.sum(~half.actions.numpy().any(axis=1))) >= 128  # 128 drawn from them, and the uniform ~10 % more
    np.random.seed(0)
    uniform = buffers[0.0].sample(256)
    np.random.seed(0)
    sb3 = plain.sample(256)
    np.testing.assert_array_equal(uniform.rewards.numpy(), sb3.rewards.numpy())  # share 0: SB3's batches exactly
    assert int(np.sum(~uniform.actions.numpy().any(axis=1))) < 60
    # the n-step targets of the reference rows are SB3's for the same rows
    rows = np.flatnonzero(buffers[0.5].reference_only)
    np.random.seed(1)
    mine = buffers[0.5]._get_samples(rows)
    np.random.seed(1)
    np.testing.assert_array_equal(mine.rewards.numpy(), plain._get_samples(rows).rewards.numpy())
    with pytest.raises(ValueError, match="reference_batch_share needs the flat observation"):
        SACHyperparameters(reference_batch_share=0.5, observation="goal_dict", n_step_return=1)
    venv = _venv()
    try:
        model = make_model("sac", venv, _tiny(reference_batch_share=0.25), residual=True, seed=0)
        assert isinstance(model.replay_buffer, BatchShareBuffer) and model.replay_buffer.reference_share == 0.25
        assert model.replay_buffer.n_steps == _tiny().n_step_return  # the run's n-step returns, made by the buffer
        model.learn(80)  # trains through its batches
        assert model.replay_buffer.reference_only[:80].any() and not model.replay_buffer.reference_only[:80].all()
    finally:
        venv.close()


def test_a_demonstration_batch_share_draws_that_share_from_the_marked_rows_beside_the_reference_share():
    from agents.rl.batch_shares import BatchShareBuffer

    observations, actions = spaces.Box(-1.0, 1.0, (1,), np.float32), spaces.Box(-1.0, 1.0, (3,), np.float32)

    def filled(**shares):
        buffer = BatchShareBuffer(200, observations, actions, n_steps=1, gamma=0.9, **shares)
        for t in range(200):  # rows 0-19 will be demonstrations; every 10th row is the reference's own (residual 0)
            action = np.zeros((1, 3), np.float32) if t % 10 == 5 else np.full((1, 3), 0.3, np.float32)
            buffer.add(np.full((1, 1), t, np.float32), np.full((1, 1), t + 1, np.float32), action,
                       np.array([0.0]), np.array([t % 10 == 9]), [{}])
        return buffer

    def rows_of(batch):
        return batch.observations.numpy()[:, 0].astype(int)

    unmarked = filled(demonstration_share=0.5)
    np.random.seed(0)
    assert np.mean(rows_of(unmarked.sample(256)) < 20) < 0.2  # nothing marked yet: uniform (~10 % are rows 0-19)
    both = filled(demonstration_share=0.5, reference_share=0.25)
    both.mark_demonstrations(0, 20)
    np.random.seed(0)
    rows = rows_of(both.sample(256))
    assert np.sum(rows < 20) >= 128  # 128 drawn from the demonstrations, and the uniform quarter some more
    assert np.sum(rows % 10 == 5) >= 64  # 64 from the reference's rows
    assert set(rows[-128:]) <= set(range(20))  # the demonstration part is the batch's last 128 rows
    with pytest.raises(ValueError, match=r"reference_share \+ demonstration_share must be <= 1"):
        BatchShareBuffer(10, observations, actions, reference_share=0.6, demonstration_share=0.5)
    with pytest.raises(ValueError, match="demonstration_share must be"):
        BatchShareBuffer(10, observations, actions, demonstration_share=1.5)
    with pytest.raises(ValueError, match=r"0 <= start <= stop <= buffer_size=200, got 190 and 210"):
        both.mark_demonstrations(190, 210)
    with pytest.raises(ValueError, match=r"reference_batch_share \+ demonstration_batch_share must be <= 1"):
        SACHyperparameters(reference_batch_share=0.5, demonstration_batch_share=0.75)
    with pytest.raises(ValueError, match="demonstration_batch_share needs the flat observation"):
        SACHyperparameters(demonstration_batch_share=0.5, observation="goal_dict", n_step_return=1)


# ---------------------------------------------------------------------------------------------- periodic evaluation
class _ToyEnv(gym.Env):
    """One-step episodes: success iff the action's first entry is > 0."""

    observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        ok = bool(action[0] > 0)
        return np.zeros(2, np.float32), float(ok), True, False, {"is_success": ok, "collision": False}


class _ScriptedModel:
    """A model whose deterministic action is set by the test; ``save`` writes that action."""

    def __init__(self) -> None:
        from stable_baselines3.common.logger import Logger

        self.action = 1.0
        self.num_timesteps = 0
        self.logger = Logger(folder=None, output_formats=[])

    def predict(self, obs, deterministic=True):
        return np.full((len(obs), 1), self.action, np.float32), None

    def save(self, path):
        Path(path).write_text(str(self.action))

    def get_vec_normalize_env(self):
        return None


def test_curve_starts_at_step_zero_and_best_is_never_worse_than_step_zero(tmp_path):
    callback = PeriodicEvaluation(DummyVecEnv([_ToyEnv]), seeds=[1, 2, 3], eval_freq=10, run_dir=str(tmp_path))
    model = _ScriptedModel()
    callback.model = model
    best = tmp_path / "best" / "best_model.zip"
    for steps, action, want_best in ((0, 1.0, "1.0"), (10, -1.0, "1.0"), (20, 0.5, "1.0"), (30, 0.7, "1.0")):
        model.action, model.num_timesteps, callback.num_timesteps = action, steps, steps
        callback.record_curve_point()
        assert best.read_text() == want_best  # ties and worse evaluations keep the step-0 model
    curve = read_curve(str(tmp_path / "eval" / "curve.csv"))
    assert [r["timesteps"] for r in curve] == [0, 10, 20, 30] and [r["success_rate"] for r in curve] == [1, 0, 1, 1]
    # a resumed callback keeps the best score and the next step
    again = PeriodicEvaluation(DummyVecEnv([_ToyEnv]), seeds=[1], eval_freq=10, run_dir=str(tmp_path))
    assert again.best_score == (1.0, -0.0, 1.0) and again._next == 40


# ---------------------------------------------------------------------------------------------- HER relabelling
def test_relabelling_recomputes_reference_action_and_residual_for_the_new_goal():
    from agents.rl.relabelling import ReferenceRelabellingHerBuffer

    venv = _venv(observation="goal_dict")
    try:
        model = make_model("sac", venv, _tiny(observation="goal_dict", n_step_return=1, her=True,
                                               learning_starts=3 * STEPS), residual=True, seed=0)
        assert isinstance(model.replay_buffer, ReferenceRelabellingHerBuffer)
        model.learn(3 * STEPS)
        buffer = model.replay_buffer
        n = buffer.pos
        batch_indices, env_indices = np.arange(n), np.zeros(n, dtype=int)
        samples = buffer._get_virtual_samples(batch_indices, env_indices)
        obs = {k: v.numpy() for k, v in samples.observations.items()}
        reference = venv.envs[0].reference
        a_ref, _ = reference.predict({k: obs[k] for k in ("observation", "achieved_goal", "desired_goal")})
        np.testing.assert_allclose(obs[REFERENCE_KEY], np.clip(a_ref, -1, 1), atol=1e-6)
        applied = np.stack([info[APPLIED_ACTION_KEY] for info in buffer.infos[batch_indices, env_indices]])
        from agents.rl.residual import DEFAULT_GOAL_GATE_RADIUS, goal_gate

        reach = 0.5 * goal_gate(obs, DEFAULT_GOAL_GATE_RADIUS)
        rebuilt = np.clip(obs[REFERENCE_KEY] + reach * samples.actions.numpy(), -1, 1)
        inside = np.all(np.abs(applied - obs[REFERENCE_KEY]) <= reach, axis=1)
        assert inside.any()
        np.testing.assert_allclose(rebuilt[inside], applied[inside], atol=1e-5)
        relabelled = ~np.all(np.isclose(obs["desired_goal"], buffer.observations["desired_goal"][:n, 0]), axis=1)
        assert relabelled.any()  # the goals did change, so a_ref had to be recomputed
    finally:
        venv.close()


# ---------------------------------------------------------------------------------------------- end to end
@pytest.mark.parametrize("field, value, message", [
    ("observation", "pixels", "observation must be one of"),
    ("her", True, "her=True needs observation='goal_dict'"),
    ("n_step_return", 0, "n_step_return must be an integer >= 1"),
    ("critic_burn_in_until", -1, "critic_burn_in_until must be an integer >= 0"),
    ("warmup_zero_fraction", 1.5, "warmup_zero_fraction must be a finite number in [0, 1], got 1.5"),
    ("warmup_noise_std", 2.0, "warmup_noise_std must be a finite number in [0, 1], got 2.0"),
    ("log_std_init", 5.0, "log_std_init must be None or in [-20, 2]"),
    ("ent_coef", "auto_x", "ent_coef must be"),
])
def test_bad_settings_name_themselves(field, value, message):
    with pytest.raises(ValueError, match=message.replace("[", "\\[").replace("]", "\\]")):
        SACHyperparameters(**{field: value})
    with pytest.raises(ValueError, match="n_step_return must be 1 with observation='goal_dict'"):
        SACHyperparameters(observation="goal_dict", n_step_return=3)


def test_untrained_run_is_the_reference_episode_by_episode(tmp_path):
    """With the defaults, a run shorter than warm-up + burn-in evaluates exactly as the reference."""
    run = tmp_path / "run"
    result = subprocess.run([sys.executable, str(REPO / "train.py"), "--total-timesteps", "300", "--eval-freq", "0",
                             "--out-dir", str(run), "--no-progress-bar", "--verbose", "0", "--scenario", "cluttered"],
                            capture_output=True, text=True, cwd=REPO, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert json.loads((run / "config.json").read_text())["hyperparameters"]["learning_starts"] > 300
    tables = {}
    for name, policy in (("trained", str(run)), ("reference", "reference")):
        out = tmp_path / name
        result = subprocess.run([sys.executable, "-m", "nav_gym.cli", "evaluate", "--policy", policy, "--episodes", "3",
                                 "--scenario", "cluttered", "--no-video", "--no-plots", "--quiet", "--out", str(out)],
                                capture_output=True, text=True, cwd=REPO, timeout=600)
        assert result.returncode == 0, result.stderr[-3000:]
        tables[name] = pd.read_csv(out / "episodes.csv").drop(columns=["policy"])
    pd.testing.assert_frame_equal(tables["trained"], tables["reference"])
    policy = load_trained_policy(run)
    assert policy.flattener is not None and policy.env_id == f"nav_gym:{nav_gym.ENV_ID}"
