"""Training a residual (or pure) RL policy: the typed settings of a run (:mod:`agents.training.settings`),
the run itself (:mod:`agents.training.run`), its SB3 model, callbacks and vectorised environments
(:mod:`agents.training.sb3`), periodic evaluation (:mod:`agents.training.periodic_evaluation`),
atomic checkpoints (:mod:`agents.training.checkpoints`), stop signals (:mod:`agents.training.signals`)
and resuming (:mod:`agents.training.resume`).
"""

from nav_gym import _moved

__getattr__ = _moved.moved_names(__name__)  # names that moved: an error naming their new place
