"""The evaluation suites as data: which robots, scenarios and policies are measured, on which episodes.

One definition read by every consumer: the command line's default (:data:`DEFAULT_SUITE`, through
:mod:`nav_gym.evaluation.runner`), the comparison study (:mod:`agents.study.config`) and ``scripts/reference_suite.sh``
(:data:`REFERENCE_SUITE`). Policies are named, not imported:
``nav_gym`` never imports ``baselines`` or ``agents``; the names resolve where policies are built.

The held-out episodes are those of :mod:`nav_gym.evaluation.evaluator`: episode i resets with seed
``DEFAULT_SEED + i`` (100000 + i), and training only ever draws seeds below ``DEFAULT_SEED``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from nav_gym.envs.config import SCENARIOS, EnvConfig
from nav_gym.robots import ROBOTS

__all__ = ["Suite", "SETTINGS", "DEFAULT_SUITE", "REFERENCE_POLICIES", "REFERENCE_SUITE", "setting"]

SETTINGS: dict[str, tuple[str, dict[str, Any]]] = {
    **{name: (name, {}) for name in SCENARIOS},
    "cluttered_noisy": ("cluttered", {"sensor_noise_std": 0.01, "sensor_dropout": 0.05}),
}
"""Setting name -> (scenario, EnvConfig fields): a scenario as it is, or with changed settings."""

DEFAULT_SUITE: tuple[str, ...] = ("sparse",)
"""The scenarios ``nav-gym evaluate`` runs when given none (and the policy is not a saved run)."""

REFERENCE_POLICIES: tuple[str, ...] = ("reference", "no_null_space", "no_obstacles")
"""The paper's controller and its two ablations (``baselines.POLICIES``' names)."""


def setting(name: str) -> tuple[str, dict[str, Any]]:
    """Returns (scenario, EnvConfig fields) of the setting `name`; ValueError naming the settings that exist."""
    if name not in SETTINGS:
        raise ValueError(f"setting must be one of {list(SETTINGS)}, got {name!r}")
    scenario, fields = SETTINGS[name]
    return scenario, dict(fields)


@dataclasses.dataclass(frozen=True)
class Suite:
    """Robots x settings x policies, each evaluated on ``episodes`` held-out episodes."""

    robots: tuple[str, ...]
    settings: tuple[str, ...]
    policies: tuple[str, ...]
    episodes: int = 100

    def __post_init__(self) -> None:
        for robot in self.robots:
            if robot not in ROBOTS:
                raise ValueError(f"robots must be drawn from {sorted(ROBOTS)}, got {robot!r}")
        for name in self.settings:
            scenario, fields = setting(name)
            EnvConfig(scenario=scenario, **fields)
        if not self.robots or not self.settings or not self.policies:
            raise ValueError("robots, settings and policies must each name at least one entry")
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) or self.episodes < 1:
            raise ValueError(f"episodes must be an integer >= 1, got {self.episodes!r}")


REFERENCE_SUITE = Suite(robots=("kuka_iiwa", "panda"), settings=tuple(SCENARIOS),
                        policies=("reference", "reference_as_printed", "no_null_space", "no_obstacles", "oracle"))
"""The reference controller, the controller as printed, the two ablations and the privileged oracle (the
ceiling) on every scenario, both robots: what ``scripts/reference_suite.sh`` runs (docs/reference-controller.md,
docs/oracle.md and the README's key results)."""
