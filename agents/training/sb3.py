"""Stable-Baselines3 agents for nav_gym: model construction, zero-initialised residual, callbacks.

The hyperparameters and the registry of algorithms are :mod:`agents.rl.hyperparameters` (re-exported
here). :func:`make_model` builds the model (``MlpPolicy`` on the flat
observation, ``MultiInputPolicy`` on the Dict); :func:`zero_init_residual` zeroes the actor's
last layer so that an untrained residual agent's deterministic action is exactly 0, i.e. the
combined action is exactly the reference's.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3 import PPO, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import HumanOutputFormat, Logger
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecNormalize
from torch import nn

from agents.rl.critics import policy_class
from agents.rl.hyperparameters import (ALGORITHMS, HYPERPARAMETERS, PURE_RL_DEFAULTS, Hyperparameters,
                                       PPOHyperparameters, SACHyperparameters, TD3Hyperparameters, algorithm_class,
                                       pure_rl_hyperparameters)
from agents.rl.loading import make_env_id
from agents.rl.observation import FlatObservation
from agents.rl.relabelling import ReferenceRelabellingHerBuffer
from agents.rl.residual import REFERENCE_KEY
from agents.rl.batch_shares import BatchShareBuffer
from agents.rl.residual_family import wrap_residual
from agents.training.periodic_evaluation import PeriodicEvaluation
from agents.training.signals import ignore_stop_signals

__all__ = [
    "ALGORITHMS", "HYPERPARAMETERS", "SACHyperparameters", "TD3Hyperparameters", "PPOHyperparameters",
    "PURE_RL_DEFAULTS", "pure_rl_hyperparameters", "algorithm_class", "make_model", "zero_init_residual",
    "actor_output_layers", "EpisodeMetricsCallback", "StopAtTotalTimesteps", "make_callbacks", "learner_env", "make_training_venv",
    "make_vec_normalize",
]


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
    """Returns a new SB3 model for ``env``; a residual model starts as exactly the reference.

    ``hyperparameters`` defaults to the algorithm's dataclass defaults (residual runs) or
    :func:`pure_rl_hyperparameters` (``residual=False``); it must be the dataclass of
    ``algorithm``. ``env`` must match its ``observation`` (a flat Box, or the Dict for
    ``goal_dict`` and PPO). With ``residual=True``, SAC and TD3 are :mod:`agents.rl.algorithms`'
    classes (reference warm-up, critic burn-in) and the actor's last layer is zeroed
    (:func:`zero_init_residual`); SAC's log std layer starts at ``log_std_init``.
    """
    if algorithm not in HYPERPARAMETERS:
        raise ValueError(f"algorithm must be one of {sorted(HYPERPARAMETERS)}, got {algorithm!r}")
    if hyperparameters is None:
        hyperparameters = HYPERPARAMETERS[algorithm]() if residual else pure_rl_hyperparameters(algorithm)
    hp = hyperparameters
    if not isinstance(hp, HYPERPARAMETERS[algorithm]):
        raise TypeError(f"hyperparameters for {algorithm} must be {HYPERPARAMETERS[algorithm].__name__}, "
                        f"got {type(hp).__name__}")
    cls = algorithm_class(algorithm, residual)
    common = dict(env=env, seed=seed, tensorboard_log=tensorboard_log, verbose=verbose, device=device)
    net_arch = list(hp.net_arch)
    if hp.off_policy:
        flat = hp.observation == "flat"
        off_policy = dict(learning_rate=hp.learning_rate, buffer_size=hp.buffer_size,
                          learning_starts=hp.learning_starts, batch_size=hp.batch_size, tau=hp.tau,
                          gamma=hp.gamma, train_freq=hp.train_freq, gradient_steps=hp.gradient_steps,
                          policy_kwargs=dict(net_arch=net_arch), n_steps=hp.n_step_return)
        if hp.her:
            buffer_class = ReferenceRelabellingHerBuffer if residual else HerReplayBuffer
            off_policy.update(replay_buffer_class=buffer_class,
                              replay_buffer_kwargs=dict(n_sampled_goal=hp.her_n_sampled_goal,
                                                        goal_selection_strategy=hp.her_goal_selection_strategy,
                                                        copy_info_dict=True))
        if hp.reference_batch_share or hp.demonstration_batch_share:  # the buffer makes the n-step returns itself
            off_policy.update(n_steps=1, replay_buffer_class=BatchShareBuffer,  # (SB3 takes n_steps=1 with it)
                              replay_buffer_kwargs=dict(n_steps=hp.n_step_return, gamma=hp.gamma,
                                                        reference_share=hp.reference_batch_share,
                                                        demonstration_share=hp.demonstration_batch_share))
        policy = policy_class(algorithm, flat, hp.critic_layer_norm)
        model = cls(policy, **hp.algorithm_kwargs(env.action_space.shape[0]), **off_policy, **common)
        hp.initialise(model)
        if residual:
            model.configure_start(warmup_zero_fraction=hp.warmup_zero_fraction, warmup_noise_std=hp.warmup_noise_std,
                                  critic_burn_in_until=hp.critic_burn_in_until,
                                  actor_learning_rate_factor=hp.actor_learning_rate_factor, seed=seed,
                                  release_critic_corr=hp.release_critic_corr,
                                  progressive_exploration_steps=hp.progressive_exploration_steps)
            model.configure_actor_loss(l2_weight=hp.actor_l2_weight, q_normalised=hp.actor_q_normalised)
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
    if tensorboard_log is None:
        model.set_logger(folderless_logger(verbose))
    return model


def folderless_logger(verbose: int) -> Logger:
    """Returns SB3's logger without a folder: stdout only with ``verbose`` >= 1, else nothing.

    Without TensorBoard, SB3's own logger (``configure(None, ...)`` in every ``learn()``) creates an
    empty ``<tmp>/SB3-<date>`` folder per call and leaves it behind.
    """
    return Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if verbose >= 1 else [])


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


class StopAtTotalTimesteps(BaseCallback):
    """Ends an off-policy ``learn()`` at the env step that reaches ``total_timesteps``, that step's transition
    stored: SB3's loop collects whole ``train_freq`` chunks and would overshoot a target that is not a multiple
    of one (e.g. after a resume), and a callback that stops it drops the transition of the step it stops on."""

    def __init__(self, total_timesteps: int) -> None:
        super().__init__(0)
        self.total_timesteps = int(total_timesteps)

    def _on_step(self) -> bool:
        if self.model.num_timesteps < self.total_timesteps:
            return True
        model, step = self.model, self.locals
        model._update_info_buffer(step["infos"], step["dones"])
        model._store_transition(model.replay_buffer, step["buffer_actions"], step["new_obs"], step["rewards"],
                                step["dones"], step["infos"])
        return False


def make_callbacks(out_dir: str, eval_env: VecEnv | None, *, eval_freq: int, eval_seeds: Sequence[int],
                   verbose: int = 1, save_models: bool = True, env_steps_per_step: int = 1) -> CallbackList:
    """Returns the monitoring callbacks of a training run: episode metrics, and the learning curve (from
    step 0) to ``out_dir/eval/curve.csv`` with the best model to ``out_dir/best`` and the model of every point
    to ``out_dir/eval/models`` (``save_models``)
    (:class:`agents.training.periodic_evaluation.PeriodicEvaluation`; ``eval_freq`` in env steps, 0: off).
    Checkpoints are :class:`agents.training.checkpoints.AtomicCheckpointCallback`'s (agents.training adds it).
    """
    callbacks: list[BaseCallback] = [EpisodeMetricsCallback()]
    if eval_env is not None and eval_freq > 0:
        callbacks.append(PeriodicEvaluation(eval_env, eval_seeds, eval_freq, out_dir, verbose=verbose,
                                            save_models=save_models, env_steps_per_step=env_steps_per_step))
    return CallbackList(callbacks)


def learner_env(env: gym.Env, *, residual: bool, scale: float, observation: str,
                goal_gate_radius: float | None = None, family: str = "velocity", stall_gate: Any = None,
                setpoint: Any = None, gamma: float = 0.99) -> gym.Env:
    """Returns ``env`` as the learner sees it: residual-wrapped (residual runs), then flat (``observation="flat"``).

    ``family`` is the residual's (:data:`agents.rl.residual_family.RESIDUAL_FAMILIES`): ``velocity``, the joint
    velocity residual of :class:`agents.rl.residual.ResidualActionWrapper` (``scale``, ``goal_gate_radius``,
    optional ``stall_gate`` settings), or ``setpoint`` and ``setpoint_range``, the goal offset (and the sensing
    range) of :class:`agents.rl.setpoint.SetpointResidualWrapper` (``setpoint`` settings; rewards summed with
    ``gamma``).
    A module-level function, so ``functools.partial(learner_env, ...)`` can be the ``wrapper_class``
    of ``make_vec_env`` in subprocess workers.
    """
    if residual:
        env = wrap_residual(env, family=family, scale=scale, goal_gate_radius=goal_gate_radius,
                            stall_gate=stall_gate, setpoint=setpoint, gamma=gamma)
    return FlatObservation(env) if observation == "flat" else env


def make_training_venv(env_kwargs: dict, n_envs: int, seed: int, *, residual: bool, scale: float, observation: str,
                       goal_gate_radius: float, **family: Any) -> VecEnv:
    """Returns a VecEnv of ``n_envs`` monitored envs (env i seeded ``seed + i``) as the learner sees them
    (:func:`learner_env`; ``family``: its residual-family arguments): a SubprocVecEnv when ``n_envs > 1``, whose
    workers ignore SIGINT/SIGTERM (the main process stops training and saves, :mod:`agents.training.signals`), else a
    DummyVecEnv."""
    in_workers = n_envs > 1
    return make_vec_env(make_env_id(), n_envs=n_envs, seed=seed, env_kwargs=env_kwargs,
                        vec_env_cls=SubprocVecEnv if in_workers else DummyVecEnv, wrapper_class=_worker_env,
                        wrapper_kwargs={"residual": residual, "scale": scale, "observation": observation,
                                        "goal_gate_radius": goal_gate_radius, "in_worker": in_workers, **family})


def _worker_env(env: gym.Env, *, in_worker: bool, **learner: Any) -> gym.Env:
    """Wraps one training env as the learner sees it, in its worker process for a SubprocVecEnv."""
    if in_worker:
        ignore_stop_signals()
    return learner_env(env, **learner)


def make_vec_normalize(venv: VecEnv, normalize_reward: bool, gamma: float, training: bool = True) -> VecNormalize:
    """Returns ``venv`` wrapped in VecNormalize on every observation key except ``reference_action``.

    a_ref already lies in [-1, 1]; leaving it raw keeps the agent's view of the reference exact.
    """
    keys = [k for k in venv.observation_space.spaces if k != REFERENCE_KEY]
    return VecNormalize(venv, training=training, norm_obs=True, norm_reward=normalize_reward and training,
                        norm_obs_keys=keys, gamma=gamma)
