"""``nav-gym train`` (``python train.py``): train a residual (or pure) RL policy on nav_gym with
stable-baselines3. Its settings are :class:`agents.training.settings.TrainSettings`
(the command: :class:`agents.cli.Train`).

Examples::

    nav-gym train                                            # SAC residual on the reference, sparse scenario
    nav-gym train --algo td3 --scenario cluttered --n-envs 2 --total-timesteps 300000
    nav-gym train --no-residual --algo ppo                   # pure RL, same agent on the unwrapped env
    nav-gym train --resume runs/sac_residual_sparse_kuka_iiwa_seed0 --total-timesteps 400000

A run directory (``--out-dir``) receives ``config.json`` (the whole config, also printed),
TensorBoard logs (``tb/``), checkpoints (``checkpoints/``), the best model by periodic
evaluation (``best/``, history in ``eval/evaluations.npz``) and, at the end, ``model.zip``,
``vecnormalize.pkl`` and (SAC/TD3) ``replay_buffer.pkl`` (layout: :mod:`agents.rl.run_files`).
``agents.rl.loading.load_trained_policy(<run dir>)`` rebuilds the policy from these files.

Stops lose nothing (``agents/training/checkpoints.py``, ``agents/training/signals.py``, ``agents/training/resume.py``): files
are written to a temporary name and renamed; SIGINT and SIGTERM end training at the next step and
save a checkpoint (a second signal waits for the save); ``--resume DIR`` continues the newest saved
model (or restarts a run stopped before its first checkpoint) to the run's own target, writing
nothing until it has loaded, and refills a missing replay buffer first (a warm-up).

Bad arguments print one line on stderr and exit with code 2; SIGINT exits with 130, SIGTERM with 143.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.callbacks import CallbackList

from agents.rl import run_files as layout
from agents.rl.demonstrations import (DEMONSTRATION_GUIDANCE, DEMONSTRATION_SEED, MAX_DEMONSTRATIONS, Demonstrations,
                                     add_to_replay_buffer, collect_demonstrations)
from agents.rl.hyperparameters import HYPERPARAMETERS, pure_rl_hyperparameters
from agents.rl.loading import make_env_id
from agents.rl.residual_family import (FAMILY_HYPERPARAMETERS, FAMILY_SETPOINT, RESIDUAL_FAMILIES, SETPOINT_FAMILIES,
                                       ResidualSettings, wrap_residual)
from agents.rl.setpoint import SetpointSettings
from agents.rl.stall_gate import StallGateSettings
from agents.rl.validation import VALIDATION_EPISODES, VALIDATION_SEED, highest_training_seed, validation_seeds
from agents.training.checkpoints import AtomicCheckpointCallback, atomic_write_json, remove_temporaries, save_checkpoint
from agents.training.resume import ResumeError, adopt_saved, load_newest, restore_buffer, resume_source, run_config
from agents.training.sb3 import (StopAtTotalTimesteps, make_callbacks, make_model, make_training_venv,
                                 make_vec_normalize)
from agents.training.selection import select_run
from agents.training.settings import (OFF_POLICY_ONLY, PPO_ONLY, RUN_FIELDS, SETPOINT_OPTIONS, TrainSettings,
                                      canonical_env, checked_run_dir, upgrade_saved_args)
from agents.training.signals import StopSignals, StopTrainingOnSignal, exit_code
from baselines.oracle import OracleUnavailable
from baselines.oracle.guidance import OracleGuidance
from nav_gym.cli.settings import CommandError, env_settings
from nav_gym.envs.config import SCENARIOS, EnvConfig
from nav_gym.robots import ROBOTS
from nav_gym.validation import integer, non_negative, non_negative_int, positive, positive_int

__all__ = ["train"]


# ---------------------------------------------------------------------------------------------- settings
def _env_kwargs(args: TrainSettings) -> dict[str, Any]:
    """Returns the gym.make kwargs of the run (EnvConfig fields + max_episode_steps), validated."""
    if args.scenario not in SCENARIOS:
        raise CommandError(f"--scenario must be one of {list(SCENARIOS)}, got {args.scenario!r}")
    if args.robot not in ROBOTS:
        raise CommandError(f"--robot must be one of {sorted(ROBOTS)}, got {args.robot!r}")
    extra = env_settings(args.env)
    for key in ("robot", "scenario", "max_episode_steps"):
        if key in extra:
            raise CommandError(f"--env must not set {key!r}: use --{key.replace('_', '-')}")
    kwargs = {"robot": args.robot, "scenario": args.scenario, **extra}
    try:
        EnvConfig(**kwargs)
    except (TypeError, ValueError) as e:
        raise CommandError(f"--env: {e}") from None
    return {**kwargs, "max_episode_steps": args.max_episode_steps}


def _hyperparameters(args: TrainSettings) -> Any:
    """Returns the algorithm's hyperparameter dataclass (residual or pure-RL defaults, then the residual family's own,
    :data:`agents.rl.residual_family.FAMILY_HYPERPARAMETERS`) with the overrides of ``args``."""
    overrides: dict[str, Any] = {}
    if args.residual and args.algo in HYPERPARAMETERS:
        fields = {f.name for f in dataclasses.fields(HYPERPARAMETERS[args.algo])}
        overrides.update({k: v for k, v in FAMILY_HYPERPARAMETERS.get(args.residual_family, {}).items() if k in fields})
    for name in ("learning_rate", "gamma", "batch_size", "net_arch", "learning_starts", "buffer_size",
                 "n_steps", "n_epochs", "her", "observation", "n_step_return", "critic_burn_in_until",
                 "release_critic_corr", "progressive_exploration_steps", "reference_batch_share",
                 "demonstration_batch_share", "actor_learning_rate_factor", "actor_l2_weight", "actor_q_normalised",
                 "critic_layer_norm",
                 "warmup_noise_std", "log_std_init"):
        value = getattr(args, name)
        if value is None:
            continue
        off_policy = HYPERPARAMETERS[args.algo].off_policy
        if (name in OFF_POLICY_ONLY and not off_policy) or (name in PPO_ONLY and off_policy):
            which = [n for n, hp in HYPERPARAMETERS.items() if hp.off_policy == (name in OFF_POLICY_ONLY)]
            raise CommandError(f"--{name.replace('_', '-')} applies to {' and '.join(which)} only")
        overrides[name] = tuple(value) if name == "net_arch" else value
    if overrides.get("her") and "observation" not in overrides:
        overrides["observation"] = "goal_dict"  # HER relabels the Dict's desired_goal
    if overrides.get("observation") == "goal_dict" and "n_step_return" not in overrides:
        overrides["n_step_return"] = 1
    if args.algo != "ppo" and args.buffer_size is None:  # sized to the run: a 300-step run needs no 300k buffer
        overrides["buffer_size"] = min(HYPERPARAMETERS[args.algo]().buffer_size, args.total_timesteps)
    try:
        hp = HYPERPARAMETERS[args.algo](**overrides) if args.residual else \
            pure_rl_hyperparameters(args.algo, **overrides)
    except (TypeError, ValueError) as e:
        raise CommandError(f"hyperparameters: {e}") from None
    if getattr(hp, "her", False) and hp.learning_starts < args.n_envs * args.max_episode_steps:
        raise CommandError(f"--learning-starts must be >= n_envs * max_episode_steps = "
                           f"{args.n_envs * args.max_episode_steps} with HER (it cannot sample before the first "
                           f"episodes end), got {hp.learning_starts}; or pass --no-her")
    return hp


def _observation_mode(hp: Any) -> str:
    """Returns how the learner sees the env: the hyperparameters' ``observation`` (PPO: the Dict)."""
    return getattr(hp, "observation", "goal_dict")


