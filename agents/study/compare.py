"""``nav-gym compare``: run the comparison study on Ray, on this machine or on a cluster.

Examples::

    nav-gym compare --dry-run                                 # the plan, what is done, the cost estimate
    nav-gym compare --out results/comparison                  # the study; stop it any time, rerun to resume
    nav-gym compare --rerun-other-commits                     # rerun the finished tasks made by other code
    nav-gym compare --address auto --out results/comparison   # the same study on a running Ray cluster
    nav-gym compare --settings sparse --methods reference residual_sac --seeds 0 --timesteps 2000 \\
        --eval-episodes 5 --out /tmp/smoke                    # a smoke run

(``nav-gym-compare ...`` and ``python -m agents.study.compare ...`` are the same command.) Without
``--address`` a local Ray instance with one CPU per core (``--cpus`` to change it) runs one task
per CPU. Exit status: 0 every task done, 1 some task failed twice (the report covers the rest),
2 bad arguments, 130 stopped by SIGINT (Ctrl-C), 143 by SIGTERM: either cancels the running
tasks, logs the stop and shuts the local Ray instance down.
"""

from __future__ import annotations

import dataclasses
import signal
import sys
from pathlib import Path
from typing import Annotated

import tyro

from agents.study.config import StudyConfig
from nav_gym import _moved
from nav_gym.cli.settings import CommandError, options_of
from nav_gym.validation import positive_int

__all__ = ["Compare"]

__getattr__ = _moved.moved_names(__name__)  # names that moved: an error naming their new place


@dataclasses.dataclass(frozen=True)
class Compare:
    """Run the comparison study: train the learned methods, evaluate every method, report (stop it at any
    moment; the same command resumes it). Needs Ray core: pip install ".[study]" (--dry-run does not)."""

    study: Annotated[StudyConfig, tyro.conf.OmitArgPrefixes] = StudyConfig()
    """The study."""
    out: Path = Path("results/comparison")
    """Study folder: finished tasks found there are skipped."""
    address: str | None = None
    """Ray cluster to run on ("auto": the one this machine belongs to); default: a local instance."""
    cpus: int | None = None
    """CPUs of the local Ray instance (default: every core)."""
    dry_run: bool = False
    """Print the plan and its cost estimate; run nothing."""
    git_commit: bool = False
    """Not supported: version control is yours; commit the study folder with git when you choose."""
    replace_unreproduced: bool = False
    """A finished run whose model a video needs is rerun; if the rerun does not reproduce its held-out
    episodes, replace the run with it (its result.json keeps the replaced figures) instead of failing."""
    rerun_other_commits: bool = False
    """Rerun (and replace) the finished tasks that ran at another commit than the code that runs now, so that
    every task of the study is at one commit, which the bar needs (the plan lists them either way)."""

    def run(self, process: bool = False) -> int:
        """Runs (or with --dry-run plans) the study; returns 0, or 1 if some task failed twice."""
        from agents.study.run import run_study  # Ray, SB3 and torch load when a study runs, not for --help
        from agents.training.signals import exit_code, ignore_stop_signals

        if self.git_commit:
            raise CommandError(f"--git-commit is not supported: nav-gym compare writes results and leaves version "
                               f"control to you; drop the flag and commit the study folder yourself "
                               f"(git add {self.out} && git commit)")
        try:
            if self.cpus is not None:
                positive_int("--cpus", self.cpus)
            failed = run_study(self.study, self.out, command=["nav-gym", "compare", *self.argv()],
                               address=self.address, num_cpus=self.cpus, dry_run=self.dry_run,
                               replace_unreproduced=self.replace_unreproduced,
                               rerun_other_commits=self.rerun_other_commits)
        except ValueError as error:
            raise CommandError(str(error)) from None
        except KeyboardInterrupt as stop:

            if process:  # the process exits next: a signal pressed again must not turn that into a traceback
                ignore_stop_signals()
            print("nav-gym compare: stopped; finished tasks are kept, run the same command again to resume",
                  file=sys.stderr)
            return exit_code(getattr(stop, "signum", signal.SIGINT))
        return 1 if failed else 0

    def argv(self) -> list[str]:
        """Returns the options that differ from the defaults, as the command line that asks for this study."""
        return [*options_of(self.study, StudyConfig()), *options_of(self, Compare(), skip=("study",))]
