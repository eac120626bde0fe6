"""The sensing world: where sensors look for the obstacles (paper Section II: the only way anything learns of them).

A ray's reading is its normalised range: the distance to the first obstacle surface divided by
the ray's length (r_s,max for the range sensors of ``nav_gym.sensing.rays``), and 1 when nothing
lies within it.

Rays are cast in a *sensing world*: a second PyBullet DIRECT client that holds copies of the
obstacles (primitives) and not the arm. Hence (i) a ray can never report the arm itself, and
(ii) a ray costs about 1 us instead of the 5-80 us it costs when the arm's mesh shapes are in
the world (``docs/simulator-notes.md``). All rays of a step go in one ``rayTestBatch`` (chunked below
PyBullet's 16384-ray limit), and only the rays that pass near an obstacle are cast.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
from nav_gym.sim.bullet_client import BulletClient

from nav_gym.sim.obstacles import Obstacle, create_obstacles_body
from nav_gym.sim.simulation import MAX_SHAPES_BEFORE_REBUILD

__all__ = ["SensingWorld", "MAX_RAYS_PER_BATCH"]

MAX_RAYS_PER_BATCH = 16000  # PyBullet's limit is 16384, and exactly 16384 silently loses one
RAY_MARGIN = 0.05  # m beyond an obstacle's bounding sphere that a ray is still cast (Bullet's margin is 0.04)


class SensingWorld:
    """Holds copies of the obstacles, and not the arm, for the sensors to cast rays against (one per environment)."""

    def __init__(self) -> None:
        self.client = BulletClient(p.DIRECT)
        self.obstacle_ids: list[int] = []
        self._shapes_created = 0
        self._bounds = np.zeros((0, 4))  # per obstacle: bounding-sphere centre and radius
        self._closed = False

    def set_obstacles(self, obstacles: list[Obstacle]) -> None:
        """Replaces the sensing world's obstacles by ``obstacles``, all in one body (removing the old
        body is cheaper than ``resetSimulation``, which is done only to free the shapes, as in
        ``nav_gym.sim.simulation``)."""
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

    def cast(self, origins: np.ndarray, directions: np.ndarray, length: float) -> np.ndarray:
        """Returns the exact normalised ranges (..., ) of rays of ``length`` (m) from ``origins`` (..., 3)
        along unit ``directions`` (..., 3): hit distance / length in [0, 1), and 1 for no hit."""
        shape = directions.shape[:-1]
        if not self.obstacle_ids:
            return np.ones(shape)
        origins = np.asarray(origins, dtype=np.float64)
        starts = np.broadcast_to(origins, directions.shape).reshape(-1, 3)
        segments = length * directions.reshape(-1, 3)
        cast = self._may_hit(origins, directions, length)
        fractions = np.ones(len(starts))
        for lo in range(0, len(cast), MAX_RAYS_PER_BATCH):
            chosen = cast[lo:lo + MAX_RAYS_PER_BATCH]
            ray_from = starts[chosen]
            results = self.client.rayTestBatch(ray_from.tolist(), (ray_from + segments[chosen]).tolist(), numThreads=1)
            fractions[chosen] = [r[2] if r[0] >= 0 else 1.0 for r in results]
        return fractions.reshape(shape)

    def _may_hit(self, origins: np.ndarray, directions: np.ndarray, length: float) -> np.ndarray:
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
        t = np.minimum(np.maximum(along, 0.0), length)
        near = dist2[:, None, :] - t * (2.0 * along - t) <= reach * reach
        return np.flatnonzero(near.any(axis=2))

    def close(self) -> None:
        """Disconnects the sensing world; safe to call more than once."""
        if not self._closed:
            self.client.disconnect()
            self._closed = True
