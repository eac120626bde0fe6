"""Critics with LayerNorm after every hidden layer, as SB3 policy classes for SAC and TD3.

Each Q network is Linear -> LayerNorm -> activation per hidden layer, then a Linear to one value
(Ba et al. 2016's LayerNorm; in off-policy critics: RLPD, Ball et al. 2023, and ResFiT, Ankile et
al. 2025, whose ablation credits it with keeping Q bounded off the data). SB3's
:class:`~stable_baselines3.common.policies.ContinuousCritic` is kept otherwise: ``n_critics`` heads,
the targets' and the actor's min over two heads, its feature extractor. The actor is SB3's.

:func:`policy_class` is the one place that picks the class: SB3's own policy string without
LayerNorm, else one of the four classes here (flat or Dict observation, SAC or TD3). The class is
saved by reference in the model's zip, so a saved model loads with ``SAC.load`` / ``TD3.load``.
"""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.sac.policies import MultiInputPolicy as SACMultiInputPolicy
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import MultiInputPolicy as TD3MultiInputPolicy
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

__all__ = ["LayerNormContinuousCritic", "LayerNormSACPolicy", "LayerNormMultiInputSACPolicy", "LayerNormTD3Policy",
           "LayerNormMultiInputTD3Policy", "policy_class", "layer_norm_mlp"]


def layer_norm_mlp(input_dim: int, net_arch: list[int], activation_fn: type[nn.Module]) -> nn.Sequential:
    """Returns Linear -> LayerNorm -> activation for each width of ``net_arch``, then Linear(-> 1)."""
    layers: list[nn.Module] = []
    width = input_dim
    for hidden in net_arch:
        layers += [nn.Linear(width, hidden), nn.LayerNorm(hidden), activation_fn()]
        width = hidden
    layers.append(nn.Linear(width, 1))
    return nn.Sequential(*layers)


class LayerNormContinuousCritic(ContinuousCritic):
    """SB3's ContinuousCritic with :func:`layer_norm_mlp` Q networks (same heads, names and forward)."""

    def __init__(self, observation_space: Any, action_space: Any, net_arch: list[int], features_extractor: Any,
                 features_dim: int, activation_fn: type[nn.Module] = nn.ReLU, **kwargs: Any) -> None:
        super().__init__(observation_space, action_space, net_arch, features_extractor, features_dim,
                         activation_fn=activation_fn, **kwargs)
        input_dim = features_dim + get_action_dim(self.action_space)
        self.q_networks = []
        for idx in range(self.n_critics):
            q_net = layer_norm_mlp(input_dim, list(net_arch), activation_fn)
            self.add_module(f"qf{idx}", q_net)  # replaces SB3's module of the same name
            self.q_networks.append(q_net)


class _LayerNormCritic:
    """Policy mixin: the critic (and its target) is a :class:`LayerNormContinuousCritic`."""

    def make_critic(self, features_extractor: Any = None) -> ContinuousCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LayerNormContinuousCritic(**critic_kwargs).to(self.device)


class LayerNormSACPolicy(_LayerNormCritic, SACPolicy):
    """SAC's MlpPolicy with LayerNorm critics."""


class LayerNormMultiInputSACPolicy(_LayerNormCritic, SACMultiInputPolicy):
    """SAC's MultiInputPolicy (Dict observation) with LayerNorm critics."""


class LayerNormTD3Policy(_LayerNormCritic, TD3Policy):
    """TD3's MlpPolicy with LayerNorm critics."""


class LayerNormMultiInputTD3Policy(_LayerNormCritic, TD3MultiInputPolicy):
    """TD3's MultiInputPolicy (Dict observation) with LayerNorm critics."""


_LAYER_NORM = {("sac", True): LayerNormSACPolicy, ("sac", False): LayerNormMultiInputSACPolicy,
               ("td3", True): LayerNormTD3Policy, ("td3", False): LayerNormMultiInputTD3Policy}


def policy_class(algorithm: str, flat: bool, critic_layer_norm: bool) -> str | type:
    """Returns the SB3 policy of an off-policy run: SB3's name, or the LayerNorm-critic class."""
    if not critic_layer_norm:
        return "MlpPolicy" if flat else "MultiInputPolicy"
    try:
        return _LAYER_NORM[(algorithm, flat)]
    except KeyError:
        raise ValueError(f"critic_layer_norm applies to sac and td3, got {algorithm!r}") from None
