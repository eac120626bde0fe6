"""Stable-Baselines3 agents for nav_gym: hyperparameters, model construction, zero-initialised residual, callbacks.

One frozen dataclass per algorithm holds its hyperparameters, starting from rl-baselines3-zoo's
values for the closest reach tasks (cited in each docstring; deviations are named there).
:func:`make_model` builds the model with ``MultiInputPolicy`` (the observation is a Dict);
:func:`zero_init_residual` zeroes the actor's last layer so that an untrained residual agent's
deterministic action is exactly 0, i.e. the combined action is exactly the reference's.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3 import PPO, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from torch import nn

__all__ = [
    "ALGORITHMS", "HYPERPARAMETERS", "SACHyperparameters", "TD3Hyperparameters", "PPOHyperparameters",
    "make_model", "zero_init_residual", "actor_output_layers", "ActorBurnInCallback", "EpisodeMetricsCallback",
    "SaveVecNormalizeCallback", "make_callbacks", "restore_eval_history", "make_vec_normalize",
]


def _check_positive_int(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


def _check_fraction(name: str, value: float, low_open: bool = True) -> None:
    if not isinstance(value, (int, float)) or not (0.0 < value <= 1.0 if low_open else 0.0 <= value <= 1.0):
        raise ValueError(f"{name} must be in {'(0, 1]' if low_open else '[0, 1]'}, got {value!r}")


def _check_net_arch(value: tuple[int, ...]) -> None:
    if not value or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value):
        raise ValueError(f"net_arch must be a non-empty tuple of layer widths >= 1, got {value!r}")


@dataclasses.dataclass(frozen=True)
class _OffPolicyHyperparameters:
    """The settings SAC and TD3 share (rl-baselines3-zoo's FetchReach values; see the subclasses)."""

    learning_rate: float = 1e-3
    buffer_size: int = 300_000
    learning_starts: int = 1000
    batch_size: int = 256
    tau: float = 0.005
    gamma: float = 0.95
    train_freq: int = 1
    gradient_steps: int = 1
    net_arch: tuple[int, ...] = (256, 256)
    her: bool = True
    her_n_sampled_goal: int = 4
    her_goal_selection_strategy: str = "future"
    normalize_reward: bool = False
    """VecNormalize's reward scaling: off, so the success bonus and penalties keep their scale."""

    def __post_init__(self) -> None:
        _common_off_policy_checks(self)


@dataclasses.dataclass(frozen=True)
class SACHyperparameters(_OffPolicyHyperparameters):
    """SAC (Haarnoja et al. 2018) settings.

    From rl-baselines3-zoo ``hyperparams/sac.yml`` ``FetchReach-v1`` (the same values as
    ``tqc.yml`` ``PandaReach-v1``): learning_rate 1e-3, batch_size 256, gamma 0.95, ent_coef
    "auto", learning_starts 1000, HER ("future", n_sampled_goal 4), VecNormalize on.
    Deviations: ``buffer_size`` 300k instead of 1e6 (our observation has about 290 floats, so
    obs + next_obs of 1e6 transitions would take 2.3 GB; 300k is the zoo's PyBullet value);
    ``net_arch`` (256, 256) instead of FetchReach's (64, 64), whose observation has 10 entries
    (the zoo's harder Fetch/Panda tasks use (512, 512, 512)); ``copy_info_dict=True`` for HER,
    so relabelled transitions keep the collision and boundary penalties (facts.md);
    the reward is not normalised (see ``normalize_reward``). SB3 acts uniformly at random for
    the first ``learning_starts`` steps, so these are random residuals around the reference.
    """

    ent_coef: str = "auto"

    algorithm: ClassVar[str] = "sac"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (self.ent_coef == "auto" or self.ent_coef.startswith("auto_") or _is_float(self.ent_coef)):
            raise ValueError(f"ent_coef must be 'auto', 'auto_<init>' or a number, got {self.ent_coef!r}")


@dataclasses.dataclass(frozen=True)
class TD3Hyperparameters(_OffPolicyHyperparameters):
    """TD3 (Fujimoto et al. 2018) settings.

    From rl-baselines3-zoo ``hyperparams/her.yml``'s TD3 ``FetchReach`` block: learning_rate
    1e-3, batch_size 256, gamma 0.95, learning_starts 1000, HER ("future", 4); Gaussian action
    noise of std 0.1 as in the zoo's ``td3.yml`` PyBullet entries; policy_delay, target noise and
    its clip are SB3's (= the paper's) defaults. The same deviations as :class:`SACHyperparameters`
    (buffer_size, net_arch, copy_info_dict). The noise is added to the residual, so its effect
    on the applied action is ``scale * action_noise_std``.
    """

    policy_delay: int = 2
    target_policy_noise: float = 0.2
    target_noise_clip: float = 0.5
    action_noise_std: float = 0.1

    algorithm: ClassVar[str] = "td3"

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_positive_int("policy_delay", self.policy_delay)
        for name in ("target_policy_noise", "target_noise_clip", "action_noise_std"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or value < 0:
                raise ValueError(f"{name} must be a number >= 0, got {value!r}")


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

    def __post_init__(self) -> None:
        for name in ("n_steps", "batch_size", "n_epochs"):
            _check_positive_int(name, getattr(self, name))
        _check_learning_rate(self.learning_rate)
        _check_fraction("gamma", self.gamma)
        _check_fraction("gae_lambda", self.gae_lambda, low_open=False)
        if not isinstance(self.clip_range, (int, float)) or self.clip_range <= 0:
            raise ValueError(f"clip_range must be > 0, got {self.clip_range!r}")
        _check_net_arch(self.net_arch)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _check_learning_rate(value: float) -> None:
    if not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise ValueError(f"learning_rate must be a finite number > 0, got {value!r}")


def _common_off_policy_checks(hp: Any) -> None:
    for name in ("buffer_size", "batch_size", "train_freq", "her_n_sampled_goal"):
        _check_positive_int(name, getattr(hp, name))
    if isinstance(hp.learning_starts, bool) or not isinstance(hp.learning_starts, int) or hp.learning_starts < 0:
        raise ValueError(f"learning_starts must be an integer >= 0, got {hp.learning_starts!r}")
    if isinstance(hp.gradient_steps, bool) or not isinstance(hp.gradient_steps, int) or hp.gradient_steps == 0 \
            or hp.gradient_steps < -1:
        raise ValueError(f"gradient_steps must be an integer >= 1 or -1 (as many as env steps), got {hp.gradient_steps!r}")
    _check_learning_rate(hp.learning_rate)
    _check_fraction("tau", hp.tau)
    _check_fraction("gamma", hp.gamma)
    _check_net_arch(hp.net_arch)
    if hp.her_goal_selection_strategy not in ("future", "final", "episode"):
        raise ValueError("her_goal_selection_strategy must be one of ['future', 'final', 'episode'], got "
                         f"{hp.her_goal_selection_strategy!r}")


Hyperparameters = SACHyperparameters | TD3Hyperparameters | PPOHyperparameters

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"sac": SAC, "td3": TD3, "ppo": PPO}
"""SB3 class of each algorithm name."""

HYPERPARAMETERS: dict[str, type] = {"sac": SACHyperparameters, "td3": TD3Hyperparameters, "ppo": PPOHyperparameters}
"""Hyperparameter dataclass of each algorithm name."""


class _LinearSchedule:
    """A picklable linear schedule: returns ``initial * progress_remaining`` (1 -> 0 over training)."""

    def __init__(self, initial: float) -> None:
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * progress_remaining

    def __repr__(self) -> str:
        return f"lin_{self.initial}"


def make_model(algorithm: str, env: VecEnv, hyperparameters: Hyperparameters | None = None, *,
               residual: bool = True, seed: int | None = None, tensorboard_log: str | None = None,
               verbose: int = 0, device: str = "cpu") -> BaseAlgorithm:
    """Returns a new SB3 model (``MultiInputPolicy``) for ``env``; a residual model starts at exactly 0.

    ``hyperparameters`` defaults to the algorithm's dataclass defaults; it must be the dataclass
    of ``algorithm``. With ``residual=True`` the actor's last layer is zeroed
    (:func:`zero_init_residual`).
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {sorted(ALGORITHMS)}, got {algorithm!r}")
    hp = hyperparameters if hyperparameters is not None else HYPERPARAMETERS[algorithm]()
    if not isinstance(hp, HYPERPARAMETERS[algorithm]):
        raise TypeError(f"hyperparameters for {algorithm} must be {HYPERPARAMETERS[algorithm].__name__}, "
                        f"got {type(hp).__name__}")
    common = dict(env=env, seed=seed, tensorboard_log=tensorboard_log, verbose=verbose, device=device)
    net_arch = list(hp.net_arch)
    if algorithm in ("sac", "td3"):
        off_policy = dict(learning_rate=hp.learning_rate, buffer_size=hp.buffer_size,
                          learning_starts=hp.learning_starts, batch_size=hp.batch_size, tau=hp.tau,
                          gamma=hp.gamma, train_freq=hp.train_freq, gradient_steps=hp.gradient_steps,
                          policy_kwargs=dict(net_arch=net_arch))
        if hp.her:
            off_policy.update(replay_buffer_class=HerReplayBuffer,
                              replay_buffer_kwargs=dict(n_sampled_goal=hp.her_n_sampled_goal,
                                                        goal_selection_strategy=hp.her_goal_selection_strategy,
                                                        copy_info_dict=True))
        if algorithm == "sac":
            model = SAC("MultiInputPolicy", ent_coef=hp.ent_coef, **off_policy, **common)
        else:
            n = env.action_space.shape[0]
            noise = (NormalActionNoise(np.zeros(n), hp.action_noise_std * np.ones(n))
                     if hp.action_noise_std > 0 else None)
            model = TD3("MultiInputPolicy", action_noise=noise, policy_delay=hp.policy_delay,
                        target_policy_noise=hp.target_policy_noise, target_noise_clip=hp.target_noise_clip,
                        **off_policy, **common)
    else:
        clip_range = _LinearSchedule(hp.clip_range) if hp.clip_range_linear else hp.clip_range
        policy_kwargs = dict(log_std_init=hp.log_std_init, ortho_init=False, activation_fn=nn.ReLU,
                             net_arch=dict(pi=net_arch, vf=list(net_arch)))
        model = PPO("MultiInputPolicy", learning_rate=hp.learning_rate, n_steps=hp.n_steps,
                    batch_size=hp.batch_size, n_epochs=hp.n_epochs, gamma=hp.gamma, gae_lambda=hp.gae_lambda,
                    clip_range=clip_range, ent_coef=hp.ent_coef, vf_coef=hp.vf_coef,
                    max_grad_norm=hp.max_grad_norm, use_sde=hp.use_sde, sde_sample_freq=hp.sde_sample_freq,
                    policy_kwargs=policy_kwargs, **common)
    if residual:
        zero_init_residual(model)
    return model


def _last_linear(module: nn.Module) -> nn.Linear:
    """Returns the last ``nn.Linear`` inside ``module`` (or ``module`` itself)."""
    if isinstance(module, nn.Linear):
        return module
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
    if not linears:
        raise TypeError(f"no nn.Linear in {module!r}")
    return linears[-1]


def actor_output_layers(model: BaseAlgorithm) -> list[nn.Linear]:
    """Returns the layer(s) whose output is the actor's mean action (SAC actor.mu, TD3 actor.mu[-2], PPO action_net)."""
    if isinstance(model, SAC):
        return [_last_linear(model.actor.mu)]
    if isinstance(model, TD3):
        return [_last_linear(model.actor.mu)]
    if isinstance(model, PPO):
        return [_last_linear(model.policy.action_net)]
    raise TypeError(f"unsupported model {type(model).__name__}")


@th.no_grad()
def zero_init_residual(model: BaseAlgorithm) -> None:
    """Zeroes the actor's last layer so that the deterministic residual is exactly 0 for every input.

    SAC: ``actor.mu`` (weights and bias), so the squashed mean is tanh(0) = 0. TD3: the last
    Linear of ``actor.mu`` (before its tanh), then the actor's weights are copied to
    ``actor_target``. PPO: ``policy.action_net``, so the Gaussian mean is 0. Exploration noise
    (SAC's log_std, TD3's action noise, PPO's log_std / gSDE) is left as it is.
    """
    for layer in actor_output_layers(model):
        layer.weight.zero_()
        layer.bias.zero_()
    if isinstance(model, TD3):
        model.actor_target.load_state_dict(model.actor.state_dict())


def _actor_parameters(model: BaseAlgorithm) -> list[nn.Parameter]:
    """Returns the parameters that only the actor uses (not shared with a critic)."""
    if isinstance(model, (SAC, TD3)):
        critic_ids = {id(p) for p in model.critic.parameters()}
        return [p for p in model.actor.parameters() if id(p) not in critic_ids]
    if isinstance(model, PPO):
        policy = model.policy
        params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
        if isinstance(policy.log_std, nn.Parameter):
            params.append(policy.log_std)
        if not policy.share_features_extractor:
            params += list(policy.pi_features_extractor.parameters())
        return params
    raise TypeError(f"unsupported model {type(model).__name__}")


class ActorBurnInCallback(BaseCallback):
    """Critic burn-in: the actor is frozen (no gradient updates) until ``burn_in_steps`` env steps.

    The critic (and SAC's entropy coefficient) trains on data of the zero-initialised residual,
    so that the first actor updates follow a critic that has seen the reference's behaviour.
    Freezing sets ``requires_grad=False`` on the actor-only parameters, which the optimisers then
    skip. Counted in env steps (``model.num_timesteps``), so it survives a resume.
    """

    def __init__(self, burn_in_steps: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        if isinstance(burn_in_steps, bool) or not isinstance(burn_in_steps, int) or burn_in_steps < 0:
            raise ValueError(f"burn_in_steps must be an integer >= 0, got {burn_in_steps!r}")
        self.burn_in_steps = burn_in_steps
        self.frozen = False

    def _set_frozen(self, frozen: bool) -> None:
        for p in _actor_parameters(self.model):
            p.requires_grad_(not frozen)
        if self.frozen and not frozen and self.verbose:
            print(f"burn-in over at {self.num_timesteps} steps: the actor now trains")
        self.frozen = frozen

    def _on_training_start(self) -> None:
        self._set_frozen(self.model.num_timesteps < self.burn_in_steps)

    def _on_step(self) -> bool:
        if self.frozen and self.model.num_timesteps >= self.burn_in_steps:
            self._set_frozen(False)
        self.logger.record("train/actor_frozen", float(self.frozen))
        return True

    def _on_training_end(self) -> None:
        if self.frozen:
            self._set_frozen(False)


class EpisodeMetricsCallback(BaseCallback):
    """Logs, per finished training episode, success, collision, boundary violation and final distance.

    TensorBoard keys ``episode/success_rate``, ``episode/collision_rate``,
    ``episode/boundary_violation_rate``, ``episode/final_distance`` (means over the episodes
    since the last dump; SB3 itself logs ``rollout/success_rate`` over its last 100 episodes).
    """

    _KEYS = (("is_success", "episode/success_rate"), ("collision", "episode/collision_rate"),
             ("boundary_violation", "episode/boundary_violation_rate"), ("distance_to_goal", "episode/final_distance"))

    def _on_step(self) -> bool:
        dones = self.locals.get("dones")
        infos = self.locals.get("infos")
        if dones is None or infos is None:
            return True
        for done, info in zip(dones, infos):
            if not done:
                continue
            for key, name in self._KEYS:
                if key in info:
                    self.logger.record_mean(name, float(info[key]))
        return True


class SaveVecNormalizeCallback(BaseCallback):
    """Saves the training env's VecNormalize statistics next to a new best model (for EvalCallback)."""

    def __init__(self, save_path: str, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.save_path = save_path

    def _on_step(self) -> bool:
        vec_normalize = self.model.get_vec_normalize_env()
        if vec_normalize is not None:
            os.makedirs(os.path.dirname(self.save_path), exist_ok=True)
            vec_normalize.save(self.save_path)
        return True


def restore_eval_history(callback: EvalCallback, npz_path: str) -> None:
    """Reloads an EvalCallback's earlier evaluations (resumed runs): keeps the history and the best reward."""
    if not os.path.exists(npz_path):
        return
    with np.load(npz_path) as data:
        callback.evaluations_timesteps = [int(t) for t in data["timesteps"]]
        callback.evaluations_results = [list(r) for r in data["results"]]
        callback.evaluations_length = [list(l) for l in data["ep_lengths"]]
        if "successes" in data:
            callback.evaluations_successes = [list(s) for s in data["successes"]]
        if len(callback.evaluations_results):
            callback.best_mean_reward = float(max(np.mean(r) for r in callback.evaluations_results))


def make_callbacks(out_dir: str, n_envs: int, eval_env: VecEnv | None, *, eval_freq: int, eval_episodes: int,
                   checkpoint_freq: int, burn_in_steps: int, save_replay_buffer: bool,
                   verbose: int = 1) -> CallbackList:
    """Returns the callbacks of a training run; frequencies are in env steps (divided by ``n_envs``).

    Checkpoints go to ``out_dir/checkpoints`` (``model_<N>_steps.zip`` and, when present,
    ``model_vecnormalize_<N>_steps.pkl`` and ``model_replay_buffer_<N>_steps.pkl``); the best
    model by periodic evaluation to ``out_dir/best`` (``best_model.zip``, ``vecnormalize.pkl``),
    its history to ``out_dir/eval/evaluations.npz``. A frequency of 0 turns that callback off.
    """
    callbacks: list[BaseCallback] = [EpisodeMetricsCallback()]
    if burn_in_steps > 0:
        callbacks.append(ActorBurnInCallback(burn_in_steps, verbose=verbose))
    if checkpoint_freq > 0:
        callbacks.append(CheckpointCallback(save_freq=max(checkpoint_freq // n_envs, 1),
                                            save_path=os.path.join(out_dir, "checkpoints"), name_prefix="model",
                                            save_replay_buffer=save_replay_buffer, save_vecnormalize=True))
    if eval_env is not None and eval_freq > 0:
        best_dir = os.path.join(out_dir, "best")
        eval_callback = EvalCallback(
            eval_env, n_eval_episodes=eval_episodes, eval_freq=max(eval_freq // n_envs, 1),
            best_model_save_path=best_dir, log_path=os.path.join(out_dir, "eval"), deterministic=True,
            callback_on_new_best=SaveVecNormalizeCallback(os.path.join(best_dir, "vecnormalize.pkl")),
            verbose=verbose)
        restore_eval_history(eval_callback, os.path.join(out_dir, "eval", "evaluations.npz"))
        callbacks.append(eval_callback)
    return CallbackList(callbacks)


def make_vec_normalize(venv: VecEnv, normalize_reward: bool, gamma: float, training: bool = True) -> VecNormalize:
    """Returns ``venv`` wrapped in VecNormalize on every observation key except ``reference_action``.

    a_ref already lies in [-1, 1]; leaving it raw keeps the agent's view of the reference exact.
    """
    from agents.residual import REFERENCE_KEY

    keys = [k for k in venv.observation_space.spaces if k != REFERENCE_KEY]
    return VecNormalize(venv, training=training, norm_obs=True, norm_reward=normalize_reward and training,
                        norm_obs_keys=keys, gamma=gamma)
