"""Model selection on the validation seeds: the model a run ships is never worse than the reference by construction.

The candidates are the models the periodic evaluation kept (``eval/models/model_<N>_steps.zip``,
:mod:`agents.training.periodic_evaluation`) and the final ``model.zip``; the step-0 model is the reference
itself (an untrained residual's action is exactly the reference's, tests/test_residual_families.py).
Each is played on the same :data:`agents.rl.validation.VALIDATION_EPISODES` validation episodes (seeds
50000-50199, apart from training and from the held-out 100000-100099) and compared with the step-0
model episode by episode:

* gains = episodes the candidate succeeds in and the reference does not, losses the converse;
* p = the one-sided exact McNemar p-value of the gains against the losses
  (:func:`nav_gym.reporting.statistics.exact_mcnemar`, "greater");
* a candidate qualifies when p < alpha / m (Bonferroni over the m candidates besides the reference,
  alpha = :data:`ALPHA`, so the chance of shipping a model that is no better than the reference stays
  below alpha however many candidates there are) and its collision rate is at most the reference's
  plus :data:`COLLISION_MARGIN`;
* the chosen model is the qualifying candidate with the highest validation success (then fewer
  collisions, then fewer env steps); if none qualifies, the step-0 model: the reference.

Only the candidates whose learning-curve point (the first ``eval_episodes`` of the same validation seeds,
``eval/curve.csv``) succeeded more often than the step-0 point, with collisions within the margin, are
played on all the validation episodes: the others cannot be shipped, and playing them costs
``VALIDATION_EPISODES`` episodes each. m stays the number of all candidates, so this screening only
removes candidates and the family-wise bound alpha still holds. A candidate screened out is listed with
its curve point.

:func:`select_run` writes ``<run>/selection.json`` (the rule, every candidate's figures, the choice and
why, and the final model's figures beside it, so nobody mistakes selection for learning), and
``nav-gym evaluate --policy <run dir>`` evaluates the chosen model (:func:`agents.rl.run_files.run_files`);
``<run dir>/model.zip`` names the final model explicitly. Each candidate's episodes are kept in
``<run>/selection/model_<N>_steps.csv`` as they finish, so an interrupted selection resumes.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import json
import os
import re
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from agents.rl.loading import load_trained_policy
from agents.rl.run_files import CONFIG_NAME, MODEL_NAME, SELECTION, SELECTION_NAME, model_steps
from agents.rl.validation import (COLLISION_MARGIN, SELECTION_ALPHA, VALIDATION_EPISODES, VALIDATION_SEED,
                                  validation_seeds)
from agents.training.csv_rows import append_rows
from agents.training.periodic_evaluation import read_curve
from nav_gym.evaluation.episode import run_episode
from nav_gym.reporting import write_json
from nav_gym.reporting.statistics import exact_mcnemar, wilson_interval
from nav_gym.validation import number

__all__ = ["ALPHA", "COLLISION_MARGIN", "Outcomes", "Verdict", "choose", "candidate_models", "select_run"]

ALPHA = SELECTION_ALPHA
"""Family-wise level of the one-sided test that a candidate beats the reference."""
SELECTION_FIELDS = ("seed", "success", "collision", "return", "final_distance")
"""Columns of ``selection/model_<N>_steps.csv``: one validation episode of a candidate a row."""

_POINT_MODEL = re.compile(r"^model_(\d+)_steps\.zip$")


@dataclasses.dataclass(frozen=True)
class Outcomes:
    """One candidate's validation episodes: success and collision per seed, in the order of ``seeds``."""

    steps: int
    model: str
    seeds: tuple[int, ...]
    success: tuple[bool, ...]
    collision: tuple[bool, ...]

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.success))

    @property
    def collision_rate(self) -> float:
        return float(np.mean(self.collision))


@dataclasses.dataclass(frozen=True)
class Verdict:
    """A candidate against the reference: paired counts, p-value, whether it qualifies."""

    outcomes: Outcomes
    gains: int
    losses: int
    p_value: float
    qualifies: bool


