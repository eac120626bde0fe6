"""Baselines: the paper's navigation-function controller and its ablations.

``POLICIES`` maps a name to a policy class, read from the one registry of policy names,
:data:`nav_gym.evaluation.policies.POLICY_ENTRY_POINTS` (its ``baselines`` entries); every class is built
with ``cls.from_env(env, **gains)`` (gains: fields of :class:`ReferenceConfig`).
"""

from baselines.ablations import AsPrintedPolicy, NoNullSpacePolicy, NoObstaclesPolicy
from baselines.reference import ReferenceConfig, ReferencePolicy
from nav_gym.evaluation.policies import POLICY_ENTRY_POINTS, load_entry_point

__all__ = ["POLICIES", "AsPrintedPolicy", "NoNullSpacePolicy", "NoObstaclesPolicy", "ReferenceConfig", "ReferencePolicy"]

POLICIES: dict[str, type[ReferencePolicy]] = {
    name: load_entry_point(entry_point) for name, entry_point in POLICY_ENTRY_POINTS.items()
    if entry_point.startswith("baselines.")
}
"""The registered policies this package defines, by name."""
