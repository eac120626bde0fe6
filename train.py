"""Train a residual (or pure) RL policy on nav_gym with stable-baselines3.

Examples::

    python train.py                                            # SAC residual on the reference, sparse scenario
    python train.py --algo td3 --scenario cluttered --n-envs 2 --total-timesteps 300000
    python train.py --no-residual --algo ppo                   # pure RL, same agent on the unwrapped env
    python train.py --resume runs/sac_residual_sparse_kuka_iiwa_seed0 --total-timesteps 400000

A run directory (``--out-dir``) receives ``config.json`` (the whole config, also printed),
TensorBoard logs (``tb/``), checkpoints (``checkpoints/``), the best model by periodic
evaluation (``best/``, history in ``eval/evaluations.npz``) and, at the end, ``model.zip``,
``vecnormalize.pkl`` and (SAC/TD3) ``replay_buffer.pkl`` (layout: ``agents/run_dir.py``).
``agents.loading.load_trained_policy(<run dir>)`` rebuilds the policy from these files.

Stops lose nothing (``agents/checkpoints.py``, ``agents/signals.py``, ``agents/resume.py``): files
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
from typing import Any

import tyro

from agents.residual import DEFAULT_GOAL_GATE_RADIUS, DEFAULT_RESIDUAL_SCALE
from nav_gym.config import EnvConfig
from nav_gym.env import DEFAULT_MAX_EPISODE_STEPS

__all__ = ["Args", "main", "RUN_FIELDS"]

ALGOS = ("sac", "td3", "ppo")


@dataclasses.dataclass
class Args:
    """Train a residual (a = clip(a_ref + scale * a_res, -1, 1)) or pure RL policy on NavGym/RedundantArmNav-v1."""

    algo: str = "sac"
    """Algorithm: sac, td3 or ppo (hyperparameters in agents/sb3.py, from rl-baselines3-zoo)."""
    residual: bool = True
    """Learn a residual on top of the reference controller (--no-residual: pure RL on the unwrapped env)."""
    residual_scale: float = DEFAULT_RESIDUAL_SCALE
    """Scale of the residual (> 0): at most this fraction of the action range is added to a_ref."""
    goal_gate_radius: float = DEFAULT_GOAL_GATE_RADIUS
    """Residual runs: the residual fades out linearly within this distance (m) of the goal, so the goal stays an
    equilibrium (0: no gate; agents/residual.py)."""
    scenario: str = EnvConfig.scenario
    """Scenario of the environment (nav_gym.config.SCENARIOS)."""
    robot: str = EnvConfig.robot
    """Robot (nav_gym.robots.ROBOTS)."""
    max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS
    """Time limit of an episode in control steps (the env id's default; at 25 Hz, 25 steps = 1 s)."""
    env_kwargs: str = "{}"
    """Further EnvConfig fields as a JSON object, e.g. '{"reward_type": "success", "n_sensors": 6}'."""
    total_timesteps: int = 200_000
    """Total env steps of the run; with --resume, the total including the steps already done."""
    n_envs: int = 1
    """Parallel envs: SubprocVecEnv when > 1, DummyVecEnv when 1."""
    seed: int = 0
    """Seed of the model and of the training envs (env i gets seed + i; the eval env seed + 10000); kept below
    nav_gym.evaluation.DEFAULT_SEED - 10001 so training never meets the evaluation suite's seeds."""
    out_dir: str | None = None
    """Run directory (default runs/<algo>_<residual|pure>_<scenario>_<robot>_seed<seed>; with --resume, the resumed run's)."""
    eval_freq: int = 10_000
    """Evaluate at step 0 and every this many env steps on a separate env (curve in eval/curve.csv); keep the
    best model, never worse than the step-0 policy (0: never)."""
    eval_episodes: int = 20
    """Episodes per periodic evaluation (the same seeds each time: seed + 10000 + i)."""
    checkpoint_freq: int = 50_000
    """Save a checkpoint every this many env steps (0: never)."""
    actor_learning_rate_factor: float | None = None
    """SAC/TD3 residual runs: override the actor's learning rate as a fraction of --learning-rate."""
    critic_burn_in_until: int | None = None
    """SAC/TD3: override the env step until which only the critic learns (actor and entropy coefficient frozen)."""
    observation: str | None = None
    """SAC/TD3: override the learner's observation: flat (n-step returns) or goal_dict (the Dict, for HER)."""
    n_step_return: int | None = None
    """SAC/TD3: override n of the n-step returns (flat observation)."""
    normalize: bool | None = None
    """VecNormalize the observations (all keys but reference_action); default: on for the Dict observation (as the
    zoo does for Fetch/PandaReach) and PPO, off for the flat one, which is already scaled by its bounds."""
    her: bool | None = None
    """SAC/TD3: HER replay buffer ("future", 4 goals, copy_info_dict; a residual run's relabelled samples get the
    reference action of their goal); implies --observation goal_dict. Default off."""
    learning_rate: float | None = None
    """Override the algorithm's learning rate."""
    gamma: float | None = None
    """Override the algorithm's discount factor."""
    batch_size: int | None = None
    """Override the algorithm's minibatch size."""
    net_arch: tuple[int, ...] | None = None
    """Override the hidden layer widths of actor and critic, e.g. --net-arch 64 64."""
    learning_starts: int | None = None
    """SAC/TD3: override the number of random steps before learning starts."""
    buffer_size: int | None = None
    """SAC/TD3: override the replay buffer size (transitions)."""
    n_steps: int | None = None
    """PPO: override the rollout length per env."""
    n_epochs: int | None = None
    """PPO: override the epochs per update."""
    save_replay_buffer: bool = True
    """SAC/TD3: save the replay buffer with the final model and the Ctrl-C checkpoint (for --resume)."""
    checkpoint_replay_buffer: bool = False
    """SAC/TD3: also save the replay buffer with every periodic checkpoint (large: buffer_size x ~2.3 kB)."""
    resume: str | None = None
    """Continue a run: its directory or a model .zip in it (settings left at their defaults are taken from it)."""
    progress_bar: bool = True
    """Show SB3's progress bar."""
    tensorboard: bool = True
    """Write TensorBoard logs to <out_dir>/tb."""
    torch_threads: int = 1
    """torch.set_num_threads: 1 is fastest for these small networks on a shared machine."""
    verbose: int = 1
    """SB3 verbosity (0, 1, 2)."""


RUN_FIELDS = ("algo", "residual", "residual_scale", "goal_gate_radius", "scenario", "robot", "max_episode_steps",
              "env_kwargs",
              "n_envs", "normalize", "her", "observation", "n_step_return", "critic_burn_in_until",
              "actor_learning_rate_factor", "learning_rate",
              "gamma", "batch_size", "net_arch", "learning_starts", "buffer_size", "n_steps", "n_epochs")
"""Fields that define a run: on --resume they must equal the saved run's (or be left at their defaults)."""

_OFF_POLICY_ONLY = ("learning_starts", "buffer_size", "her", "observation", "n_step_return", "critic_burn_in_until",
                    "actor_learning_rate_factor")
_PPO_ONLY = ("n_steps", "n_epochs")


class UsageError(Exception):
    """A bad argument: reported as one line on stderr, exit code 2."""


# ---------------------------------------------------------------------------------------------- settings
def _env_kwargs(args: Args) -> dict[str, Any]:
    """Returns the gym.make kwargs of the run (EnvConfig fields + max_episode_steps), validated."""
    from nav_gym.config import SCENARIOS
    from nav_gym.robots import ROBOTS

    if args.scenario not in SCENARIOS:
        raise UsageError(f"--scenario must be one of {list(SCENARIOS)}, got {args.scenario!r}")
    if args.robot not in ROBOTS:
        raise UsageError(f"--robot must be one of {sorted(ROBOTS)}, got {args.robot!r}")
    try:
        extra = json.loads(args.env_kwargs)
    except json.JSONDecodeError as e:
        raise UsageError(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r} ({e.msg})") from None
    if not isinstance(extra, dict):
        raise UsageError(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
    for key in ("robot", "scenario", "max_episode_steps"):
        if key in extra:
            raise UsageError(f"--env-kwargs must not set {key!r}: use --{key.replace('_', '-')}")
    kwargs = {"robot": args.robot, "scenario": args.scenario, **extra}
    try:
        EnvConfig(**kwargs)
    except (TypeError, ValueError) as e:
        raise UsageError(f"--env-kwargs: {e}") from None
    return {**kwargs, "max_episode_steps": args.max_episode_steps}


def _hyperparameters(args: Args) -> Any:
    """Returns the algorithm's hyperparameter dataclass (residual or pure-RL defaults) with the overrides of ``args``."""
    from agents.sb3 import HYPERPARAMETERS, pure_rl_hyperparameters

    overrides: dict[str, Any] = {}
    for name in ("learning_rate", "gamma", "batch_size", "net_arch", "learning_starts", "buffer_size",
                 "n_steps", "n_epochs", "her", "observation", "n_step_return", "critic_burn_in_until",
                 "actor_learning_rate_factor"):
        value = getattr(args, name)
        if value is None:
            continue
        if args.algo == "ppo" and name in _OFF_POLICY_ONLY:
            raise UsageError(f"--{name.replace('_', '-')} applies to sac and td3 only")
        if args.algo != "ppo" and name in _PPO_ONLY:
            raise UsageError(f"--{name.replace('_', '-')} applies to ppo only")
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
        raise UsageError(f"hyperparameters: {e}") from None
    if getattr(hp, "her", False) and hp.learning_starts < args.n_envs * args.max_episode_steps:
        raise UsageError(f"--learning-starts must be >= n_envs * max_episode_steps = "
                         f"{args.n_envs * args.max_episode_steps} with HER (it cannot sample before the first "
                         f"episodes end), got {hp.learning_starts}; or pass --no-her")
    return hp


def _observation_mode(hp: Any) -> str:
    """Returns how the learner sees the env: the hyperparameters' ``observation`` (PPO: the Dict)."""
    return getattr(hp, "observation", "goal_dict")


def _normalize(args: Args, hp: Any) -> bool:
    """Returns whether the run uses VecNormalize: --normalize, else on for the Dict observation only."""
    return args.normalize if args.normalize is not None else _observation_mode(hp) == "goal_dict"


def _validate(args: Args) -> None:
    """Raises UsageError for a bad argument that does not depend on other files."""
    if args.algo not in ALGOS:
        raise UsageError(f"--algo must be one of {list(ALGOS)}, got {args.algo!r}")
    for name in ("total_timesteps", "n_envs", "max_episode_steps", "eval_episodes", "torch_threads"):
        value = getattr(args, name)
        if value <= 0:
            raise UsageError(f"--{name.replace('_', '-')} must be > 0, got {value}")
    for name in ("eval_freq", "checkpoint_freq"):
        value = getattr(args, name)
        if value < 0:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 0, got {value}")
    from nav_gym.evaluation import DEFAULT_SEED

    highest = args.seed + 10_000 + max(args.eval_episodes, 1)
    if args.seed < 0 or highest >= DEFAULT_SEED:
        raise UsageError(f"--seed must be in [0, {DEFAULT_SEED - 10_000 - max(args.eval_episodes, 1) - 1}] so that "
                         f"training never uses the evaluation seeds (>= {DEFAULT_SEED}), got {args.seed}")
    if args.residual:
        from agents.residual import validate_goal_gate_radius, validate_scale

        try:
            validate_scale(args.residual_scale)
        except ValueError:
            raise UsageError(f"--residual-scale must be a finite number > 0, got {args.residual_scale}") from None
        try:
            validate_goal_gate_radius(args.goal_gate_radius)
        except ValueError:
            raise UsageError(f"--goal-gate-radius must be a finite number >= 0 (m), got {args.goal_gate_radius}") \
                from None


def _jsonable(value: Any) -> Any:
    """Returns ``value`` as it reads back from JSON (tuples become lists)."""
    return json.loads(json.dumps(value))


def _default_out_dir(args: Args) -> str:
    kind = "residual" if args.residual else "pure"
    return os.path.join("runs", f"{args.algo}_{kind}_{args.scenario}_{args.robot}_seed{args.seed}")


# ---------------------------------------------------------------------------------------------- envs
def _make_venv(env_kwargs: dict[str, Any], args: Args, observation: str, n_envs: int, seed: int,
               subprocess_ok: bool = True):
    """Returns a VecEnv of ``n_envs`` monitored envs as the learner sees them (:func:`agents.sb3.learner_env`)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from agents.loading import make_env_id

    in_workers = n_envs > 1 and subprocess_ok
    vec_env_cls = SubprocVecEnv if in_workers else DummyVecEnv
    return make_vec_env(make_env_id(), n_envs=n_envs, seed=seed, env_kwargs=env_kwargs, vec_env_cls=vec_env_cls,
                        wrapper_class=_wrap_env, wrapper_kwargs={
                            "residual": args.residual, "scale": args.residual_scale, "observation": observation,
                            "goal_gate_radius": args.goal_gate_radius, "in_worker": in_workers})


def _wrap_env(env: Any, *, residual: bool, scale: float, observation: str, goal_gate_radius: float,
              in_worker: bool) -> Any:
    """Wraps one training env as the learner sees it (in its worker process for SubprocVecEnv, whose
    workers ignore SIGINT/SIGTERM)."""
    from agents.sb3 import learner_env
    from agents.signals import ignore_stop_signals

    if in_worker:
        ignore_stop_signals()
    return learner_env(env, residual=residual, scale=scale, observation=observation, goal_gate_radius=goal_gate_radius)


# ---------------------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    """Runs the training command; returns the exit code (0 done, 2 bad arguments, 130 interrupted)."""
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    try:
        return _run(args, exiting=argv is None)
    except UsageError as e:
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2


def _run(args: Args, exiting: bool = False) -> int:
    from agents import run_dir as layout
    from agents.resume import ResumeError, adopt_saved, resume_source
    from agents.signals import StopSignals

    _validate(args)
    saved_config = resume_dir = None
    candidates: list[tuple[int, str]] = []
    if args.resume is not None:
        try:
            resume_dir, saved_config, candidates = resume_source(args.resume)
        except ResumeError as e:
            raise UsageError(str(e)) from None
        try:
            args = adopt_saved(args, saved_config.get("args", {}), Args(), RUN_FIELDS)
        except ResumeError as e:
            raise UsageError(str(e)) from None
        _validate(args)
        if args.out_dir is None:
            args = dataclasses.replace(args, out_dir=resume_dir)
    env_kwargs = _env_kwargs(args)
    hp = _hyperparameters(args)
    out_dir = args.out_dir if args.out_dir is not None else _default_out_dir(args)
    same_run = resume_dir is not None and os.path.abspath(out_dir) == resume_dir
    if layout.holds_run(out_dir) and not same_run:
        raise UsageError(f"--out-dir {out_dir!r} already holds a run (config.json, model.zip, checkpoints/ or "
                         "best/): choose another directory, or continue it with --resume")
    args = dataclasses.replace(args, out_dir=out_dir)
    with StopSignals(ignore_after_stop=exiting) as signals:
        try:
            return _train(args, env_kwargs, hp, saved_config, candidates, same_run, signals)
        except ResumeError as e:
            raise UsageError(str(e)) from None
        except KeyboardInterrupt:
            print("\ninterrupted before training started: nothing was saved", file=sys.stderr)
            return 128 + (signals.received or 2)


def _train(args: Args, env_kwargs: dict[str, Any], hp: Any, saved_config: dict[str, Any] | None,
           candidates: list[tuple[int, str]], same_run: bool, signals: Any) -> int:
    """Builds or loads the model, then (only then) writes config.json and trains; returns the exit code."""
    import torch

    from agents import run_dir as layout
    from agents.checkpoints import AtomicCheckpointCallback, atomic_write_json, remove_temporaries, save_checkpoint
    from agents.loading import make_env_id
    from agents.resume import load_newest, restore_buffer, run_config
    from agents.sb3 import make_callbacks, make_model, make_vec_normalize
    from agents.signals import StopTrainingOnSignal, exit_code
    from stable_baselines3.common.callbacks import CallbackList

    torch.set_num_threads(args.torch_threads)
    observation = _observation_mode(hp)
    normalize = _normalize(args, hp)
    out_dir = args.out_dir
    resuming = saved_config is not None
    tensorboard_log = os.path.join(out_dir, layout.TENSORBOARD) if args.tensorboard else None
    venv = _make_venv(env_kwargs, args, observation, args.n_envs, args.seed)
    eval_env = None
    resumed_from = None
    try:
        if candidates:
            model, files, venv = load_newest(candidates, venv, algorithm=args.algo, residual=args.residual,
                                             normalize=normalize,
                                             normalize_reward=hp.normalize_reward, tensorboard_log=tensorboard_log,
                                             verbose=args.verbose)
            restore_buffer(model, files, max(getattr(hp, "learning_starts", 0), getattr(hp, "batch_size", 0)))
            resumed_from = files.model
            print(f"resuming {files.model} at {model.num_timesteps} steps")
        else:
            if resuming:
                print("the run stopped before its first checkpoint: starting it again from step 0 with its settings")
            if normalize:
                venv = make_vec_normalize(venv, hp.normalize_reward, hp.gamma)
            model = make_model(args.algo, venv, hp, residual=args.residual, seed=args.seed,
                               tensorboard_log=tensorboard_log, verbose=args.verbose)
        if getattr(model, "replay_buffer", None) is not None:
            hp = dataclasses.replace(hp, buffer_size=int(model.buffer_size))
        remaining = args.total_timesteps - model.num_timesteps
        if remaining <= 0:
            print(f"the run is at {model.num_timesteps} >= --total-timesteps {args.total_timesteps} steps: "
                  "nothing to train (give a larger --total-timesteps to continue it)")
            return 0

        # The resume has succeeded: from here on the run directory changes.
        os.makedirs(out_dir, exist_ok=True)
        remove_temporaries(out_dir)
        config = run_config(args, env_kwargs, hp, saved_config, resumed_from, same_run, make_env_id())
        config.update(normalize=normalize, observation=observation,
                      goal_gate_radius=args.goal_gate_radius if args.residual else 0.0)
        atomic_write_json(os.path.join(out_dir, layout.CONFIG_NAME), config)
        print(json.dumps(config, indent=2))

        if args.eval_freq > 0:
            eval_env = _make_venv(env_kwargs, args, observation, 1, args.seed + 10_000)
            if normalize:
                eval_env = make_vec_normalize(eval_env, False, hp.gamma, training=False)
                eval_env.obs_rms = venv.obs_rms  # the training statistics, shared (VecNormalize does not sync them)
        eval_seeds = [args.seed + 10_000 + i for i in range(args.eval_episodes)]
        callbacks = [make_callbacks(out_dir, eval_env, eval_freq=args.eval_freq, eval_seeds=eval_seeds,
                                    verbose=args.verbose)]
        if args.checkpoint_freq > 0:
            callbacks.append(AtomicCheckpointCallback(
                out_dir, max(args.checkpoint_freq // args.n_envs, 1), shield=signals, verbose=args.verbose,
                save_replay_buffer=args.save_replay_buffer and args.checkpoint_replay_buffer))
        callbacks.append(StopTrainingOnSignal(signals))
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
        return 0
    finally:
        for env in (venv, eval_env):
            if env is not None:
                try:
                    env.close()
                except Exception:  # noqa: BLE001  (workers may already be gone)
                    pass


if __name__ == "__main__":
    sys.exit(main())
