"""The oracle: a privileged planner (OMPL RRT-Connect in joint space) that knows the true scene.

It measures the benchmark's ceiling: which episodes can be solved at all (``scripts/certify.py``
writes them down, :mod:`nav_gym.evaluation.certificates` reads them), and how a policy that knows every
obstacle does through the same actions. OMPL is an optional extra: ``pip install ".[oracle]"``.

* :class:`OracleSettings`: every setting, validated once;
* :class:`OraclePlanner`: IK goal region, RRT-Connect, simplification, dense re-check;
* :class:`PathFollower`: the timed path tracked through the velocity actions;
* :class:`OraclePolicy`: the registered policy ``oracle`` (``nav-gym evaluate --policy oracle``).
"""

from baselines.oracle.follower import PathFollower
from baselines.oracle.planner import INSTALL_HINT, OraclePlanner, OracleUnavailable, Plan, have_ompl, require_ompl
from baselines.oracle.policy import OraclePolicy
from baselines.oracle.settings import PLANNERS, OracleSettings

__all__ = ["INSTALL_HINT", "PLANNERS", "OraclePlanner", "OraclePolicy", "OracleSettings", "OracleUnavailable",
           "PathFollower", "Plan", "have_ompl", "require_ompl"]
