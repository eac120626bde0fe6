"""``nav-gym evaluate``: a policy on a fixed suite of seeded episodes (:class:`Evaluate`).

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
import time
from pathlib import Path
from typing import Annotated

import tyro
from rich.console import Console

from nav_gym import evaluation
from nav_gym.cli.settings import EnvSettings, env_settings
from nav_gym.evaluation.runner import DEFAULT_EPISODES, DEFAULT_SEED
from nav_gym.reporting.summary import print_table

__all__ = ["Evaluate"]


@dataclasses.dataclass(frozen=True)
class Evaluate:
    """Evaluate a policy on a fixed suite of seeded episodes: episode i of every scenario resets with seed
    SEED + i, so policies evaluated with one SEED meet the same scenes and dynamics. Prints the outcome and
    performance tables (95% intervals) and writes episodes.csv, summary.csv, summary.json, config.json, plots
    and a video to --out."""

    policy: str = "reference"
    """A built-in policy (nav_gym.evaluation.policies.POLICY_ENTRY_POINTS: reference, its ablations) or the path of a saved
    model: a run directory means the model its selection.json chose on the validation seeds (the reference's
    step-0 model unless a candidate beat it; agents/training/selection.py), <run>/model.zip the final model."""
    scenario: Annotated[tuple[str, ...] | None, tyro.conf.arg(metavar="SCENARIO [SCENARIO ...]")] = None
    """One or more scenarios (nav_gym.envs.config.SCENARIOS), or all (default: a saved model's own scenario, else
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
        print_table(rows, console=console)
        console.print(f"{len(records)} episodes in {elapsed:.1f} s (seeds {self.seed}..{self.seed + self.episodes - 1} "
                      f"per scenario); files in {out}/:", highlight=False)
        for name in ("config.json", "episodes.csv", "summary.csv", "summary.json"):
            console.print(f"  {name}", highlight=False)
        for folder in ("plots", "videos"):
            for path in sorted((out / folder).glob("*")) if (out / folder).is_dir() else []:
                console.print(f"  {path.relative_to(out)}", highlight=False)
        return 0

