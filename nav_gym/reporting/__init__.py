"""Evaluation reports: the one import for summary rows, tables, result files, plots and videos.

Each lives in its own module: :mod:`nav_gym.reporting.summary` (summary rows and terminal tables),
:mod:`nav_gym.reporting.result_files` (CSV and JSON), :mod:`nav_gym.reporting.plots` (one episode's plots)
and :mod:`nav_gym.reporting.video` (MP4). All are policy-agnostic: they read the episode records and
traces the evaluator produces and never touch the environment or a policy. Records and traces
are checked where they are made (:mod:`nav_gym.evaluation.episode`) or read back
(:func:`nav_gym.evaluation.output.read_records`), not again here.

Episode record (one flat dict per episode), keys read here:

==========================  ============================================  ======
key                         meaning                                       unit
==========================  ============================================  ======
policy, scenario, robot     group labels                                  str
success, collision,         episode outcome flags (rates)                 bool
boundary_violation,
joint_limit_violation,
sim_unstable
time_to_goal                time until the goal was reached, or None      s
path_length                 end-effector path length                      m
min_clearance               smallest obstacle clearance (+inf: none)      m
control_effort              control effort                                --
rms_tracking_error          RMS joint tracking error                      rad
==========================  ============================================  ======

Other keys (seed, steps, return, ...) are carried into ``episodes.csv`` as they are
(:mod:`nav_gym.evaluation.output`).

Episode trace (for :func:`plot_episode`), numpy arrays over T control steps:
``time`` (T,), ``x_ee`` (T, 3), ``goal`` (3,), ``distance_to_goal`` (T,),
``min_clearance`` (T,), optional ``phi`` (T,) and ``y_a`` (T,) (absent or
all-NaN for policies other than the reference), and optional ``obstacles``:
a list of ``{"kind": "sphere", "center": (3,), "radius": r}`` or
``{"kind": "box", "center": (3,), "half_extents": (3,), "yaw": psi}``, the box's
half extents in its own frame, turned by the optional ``yaw`` (rad, default 0)
about the world z axis, as :meth:`nav_gym.sim.obstacles.Obstacle.as_dict` writes them.
"""

from nav_gym.reporting.plots import plot_episode
from nav_gym.reporting.result_files import write_csv, write_json
from nav_gym.reporting.summary import GROUP_KEYS, MEAN_KEYS, RATE_KEYS, aggregate, print_table
from nav_gym.reporting.video import write_video

__all__ = [
    "GROUP_KEYS",
    "RATE_KEYS",
    "MEAN_KEYS",
    "aggregate",
    "print_table",
    "write_csv",
    "write_json",
    "plot_episode",
    "write_video",
]
