"""Tests of agents/: the residual wrapper and the zero-initialised residual of every algorithm
(train.py end to end is tests/test_training_runs.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import nav_gym
from agents.rl.loading import TrainedPolicy
from agents.rl.residual import REFERENCE_KEY, ResidualActionWrapper, combine_actions

N = 7
EPISODE_STEPS = 20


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
    from baselines.reference.policy import ReferencePolicy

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

    from agents.rl.loading import make_env_id

    return make_vec_env(make_env_id(), n_envs=1, seed=0, env_kwargs={"max_episode_steps": EPISODE_STEPS},
                        wrapper_class=ResidualActionWrapper, wrapper_kwargs={"scale": scale})


def _tiny_hyperparameters(algo: str, **overrides):
    from agents.training.sb3 import HYPERPARAMETERS

    if algo == "ppo":
        return HYPERPARAMETERS[algo](net_arch=(32, 32), n_steps=16, batch_size=16)
    settings = dict(net_arch=(32, 32), buffer_size=200, batch_size=16, learning_starts=EPISODE_STEPS + 5,
                    observation="goal_dict", n_step_return=1)
    return HYPERPARAMETERS[algo](**{**settings, **overrides})


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_zero_initialised_residual_reproduces_the_reference(algo, observation_batch):
    import torch as th

    from agents.training.sb3 import make_model, make_vec_normalize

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
