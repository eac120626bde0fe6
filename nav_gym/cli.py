"""The command line of the environment: the one syntax of environment settings, the ``evaluate``
command, and the runner every ``nav-gym`` subcommand goes through.

Every command that takes environment settings takes them as ``--env KEY=VALUE`` (repeatable),
typed by :func:`parse_env_setting`. A command is a frozen dataclass whose fields are its options
(tyro turns them into flags; booleans are ``--flag`` / ``--no-flag``) with a ``run(process)``
method; :func:`run_commands` parses one of them and runs it. This package's commands are
``evaluate`` (here) and ``bench`` (:mod:`nav_gym.bench`); ``nav-gym`` itself
(:func:`agents.cli.main`, the top layer) adds ``train`` and ``compare``, which need the packages
built on top of this one. ``python -m nav_gym.cli evaluate|bench`` runs this package's commands alone.

Examples::

    nav-gym evaluate                                  # reference policy, default suite, every core
    nav-gym evaluate --policy no_null_space --scenario all --episodes 100 --workers 2
    nav-gym evaluate --policy runs/sac-sparse/model.zip --scenario cluttered
    nav-gym evaluate --env sensor_noise_std=0.01 --env max_episode_steps=400

Errors in what was asked for (an unknown policy, scenario or robot, a missing model, a bad
environment setting or output folder) print one line on stderr and exit with status 2. Ctrl-C
(or SIGTERM) keeps the finished episodes and their summary in the output folder and exits with
status 130 (143); the same command again resumes the evaluation.
"""

from __future__ import annotations

import dataclasses
import signal
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any

import tyro

from nav_gym.config import parse_setting
from nav_gym.runner import DEFAULT_EPISODES, DEFAULT_SEED

__all__ = ["EnvSettings", "parse_env_setting", "env_settings", "CommandError", "Evaluate", "commands",
           "run_commands", "main"]

PROG = "nav-gym"

EnvSettings = Annotated[tuple[str, ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="KEY=VALUE")]
"""The type of an ``--env`` option: KEY=VALUE texts, repeatable; :func:`env_settings` types them."""


class CommandError(ValueError):
    """A bad argument: reported as one line on stderr naming the parameter, exit status 2."""


def parse_env_setting(text: str) -> tuple[str, Any]:
    """Returns (key, value) of a ``KEY=VALUE`` setting, typed by :func:`nav_gym.config.parse_setting`
    (JSON if it parses, lists as tuples; a bool setting from true/false/1/0/yes/no/on/off).

    Raises CommandError naming ``--env`` for text that is not KEY=VALUE or a bool that means nothing.
    """
    key, sep, raw = str(text).partition("=")
    key = key.strip()
    if not sep or not key.isidentifier():
        raise CommandError(f"--env expects KEY=VALUE (e.g. sensor_noise_std=0.01), got {text!r}")
    try:
        return key, parse_setting(key, raw)
    except ValueError as error:
        raise CommandError(f"--env {text}: {error}") from None


def env_settings(texts: Iterable[str]) -> dict[str, Any]:
    """Returns the settings of repeated ``--env KEY=VALUE`` texts as a dict (a later KEY wins)."""
    return dict(parse_env_setting(text) for text in texts)


