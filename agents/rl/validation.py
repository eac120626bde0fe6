"""The validation seeds: where learned policies are monitored and chosen, apart from training and held-out seeds.

Three disjoint seed ranges keep selection honest:

* training: the training envs are reset with ``seed + i`` (``i < n_envs``) and then run on their own
  random streams; ``--seed`` is kept below :data:`VALIDATION_SEED` - ``n_envs``;
* validation: :data:`VALIDATION_SEED` + i, i < :data:`VALIDATION_EPISODES` (50000-50199). The periodic
  evaluation's learning curve (:mod:`agents.training.periodic_evaluation`) uses the first ``eval_episodes`` of
  them, and the model selection (:mod:`agents.training.selection`) all of them;
* held-out: ``nav_gym.evaluation.DEFAULT_SEED`` + i (100000-100099), the evaluation suite's, on
  which a chosen model is reported and never chosen.
"""

from __future__ import annotations

from nav_gym.evaluation.runner import DEFAULT_SEED
from nav_gym.validation import integer

__all__ = ["VALIDATION_SEED", "VALIDATION_EPISODES", "SELECTION_ALPHA", "COLLISION_MARGIN", "validation_seeds",
           "check_training_seed"]

VALIDATION_SEED = 50_000
"""Reset seed of validation episode 0 (episode i: VALIDATION_SEED + i)."""

VALIDATION_EPISODES = 200
"""Validation episodes of the model selection (the paired test needs this many to resolve a few points)."""

assert VALIDATION_SEED + VALIDATION_EPISODES <= DEFAULT_SEED  # the ranges are disjoint

SELECTION_ALPHA = 0.05
"""Family-wise level of the one-sided test that a candidate beats the reference (agents.training.selection)."""

COLLISION_MARGIN = 0.01
"""A chosen candidate's validation collision rate may exceed the reference's by at most this much."""


def validation_seeds(episodes: int = VALIDATION_EPISODES, first: int = VALIDATION_SEED) -> list[int]:
    """Returns the reset seeds of ``episodes`` validation episodes (``first`` + i)."""
    integer("episodes", episodes, at_least=1)
    return [first + i for i in range(episodes)]


def check_training_seed(seed: int, n_envs: int) -> None:
    """Raises ValueError unless the training seeds seed .. seed + n_envs - 1 lie below the validation seeds."""
    highest = VALIDATION_SEED - n_envs
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= highest:
        raise ValueError(f"seed must be an integer in [0, {highest}] so that training (seed + i, i < n_envs = "
                         f"{n_envs}) never uses the validation seeds (>= {VALIDATION_SEED}) or the held-out ones "
                         f"(>= {DEFAULT_SEED}), got {seed!r}")
