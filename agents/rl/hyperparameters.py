"""The hyperparameters of the learned policies: one frozen dataclass per algorithm, the registry of algorithms.

Each dataclass starts from rl-baselines3-zoo's values for the closest reach tasks (cited in its
docstring; deviations are named there) and validates its fields in ``__post_init__``. The
dataclasses are the registry: :data:`HYPERPARAMETERS` maps each algorithm name to its dataclass,
which names its SB3 class and its residual class (:mod:`agents.rl.algorithms`); no string switch
elsewhere. :func:`pure_rl_hyperparameters` gives the pure-RL start.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import NormalActionNoise

from agents.rl.algorithms import ResidualSAC, ResidualTD3
from agents.rl.observation import OBSERVATION_MODES
from nav_gym.validation import fraction, non_negative, non_negative_int, number, positive, positive_int

__all__ = ["HYPERPARAMETERS", "ALGORITHMS", "SACHyperparameters", "TD3Hyperparameters", "PPOHyperparameters",
           "Hyperparameters", "PURE_RL_DEFAULTS", "pure_rl_hyperparameters", "algorithm_class"]


def _check_net_arch(value: tuple[int, ...]) -> None:
    if not value or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value):
        raise ValueError(f"net_arch must be a non-empty tuple of layer widths >= 1, got {value!r}")


@dataclasses.dataclass(frozen=True)
class _OffPolicyHyperparameters:
    """The settings SAC and TD3 share; the defaults are the residual run's (see the subclasses).

    The start follows :mod:`agents.rl.algorithms` (reference warm-up for ``learning_starts`` env
    steps, then critic-only updates until ``critic_burn_in_until``); the observation is flat
    (:mod:`agents.rl.observation`) with ``n_step_return``-step returns and no HER, whose relabelled goals
    would not match the stored ``reference_action``. ``observation="goal_dict"`` with ``her=True``
    is the alternative (HER, with ``reference_action`` recomputed for each relabelled goal in
    residual runs, :mod:`agents.rl.relabelling`). One gradient step every ``train_freq`` = 4 env steps
    (an update-to-data ratio of 1/4, Policy Decorator's, Yuan et al. 2025; Silver et al. 2018 use
    0.02-0.1) is what holds a 1e5-step run to about 15 minutes of one core (docs/benchmarks.md, "The
    learner's throughput"): a (256, 256) SAC gradient step at batch 256 costs about 17 ms on one core.
    """

    learning_rate: float = 3e-4
    actor_learning_rate_factor: float = 0.02
    """Residual runs: the actor's learning rate is this times ``learning_rate`` (1: SB3's single rate). 0.02 (6e-6,
    ResFiT's range) with ``actor_l2_weight`` 1: at 0.1 without the L2 term the residual left the burn-in data within
    5,000 steps of the release and the curve fell 12-16 points below the reference (docs/residual-levers.md)."""
    buffer_size: int = 300_000
    learning_starts: int = 5_000
    """Warm-up env steps: reference data (``warmup_*``), no gradient steps."""
    batch_size: int = 256
    tau: float = 0.005
    gamma: float = 0.99
    """0.99: an episode lasts up to 250 steps, and a success bonus 100 steps away keeps 37 % of its value (8e-3 at 0.95)."""
    train_freq: int = 4
    gradient_steps: int = 1
    net_arch: tuple[int, ...] = (256, 256)
    observation: str = "flat"
    """``flat`` (n-step returns, no HER) or ``goal_dict`` (the env's Dict; HER if ``her``)."""
    n_step_return: int = 3
    """n of the n-step returns (SB3's ``n_steps``, its NStepReplayBuffer); flat observation only."""
    her: bool = False
    her_n_sampled_goal: int = 4
    her_goal_selection_strategy: str = "future"
    warmup_zero_fraction: float = 0.5
    """Fraction of warm-up episodes whose residual is exactly 0 (the others get Gaussian noise)."""
    warmup_noise_std: float = 0.1
    """Std of the Gaussian warm-up residual (in residual units: scale * this on the env action)."""
    critic_burn_in_until: int = 15_000
    """Env steps until which only the critics learn (>= learning_starts; = learning_starts: no burn-in)."""
    reference_batch_share: float = 0.0
    """Residual runs: this share of every batch is drawn from the reference's own transitions (a stored residual of
    exactly 0; agents.rl.batch_shares); 0: SB3's uniform batches. Flat observation, one training env."""
    demonstration_batch_share: float = 0.0
    """Residual runs with oracle demonstrations: this share of every batch is drawn from the demonstrations' transitions
    (agents.rl.batch_shares); 0: they are drawn as uniformly as every other row. Flat observation, one training env."""
    progressive_exploration_steps: int = 0
    """Residual runs: for this many env steps after ``learning_starts`` the residual the learner explores with is on
    with probability (t - learning_starts) / H at each step and exactly 0 otherwise (the reference's action; Policy
    Decorator's progressive exploration, Yuan et al. 2025), then always (agents.rl.algorithms); 0: always on."""
    release_critic_corr: float | None = None
    """Residual runs: after the burn-in the actor stays frozen until a curve point (the periodic evaluation on the
    validation seeds, played by the still frozen policy: the reference) measures a correlation of the critic's
    Q(s_t, a_t) with the Monte-Carlo return from t at or above this, then for good (agents.rl.algorithms); None:
    released at ``critic_burn_in_until``."""
    normalize_reward: bool = False
    """VecNormalize's reward scaling: off, so the success bonus and penalties keep their scale."""
    actor_l2_weight: float = 1.0
    """Residual runs: weight w of mean(a_res^2) in the actor's loss (agents.rl.regularised_actor; 0: SB3's loss);
    1, Residual Policy Learning's value, holds the residual inside the burn-in data (docs/residual-levers.md)."""
    actor_q_normalised: bool = False
    """Residual runs: divide SB3's actor loss by mean |Q| of the batch (TD3+BC; then w = 1 / alpha, 0.4 for 2.5)."""
    critic_layer_norm: bool = False
    """LayerNorm after every hidden layer of the critics (agents.rl.critics)."""

    off_policy: ClassVar[bool] = True
    """Replay-buffer learner: SB3's off-policy arguments apply, and a saved model loads without its buffer."""
    pure_rl_overrides: ClassVar[dict[str, Any]] = {}
    """Fields a pure-RL run sets besides :data:`PURE_RL_DEFAULTS` (SB3's own start for this algorithm)."""

    def __post_init__(self) -> None:
        _common_off_policy_checks(self)

    def algorithm_kwargs(self, action_dim: int) -> dict[str, Any]:
        """Returns the constructor arguments of this algorithm's SB3 class beyond the shared off-policy ones; none by default."""
        return {}

    def initialise(self, model: BaseAlgorithm) -> None:
        """Sets what the SB3 constructor cannot (a layer's initial weights); nothing by default."""


@dataclasses.dataclass(frozen=True)
class SACHyperparameters(_OffPolicyHyperparameters):
    """SAC (Haarnoja et al. 2018) settings of a residual run.

    Started from rl-baselines3-zoo ``hyperparams/sac.yml`` ``FetchReach-v1`` (batch_size 256,
    ent_coef "auto", HER "future" 4). Deviations, each for the residual's start
    (docs/residual-rl.md, "The start"): learning_rate 3e-4 (SB3's default; the zoo's 1e-3 moved the actor
    at once), gamma 0.99, flat observation with 3-step returns instead of HER, reference
    warm-up and critic burn-in (:mod:`agents.rl.algorithms`), a small initial spread
    (``log_std_init``) and entropy coefficient (``ent_coef="auto_0.01"``), one gradient step
    per four env steps; ``buffer_size`` 300k (the zoo's PyBullet value); ``net_arch`` (256, 256).
    """

    ent_coef: str = "auto_0.01"
    """"auto_<init>" learns the coefficient from <init> (SB3 starts "auto" at 1.0); a number fixes it."""
    log_std_init: float | None = -2.3
    """Initial log std of the actor's pre-tanh Gaussian (its log_std layer: weights 0, bias this; e^-2.3 = 0.1);
    None keeps PyTorch's default init (a spread of about 1)."""

    algorithm: ClassVar[str] = "sac"
    sb3_class: ClassVar[type] = SAC
    residual_class: ClassVar[type] = ResidualSAC
    pure_rl_overrides: ClassVar[dict[str, Any]] = {"log_std_init": None, "ent_coef": "auto"}

    def algorithm_kwargs(self, action_dim: int) -> dict[str, Any]:
        return {"ent_coef": self.ent_coef}

    def initialise(self, model: BaseAlgorithm) -> None:
        """Starts the actor's log std layer at ``log_std_init`` (weights 0, bias the value): a spread e^log_std_init."""
        if self.log_std_init is not None:
            with th.no_grad():
                model.actor.log_std.weight.zero_()
                model.actor.log_std.bias.fill_(self.log_std_init)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (self.ent_coef == "auto" or (self.ent_coef.startswith("auto_") and _is_float(self.ent_coef[5:])
                                            and float(self.ent_coef[5:]) > 0) or _is_float(self.ent_coef)):
            raise ValueError(f"ent_coef must be 'auto', 'auto_<init > 0>' or a number, got {self.ent_coef!r}")
        if self.log_std_init is not None and not (isinstance(self.log_std_init, (int, float))
                                                  and -20.0 <= self.log_std_init <= 2.0):
            raise ValueError(f"log_std_init must be None or in [-20, 2] (SB3's clamp of log std), got {self.log_std_init!r}")


@dataclasses.dataclass(frozen=True)
class TD3Hyperparameters(_OffPolicyHyperparameters):
    """TD3 (Fujimoto et al. 2018) settings of a residual run.

    From rl-baselines3-zoo ``hyperparams/her.yml``'s TD3 ``FetchReach`` block (batch_size 256)
    and ``td3.yml``'s PyBullet entries (Gaussian action noise of std 0.1, the same spread as SAC's
    initial one here); policy_delay, target noise and its clip are SB3's (= the paper's) defaults.
    The same deviations as :class:`SACHyperparameters` for the start. The noise is added to the
    residual, so its effect on the applied action is ``scale * action_noise_std``.
    """

    policy_delay: int = 2
    target_policy_noise: float = 0.2
    target_noise_clip: float = 0.5
    action_noise_std: float = 0.1

    algorithm: ClassVar[str] = "td3"
    sb3_class: ClassVar[type] = TD3
    residual_class: ClassVar[type] = ResidualTD3

    def algorithm_kwargs(self, action_dim: int) -> dict[str, Any]:
        noise = (NormalActionNoise(np.zeros(action_dim), self.action_noise_std * np.ones(action_dim))
                 if self.action_noise_std > 0 else None)
        return {"action_noise": noise, "policy_delay": self.policy_delay,
                "target_policy_noise": self.target_policy_noise, "target_noise_clip": self.target_noise_clip}

    def __post_init__(self) -> None:
        super().__post_init__()
        positive_int("policy_delay", self.policy_delay)
        for name in ("target_policy_noise", "target_noise_clip", "action_noise_std"):
            non_negative(name, getattr(self, name))


PURE_RL_DEFAULTS: dict[str, Any] = {"learning_starts": 1000, "warmup_zero_fraction": 0.0, "critic_burn_in_until": 0,
                                     "actor_learning_rate_factor": 1.0, "actor_l2_weight": 0.0,
                                     "actor_q_normalised": False}
"""Overrides of the residual defaults for pure RL (no reference to start from): SB3's uniform
warm-up (the residual warm-up does not apply), no burn-in, and for SAC SB3's initial spread and
entropy coefficient (``log_std_init=None``, ``ent_coef="auto"``)."""


def pure_rl_hyperparameters(algorithm: str, **overrides: Any) -> Any:
    """Returns the hyperparameters of a pure-RL run of ``algorithm`` (:data:`PURE_RL_DEFAULTS`, then ``overrides``)."""
    cls = HYPERPARAMETERS[algorithm]
    fields = {f.name for f in dataclasses.fields(cls)}
    base = {k: v for k, v in PURE_RL_DEFAULTS.items() if k in fields}
    return cls(**{**base, **cls.pure_rl_overrides, **overrides})


@dataclasses.dataclass(frozen=True)
class PPOHyperparameters:
    """PPO (Schulman et al. 2017) settings.

    The zoo has no PPO entry for FetchReach/PandaReach; these are its ``hyperparams/ppo.yml``
    ``ReacherBulletEnv-v0`` values (a PyBullet reach task): n_steps 512, batch_size 64, gamma
    0.99, gae_lambda 0.9, n_epochs 20, ent_coef 0, learning_rate 3e-5, clip_range 0.4 decayed
    linearly to 0 ("lin_0.4"), max_grad_norm 0.5, vf_coef 0.5, gSDE with sde_sample_freq 4,
    log_std_init -2.7, ortho_init False, ReLU, separate pi/vf nets of (256, 256), VecNormalize
    on observations and rewards. The zoo uses 8 envs; ``n_steps`` is per env.
    """

    learning_rate: float = 3e-5
    n_steps: int = 512
    batch_size: int = 64
    n_epochs: int = 20
    gamma: float = 0.99
    gae_lambda: float = 0.9
    clip_range: float = 0.4
    clip_range_linear: bool = True
    """Decay clip_range linearly to 0 over training (the zoo's "lin_0.4")."""
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    use_sde: bool = True
    sde_sample_freq: int = 4
    log_std_init: float = -2.7
    net_arch: tuple[int, ...] = (256, 256)
    normalize_reward: bool = True
    """VecNormalize's reward scaling (the zoo's ``normalize: true``)."""

    algorithm: ClassVar[str] = "ppo"
    sb3_class: ClassVar[type] = PPO
    residual_class: ClassVar[type] = PPO
    off_policy: ClassVar[bool] = False
    pure_rl_overrides: ClassVar[dict[str, Any]] = {}

    def __post_init__(self) -> None:
        for name in ("n_steps", "batch_size", "n_epochs"):
            positive_int(name, getattr(self, name))
        positive("learning_rate", self.learning_rate)
        fraction("gamma", self.gamma)
        fraction("gae_lambda", self.gae_lambda, open_at_zero=False)
        positive("clip_range", self.clip_range)
        _check_net_arch(self.net_arch)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _common_off_policy_checks(hp: Any) -> None:
    for name in ("buffer_size", "batch_size", "train_freq", "her_n_sampled_goal", "n_step_return"):
        positive_int(name, getattr(hp, name))
    for name in ("learning_starts", "critic_burn_in_until", "progressive_exploration_steps"):
        non_negative_int(name, getattr(hp, name))
    if hp.observation not in OBSERVATION_MODES:
        raise ValueError(f"observation must be one of {list(OBSERVATION_MODES)}, got {hp.observation!r}")
    if hp.her and hp.observation != "goal_dict":
        raise ValueError("her=True needs observation='goal_dict' (HER relabels the Dict's desired_goal)")
    if hp.n_step_return > 1 and hp.observation != "flat":
        raise ValueError(f"n_step_return must be 1 with observation={hp.observation!r} (SB3's n-step returns need a "
                         f"flat Box observation), got {hp.n_step_return}")
    fraction("warmup_zero_fraction", hp.warmup_zero_fraction, open_at_zero=False)
    fraction("actor_learning_rate_factor", hp.actor_learning_rate_factor)
    fraction("warmup_noise_std", hp.warmup_noise_std, open_at_zero=False)  # residual units
    number("actor_l2_weight", hp.actor_l2_weight, at_least=0, at_most=100)
    for name in ("reference_batch_share", "demonstration_batch_share"):
        fraction(name, getattr(hp, name), open_at_zero=False)
        if getattr(hp, name) and (hp.her or hp.observation != "flat"):
            raise ValueError(f"{name} needs the flat observation without HER (its buffer is SB3's n-step one)")
    if hp.reference_batch_share + hp.demonstration_batch_share > 1:
        raise ValueError(f"reference_batch_share + demonstration_batch_share must be <= 1, got "
                         f"{hp.reference_batch_share} + {hp.demonstration_batch_share}")
    if hp.release_critic_corr is not None:
        number("release_critic_corr", hp.release_critic_corr, at_least=-1, at_most=1)
    for name in ("actor_q_normalised", "critic_layer_norm"):
        if not isinstance(getattr(hp, name), bool):
            raise ValueError(f"{name} must be a bool, got {getattr(hp, name)!r}")
    if isinstance(hp.gradient_steps, bool) or not isinstance(hp.gradient_steps, int) or hp.gradient_steps == 0 \
            or hp.gradient_steps < -1:
        raise ValueError(f"gradient_steps must be an integer >= 1 or -1 (as many as env steps), got {hp.gradient_steps!r}")
    positive("learning_rate", hp.learning_rate)
    fraction("tau", hp.tau)
    fraction("gamma", hp.gamma)
    _check_net_arch(hp.net_arch)
    if hp.her_goal_selection_strategy not in ("future", "final", "episode"):
        raise ValueError("her_goal_selection_strategy must be one of ['future', 'final', 'episode'], got "
                         f"{hp.her_goal_selection_strategy!r}")


Hyperparameters = SACHyperparameters | TD3Hyperparameters | PPOHyperparameters

HYPERPARAMETERS: dict[str, type] = {hp.algorithm: hp for hp in (SACHyperparameters, TD3Hyperparameters,
                                                                 PPOHyperparameters)}
"""Hyperparameter dataclass of each algorithm name (the one registry of algorithms)."""

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {name: hp.sb3_class for name, hp in HYPERPARAMETERS.items()}
"""SB3 class of each algorithm name (pure RL, and loading for prediction)."""


def algorithm_class(algorithm: str, residual: bool) -> type[BaseAlgorithm]:
    """Returns the class that trains ``algorithm``: the residual variant (:mod:`agents.rl.algorithms`) or SB3's."""
    if algorithm not in HYPERPARAMETERS:
        raise ValueError(f"algorithm must be one of {sorted(HYPERPARAMETERS)}, got {algorithm!r}")
    hp = HYPERPARAMETERS[algorithm]
    return hp.residual_class if residual else hp.sb3_class