@dataclasses.dataclass(frozen=True)
class Evaluate:
    """Evaluate a policy on a fixed suite of seeded episodes: episode i of every scenario resets with seed
    SEED + i, so policies evaluated with one SEED meet the same scenes and dynamics. Prints the outcome and
    performance tables (95% intervals) and writes episodes.csv, summary.csv, summary.json, config.json, plots
    and a video to --out."""

    policy: str = "reference"
    """A built-in policy (nav_gym.policies.POLICY_ENTRY_POINTS: reference, its ablations) or the path of a saved
    model."""
    scenario: Annotated[tuple[str, ...] | None, tyro.conf.arg(metavar="SCENARIO [SCENARIO ...]")] = None
    """One or more scenarios (nav_gym.config.SCENARIOS), or all (default: a saved model's own scenario, else
    sparse cluttered shelf)."""
    episodes: int = DEFAULT_EPISODES
    """Episodes per scenario."""
    seed: int = DEFAULT_SEED
    """Reset seed of episode 0; training uses seeds below the default, so they never overlap."""
    robot: Annotated[str | None, tyro.conf.arg(metavar="ROBOT")] = None
    """Robot (nav_gym.robots.ROBOTS; default: a saved model's robot, else kuka_iiwa)."""
    workers: Annotated[int | None, tyro.conf.arg(metavar="INT")] = None
    """Processes running episodes in parallel; results are identical for any number (default: every core)."""
    out: Annotated[Path | None, tyro.conf.arg(metavar="DIR")] = None
    """Output directory (default: runs/eval-<policy>-<scenarios>, unique per policy); a folder holding this same
    evaluation is resumed."""
    overwrite: bool = False
    """Replace an earlier evaluation with other settings in --out."""
    env: EnvSettings = ()
    """An environment setting KEY=VALUE (an EnvConfig field or max_episode_steps), repeatable."""
    video: bool = True
    """Render the video of episode 0 of each scenario."""
    plots: bool = True
    """Plot the episodes."""
    quiet: bool = False
    """No progress (a bar on a terminal, plain lines when stderr goes to a file)."""

    def run(self, process: bool = False) -> int:
        """Runs the evaluation and prints its tables; returns the exit status."""
        from rich.console import Console

        from nav_gym import evaluation, reporting

        env = env_settings(self.env)
        if self.scenario is not None:
            evaluation.resolve_scenarios(self.scenario)
        spec = evaluation.resolve_policy(self.policy)  # fail before anything is created
        out = self.out
        if out is None:
            default = evaluation.DEFAULT_SUITE
            if spec.kind == "saved" and self.scenario is None:  # named after the scenario it was trained on
                runner = evaluation.open_runner(spec, None, self.robot, env)
                default = (runner.trained_scenario,) if runner.trained_scenario else default
                runner.close()
            out = evaluation.default_out_dir(self.policy, evaluation.resolve_scenarios(self.scenario, default=default))
        start = time.perf_counter()
        records, rows = evaluation.evaluate(
            self.policy, self.scenario, robot=self.robot, episodes=self.episodes, seed=self.seed,
            workers=self.workers, env_kwargs=env, out_dir=out, video=self.video, plots=self.plots,
            progress=not self.quiet, overwrite=self.overwrite)
        elapsed = time.perf_counter() - start
        console = Console()
        reporting.print_table(rows, console=console)
        console.print(f"{len(records)} episodes in {elapsed:.1f} s (seeds {self.seed}..{self.seed + self.episodes - 1} "
                      f"per scenario); files in {out}/:", highlight=False)
        for name in ("config.json", "episodes.csv", "summary.csv", "summary.json"):
            console.print(f"  {name}", highlight=False)
        for folder in ("plots", "videos"):
            for path in sorted((out / folder).glob("*")) if (out / folder).is_dir() else []:
                console.print(f"  {path.relative_to(out)}", highlight=False)
        return 0


def commands() -> dict[str, type]:
    """Returns this package's commands by name (``nav-gym`` adds train and compare: :mod:`agents.cli`)."""
    from nav_gym.bench import Bench

    return {"evaluate": Evaluate, "bench": Bench}


def run_commands(commands: Mapping[str, type], argv: Sequence[str] | None = None, *, process: bool | None = None,
                 prog: str = PROG,
                 description: str = "Set-point navigation of a redundant arm with finite-range sensors.") -> int:
    """Parses `argv` (default ``sys.argv[1:]``) as one of `commands` (name -> command dataclass), runs it and
    returns the exit status: 0 done, 2 a bad argument (one line on stderr), 128 + signal when stopped.
    `process` (default: `argv` is None) tells the command that it is the process, which exits next.

    SIGTERM stops a command as Ctrl-C does (a KeyboardInterrupt), unless the command's class says
    ``handles_stop_signals`` (training saves a checkpoint instead).
    """
    from nav_gym.runner import Interrupted, SetupError

    process = argv is None if process is None else process
    command = tyro.extras.subcommand_cli_from_dict(dict(commands), prog=prog, description=description,
                                                   args=None if argv is None else list(argv))
    name = next(key for key, cls in commands.items() if isinstance(command, cls))
    stopped_by = {"signal": signal.SIGINT}

    def on_sigterm(signum: int, frame: object) -> None:
        stopped_by["signal"] = signal.SIGTERM
        raise KeyboardInterrupt

    previous = None
    try:
        if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL and not getattr(command, "handles_stop_signals", False):
            previous = signal.signal(signal.SIGTERM, on_sigterm)
    except ValueError:  # not the main thread
        pass
    try:
        return command.run(process=process)
    except (SetupError, CommandError) as error:
        print(f"{prog} {name}: error: {' '.join(str(error).split())}", file=sys.stderr)
        return 2
    except Interrupted as stop:
        kept = f"; finished episodes and their summary are in {stop.out_dir}/ (the same command resumes)" \
            if stop.out_dir is not None else ""
        print(f"{prog} {name}: interrupted after {stop.done} of {stop.total} episodes{kept}", file=sys.stderr)
        return 128 + stopped_by["signal"]
    except KeyboardInterrupt:
        print(f"{prog} {name}: interrupted", file=sys.stderr)
        return 128 + stopped_by["signal"]
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None, process: bool | None = None) -> int:
    """Runs ``evaluate`` or ``bench`` with `argv` (default: ``sys.argv[1:]``); returns the exit status."""
    return run_commands(commands(), argv, process=process)


if __name__ == "__main__":  # python -m nav_gym.cli: run the imported module, whose classes the commands share
    from nav_gym.cli import main as _main

    sys.exit(_main())
