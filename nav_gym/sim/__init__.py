"""The simulated world: the PyBullet physics of the arm (:mod:`nav_gym.sim.simulation`, through
:mod:`nav_gym.sim.bullet_client`), obstacles (:mod:`nav_gym.sim.obstacles`), the scenarios that
place them and the goal (:mod:`nav_gym.sim.scenes`) and rendering (:mod:`nav_gym.sim.rendering`).
Ground truth lives here and is never part of an observation.
"""

from nav_gym.sim.simulation import FRICTION_MODELS, MAX_SHAPES_BEFORE_REBUILD, DynamicsParameters, Simulation

__all__ = ["DynamicsParameters", "Simulation", "MAX_SHAPES_BEFORE_REBUILD", "FRICTION_MODELS"]
