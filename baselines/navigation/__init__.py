"""The navigation function of the paper, eqs. (5)-(12): the checked public functions
(:mod:`baselines.navigation.function`, re-exported here) and the compiled kernels they share with the
reference policy (:mod:`baselines.navigation.kernels`).
"""

from baselines.navigation.function import (
    BetaTerms,
    FloatArray,
    beta_and_gradient,
    detection_point_obstacle_function,
    navigation_function,
    navigation_gradient,
    navigation_terms,
    obstacle_factors,
    smooth_bump,
    smooth_bump_derivative,
    speed_floor_gain,
    task_space_controller,
    workspace_factors,
    workspace_function,
)

__all__ = ["BetaTerms", "FloatArray", "beta_and_gradient", "detection_point_obstacle_function", "speed_floor_gain",
           "navigation_terms", "navigation_function", "navigation_gradient", "obstacle_factors", "smooth_bump",
           "smooth_bump_derivative", "task_space_controller", "workspace_factors", "workspace_function"]
