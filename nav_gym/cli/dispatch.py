"""The runner every ``nav-gym`` subcommand goes through, and this package's commands.

A command is a frozen dataclass whose fields are its options (tyro turns them into flags;
booleans are ``--flag`` / ``--no-flag``) with a ``run(process)`` method; :func:`run_commands`
parses one of them and runs it. This package's commands are ``evaluate``
(:mod:`nav_gym.cli.evaluate`) and ``bench`` (:mod:`nav_gym.cli.bench`); ``nav-gym`` itself
(:func:`agents.cli.main`, the top layer) adds ``train`` and ``compare``, which need the packages
built on top of this one. ``python -m nav_gym.cli evaluate|bench`` runs this package's commands alone.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Mapping, Sequence

import tyro

from nav_gym.cli.bench import Bench
from nav_gym.cli.evaluate import Evaluate
from nav_gym.cli.settings import CommandError
from nav_gym.evaluation.runner import Interrupted, SetupError

__all__ = ["PROG", "commands", "run_commands", "main"]

PROG = "nav-gym"


def commands() -> dict[str, type]:
    """Returns this package's commands by name (``nav-gym`` adds train and compare: :mod:`agents.cli`)."""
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