def _normalize(args: TrainSettings, hp: Any) -> bool:
    """Returns whether the run uses VecNormalize: --normalize, else on for the Dict observation only."""
    return args.normalize if args.normalize is not None else _observation_mode(hp) == "goal_dict"


def _validate(args: TrainSettings) -> None:
    """Raises CommandError for a bad argument that does not depend on other files."""
    if args.algo not in HYPERPARAMETERS:
        raise CommandError(f"--algo must be one of {list(HYPERPARAMETERS)}, got {args.algo!r}")
    for name in ("total_timesteps", "n_envs", "max_episode_steps", "eval_episodes", "torch_threads"):
        _option(positive_int, args, name)
    for name in ("eval_freq", "checkpoint_freq"):
        _option(non_negative_int, args, name)
    try:
        integer("--select-episodes", args.select_episodes, at_least=0, at_most=VALIDATION_EPISODES)
        integer("--eval-episodes", args.eval_episodes, at_least=1, at_most=VALIDATION_EPISODES)
        integer("--seed", args.seed, at_least=0, at_most=highest_training_seed(args.n_envs))
    except ValueError as error:
        raise CommandError(f"{error} (the validation seeds are {VALIDATION_SEED}-{VALIDATION_SEED + VALIDATION_EPISODES - 1}"
                           f"; the training envs' seeds, seed + i for i < --n-envs, stay below them)") from None
    if args.residual:
        _option(positive, args, "residual_scale")
        _option(non_negative, args, "goal_gate_radius")
        residual_settings(args)
        if (args.stall_gate or args.residual_family != "velocity") and args.her:
            raise CommandError("--her does not apply with --stall-gate or --residual-family setpoint (a relabelled goal "
                               "would not match the stored gate or the summed rewards)")
        if args.oracle_demonstrations:
            _demonstration_options(args)
        elif args.demonstration_batch_share:
            raise CommandError(f"--demonstration-batch-share draws from the oracle's demonstrations: it needs "
                               f"--oracle-demonstrations > 0, got --demonstration-batch-share "
                               f"{args.demonstration_batch_share} without them")
        if args.reference_batch_share and args.n_envs != 1:
            raise CommandError(f"--reference-batch-share draws from the buffer of one training env: it needs --n-envs 1, "
                               f"got {args.n_envs}")
        if args.release_critic_corr is not None and (args.eval_freq == 0 or args.observation == "goal_dict" or args.her):
            raise CommandError("--release-critic-corr needs the periodic evaluation's critic measurement: --eval-freq > 0 "
                               "and the flat observation (not --observation goal_dict or --her)")
    elif args.actor_l2_weight or args.actor_q_normalised or args.stall_gate or args.residual_family != "velocity" \
            or args.release_critic_corr is not None or args.oracle_demonstrations or args.progressive_exploration_steps \
            or args.reference_batch_share or args.demonstration_batch_share \
            or any(getattr(args, option) is not None for option in SETPOINT_OPTIONS):
        raise CommandError("--actor-l2-weight, --actor-q-normalised, --stall-gate, --residual-family, "
                           "--release-critic-corr, --progressive-exploration-steps, --reference-batch-share, "
                           "--oracle-demonstrations, --demonstration-batch-share and the --setpoint-* options apply to "
                           "residual runs only")


