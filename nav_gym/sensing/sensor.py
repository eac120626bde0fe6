"""The sensor seam: what a sensor type is, and the one registry that names them.

A sensor type is one class, a subclass of :class:`Sensor`, in a module of its own
(``nav_gym.sensing.rays`` holds the paper's range rays). It carries

* its **geometry** (``geometry``): what a controller may know of the sensor, with no handle on
  the world (the range rays' fan directions; controllers rebuild obstacle points from it);
* its **reading** (``read``): the flat float64 vector it reports at the detection points x_i (1)
  of the arm's current configuration, computed against the sensing world
  (``nav_gym.sensing.world``), which holds the obstacles and not the arm;
* its **observation space** (``space``): the flat float32 box its reading lies in.

``EnvConfig.sensors`` names the sensors an environment carries, in order; the environment
appends their readings to [q, dq] in that order and assembles its observation space, and
``observation_layout``, from the sensors' own spaces. ``SENSOR_TYPES`` maps each name to its
class as a ``"module:Class"`` entry point (the way ``gym.register`` names environments), so that
this module imports no sensor and ``EnvConfig`` can validate names without importing any.
A new sensor type is its module and one line here (``docs/extending.md``).
"""

from __future__ import annotations

import abc
import importlib
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces

if TYPE_CHECKING:
    from nav_gym.envs.config import EnvConfig
    from nav_gym.kinematics.model import KinematicModel
    from nav_gym.sensing.world import SensingWorld

__all__ = ["Sensor", "SENSOR_TYPES", "sensor_class", "make_sensors"]

SENSOR_TYPES: dict[str, str] = {
    "ranges": "nav_gym.sensing.rays:RangeSensor",
}
"""Sensor name (an ``EnvConfig.sensors`` entry and its ``observation_layout`` key) -> "module:Class"."""


class Sensor(abc.ABC):
    """One sensor of the arm: geometry, reading and observation space.

    Subclasses are built as ``cls(config, kinematic_model, world)`` (the checked settings, the
    arm's detection points, the sensing world) and set ``geometry`` and ``space`` there.
    ``read`` is on the environment's per-step path: it checks nothing (its arguments come from the
    kinematic model, its settings were checked by ``EnvConfig``).
    """

    geometry: Any
    """What a controller may know of this sensor (no handle on the world or the obstacles)."""
    space: spaces.Box
    """The flat float32 box that every reading lies in."""

    @abc.abstractmethod
    def read(self, x_points: np.ndarray, rotations: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Returns the reading (flat float64, inside ``space``) at detection points x_i (nd, 3) whose
        frames have world rotations (nd, 3, 3); ``rng`` (the environment's) draws any noise."""

    def detected_points(self, x_points: np.ndarray, rotations: np.ndarray, reading: np.ndarray) -> np.ndarray:
        """Returns the world points (k, 3) where ``reading`` places obstacles, for rendering; none by default."""
        return np.zeros((0, 3))


def sensor_class(name: str) -> type[Sensor]:
    """Returns the class registered as ``name`` in ``SENSOR_TYPES`` (ValueError naming the registered ones)."""
    if name not in SENSOR_TYPES:
        raise ValueError(f"sensors entries must be drawn from {list(SENSOR_TYPES)}, got {name!r}")
    module, _, attribute = SENSOR_TYPES[name].partition(":")
    return getattr(importlib.import_module(module), attribute)


def make_sensors(config: EnvConfig, kinematic_model: KinematicModel, world: SensingWorld) -> dict[str, Sensor]:
    """Returns the sensors ``config.sensors`` names, in that order, built on ``world``."""
    return {name: sensor_class(name)(config, kinematic_model, world) for name in config.sensors}
