"""The kinematic model known to controllers (:mod:`nav_gym.kinematics.model`): detection points x_i (1),
their Jacobians (3) and frames, computed from the URDF without the simulator; its compiled kernels
(:mod:`nav_gym.kinematics.kernels`) and where the detection points sit on the links
(:mod:`nav_gym.kinematics.layouts`).
"""

from nav_gym.kinematics.model import SENSOR_LAYOUTS, KinematicModel, KinematicState

__all__ = ["KinematicModel", "KinematicState", "SENSOR_LAYOUTS"]