def _demonstration_options(args: TrainSettings) -> None:
    """Raises CommandError if ``--oracle-demonstrations`` does not fit the run (its range, family, learner, seeds)."""
    try:
        integer("--oracle-demonstrations", args.oracle_demonstrations, at_least=0, at_most=MAX_DEMONSTRATIONS)
    except ValueError as error:
        raise CommandError(str(error)) from None
    if args.residual_family not in SETPOINT_FAMILIES:
        raise CommandError(f"--oracle-demonstrations applies to the {' and '.join(SETPOINT_FAMILIES)} families (their "
                           f"actions are what the oracle's guidance is turned into), got --residual-family "
                           f"{args.residual_family}")
    if not HYPERPARAMETERS[args.algo].off_policy or args.n_envs != 1 or args.her:
        raise CommandError("--oracle-demonstrations fills the replay buffer of one training env: it needs SAC or TD3, "
                           "--n-envs 1 and no --her")
    if args.seed >= DEMONSTRATION_SEED:
        raise CommandError(f"--seed must be < {DEMONSTRATION_SEED} with --oracle-demonstrations (the demonstrations' "
                           f"seeds are {DEMONSTRATION_SEED}-{DEMONSTRATION_SEED + MAX_DEMONSTRATIONS - 1}), got {args.seed}")


def residual_settings(args: TrainSettings) -> ResidualSettings:
    """Returns the run's :class:`agents.rl.residual_family.ResidualSettings` (CommandError naming a bad option)."""
    if args.residual_family not in RESIDUAL_FAMILIES:
        raise CommandError(f"--residual-family must be one of {list(RESIDUAL_FAMILIES)}, got {args.residual_family!r}")
    try:
        stall = StallGateSettings(window=args.stall_window, min_progress=args.stall_min_progress) \
            if args.stall_gate else None
        setpoint = family_setpoint(args)
        return ResidualSettings(family=args.residual_family, scale=args.residual_scale,
                                goal_gate_radius=args.goal_gate_radius, stall_gate=stall, setpoint=setpoint)
    except ValueError as e:
        raise CommandError(f"--residual-family {args.residual_family}: {e}") from None


