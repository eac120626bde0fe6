"""``nav-gym``: the command line, one entry point with five subcommands (tyro).

* ``nav-gym evaluate``: a policy on a fixed suite of seeded episodes (:class:`nav_gym.cli.evaluate.Evaluate`);
* ``nav-gym train``: a residual or pure RL policy (:class:`Train`; ``python train.py`` is the same);
* ``nav-gym select``: a run's shipped model, chosen on the validation seeds (:class:`Select`);
* ``nav-gym compare``: the comparison study on Ray (:class:`agents.study.compare.Compare`);
* ``nav-gym bench``: throughput of the environment (:class:`nav_gym.cli.bench.Bench`).

``nav-gym <command> --help`` lists a command's options. Environment settings are ``--env KEY=VALUE``
(repeatable) in every command; booleans are ``--flag`` / ``--no-flag``. A bad argument prints one
line on stderr naming it and exits with status 2; Ctrl-C exits with 130, SIGTERM with 143.

This module is the top of the dependency chain (nav_gym <- baselines <- agents <- this): the
environment's own commands live in :mod:`nav_gym.cli`, which never imports the packages above it,
and this module adds the three that need them. Training and the study load SB3, torch and Ray only
when they run, so ``nav-gym evaluate`` and ``--help`` do not.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Sequence
from typing import ClassVar

import tyro

from agents.rl.validation import SELECTION_ALPHA, VALIDATION_EPISODES
from agents.study.compare import Compare
from agents.training.settings import TrainSettings
from nav_gym.cli import Bench, CommandError, Evaluate, run_commands

__all__ = ["Train", "Select", "commands", "main", "train_main", "compare_main"]


@dataclasses.dataclass
class Train(TrainSettings):
    """Train a residual (a = clip(a_ref + scale * a_res, -1, 1)) or pure RL policy on NavGym/RedundantArmNav-v1."""

    handles_stop_signals: ClassVar[bool] = True
    """SIGINT/SIGTERM end training at the next step with a checkpoint (agents.training.signals), not a KeyboardInterrupt."""

    def run(self, process: bool = False) -> int:
        """Trains with these settings (:func:`agents.training.run.train`); `process`: the command is the process,
        which exits next."""
        from agents.training.run import train  # SB3 and torch load when a run starts

        return train(self, process)


@dataclasses.dataclass
class Select:
    """Choose a run's shipped model on the validation seeds (agents/training/selection.py): the candidate that beats
    the step-0 model (the reference) by a one-sided exact McNemar test, else the reference; writes
    <run>/selection.json, which nav-gym evaluate --policy <run> follows."""

    run_dir: tyro.conf.Positional[str]
    """The run directory (trained with --eval-freq > 0, which keeps the candidates in eval/models/)."""
    episodes: int = VALIDATION_EPISODES
    """Validation episodes per candidate (seeds 50000 + i)."""
    alpha: float = SELECTION_ALPHA
    """Family-wise level of the test (divided by the number of candidates)."""

    def run(self, process: bool = False) -> int:
        """Plays the candidates and writes selection.json (:func:`agents.training.selection.select_run`)."""
        from agents.training.selection import select_run  # SB3 and torch load when a selection runs

        if not 1 <= self.episodes <= VALIDATION_EPISODES:
            raise CommandError(f"--episodes must be an integer in [1, {VALIDATION_EPISODES}] (the validation seeds), "
                               f"got {self.episodes}")
        if not 0.0 < self.alpha < 1.0:
            raise CommandError(f"--alpha must be a finite number in (0, 1), got {self.alpha}")
        if not os.path.isdir(self.run_dir):
            raise CommandError(f"RUN_DIR {self.run_dir!r} is not a run directory")
        try:
            select_run(self.run_dir, self.episodes, self.alpha)
        except (ValueError, FileNotFoundError) as error:
            raise CommandError(str(error)) from None
        return 0


def commands() -> dict[str, type]:
    """Returns every ``nav-gym`` command by name, in the order ``nav-gym --help`` lists them."""
    return {"evaluate": Evaluate, "train": Train, "select": Select, "compare": Compare, "bench": Bench}


def main(argv: Sequence[str] | None = None, process: bool | None = None) -> int:
    """Runs ``nav-gym`` with `argv` (default: ``sys.argv[1:]``); returns the exit status."""
    return run_commands(commands(), argv, process=process)


def train_main(argv: Sequence[str] | None = None) -> int:
    """``python train.py``: runs ``nav-gym train`` with `argv` (default: ``sys.argv[1:]``); returns the exit code
    (0 done, 2 bad arguments, 130 SIGINT, 143 SIGTERM)."""
    return main(["train", *(sys.argv[1:] if argv is None else argv)], process=argv is None)


def compare_main(argv: Sequence[str] | None = None) -> int:
    """``nav-gym-compare``: runs ``nav-gym compare`` with `argv` (default: ``sys.argv[1:]``)."""
    return main(["compare", *(sys.argv[1:] if argv is None else argv)], process=argv is None)


if __name__ == "__main__":  # python -m agents.cli: run the imported module, whose classes the commands share
    from agents.cli import main as _main

    sys.exit(_main())
