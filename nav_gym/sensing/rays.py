"""The paper's finite-range ray sensors (Section II): a fan of rays at every detection point x_i.

Geometry (:class:`RayFans`, what a controller may know): every detection point x_i (1) carries a
fan of ``rays_per_sensor`` unit directions fixed in the frame of the link that carries it, each a
ray of length r_s,max = ``sensor_range_max``:

* a point with no surface under it (every point of the ``"axis"`` layout, and x_e in both
  layouts) carries a Fibonacci sphere of directions;
* a point on a link's collision surface (the ``"surface"`` layout, ``nav_gym.kinematics.layouts``)
  carries a Fibonacci *hemisphere* about its outward normal (``KinematicModel.mount_normals``): a
  sensor on the skin does not see through the link.

Fan i is turned by i golden angles about its axis, so that neighbouring fans fill each other's gaps.

Reading (:class:`RangeSensor`): the normalised range of every ray, distance to the first obstacle
surface / r_s,max in [0, 1), and 1 when nothing lies within r_s,max, cast in the sensing world
(``nav_gym.sensing.world``); with ``sensor_noise_std`` Gaussian noise (m) is added to the hits and
with ``sensor_dropout`` a hit is lost (read as 1) with that probability. A controller turns the
readings back into the detected obstacle points x_o = x_i + r r_s,max d (``RayFans.hit_points``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from gymnasium import spaces
from numba import njit

from nav_gym.sensing.sensor import Sensor

if TYPE_CHECKING:
    from nav_gym.envs.config import EnvConfig
    from nav_gym.kinematics.model import KinematicModel
    from nav_gym.sensing.world import SensingWorld

__all__ = ["RayFans", "RangeSensor", "fibonacci_sphere", "fibonacci_hemisphere"]

_GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def fibonacci_sphere(n: int, twist: float = 0.0) -> np.ndarray:
    """Returns n near-uniform unit directions (n, 3) on the sphere, turned by ``twist`` about z."""
    k = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * k / n
    radius = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    azimuth = _GOLDEN_ANGLE * k + twist
    return np.stack([radius * np.cos(azimuth), radius * np.sin(azimuth), z], axis=1)


def fibonacci_hemisphere(n: int, normal: np.ndarray, twist: float = 0.0) -> np.ndarray:
    """Returns n near-uniform unit directions (n, 3) on the hemisphere about unit ``normal``
    (every direction d has d . normal > 0), turned by ``twist`` about the normal."""
    k = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - k / n
    radius = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    azimuth = _GOLDEN_ANGLE * k + twist
    local = np.stack([radius * np.cos(azimuth), radius * np.sin(azimuth), z], axis=1)
    normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    return local @ np.stack([e1, e2, normal])


@njit(cache=True)
def _hit_points(x, R_s, ranges, ray_local, r_max):
    """Returns x_i + r r_max R_i d_local for every ray with reading r < 1, (k, 3) (compiled)."""
    rays = ray_local.shape[1]
    count = 0
    for j in range(ranges.shape[0]):
        if ranges[j] < 1.0:
            count += 1
    out = np.empty((count, 3))
    row = 0
    for j in range(ranges.shape[0]):
        if ranges[j] < 1.0:
            i, r = j // rays, j % rays
            length = float(ranges[j]) * r_max
            for a in range(3):
                d = R_s[i, a, 0] * ray_local[i, r, 0] + R_s[i, a, 1] * ray_local[i, r, 1] \
                    + R_s[i, a, 2] * ray_local[i, r, 2]
                out[row, a] = x[i, a] + length * d
            row += 1
    return out


class RayFans:
    """The ray fans of every detection point: directions fixed in the points' frames, and range r_s,max.

    Args:
        mount_normals: (nd, 3) outward normal of each point's surface in its frame, or zero where
            the point has no surface (``KinematicModel.mount_normals``).
        rays_per_sensor: rays in each fan.
        sensor_range_max: r_s,max (m), the length of every ray.
    """

    def __init__(self, mount_normals: np.ndarray, rays_per_sensor: int, sensor_range_max: float) -> None:
        self.n_sensors = len(mount_normals)
        self.rays_per_sensor = int(rays_per_sensor)
        self.n_rays = self.n_sensors * self.rays_per_sensor
        self.sensor_range_max = float(sensor_range_max)
        self.ray_local = np.stack([
            fibonacci_hemisphere(self.rays_per_sensor, normal, twist=i * _GOLDEN_ANGLE) if np.any(normal != 0.0)
            else fibonacci_sphere(self.rays_per_sensor, twist=i * _GOLDEN_ANGLE)
            for i, normal in enumerate(np.asarray(mount_normals, dtype=np.float64))])
        """Unit ray directions in the points' frames, (nd, rays, 3)."""
        self._ray_local_T = self.ray_local.transpose(0, 2, 1).copy()  # (nd, 3, rays)

    def directions(self, rotations: np.ndarray) -> np.ndarray:
        """Returns the world ray directions (nd, rays, 3) of frames with world rotations (nd, 3, 3)."""
        return (rotations @ self._ray_local_T).transpose(0, 2, 1)

    def hit_points(self, x_points: np.ndarray, rotations: np.ndarray, ranges: np.ndarray) -> np.ndarray:
        """Returns the obstacle points x_o = x_i + r r_s,max d (k, 3) of the rays whose reading r is
        < 1 only, from the flat (nd * rays) normalised ranges; unchecked (controllers' hot path)."""
        return _hit_points(x_points, rotations, ranges, self.ray_local, self.sensor_range_max)

    def ray_points(self, x_points: np.ndarray, rotations: np.ndarray,
                   ranges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Returns the end points x_i + r r_s,max d of every ray (nd, rays, 3) rebuilt from normalised
        ranges, and the mask (nd, rays) of rays that hit something (reading < 1)."""
        ranges = np.asarray(ranges, dtype=np.float64).reshape(self.n_sensors, self.rays_per_sensor)
        lengths = (ranges * self.sensor_range_max)[:, :, None]
        return x_points[:, None, :] + lengths * self.directions(rotations), ranges < 1.0


class RangeSensor(Sensor):
    """The range readings of every ray of every fan (``EnvConfig.sensors`` entry ``"ranges"``).

    ``geometry`` is the :class:`RayFans`; ``space`` is Box(0, 1, (nd * rays,)).
    """

    def __init__(self, config: EnvConfig, kinematic_model: KinematicModel, world: SensingWorld) -> None:
        self.geometry = RayFans(kinematic_model.mount_normals, config.rays_per_sensor, config.sensor_range_max)
        self.space = spaces.Box(0.0, 1.0, shape=(self.geometry.n_rays,), dtype=np.float32)
        self.world = world
        self.noise_std = float(config.sensor_noise_std)
        self.dropout = float(config.sensor_dropout)

    def read(self, x_points: np.ndarray, rotations: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Returns every ray's normalised range, cast in one batch, with noise and dropout (flat)."""
        fans = self.geometry
        exact = self.world.cast(x_points[:, None, :], fans.directions(rotations), fans.sensor_range_max)
        return self.corrupt(exact, rng).ravel()

    def corrupt(self, ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Returns ``ranges`` with Gaussian range noise and dropout applied to the hits, in [0, 1]."""
        if self.noise_std == 0.0 and self.dropout == 0.0:
            return ranges
        hit = ranges < 1.0
        noisy = ranges + rng.normal(0.0, self.noise_std / self.geometry.sensor_range_max, size=ranges.shape) * hit
        if self.dropout > 0.0:
            noisy = np.where(hit & (rng.random(ranges.shape) < self.dropout), 1.0, noisy)
        return np.clip(noisy, 0.0, 1.0)

    def detected_points(self, x_points: np.ndarray, rotations: np.ndarray, reading: np.ndarray) -> np.ndarray:
        """Returns the ray hit points x_o (k, 3)."""
        return self.geometry.hit_points(x_points, rotations, reading)