def family_setpoint(args: TrainSettings) -> SetpointSettings | None:
    """Returns the set-point settings of the run: its family's defaults (``FAMILY_SETPOINT``) with the ``--setpoint-*``
    options given; None for the velocity family (ValueError if a --setpoint-* option is given to it, or the sensing
    range to the setpoint family)."""
    options = [option for option in SETPOINT_OPTIONS if getattr(args, option) is not None]
    given = {SETPOINT_OPTIONS[option]: getattr(args, option) for option in options}
    if args.residual_family not in SETPOINT_FAMILIES:
        if given:
            raise ValueError(f"--{options[0].replace('_', '-')}: the --setpoint-* options apply to the "
                             f"{' and '.join(SETPOINT_FAMILIES)} families only")
        return None
    if args.residual_family != "setpoint_range" and "min_sensing_range" in given:
        raise ValueError("--setpoint-min-sensing-range applies to the setpoint_range family only")
    setpoint = dataclasses.replace(FAMILY_SETPOINT[args.residual_family], **given)
    if setpoint.min_sensing_range is not None:
        try:
            config = EnvConfig(robot=args.robot, scenario=args.scenario, **env_settings(args.env))
        except (TypeError, ValueError, CommandError):
            config = None  # a bad --env is reported by the environment's own check
        if config is not None and not config.sensor_range_min < setpoint.min_sensing_range <= config.sensor_range_max:
            raise ValueError(f"--setpoint-min-sensing-range must satisfy r_s,min = {config.sensor_range_min} < it <= "
                             f"r_s,max = {config.sensor_range_max} (the sensors' range), got {setpoint.min_sensing_range!r}")
    return setpoint


