"""Ablations of the reference controller: the same policy with one part of the paper removed.

* :class:`AsPrintedPolicy` ("reference_as_printed"): not an ablation but the same controller
  with every named deviation of :class:`baselines.reference.config.ReferenceConfig` off, so that
  the suite shows the controller as printed beside the strengthened one.
* :class:`NoNullSpacePolicy` ("no_null_space"): k_m = 0 in (20), so u = J_e^+ u_e. The body of
  the arm is then protected only through beta in phi (8), which stops the end-effector when
  any detection point nears an obstacle but never moves the body away.
* :class:`NoObstaclesPolicy` ("no_obstacles"): the sensor readings are ignored, beta = beta_w
  in (9) and u_m = 0: the navigation function of the empty workspace (Theorem 1's case).

Both keep every other term, gain and the action mapping of
:class:`baselines.reference.policy.ReferencePolicy`, whose ``diagnostics()`` they inherit: it reports
the ablated controller's phi, beta, y_a, u_e, u_m and sigma_min (``u_m`` is 0).
"""

from __future__ import annotations

from baselines.reference.policy import ReferenceConfig, ReferencePolicy

__all__ = ["AsPrintedPolicy", "NoNullSpacePolicy", "NoObstaclesPolicy"]


class AsPrintedPolicy(ReferencePolicy):
    """The reference controller exactly as printed: every named deviation off (``ReferenceConfig.as_printed()``)."""

    @classmethod
    def default_config(cls) -> ReferenceConfig:
        """Returns ``ReferenceConfig.as_printed()``."""
        return ReferenceConfig.as_printed()


class NoNullSpacePolicy(ReferencePolicy):
    """The reference controller without the null-space term: u_m = 0 (k_m = 0 in (20)), u = J_e^+ u_e."""

    use_null_space = False


class NoObstaclesPolicy(ReferencePolicy):
    """The reference controller blind to obstacles: no x_o, so beta = beta_w (9) and u_m = 0."""

    use_obstacles = False
