"""The typed settings of a training run (:class:`TrainSettings`, the options of ``nav-gym train``), their JSON
form, and the translation of the older spellings of its arguments, so that a run or a study task recorded
with them compares equal.

Code that trains builds a :class:`TrainSettings` and calls :func:`agents.training.run.train` with it (the
study does); the command line parses one (``nav-gym train``: :class:`agents.cli.Train`). A task records
its settings as JSON (:func:`settings_json`, read back by :func:`settings_from_json`) and, for a reader,
the command that asks for them (:func:`command_line`).

Environment settings are ``--env KEY=VALUE`` (repeatable, :func:`nav_gym.cli.settings.parse_env_setting`);
booleans are ``--flag`` / ``--no-flag``. Runs recorded before that (``config.json``'s ``args``, a
study's ``train_argv``) wrote ``--env-kwargs '{json}'`` and ``--her True``: :func:`upgrade_argv`
and :func:`upgrade_saved_args` translate them, and :func:`canonical_env` writes a set of
settings one way only, so equal settings compare equal whatever their spelling.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import json
import shlex
from collections.abc import Sequence
from typing import Annotated, Any

import tyro

from agents.rl.residual import DEFAULT_GOAL_GATE_RADIUS, DEFAULT_RESIDUAL_SCALE
from agents.rl.run_files import default_run_dir
from agents.rl.validation import VALIDATION_SEED, highest_training_seed
from nav_gym import _moved
from nav_gym.cli.settings import CommandError, EnvSettings, env_settings, options_of
from nav_gym.envs.config import EnvConfig
from nav_gym.envs.env import DEFAULT_MAX_EPISODE_STEPS
from nav_gym.evaluation.output import OutputError, check_writable_folder
from nav_gym.evaluation.runner import DEFAULT_SEED

__all__ = ["TrainSettings", "RUN_FIELDS", "checked_run_dir", "canonical_env", "upgrade_argv",
           "upgrade_saved_args", "parse_argv", "settings_of", "settings_json", "settings_from_json", "command_line",
           "train_overrides", "OFF_POLICY_ONLY", "PPO_ONLY"]

_SEED_HELP = (f"Seed of the model and of the training envs (env i gets seed + i): from 0 to {VALIDATION_SEED} - "
              f"--n-envs, {highest_training_seed(1)} with one env, so training never meets the validation seeds "
              f"(>= {VALIDATION_SEED}, agents.rl.validation) or the held-out suite's (>= {DEFAULT_SEED}).")


@dataclasses.dataclass
class TrainSettings:
    """A residual (a = clip(a_ref + scale * a_res, -1, 1)) or pure RL run on the current env id (nav_gym.ENV_ID)."""

    algo: str = "sac"
    """Algorithm: a name of agents.rl.hyperparameters.HYPERPARAMETERS (sac, td3, ppo; defaults from rl-baselines3-zoo)."""
    residual: bool = True
    """Learn a residual on top of the reference controller (--no-residual: pure RL on the unwrapped env)."""
    residual_scale: float = DEFAULT_RESIDUAL_SCALE
    """Scale of the residual (> 0): at most this fraction of the action range is added to a_ref."""
    goal_gate_radius: float = DEFAULT_GOAL_GATE_RADIUS
    """Residual runs: the residual fades out linearly within this distance (m) of the goal, so the goal stays an
    equilibrium (0: no gate; agents/rl/residual.py)."""
    residual_family: str = "velocity"
    """Residual runs: what the learned action changes (agents.rl.residual_family): velocity (a joint-velocity residual
    on a_ref), setpoint (an offset of the goal given to the reference, held for --setpoint-hold steps) or
    setpoint_range (a wider offset, and the controller's sensing range as a fourth action)."""
    stall_gate: bool = False
    """velocity residual: the residual acts only once the reference has stalled (agents.rl.stall_gate)."""
    stall_window: int = 50
    """Stall gate: W, the control steps over which progress is measured."""
    stall_min_progress: float = 0.01
    """Stall gate: epsilon (m), the progress over W steps at or below which the reference has stalled."""
    setpoint_radius: float | None = None
    """set-point residuals: r (m), the offset fades out linearly within r of the goal (default: the family's, 0.3 for
    setpoint, 1.0 for setpoint_range; agents.rl.residual_family.FAMILY_SETPOINT)."""
    setpoint_max_offset: float | None = None
    """set-point residuals: delta_max (m) < r, the largest offset of the goal (default: the family's, 0.2 or 0.8)."""
    setpoint_hold: int | None = None
    """set-point residuals: k, control steps each offset is held (default: the family's, 5; the learner counts
    decisions; its step counts and gamma are converted: agents/training/run.py)."""
    setpoint_min_sensing_range: float | None = None
    """setpoint_range residual: r_min (m), the shortest sensing range its fourth action can set, in (r_s,min, r_s,max]
    (default: the family's, 0.2)."""
    scenario: str = EnvConfig.scenario
    """Scenario of the environment (nav_gym.envs.config.SCENARIOS)."""
    robot: str = EnvConfig.robot
    """Robot (nav_gym.robots.ROBOTS)."""
    max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS
    """Time limit of an episode in control steps (the env id's default; at 25 Hz, 25 steps = 1 s)."""
    env: EnvSettings = ()
    """A further environment setting KEY=VALUE (an EnvConfig field), repeatable, e.g. --env n_sensors=6; a pair as
    "mass_scale_range=(0.8,1.1)" or [0.8,1.1]."""
    total_timesteps: int = 200_000
    """Total env steps of the run; with --resume, the total including the steps already done."""
    n_envs: int = 1
    """Parallel envs: SubprocVecEnv when > 1, DummyVecEnv when 1."""
    seed: Annotated[int, tyro.conf.arg(help=_SEED_HELP)] = 0
    out_dir: str | None = None
    """Run directory (default runs/<algo>_<residual|pure>_<scenario>_<robot>_seed<seed>; with --resume, the resumed run's)."""
    eval_freq: int = 10_000
    """Evaluate at step 0 and every this many env steps on a separate env (curve in eval/curve.csv, episodes in
    eval/episodes.csv, the model of each point in eval/models/); keep the best model, never worse than the step-0
    policy (0: never)."""
    eval_episodes: int = 50
    """Episodes per periodic evaluation: the first this many validation seeds (agents.rl.validation: 50000 + i), the
    same each time."""
    oracle_demonstrations: int = 0
    """Set-point residual runs (SAC/TD3, one training env): before learning, play this many episodes guided by the
    oracle (privileged: the true scene; needs OMPL, pip install ".[oracle]") into the replay buffer, as set-point
    actions (agents.rl.demonstrations; seeds 45000 + i). 0: none."""
    select_episodes: int = 200
    """Residual runs: after training, choose the shipped model on this many validation episodes (agents.training.selection: the candidate
    that beats the step-0 model, the reference, by a one-sided exact McNemar test, else the reference; needs
    --eval-freq > 0, whose points are the candidates); written to selection.json, which nav-gym evaluate --policy
    <run dir> follows (0: no selection, the run directory means model.zip)."""
    checkpoint_freq: int = 50_000
    """Save a checkpoint every this many env steps (0: never)."""
    actor_learning_rate_factor: float | None = None
    """SAC/TD3 residual runs: override the actor's learning rate as a fraction of --learning-rate."""
    actor_l2_weight: float | None = None
    """SAC/TD3 residual runs: override the weight of mean(a_res^2) in the actor loss (agents.rl.regularised_actor)."""
    actor_q_normalised: tyro.conf.DisallowNone[bool | None] = None
    """SAC/TD3 residual runs: divide the actor's Q term by mean |Q| of the batch (TD3+BC's normalisation)."""
    critic_layer_norm: tyro.conf.DisallowNone[bool | None] = None
    """SAC/TD3: LayerNorm after every hidden layer of the critics (agents.rl.critics)."""
    warmup_noise_std: float | None = None
    """SAC/TD3 residual runs: override the std of the Gaussian warm-up residual (residual units)."""
    log_std_init: float | None = None
    """SAC/PPO: override the initial log std of the policy's Gaussian."""
    critic_burn_in_until: int | None = None
    """SAC/TD3: override the env step until which only the critic learns (actor and entropy coefficient frozen)."""
    reference_batch_share: float | None = None
    """SAC/TD3 residual runs: draw this share of every batch from the reference's own transitions (stored residual 0;
    agents.rl.batch_shares; one training env, flat observation; default 0: uniform batches)."""
    demonstration_batch_share: float | None = None
    """SAC/TD3 residual runs with --oracle-demonstrations: draw this share of every batch from the demonstrations'
    transitions (agents.rl.batch_shares; default 0: as uniformly as every other row, a share that shrinks as the run's
    own steps are stored)."""
    progressive_exploration_steps: int | None = None
    """SAC/TD3 residual runs: over this many env steps after --learning-starts the explored residual is on with a
    probability rising linearly from 0 to 1 at each step, else 0 (progressive exploration; default 0: always on)."""
    release_critic_corr: float | None = None
    """SAC/TD3 residual runs: after the burn-in, keep the actor frozen until a curve point measures the critic's
    correlation with the Monte-Carlo return at or above this, in [-1, 1] (needs --eval-freq > 0 and the flat
    observation; default: released at --critic-burn-in-until)."""
    observation: str | None = None
    """SAC/TD3: override the learner's observation: flat (n-step returns) or goal_dict (the Dict, for HER)."""
    n_step_return: int | None = None
    """SAC/TD3: override n of the n-step returns (flat observation)."""
    normalize: tyro.conf.DisallowNone[bool | None] = None
    """VecNormalize the observations (all keys but reference_action); default: on for the Dict observation (as the
    zoo does for Fetch/PandaReach) and PPO, off for the flat one, which is already scaled by its bounds."""
    her: tyro.conf.DisallowNone[bool | None] = None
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
    """Continue a run: its directory or a model .zip in it. Every option left at its default is the run's own (its
    settings, --eval-freq, --checkpoint-freq, --seed, ...; --total-timesteps: its target); one given applies from here."""
    progress_bar: bool = True
    """Show SB3's progress bar."""
    tensorboard: bool = True
    """Write TensorBoard logs to <out_dir>/tb."""
    torch_threads: int = 1
    """torch.set_num_threads: 1 is fastest for these small networks on a shared machine."""
    verbose: int = 1
    """SB3 verbosity (0, 1, 2)."""


SETPOINT_OPTIONS = {"setpoint_radius": "radius", "setpoint_max_offset": "max_offset", "setpoint_hold": "hold",
                    "setpoint_min_sensing_range": "min_sensing_range"}
"""The ``--setpoint-*`` options and the :class:`agents.rl.setpoint.SetpointSettings` field each sets (None: the
family's default, agents.rl.residual_family.FAMILY_SETPOINT)."""

RUN_FIELDS = ("algo", "residual", "residual_scale", "goal_gate_radius", "residual_family", "stall_gate", "stall_window",
              "stall_min_progress", "setpoint_radius", "setpoint_max_offset", "setpoint_hold", "setpoint_min_sensing_range",
              "warmup_noise_std",
              "log_std_init", "scenario", "robot", "max_episode_steps",
              "env",
              "n_envs", "normalize", "her", "observation", "n_step_return", "critic_burn_in_until",
              "release_critic_corr", "progressive_exploration_steps", "reference_batch_share", "demonstration_batch_share",
              "actor_learning_rate_factor", "actor_l2_weight", "actor_q_normalised", "critic_layer_norm",
              "oracle_demonstrations", "learning_rate", "gamma", "batch_size", "net_arch", "learning_starts", "buffer_size", "n_steps", "n_epochs")
"""Fields that define a run: on --resume they must equal the saved run's (or be left at their defaults)."""

OFF_POLICY_ONLY = ("learning_starts", "buffer_size", "her", "observation", "n_step_return", "critic_burn_in_until",
                   "release_critic_corr", "progressive_exploration_steps", "reference_batch_share", "demonstration_batch_share",
                   "actor_learning_rate_factor", "actor_l2_weight", "actor_q_normalised",
                   "critic_layer_norm", "warmup_noise_std")
PPO_ONLY = ("n_steps", "n_epochs")
"""Hyperparameter overrides that apply to SAC and TD3 only, to PPO only."""

__getattr__ = _moved.moved_names(__name__)  # names that moved: an error naming their new place


_TRISTATE_FLAGS = tuple(f.name for f in dataclasses.fields(TrainSettings) if "DisallowNone" in str(f.type))
"""Booleans that default to None (decided by the run: --normalize) and were once written --name True|False|None."""


def checked_run_dir(settings: TrainSettings) -> str:
    """Returns the run directory `settings` write to (--out-dir, else the default one), once it is known to be a
    folder this process can write to (nothing is left made); raises CommandError, one line naming --out-dir."""
    folder = settings.out_dir if settings.out_dir is not None else \
        default_run_dir(settings.algo, settings.residual, settings.scenario, settings.robot, settings.seed)
    try:
        check_writable_folder(folder, "--out-dir")
    except OutputError as error:
        raise CommandError(str(error)) from None
    return folder


def canonical_env(settings: dict[str, Any] | Sequence[str]) -> tuple[str, ...]:
    """Returns environment settings (a dict, or KEY=VALUE texts) as KEY=JSON texts sorted by key: one spelling
    per set of settings (``n_sensors=6`` and ``n_sensors=6.0`` stay different; ``[0.9,1.1]`` and ``[0.9, 1.1]`` do not)."""
    values = settings if isinstance(settings, dict) else env_settings(settings)
    return tuple(f"{key}={json.dumps(values[key])}" for key in sorted(values))


def upgrade_argv(argv: Sequence[str]) -> list[str]:
    """Returns train arguments with the older spellings translated: ``--env-kwargs JSON`` becomes one
    ``--env KEY=VALUE`` per field, ``--her True|False`` (every boolean that defaults to None) ``--her`` /
    ``--no-her``, and ``--her None`` nothing."""
    argv, out, i = list(argv), [], 0
    flags = {f"--{name.replace('_', '-')}" for name in _TRISTATE_FLAGS}
    while i < len(argv):
        token = argv[i]
        name, sep, inline = token.partition("=")
        value = inline if sep else (argv[i + 1] if i + 1 < len(argv) else None)
        step = 1 if sep else 2
        if name == "--env-kwargs" and value is not None:
            try:
                fields = json.loads(value)
            except json.JSONDecodeError:
                fields = None
            if isinstance(fields, dict):
                out += [part for text in canonical_env(fields) for part in ("--env", text)]
                i += step
                continue
        if name in flags and value in ("True", "False", "None"):
            out += [] if value == "None" else [name if value == "True" else f"--no-{name[2:]}"]
            i += step
            continue
        out.append(token)
        i += 1
    return out


def upgrade_saved_args(saved: dict[str, Any]) -> dict[str, Any]:
    """Returns a run's saved ``args`` (config.json) with an older ``env_kwargs`` JSON text as ``env``."""
    saved = dict(saved)
    if "env_kwargs" in saved and "env" not in saved:
        text = saved.pop("env_kwargs")
        try:
            fields = json.loads(text) if isinstance(text, str) else text
        except json.JSONDecodeError:
            fields = None
        if isinstance(fields, dict):
            saved["env"] = list(canonical_env(fields))
    return saved


def parse_argv(argv: Sequence[str]) -> TrainSettings:
    """Returns the settings a recorded argument list asks for (older spellings accepted; SystemExit from tyro
    for a bad argument)."""
    return tyro.cli(TrainSettings, args=upgrade_argv(argv))


def settings_json(settings: TrainSettings) -> dict[str, Any]:
    """Returns `settings` as JSON types with the environment settings in canonical form: equal settings give
    equal dicts, whatever the spelling they were given in."""
    return json.loads(json.dumps({**dataclasses.asdict(settings), "env": list(canonical_env(settings.env))}))


def settings_from_json(fields: dict[str, Any]) -> TrainSettings:
    """Returns the settings :func:`settings_json` wrote (its lists as the tuples the fields hold)."""
    return TrainSettings(**{key: tuple(value) if isinstance(value, list) else value for key, value in fields.items()})


def settings_of(argv: Sequence[str]) -> dict[str, Any]:
    """Returns :func:`settings_json` of a recorded argument list: two lists that ask for the same run give equal
    dicts, whatever their spelling or order."""
    return settings_json(parse_argv(argv))


def command_line(settings: TrainSettings) -> list[str]:
    """Returns the ``nav-gym train`` options that ask for `settings` (those that differ from the defaults)."""
    return options_of(settings, TrainSettings(), repeated=("env",))


def _parser_message(text: str) -> str:
    """Returns the last line of the parser's output that says something before tyro's "For full helptext" hint
    (which wraps over several lines when the program's path is long), box drawing dropped."""
    lines = [line.strip(" \t│╭╮╰╯─-") for line in text.splitlines()]
    hint = next((i for i, line in enumerate(lines) if line.startswith("For full helptext")), len(lines))
    lines = [line for line in lines[:hint] if line]
    return lines[-1] if lines else "(no output)"


_BOOLEANS = {f.name for f in dataclasses.fields(TrainSettings) if "bool" in str(f.type)}


def train_overrides(text: str) -> dict[str, Any]:
    """Returns the fields that a text of further ``nav-gym train`` options (``--learning-starts 500 --her``)
    sets, typed; ``env`` as KEY=VALUE texts, to add to a run's own. Each text is parsed once.

    Raises ValueError naming ``train_args`` with the parser's own message for options ``nav-gym train``
    does not take (older spellings included: those are read back from recorded runs only).
    """
    return dict(_parsed_overrides(text))


@functools.lru_cache(maxsize=32)
def _parsed_overrides(text: str) -> tuple[tuple[str, Any], ...]:
    tokens = shlex.split(text)
    stream = io.StringIO()
    try:
        with contextlib.redirect_stdout(stream), contextlib.redirect_stderr(stream):
            parsed = tyro.cli(TrainSettings, args=tokens)
    except SystemExit:
        raise ValueError(f"train_args: train.py rejects them: {_parser_message(stream.getvalue())}") from None
    named = set()
    for token in tokens:
        if token.startswith("--"):
            name = token[2:].partition("=")[0].replace("-", "_")
            named.add(name[3:] if name.startswith("no_") and name[3:] in _BOOLEANS else name)
    return tuple((name, getattr(parsed, name)) for name in sorted(named) if name in parsed.__dataclass_fields__)