def learner_hyperparameters(hp: Any, steps_per_decision: int) -> Any:
    """Returns the hyperparameters in the learner's steps: for a family with decisions of k control steps the env-step
    counts (learning_starts, critic_burn_in_until, progressive_exploration_steps, buffer_size, train_freq) are
    divided by k (rounded up; train_freq rounded, >= 1) and gamma becomes gamma^k (the semi-MDP's discount); unchanged
    for k = 1."""
    k = int(steps_per_decision)
    if k == 1 or not getattr(hp, "off_policy", False):
        return hp
    return dataclasses.replace(hp, gamma=hp.gamma ** k, learning_starts=-(-hp.learning_starts // k),
                               critic_burn_in_until=-(-hp.critic_burn_in_until // k),
                               progressive_exploration_steps=-(-hp.progressive_exploration_steps // k),
                               buffer_size=-(-hp.buffer_size // k), train_freq=max(1, round(hp.train_freq / k)))


def demonstrate(env_kwargs: dict[str, Any], settings: ResidualSettings, gamma: float,
                episodes: int) -> tuple[Demonstrations, dict[str, Any]]:
    """Plays ``episodes`` oracle-guided episodes of the run's set-point semi-MDP (:mod:`agents.rl.demonstrations`);
    returns their transitions and what ``config.json`` records of them."""
    env = wrap_residual(gym.make(make_env_id(), **env_kwargs), family=settings.family, setpoint=settings.setpoint,
                        gamma=gamma)
    guidance = None
    try:
        guidance = OracleGuidance.from_env(env, DEMONSTRATION_GUIDANCE[settings.family])
        demonstrations = collect_demonstrations(env, guidance, episodes)
    except OracleUnavailable as error:
        raise CommandError(f"--oracle-demonstrations: {error}") from None
    finally:
        if guidance is not None:
            guidance.close()
        env.close()
    record = {"episodes": episodes, "planned": demonstrations.episodes, "successes": demonstrations.successes,
              "transitions": len(demonstrations), "first_seed": DEMONSTRATION_SEED}
    print(f"oracle demonstrations: {demonstrations.episodes} of {episodes} episodes planned, "
          f"{demonstrations.successes} reached the goal; {len(demonstrations)} transitions in the replay buffer")
    return demonstrations, record


def _option(check: Callable[[str, Any], Any], args: TrainSettings, name: str) -> None:
    """Applies a :mod:`nav_gym.validation` check to the option ``--name``: its error, naming the flag and the
    allowed range, becomes a CommandError."""
    try:
        check(f"--{name.replace('_', '-')}", getattr(args, name))
    except ValueError as error:
        raise CommandError(str(error)) from None


# ---------------------------------------------------------------------------------------------- the run
def train(args: TrainSettings, process: bool = False) -> int:
    """Trains the run the settings `args` ask for; returns the exit code. Raises CommandError for a bad argument.
    `process`: the command is the process (after a stop, further signals are ignored until it exits)."""
    _validate(args)
    args = dataclasses.replace(args, env=canonical_env(args.env))  # one spelling, as config.json keeps it
    saved_config = resume_dir = None
    candidates: list[tuple[int, str]] = []
    if args.resume is not None:
        try:
            resume_dir, saved_config, candidates = resume_source(args.resume)
        except ResumeError as e:
            raise CommandError(str(e)) from None
        try:
            args = adopt_saved(args, upgrade_saved_args(saved_config.get("args", {})), TrainSettings(), RUN_FIELDS)
        except ResumeError as e:
            raise CommandError(str(e)) from None
        _validate(args)
        if args.out_dir is None:
            args = dataclasses.replace(args, out_dir=resume_dir)
    env_kwargs = _env_kwargs(args)
    out_dir = checked_run_dir(args)  # before anything is built
    hp = _hyperparameters(args)
    same_run = resume_dir is not None and os.path.abspath(out_dir) == resume_dir
    if layout.holds_run(out_dir) and not same_run:
        raise CommandError(f"--out-dir {out_dir!r} already holds a run (config.json, model.zip, checkpoints/ or "
                           "best/): choose another directory, or continue it with --resume")
    args = dataclasses.replace(args, out_dir=out_dir)
    with StopSignals(ignore_after_stop=process) as signals:
        try:
            return _train(args, env_kwargs, hp, saved_config, candidates, same_run, signals)
        except ResumeError as e:
            raise CommandError(str(e)) from None
        except KeyboardInterrupt:
            print("\ninterrupted before training started: nothing was saved", file=sys.stderr)
            return 128 + (signals.received or 2)


def _train(args: TrainSettings, env_kwargs: dict[str, Any], hp: Any, saved_config: dict[str, Any] | None,
           candidates: list[tuple[int, str]], same_run: bool, signals: Any) -> int:
    """Builds or loads the model, then (only then) writes config.json and trains; returns the exit code."""
    torch.set_num_threads(args.torch_threads)
    observation = _observation_mode(hp)
    normalize = _normalize(args, hp)
    out_dir = args.out_dir
    resuming = saved_config is not None
    tensorboard_log = os.path.join(out_dir, layout.TENSORBOARD) if args.tensorboard else None
    settings = residual_settings(args) if args.residual else None
    k = settings.steps_per_decision if settings is not None else 1
    learner_hp = learner_hyperparameters(hp, k)
    learner = dict(residual=args.residual, scale=args.residual_scale, observation=observation,
                   goal_gate_radius=args.goal_gate_radius)
    if settings is not None:
        learner.update(family=settings.family, stall_gate=settings.stall_gate, setpoint=settings.setpoint,
                       gamma=hp.gamma)
    venv = make_training_venv(env_kwargs, args.n_envs, args.seed, **learner)
    eval_env = None
    resumed_from = None
    demonstrated = None
    try:
        if candidates:
            model, files, venv = load_newest(candidates, venv, algorithm=args.algo, residual=args.residual,
                                             normalize=normalize,
                                             normalize_reward=hp.normalize_reward, tensorboard_log=tensorboard_log,
                                             verbose=args.verbose)
            restore_buffer(model, files, max(getattr(learner_hp, "learning_starts", 0),
                                             getattr(learner_hp, "batch_size", 0)))
            resumed_from = files.model
            print(f"resuming {files.model} at {model.num_timesteps} steps")
        else:
            if resuming:
                print("the run stopped before its first checkpoint: starting it again from step 0 with its settings")
            if normalize:
                venv = make_vec_normalize(venv, hp.normalize_reward, learner_hp.gamma)
            demonstrations = None
            if args.oracle_demonstrations:  # the buffer holds them besides the run's own steps: none is overwritten
                demonstrations, demonstrated = demonstrate(env_kwargs, settings, hp.gamma, args.oracle_demonstrations)
                learner_hp = dataclasses.replace(learner_hp, buffer_size=learner_hp.buffer_size + len(demonstrations))
            model = make_model(args.algo, venv, learner_hp, residual=args.residual, seed=args.seed,
                               tensorboard_log=tensorboard_log, verbose=args.verbose)
            if demonstrations is not None:
                add_to_replay_buffer(model.replay_buffer, demonstrations)
        if getattr(model, "replay_buffer", None) is not None:
            learner_hp = dataclasses.replace(learner_hp, buffer_size=int(model.buffer_size))
            if k == 1:
                hp = learner_hp
        remaining = -(-args.total_timesteps // k) - model.num_timesteps
        if remaining <= 0:
            print(f"the run is at {model.num_timesteps} >= --total-timesteps {args.total_timesteps} steps: "
                  "nothing to train (give a larger --total-timesteps to continue it)")
            return 0

        # The resume has succeeded: from here on the run directory changes.
        os.makedirs(out_dir, exist_ok=True)
        remove_temporaries(out_dir)
        stale = os.path.join(out_dir, layout.SELECTION_NAME)
        if os.path.isfile(stale):  # the run goes on: its models change, and the selection is made again at the end
            os.remove(stale)
        config = run_config(args, env_kwargs, hp, saved_config, resumed_from, same_run, make_env_id())
        config.update(normalize=normalize, observation=observation,
                      goal_gate_radius=args.goal_gate_radius if args.residual else 0.0,
                      residual_family=settings.to_config() if settings is not None else None,
                      steps_per_decision=k, learner_hyperparameters=dataclasses.asdict(learner_hp))
        if demonstrated is not None or "demonstrations" in (saved_config or {}):
            config["demonstrations"] = demonstrated if demonstrated is not None else saved_config["demonstrations"]
        atomic_write_json(os.path.join(out_dir, layout.CONFIG_NAME), config)
        print(json.dumps(config, indent=2))

        if args.eval_freq > 0:
            eval_env = make_training_venv(env_kwargs, 1, VALIDATION_SEED, **learner)
            if normalize:
                eval_env = make_vec_normalize(eval_env, False, learner_hp.gamma, training=False)
                eval_env.obs_rms = venv.obs_rms  # the training statistics, shared (VecNormalize does not sync them)
        eval_seeds = validation_seeds(args.eval_episodes)
        callbacks = [make_callbacks(out_dir, eval_env, eval_freq=max(args.eval_freq // k, 1), eval_seeds=eval_seeds,
                                    verbose=args.verbose, env_steps_per_step=k)]
        if args.checkpoint_freq > 0:
            callbacks.append(AtomicCheckpointCallback(
                out_dir, max(args.checkpoint_freq // (args.n_envs * k), 1), shield=signals, verbose=args.verbose,
                save_replay_buffer=args.save_replay_buffer and args.checkpoint_replay_buffer))
        callbacks.append(StopTrainingOnSignal(signals))
        if getattr(model, "replay_buffer", None) is not None:  # PPO trains on whole rollouts: it ends after one
            callbacks.append(StopAtTotalTimesteps(args.total_timesteps))
        try:
            with signals.training():
                model.learn(total_timesteps=remaining, callback=CallbackList(callbacks),
                            progress_bar=args.progress_bar, reset_num_timesteps=not candidates,
                            tb_log_name=args.algo)
        except (EOFError, BrokenPipeError, ConnectionResetError):
            if not signals.stop_requested:  # a worker died on its own: a real error
                raise
        if signals.stop_requested:
            with signals.deferred():
                files = save_checkpoint(model, out_dir, final=False, save_replay_buffer=args.save_replay_buffer)
            name = "SIGTERM" if signals.received == 15 else "SIGINT"
            print(f"\n{name}: interrupted at {model.num_timesteps} steps: saved {files.model} "
                  f"(continue with --resume {out_dir})", file=sys.stderr)
            return exit_code(signals.received)
        with signals.deferred():
            files = save_checkpoint(model, out_dir, final=True, save_replay_buffer=args.save_replay_buffer)
        print(f"done: {model.num_timesteps} steps; saved {files.model}")
        if args.residual and args.select_episodes > 0 and args.eval_freq > 0:
            venv.close()
            select_run(out_dir, args.select_episodes)
        return 0
    finally:
        for env in (venv, eval_env):
            if env is not None:
                try:
                    env.close()
                except Exception:  # noqa: BLE001  (workers may already be gone)
                    pass


