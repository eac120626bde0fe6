"""The paper's reference controller as a policy (:mod:`baselines.reference.policy`), its gains and
named deviations (:mod:`baselines.reference.config`) and its compiled per-observation kernels
(:mod:`baselines.reference.kernels`).
"""

from baselines.reference.config import ReferenceConfig
from baselines.reference.policy import DIAGNOSTIC_KEYS, ControllerTerms, ReferencePolicy

__all__ = ["ReferenceConfig", "ReferencePolicy", "ControllerTerms", "DIAGNOSTIC_KEYS"]