def _verdict(candidate: Outcomes, reference: Outcomes, threshold: float, collision_margin: float) -> Verdict:
    if candidate.seeds != reference.seeds:
        raise ValueError(f"candidate at {candidate.steps} steps was played on other seeds than the reference")
    ours, theirs = np.asarray(candidate.success), np.asarray(reference.success)
    gains, losses = int(np.sum(ours & ~theirs)), int(np.sum(~ours & theirs))
    p = exact_mcnemar(gains, losses, alternative="greater")
    qualifies = p < threshold and candidate.collision_rate <= reference.collision_rate + collision_margin + 1e-12
    return Verdict(candidate, gains, losses, p, qualifies)


def choose(reference: Outcomes, candidates: Sequence[Outcomes], alpha: float = ALPHA,
           collision_margin: float = COLLISION_MARGIN, family_size: int | None = None
           ) -> tuple[Outcomes, list[Verdict], str]:
    """Returns (chosen outcomes, every candidate's verdict, the reason) by the rule of the module docstring;
    ``family_size`` is m, the number of candidates the test corrects for (default: those given)."""
    number("alpha", alpha, above=0, below=1)
    m = len(candidates) if family_size is None else int(family_size)
    if m < len(candidates):
        raise ValueError(f"family_size must be >= the number of candidates ({len(candidates)}), got {family_size}")
    threshold = alpha / max(m, 1)
    verdicts = [_verdict(c, reference, threshold, collision_margin) for c in candidates]
    qualifying = [v for v in verdicts if v.qualifies]
    if not qualifying:
        return reference, verdicts, (f"no candidate beats the reference (one-sided exact McNemar p < {alpha:g} / "
                                     f"{m} with collisions <= reference + {collision_margin:g}): the "
                                     "reference (the step-0 model) is shipped")
    best = max(qualifying, key=lambda v: (v.outcomes.success_rate, -v.outcomes.collision_rate, -v.outcomes.steps))
    return best.outcomes, verdicts, (f"the model at {best.outcomes.steps} env steps beats the reference on the "
                                     f"validation episodes: {best.gains} gains, {best.losses} losses, one-sided exact "
                                     f"McNemar p = {best.p_value:.2g} < {alpha:g} / {m}, the highest "
                                     "success of the qualifying candidates")


def candidate_models(run_dir: str) -> list[tuple[int, str]]:
    """Returns (env steps, path) of the run's kept models (eval/models/) and its final model, by steps."""
    found: dict[int, str] = {}
    folder = os.path.join(run_dir, "eval", "models")
    if os.path.isdir(folder):
        for name in os.listdir(folder):
            match = _POINT_MODEL.match(name)
            if match:
                found[int(match[1])] = os.path.join(folder, name)
    steps = _final_steps(run_dir)
    if steps is not None:
        found.setdefault(steps, os.path.join(run_dir, MODEL_NAME))  # a kept model of the same steps is the same model
    return sorted(found.items())


def _final_steps(run_dir: str) -> int | None:
    """Returns the env steps of the run's final model.zip (learner steps x steps_per_decision), None without one."""
    final = os.path.join(run_dir, MODEL_NAME)
    if not os.path.isfile(final):
        return None
    with open(os.path.join(run_dir, CONFIG_NAME)) as f:
        k = int(json.load(f).get("steps_per_decision", 1))
    return model_steps(final) * k


def _read_outcomes(path: str, steps: int, model: str, seeds: Sequence[int]) -> Outcomes | None:
    if not os.path.isfile(path):
        return None
    with open(path, newline="") as f:
        rows = {int(r["seed"]): r for r in csv.DictReader(f)}
    if not all(s in rows for s in seeds):
        return None
    return Outcomes(steps, model, tuple(seeds), tuple(rows[s]["success"] == "1" for s in seeds),
                    tuple(rows[s]["collision"] == "1" for s in seeds))


def _play(model: str, seeds: Sequence[int], path: str, progress: Callable[[str], None]) -> None:
    """Plays the model on every seed missing from ``path``, appending one row per episode."""
    done: set[int] = set()
    if os.path.isfile(path):
        with open(path, newline="") as f:
            done = {int(r["seed"]) for r in csv.DictReader(f)}
    policy = load_trained_policy(model)
    env = gym.make(policy.env_id, **policy.env_kwargs)
    try:
        for seed in seeds:
            if seed in done:
                continue
            record = run_episode(env, policy, seed)[0]
            append_rows(path, SELECTION_FIELDS, [{
                "seed": seed, "success": int(bool(record["success"])), "collision": int(bool(record["collision"])),
                "return": record["return"], "final_distance": record["final_distance"]}])
    finally:
        env.close()
    progress(f"played {model} on {len(seeds)} validation episodes")


