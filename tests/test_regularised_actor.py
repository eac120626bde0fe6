"""The regularised actor loss (agents.rl.regularised_actor) and the LayerNorm critics (agents.rl.critics)."""

from __future__ import annotations

import copy
import functools

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.env_util import make_vec_env

from agents.rl.critics import LayerNormContinuousCritic
from agents.rl.loading import make_env_id
from agents.rl.regularised_actor import regularised_actor_loss
from agents.training.sb3 import SACHyperparameters, TD3Hyperparameters, learner_env, make_model

STEPS = 20


def _venv():
    wrapper = functools.partial(learner_env, residual=True, scale=0.5, observation="flat")
    return make_vec_env(make_env_id(), n_envs=1, seed=0, env_kwargs={"max_episode_steps": STEPS}, wrapper_class=wrapper)


def _tiny(cls, **overrides):
    settings = dict(net_arch=(32, 32), buffer_size=500, batch_size=16, learning_starts=60, critic_burn_in_until=60,
                    train_freq=1, gradient_steps=1)
    return cls(**{**settings, **overrides})


# ---------------------------------------------------------------------------------------------- the loss
def test_l2_term_gradient_is_two_w_a_over_n_and_normalisation_divides_the_q_term():
    th.manual_seed(0)
    policy_loss = th.randn(8, 1, requires_grad=True)
    q = th.randn(8, 1) * 5.0
    residual = th.randn(8, 3, requires_grad=True)
    loss = regularised_actor_loss(policy_loss, q, residual, l2_weight=0.7, q_normalised=False)
    loss.backward()
    th.testing.assert_close(residual.grad, 2 * 0.7 * residual.detach() / residual.numel())
    th.testing.assert_close(policy_loss.grad, th.full((8, 1), 1 / 8))
    policy_loss.grad = residual.grad = None
    loss = regularised_actor_loss(policy_loss, q, residual, l2_weight=0.0, q_normalised=True)
    loss.backward()
    th.testing.assert_close(policy_loss.grad, th.full((8, 1), 1 / 8) / q.abs().mean())
    assert residual.grad is None  # no L2 term at w = 0
    th.testing.assert_close(loss, policy_loss.detach().mean() / q.abs().mean())


# ---------------------------------------------------------------------------------------------- SB3's step at w = 0
def _trained_pair(cls_hp, base, gradient_steps=2, **overrides):
    """Returns (ours, SB3's) parameters after the same gradient steps from the same state on the same batches
    (the L2 weight 0 unless ``overrides`` set it)."""
    venv = _venv()
    try:
        model = make_model(cls_hp.algorithm, venv, _tiny(cls_hp, **{"actor_l2_weight": 0.0, **overrides}),
                           residual=True, seed=0)
        model.learn(80)  # fills the buffer and leaves the burn-in (num_timesteps >= critic_burn_in_until)
        # give the actor a non-zero last layer, so that its residual and the L2 term are not 0
        with th.no_grad():
            for p in model.actor.parameters():
                p.add_(0.05 * th.randn_like(p))
        start = copy.deepcopy({"policy": model.policy.state_dict(),
                               "actor_opt": model.actor.optimizer.state_dict(),
                               "critic_opt": model.critic.optimizer.state_dict(),
                               "ent": getattr(model, "log_ent_coef", None),
                               "ent_opt": (model.ent_coef_optimizer.state_dict()
                                           if getattr(model, "ent_coef_optimizer", None) is not None else None),
                               "n_updates": model._n_updates})
        results = []
        for train in (type(model).train, base.train):
            state = copy.deepcopy(start)  # an optimizer loads the tensors it is given and then steps them in place
            model.policy.load_state_dict(state["policy"])
            model.actor.optimizer.load_state_dict(state["actor_opt"])
            model.critic.optimizer.load_state_dict(state["critic_opt"])
            model._n_updates = state["n_updates"]
            if state["ent"] is not None:
                with th.no_grad():
                    model.log_ent_coef.copy_(state["ent"])
                model.ent_coef_optimizer.load_state_dict(state["ent_opt"])
            np.random.seed(3)
            th.manual_seed(3)
            train(model, gradient_steps=gradient_steps, batch_size=16)
            results.append({k: v.clone() for k, v in model.policy.state_dict().items()})
            with th.no_grad():
                observations = th.as_tensor(model.replay_buffer.observations[:80, 0])
                residual = model.actor(observations, deterministic=True) if isinstance(model, SAC) else \
                    model.actor(observations)
                results[-1]["residual_sq"] = residual.pow(2).mean()
        return results
    finally:
        venv.close()


@pytest.mark.parametrize("cls_hp, base", [(SACHyperparameters, SAC), (TD3Hyperparameters, TD3)])
def test_with_weight_zero_the_step_is_sb3s_bit_for_bit(cls_hp, base):
    ours, sb3 = _trained_pair(cls_hp, base)
    assert ours.keys() == sb3.keys() and float(ours["residual_sq"]) > 0
    for key in ours:
        assert th.equal(ours[key], sb3[key]), key


def test_with_a_weight_the_actor_moves_differently_and_towards_zero():
    ours, sb3 = _trained_pair(SACHyperparameters, SAC, gradient_steps=1, actor_l2_weight=50.0)
    mu = [k for k in ours if k.startswith("actor.mu.")]
    assert any(not th.equal(ours[k], sb3[k]) for k in mu)
    critic = [k for k in ours if k.startswith("critic.")]
    assert all(th.equal(ours[k], sb3[k]) for k in critic)  # one step: the critics are updated before the actor
    assert ours["residual_sq"] < sb3["residual_sq"]


# ---------------------------------------------------------------------------------------------- LayerNorm critics
def test_layer_norm_critic_has_a_layer_norm_per_hidden_layer_and_loads_back(tmp_path):
    venv = _venv()
    try:
        model = make_model("sac", venv, _tiny(SACHyperparameters, critic_layer_norm=True), residual=True, seed=0)
        assert isinstance(model.critic, LayerNormContinuousCritic)
        assert isinstance(model.critic_target, LayerNormContinuousCritic)
        for net in model.critic.q_networks:
            assert [type(m).__name__ for m in net] == ["Linear", "LayerNorm", "ReLU", "Linear", "LayerNorm", "ReLU",
                                                       "Linear"]
        assert all(p in {id(q) for q in model.critic.parameters()} for p in map(id, model.critic.qf0.parameters()))
        model.learn(70)
        model.save(tmp_path / "m.zip")
        loaded = SAC.load(tmp_path / "m.zip", custom_objects={"buffer_size": 1, "replay_buffer_class": None,
                                                             "replay_buffer_kwargs": {}})
        assert isinstance(loaded.critic, LayerNormContinuousCritic)
        obs = th.as_tensor(venv.reset())
        a = th.zeros((1, 7))
        th.testing.assert_close(loaded.critic(obs, a)[0], model.critic(obs, a)[0])
    finally:
        venv.close()
