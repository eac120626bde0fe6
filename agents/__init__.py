"""Learned policies on nav_gym: residual RL on top of the reference controller, with stable-baselines3.

- :mod:`agents.rl.residual`: :class:`ResidualActionWrapper` (a = clip(a_ref + scale * a_res, -1, 1)).
- :mod:`agents.training.sb3`: hyperparameters per algorithm, model construction with a zero-initialised
  residual, critic burn-in and the training callbacks (imports torch; not imported here).
- :mod:`agents.rl.loading`: :func:`load_trained_policy`, a run's files -> a ``predict`` on raw observations.
- :mod:`agents.rl.run_files`: the layout of a run directory; :mod:`agents.training.checkpoints` (atomic saves),
  :mod:`agents.training.signals` (SIGINT/SIGTERM) and :mod:`agents.training.resume` make runs survive any stop.

:mod:`agents.training.run` is ``nav-gym train`` (its options :mod:`agents.training.settings`; ``python train.py``
at the top level is the same command), and :mod:`agents.cli` the ``nav-gym`` command, the top of
the dependency chain nav_gym <- baselines <- agents <- the command line.
"""

from agents.rl.loading import TrainedPolicy, load_trained_policy
from agents.rl.residual import REFERENCE_KEY, ResidualActionWrapper, combine_actions

__all__ = ["ResidualActionWrapper", "REFERENCE_KEY", "combine_actions", "load_trained_policy", "TrainedPolicy"]