def _figures(outcomes: Outcomes) -> dict[str, Any]:
    n = len(outcomes.seeds)
    s, c = int(np.sum(outcomes.success)), int(np.sum(outcomes.collision))
    return {"steps": outcomes.steps, "model": outcomes.model, "episodes": n, "successes": s, "collisions": c,
            "success_rate": s / n, "success_wilson95": list(wilson_interval(s, n)), "collision_rate": c / n,
            "collision_wilson95": list(wilson_interval(c, n))}


def select_run(run_dir: str, episodes: int = VALIDATION_EPISODES, alpha: float = ALPHA,
               collision_margin: float = COLLISION_MARGIN, progress: Callable[[str], None] = print) -> dict[str, Any]:
    """Plays every candidate of ``run_dir`` on the validation episodes, chooses by the rule and writes selection.json.

    Returns the selection's content. Raises ValueError (one line) if the run kept no step-0 model (it was
    trained with ``--eval-freq 0``, so there is nothing to compare with).
    """
    run_dir = os.path.abspath(run_dir)
    models = candidate_models(run_dir)
    if not models or models[0][0] != 0:
        raise ValueError(f"{run_dir} holds no step-0 model (eval/models/model_0_steps.zip): train with --eval-freq > 0 "
                         "to keep the candidates of the selection")
    seeds = validation_seeds(episodes)
    folder = os.path.join(run_dir, SELECTION)
    os.makedirs(folder, exist_ok=True)
    curve = {int(row["timesteps"]): row for row in read_curve(os.path.join(run_dir, "eval", "curve.csv"))}
    start = curve.get(0)
    outcomes: list[Outcomes] = []
    screened_out: list[dict[str, Any]] = []
    for steps, model in models:
        point = curve.get(steps)
        if steps > 0 and start is not None and point is not None and not (
                point["success_rate"] > start["success_rate"]
                and point["collision_rate"] <= start["collision_rate"] + collision_margin + 1e-12):
            screened_out.append({"steps": steps, "model": os.path.relpath(model, run_dir),
                                 "curve_success_rate": point["success_rate"],
                                 "curve_collision_rate": point["collision_rate"],
                                 "curve_episodes": int(point["episodes"])})
            continue
        path = os.path.join(folder, f"model_{steps}_steps.csv")
        found = _read_outcomes(path, steps, model, seeds)
        if found is None:
            _play(model, seeds, path, progress)
            found = _read_outcomes(path, steps, model, seeds)
        outcomes.append(found)
    reference, candidates = outcomes[0], outcomes[1:]
    chosen, verdicts, reason = choose(reference, candidates, alpha, collision_margin,
                                      family_size=len(models) - 1)
    final_steps = _final_steps(run_dir)
    final = next((o for o in outcomes if o.steps == final_steps), None)

    def relative(o: Outcomes) -> dict[str, Any]:
        return {**_figures(o), "model": os.path.relpath(o.model, run_dir)}

    selection = {
        "rule": "agents.training.selection: the candidate whose validation success beats the step-0 model (the reference) by a "
                "one-sided exact McNemar test at alpha / m with collisions <= the reference's + margin; else the "
                "reference",
        "alpha": alpha, "collision_margin": collision_margin, "validation_seeds": [VALIDATION_SEED, seeds[-1]],
        "episodes": episodes, "reference": relative(reference),
        "candidates": [{**relative(v.outcomes), "gains": v.gains, "losses": v.losses, "p_value": v.p_value,
                        "qualifies": v.qualifies} for v in verdicts],
        "screened_out_by_the_curve": screened_out,
        "family_size": len(models) - 1,
        "chosen": {**relative(chosen), "reason": reason},
        "final": relative(final) if final is not None else next(
            ({**c, "note": "screened out: its figures are its curve point's"} for c in screened_out
             if c["steps"] == final_steps), None),
        "selected_at": datetime.datetime.now().isoformat(timespec="seconds"),
    }
    write_json(selection, os.path.join(run_dir, SELECTION_NAME))  # atomic
    progress(f"{run_dir}: {reason}")
    return selection

