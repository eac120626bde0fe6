"""Finite-range ray sensors (paper Section II): the only way anything learns of the obstacles.

Every detection point x_i casts a fan of rays (``KinematicModel`` gives their directions) out to
r_s,max. The reading of a ray is its normalised range: the distance to the first obstacle
surface divided by r_s,max, and 1 when nothing lies within r_s,max.

Rays are cast in a *sensing world*: a second PyBullet DIRECT client that holds copies of the
obstacles (primitives) and not the arm. Hence (i) a ray can never report the arm itself, and
(ii) a ray costs about 1 us instead of the 5-80 us it costs when the arm's mesh shapes are in
the world (``docs/simulator-notes.md``). All rays of a step go in one ``rayTestBatch`` (chunked below
PyBullet's 16384-ray limit), and only the rays that pass near an obstacle are cast.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
from nav_gym.bullet_client import BulletClient

from nav_gym.obstacles import Obstacle, create_obstacles_body
from nav_gym.sim import MAX_SHAPES_BEFORE_REBUILD

__all__ = ["RaySensors", "MAX_RAYS_PER_BATCH"]

MAX_RAYS_PER_BATCH = 16000  # PyBullet's limit is 16384, and exactly 16384 silently loses one
RAY_MARGIN = 0.05  # m beyond an obstacle's bounding sphere that a ray is still cast (Bullet's margin is 0.04)


class RaySensors:
    """Casts the arm's rays against the obstacles in a dedicated sensing world.

    Args:
        range_max: r_s,max (m), the length of every ray.
        noise_std: standard deviation of Gaussian range noise (m) added to hits.
        dropout: probability that a hit is lost (read as 1, "nothing seen").
    """

    def __init__(self, range_max: float, noise_std: float = 0.0, dropout: float = 0.0) -> None:
        self.range_max = float(range_max)
        self.noise_std = float(noise_std)
        self.dropout = float(dropout)
        self.client = BulletClient(p.DIRECT)
        self.obstacle_ids: list[int] = []
        self._shapes_created = 0
        self._bounds = np.zeros((0, 4))  # per obstacle: bounding-sphere centre and radius
        self._closed = False

    def set_obstacles(self, obstacles: list[Obstacle]) -> None:
        """Replaces the sensing world's obstacles by ``obstacles``, all in one body (removing the old
        body is cheaper than ``resetSimulation``, which is done only to free the shapes, as in
        ``nav_gym.sim``)."""
        if self._shapes_created >= MAX_SHAPES_BEFORE_REBUILD:
            self.client.resetSimulation()
            self._shapes_created = 0
        else:
            for body in reversed(self.obstacle_ids):
                self.client.removeBody(body)
        self.obstacle_ids = [create_obstacles_body(obstacles, self.client)] if obstacles else []
        self._shapes_created += len(obstacles)
        self._bounds = np.array([[*ob.center, ob.size[0] if ob.kind == "sphere" else float(np.linalg.norm(ob.size))]
                                 for ob in obstacles]).reshape(-1, 4)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Returns the exact normalised ranges (..., ) of rays from ``origins`` (..., 3) along unit
        ``directions`` (..., 3): hit distance / r_s,max in [0, 1), and 1 for no hit."""
        shape = directions.shape[:-1]
        if not self.obstacle_ids:
            return np.ones(shape)
        origins = np.asarray(origins, dtype=np.float64)
        starts = np.broadcast_to(origins, directions.shape).reshape(-1, 3)
        segments = self.range_max * directions.reshape(-1, 3)
        cast = self._may_hit(origins, directions)
        fractions = np.ones(len(starts))
        for lo in range(0, len(cast), MAX_RAYS_PER_BATCH):
            chosen = cast[lo:lo + MAX_RAYS_PER_BATCH]
            ray_from = starts[chosen]
            results = self.client.rayTestBatch(ray_from.tolist(), (ray_from + segments[chosen]).tolist(), numThreads=1)
            fractions[chosen] = [r[2] if r[0] >= 0 else 1.0 for r in results]
        return fractions.reshape(shape)

    def _may_hit(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Returns the flat indices of the rays that pass within RAY_MARGIN of an obstacle's
        bounding sphere: only those can hit anything (conservative; unit directions).

        The rays are taken as fans, all rays of a fan sharing one origin (the sensors' case:
        origins (nd, 1, 3), directions (nd, rays, 3)); for ray s of length L from p along d, the
        closest approach to a centre c is |c - p|^2 - t (2 d.(c - p) - t) with t = clip(d.(c - p), 0, L).
        """
        if origins.ndim >= 2 and directions.ndim >= 2 and origins.shape[-2] == 1:
            fans = directions.reshape(-1, directions.shape[-2], 3)
            points = np.broadcast_to(origins, directions.shape[:-2] + (1, 3)).reshape(-1, 3)
        else:
            fans = directions.reshape(-1, 1, 3)
            points = np.broadcast_to(origins, directions.shape).reshape(-1, 3)
        centres, reach = self._bounds[:, :3], self._bounds[:, 3] + RAY_MARGIN
        rel = centres[None, :, :] - points[:, None, :]  # (fans, obstacles, 3)
        dist2 = (rel * rel).sum(axis=2)  # (fans, obstacles)
        along = fans @ rel.transpose(0, 2, 1)  # (fans, rays, obstacles): d.(c - p)
        t = np.minimum(np.maximum(along, 0.0), self.range_max)
        near = dist2[:, None, :] - t * (2.0 * along - t) <= reach * reach
        return np.flatnonzero(near.any(axis=2))

    def corrupt(self, ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Returns ``ranges`` with Gaussian range noise and dropout applied to the hits, in [0, 1]."""
        if self.noise_std == 0.0 and self.dropout == 0.0:
            return ranges
        hit = ranges < 1.0
        noisy = ranges + rng.normal(0.0, self.noise_std / self.range_max, size=ranges.shape) * hit
        if self.dropout > 0.0:
            noisy = np.where(hit & (rng.random(ranges.shape) < self.dropout), 1.0, noisy)
        return np.clip(noisy, 0.0, 1.0)

    def close(self) -> None:
        """Disconnects the sensing world; safe to call more than once."""
        if not self._closed:
            self.client.disconnect()
            self._closed = True
