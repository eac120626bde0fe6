"""``nav-gym``: the command line, one entry point with five subcommands (tyro).

* ``nav-gym evaluate``: a policy on a fixed suite of seeded episodes (:class:`nav_gym.cli.Evaluate`);
* ``nav-gym train``: a residual or pure RL policy (:class:`agents.training.settings.Train`; ``python train.py`` is the same);
* ``nav-gym select``: a run's shipped model on the validation seeds (:class:`agents.training.selection.Select`);
* ``nav-gym compare``: the comparison study on Ray (:class:`agents.study_cli.Compare`);
* ``nav-gym bench``: throughput of the environment (:class:`nav_gym.bench.Bench`).

``nav-gym <command> --help`` lists a command's options. Environment settings are ``--env KEY=VALUE``
(repeatable) in every command; booleans are ``--flag`` / ``--no-flag``. A bad argument prints one
line on stderr naming it and exits with status 2; Ctrl-C exits with 130, SIGTERM with 143.

This module is the top of the dependency chain (nav_gym <- baselines <- agents <- this): the
environment's own commands live in :mod:`nav_gym.cli`, which never imports the packages above it,
and this module adds the two that need them. Each command's module is imported only when it is
run or its options are listed, so ``nav-gym evaluate`` does not load SB3.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

__all__ = ["commands", "main"]


def commands() -> dict[str, type]:
    """Returns every ``nav-gym`` command by name, in the order ``nav-gym --help`` lists them."""
    from agents.training.selection import Select
    from agents.study_cli import Compare
    from agents.training.settings import Train
    from nav_gym import cli

    env_commands = cli.commands()
    return {"evaluate": env_commands["evaluate"], "train": Train, "select": Select, "compare": Compare,
            "bench": env_commands["bench"]}


def main(argv: Sequence[str] | None = None, process: bool | None = None) -> int:
    """Runs ``nav-gym`` with `argv` (default: ``sys.argv[1:]``); returns the exit status."""
    from nav_gym.cli.dispatch import run_commands

    return run_commands(commands(), argv, process=process)


if __name__ == "__main__":  # python -m agents.cli: run the imported module, whose classes the commands share
    from agents.cli import main as _main

    sys.exit(_main())
