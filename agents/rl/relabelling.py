"""HER for the residual's MDP: each relabelled goal gets the reference action and the residual it implies.

Plain HER (Andrychowicz et al. 2017) relabels ``desired_goal`` but keeps the stored
``reference_action`` and residual, which were computed for the original goal: in the residual's
MDP (observation incl. a_ref(s, g), action a_res) such a sample belongs to another problem. For a
relabelled goal g', :class:`ReferenceRelabellingHerBuffer` rebuilds the transition the residual
agent would have seen had g' been its goal:

* ``reference_action`` of the observation and of the next observation: a_ref(s, g') and
  a_ref(s', g'), from the reference policy of the first training env (the wrapper's
  :meth:`agents.rl.residual.ResidualActionWrapper.reference_actions`, which is memoryless);
* the stored action: the residual that gives the same applied action a (stored in ``info``,
  ``applied_action``) under g', a_res' = (a - a_ref(s, g')) / (scale * gate(s, g')), clipped to
  [-1, 1] (a sample whose a lies outside that reach is clipped, i.e. approximated; where the goal
  gate is 0 the residual has no effect and is set to 0);
* the reward: ``compute_reward`` as in SB3's HER (it needs ``copy_info_dict=True``).

The cost is two reference evaluations per relabelled sample and gradient step.
"""

from __future__ import annotations

import copy

import numpy as np
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from agents.rl.residual import APPLIED_ACTION_KEY, REFERENCE_KEY, goal_gate

__all__ = ["ReferenceRelabellingHerBuffer"]


class ReferenceRelabellingHerBuffer(HerReplayBuffer):
    """SB3's HerReplayBuffer that recomputes ``reference_action`` and the residual for every relabelled goal."""

    def __init__(self, *args, **kwargs) -> None:
        if not kwargs.get("copy_info_dict", False):
            raise ValueError("copy_info_dict must be True: the applied action and the event flags travel in info")
        super().__init__(*args, **kwargs)

    def _get_virtual_samples(self, batch_indices: np.ndarray, env_indices: np.ndarray,
                             env: VecNormalize | None = None) -> DictReplayBufferSamples:
        """Returns relabelled samples of the residual's MDP for the goals HER draws (see the module)."""
        obs = {key: values[batch_indices, env_indices, :] for key, values in self.observations.items()}
        next_obs = {key: values[batch_indices, env_indices, :] for key, values in self.next_observations.items()}
        infos = copy.deepcopy(self.infos[batch_indices, env_indices])
        goals = self._sample_goals(batch_indices, env_indices)
        obs["desired_goal"] = goals
        next_obs["desired_goal"] = goals
        a_ref = self.env.env_method("reference_actions", obs, indices=[0])[0]
        obs[REFERENCE_KEY] = a_ref.astype(np.float32)
        next_obs[REFERENCE_KEY] = self.env.env_method("reference_actions", next_obs, indices=[0])[0].astype(np.float32)
        scale = float(self.env.get_attr("scale", indices=[0])[0])
        reach = scale * goal_gate(obs, float(self.env.get_attr("goal_gate_radius", indices=[0])[0]))
        applied = np.stack([np.asarray(info[APPLIED_ACTION_KEY], dtype=np.float32) for info in infos])
        residual = (applied - obs[REFERENCE_KEY]) / np.maximum(reach, 1e-12)
        actions = np.where(reach > 1e-9, np.clip(residual, -1.0, 1.0), 0.0).astype(np.float32)
        rewards = self.env.env_method("compute_reward", next_obs["achieved_goal"], goals, infos, indices=[0])[0]
        rewards = np.asarray(rewards, dtype=np.float32)
        obs = self._normalize_obs(obs, env)
        next_obs = self._normalize_obs(next_obs, env)
        return DictReplayBufferSamples(
            observations={key: self.to_torch(value) for key, value in obs.items()},
            actions=self.to_torch(actions),
            next_observations={key: self.to_torch(value) for key, value in next_obs.items()},
            dones=self.to_torch(self.dones[batch_indices, env_indices]
                                * (1 - self.timeouts[batch_indices, env_indices])).reshape(-1, 1),
            rewards=self.to_torch(self._normalize_reward(rewards.reshape(-1, 1), env)),
        )
