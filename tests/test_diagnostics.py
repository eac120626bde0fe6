"""The diagnostics protocol (nav_gym.evaluation.policies.Diagnosed): the reference reports the paper's quantities
behind its last action, every wrapper forwards its reference's, and run_episode traces them.

Checked on real observations: the residual environment wrapper and a saved residual policy report
exactly what their reference computed for the observation their a_ref answers; a pure-RL policy
and a policy without the method report nothing; a traced episode's phi and y_a are those the
policy reported step by step.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import nav_gym
from agents.rl.loading import TrainedPolicy
from agents.rl.residual import ResidualActionWrapper
from baselines import NoNullSpacePolicy, NoObstaclesPolicy, ReferencePolicy
from nav_gym.evaluation.episode import run_episode
from nav_gym.evaluation.policies import Diagnosed, diagnostics_of


class _ZeroModel:
    """An SB3-like model whose action is always 0: the residual policy then acts as its reference."""

    def __init__(self, n: int) -> None:
        self.n = n

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(self.n, dtype=np.float32), state


class _Silent:
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(7, dtype=np.float32), state


@pytest.fixture
def env():
    env = gym.make(nav_gym.ENV_ID, scenario="cluttered", max_episode_steps=12)
    yield env
    env.close()


def _same(a, b) -> None:
    assert set(a) == set(b)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_a_policy_without_the_method_reports_nothing() -> None:
    assert not isinstance(_Silent(), Diagnosed) and diagnostics_of(_Silent()) == {}


def test_ablations_report_their_own_terms(env) -> None:
    observation, _ = env.reset(seed=4)
    for cls in (NoNullSpacePolicy, NoObstaclesPolicy):
        ablated = cls.from_env(env)
        ablated.predict(observation)
        assert np.all(ablated.diagnostics()["u_m"] == 0.0), cls.__name__
    reference = ReferencePolicy.from_env(env)
    reference.predict(observation)
    assert np.linalg.norm(reference.diagnostics()["u_m"]) > 0.0, "seed 4 must start with a ray hit"
    blind = NoObstaclesPolicy.from_env(env)
    blind.predict(observation)
    assert blind.diagnostics()["beta"] > reference.diagnostics()["beta"]  # beta_w alone, no obstacle factor


def test_residual_wrapper_forwards_the_diagnostics_of_its_reference(env) -> None:
    reference = ReferencePolicy.from_env(env)
    wrapper = ResidualActionWrapper(env, reference=reference)
    assert isinstance(wrapper, Diagnosed) and wrapper.diagnostics() == {}
    observation, _ = wrapper.reset(seed=4)
    raw = {key: observation[key] for key in ("observation", "achieved_goal", "desired_goal")}
    own = ReferencePolicy.from_env(env)
    own.predict(raw)
    _same(wrapper.diagnostics(), own.diagnostics())
    observation, *_ = wrapper.step(np.full(7, 0.5, dtype=np.float32))
    raw = {key: observation[key] for key in ("observation", "achieved_goal", "desired_goal")}
    own.predict(raw)  # after a step the wrapper reports the reference at the new observation
    _same(wrapper.diagnostics(), own.diagnostics())


def test_saved_policy_forwards_its_reference_and_a_pure_rl_one_reports_nothing(env) -> None:
    reference = NoNullSpacePolicy.from_env(env)
    residual = TrainedPolicy(_ZeroModel(7), algorithm="sac", residual=True, scale=0.2, env_kwargs={},
                             reference=reference)
    pure = TrainedPolicy(_ZeroModel(7), algorithm="sac", residual=False, scale=0.2, env_kwargs={},
                         reference=reference)
    observation, _ = env.reset(seed=5)
    assert isinstance(residual, Diagnosed) and residual.diagnostics() == {}
    action, _ = residual.predict(observation)
    _same(residual.diagnostics(), reference.diagnostics())
    assert np.all(residual.diagnostics()["u_m"] == 0.0)  # the ablation's own terms, forwarded
    np.testing.assert_array_equal(action, reference.predict(observation)[0])  # a zero residual is a_ref
    pure.predict(observation)
    assert pure.diagnostics() == {}


def test_run_episode_traces_what_the_policy_reported(env) -> None:
    policy = ReferencePolicy.from_env(env)
    reported = []

    class Recording:
        def predict(self, *args, **kwargs):
            out = policy.predict(*args, **kwargs)
            reported.append(dict(policy.diagnostics()))
            return out

        def diagnostics(self):
            return policy.diagnostics()

    record, trace, _ = run_episode(env, Recording(), seed=6, record_trace=True)
    assert record["steps"] == len(reported) == len(trace["phi"]) - 1
    np.testing.assert_array_equal(trace["phi"][:-1], [d["phi"] for d in reported])
    np.testing.assert_array_equal(trace["y_a"][:-1], [d["y_a"] for d in reported])
    assert math.isnan(trace["phi"][-1]) and math.isnan(trace["y_a"][-1])
    # and the saved residual policy's trace is its reference's
    saved = TrainedPolicy(_ZeroModel(7), algorithm="sac", residual=True, scale=0.2, env_kwargs={},
                          reference=ReferencePolicy.from_env(env))
    _, saved_trace, _ = run_episode(env, saved, seed=6, record_trace=True)
    np.testing.assert_array_equal(saved_trace["phi"], trace["phi"])
    _, silent_trace, _ = run_episode(env, _Silent(), seed=6, record_trace=True)
    assert "phi" not in silent_trace and "y_a" not in silent_trace
