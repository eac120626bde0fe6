"""SAC and TD3 gradient steps whose actor loss holds the residual near 0: an L2 (behaviour-cloning) term.

A residual agent's actor that leaves the actions the critic was trained on climbs into the critic's
errors (docs/residual-levers.md). The published remedy is a term in the actor loss that pulls the
actor's deterministic action towards the base policy's, which for a residual is a_res = 0:

    L_actor = L_SB3 / s + w * mean(a_res(s)^2),

where L_SB3 is SB3's own actor loss (SAC: ent_coef * log pi(a|s) - min_j Q_j(s, a), a ~ pi;
TD3: -Q_1(s, mu(s))), a_res(s) the deterministic residual (SAC: tanh of the Gaussian's mean;
TD3: mu(s)), the mean over the batch and the action's dimensions, w = ``actor_l2_weight`` and

* s = 1: the plain L2 penalty of Residual Policy Learning (Silver et al. 2018; its code uses w = 1);
* s = mean |Q| over the batch, detached (``actor_q_normalised``): TD3+BC's normalisation (Fujimoto
  and Gu 2021, lambda = alpha / mean|Q| with alpha = 2.5, i.e. w = 1 / alpha = 0.4), which makes w
  independent of the scale of the returns.

With w = 0 and s = 1 the step is SB3's, update for update (the same operations in the same order, so the
same random draws; tests/test_regularised_actor.py checks it bit for bit on a fixed batch). SAC's
deterministic residual assumes ``use_sde=False`` (the residual runs' setting).

The critics' updates are SB3's (clipped double Q, SAC's entropy term, n-step discounts); only the
actor's loss differs. The two classes here are mixins placed before SB3's class
(:class:`agents.rl.algorithms.ResidualSAC`); their settings are attributes saved with the model.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import torch as th
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

__all__ = ["regularised_actor_loss", "RegularisedSACStep", "RegularisedTD3Step"]


def regularised_actor_loss(policy_loss: th.Tensor, q_values: th.Tensor, residual: th.Tensor, l2_weight: float,
                           q_normalised: bool) -> th.Tensor:
    """Returns mean(policy_loss) / s + l2_weight * mean(residual^2) (s = mean |q_values|, detached, or 1; module)."""
    loss = policy_loss.mean()
    if q_normalised:
        loss = loss / q_values.abs().mean().detach().clamp_min(1e-6)
    if l2_weight > 0.0:
        loss = loss + l2_weight * residual.pow(2).mean()
    return loss


class _ActorLoss:
    """The settings of the actor's loss (attributes, saved with the model)."""

    actor_l2_weight: float = 0.0
    actor_q_normalised: bool = False

    def configure_actor_loss(self, *, l2_weight: float, q_normalised: bool) -> None:
        """Sets w and the normalisation (validated by the hyperparameter dataclass)."""
        self.actor_l2_weight = float(l2_weight)
        self.actor_q_normalised = bool(q_normalised)

    def _actor_loss(self, policy_loss: th.Tensor, q_values: th.Tensor, residual: th.Tensor,
                    logs: dict[str, list[float]]) -> th.Tensor:
        logs["actor_residual_sq"].append(float(residual.detach().pow(2).mean()))
        return regularised_actor_loss(policy_loss, q_values, residual, self.actor_l2_weight, self.actor_q_normalised)

    def _record(self, logs: dict[str, list[float]]) -> None:
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logs.items():
            if values:
                self.logger.record(f"train/{key}", float(np.mean(values)))


class RegularisedSACStep(_ActorLoss):
    """SAC's gradient step with the regularised actor loss of :mod:`agents.rl.regularised_actor`."""

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        logs: dict[str, list[float]] = defaultdict(list)
        for step in range(gradient_steps):
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = batch.discounts if batch.discounts is not None else self.gamma
            if self.use_sde:
                self.actor.reset_noise()
            mean_actions, log_std, kwargs = self.actor.get_action_dist_params(batch.observations)
            actions_pi, log_prob = self.actor.action_dist.log_prob_from_params(mean_actions, log_std, **kwargs)
            log_prob = log_prob.reshape(-1, 1)
            ent_coef = self._entropy_coefficient_step(log_prob, logs)

            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(batch.next_observations)
                next_q = th.cat(self.critic_target(batch.next_observations, next_actions), dim=1).min(
                    dim=1, keepdim=True)[0]
                next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
                target_q = batch.rewards + (1 - batch.dones) * discounts * next_q
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in self.critic(batch.observations, batch.actions))
            logs["critic_loss"].append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            q_pi = th.cat(self.critic(batch.observations, actions_pi), dim=1).min(dim=1, keepdim=True)[0]
            actor_loss = self._actor_loss(ent_coef * log_prob - q_pi, q_pi, th.tanh(mean_actions), logs)
            logs["actor_loss"].append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps
        self._record(logs)

    def _entropy_coefficient_step(self, log_prob: th.Tensor, logs: dict[str, list[float]]) -> th.Tensor:
        """Returns the entropy coefficient of this step, after SB3's update of it (when it is learnt)."""
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            logs["ent_coef"].append(self.ent_coef_tensor.item())
            return self.ent_coef_tensor
        ent_coef = th.exp(self.log_ent_coef.detach())
        loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
        logs["ent_coef_loss"].append(loss.item())
        logs["ent_coef"].append(ent_coef.item())
        self.ent_coef_optimizer.zero_grad()
        loss.backward()
        self.ent_coef_optimizer.step()
        return ent_coef


class RegularisedTD3Step(_ActorLoss):
    """TD3's gradient step with the regularised actor loss of :mod:`agents.rl.regularised_actor` (TD3+BC's form)."""

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        logs: dict[str, list[float]] = defaultdict(list)
        for _ in range(gradient_steps):
            self._n_updates += 1
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = batch.discounts if batch.discounts is not None else self.gamma
            with th.no_grad():
                noise = batch.actions.clone().data.normal_(0, self.target_policy_noise).clamp(
                    -self.target_noise_clip, self.target_noise_clip)
                next_actions = (self.actor_target(batch.next_observations) + noise).clamp(-1, 1)
                next_q = th.cat(self.critic_target(batch.next_observations, next_actions), dim=1).min(
                    dim=1, keepdim=True)[0]
                target_q = batch.rewards + (1 - batch.dones) * discounts * next_q
            critic_loss = sum(F.mse_loss(q, target_q) for q in self.critic(batch.observations, batch.actions))
            logs["critic_loss"].append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            if self._n_updates % self.policy_delay == 0:
                residual = self.actor(batch.observations)
                q_pi = self.critic.q1_forward(batch.observations, residual)
                actor_loss = self._actor_loss(-q_pi, q_pi, residual, logs)
                logs["actor_loss"].append(actor_loss.item())
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
                polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
                polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)
        self._record(logs)
