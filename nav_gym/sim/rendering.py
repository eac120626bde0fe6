"""Rendering: a goal marker, ray-hit markers and a floor in the physics world (visual only), and a
TinyRenderer camera frame (headless).

The markers are bodies of the physics world without collision shapes, so the arm never touches
them; :meth:`SceneRenderer.clear` removes them before the world is restored for a new episode
(``nav_gym.sim.simulation``: a restored state must have the bodies it was saved with), last created first.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from nav_gym.sim.bullet_client import BulletClient

__all__ = ["SceneRenderer", "MAX_HIT_MARKERS"]

MAX_HIT_MARKERS = 64
_WIDTH, _HEIGHT = 320, 240


class SceneRenderer:
    """Draws one environment's physics world.

    Args:
        client: the physics world's PyBullet client.
        target: the point the camera looks at (the workspace centre), shape (3,).
    """

    def __init__(self, client: BulletClient, target: np.ndarray) -> None:
        self.client = client
        self.target = [float(v) for v in target]
        self._bodies: list[int] = []  # every marker body, in creation order
        self._hits: list[int] = []

    def clear(self) -> None:
        """Removes the markers (before the world is reset)."""
        for body in reversed(self._bodies):
            self.client.removeBody(body)
        self._bodies, self._hits = [], []

    def update(self, goal: np.ndarray, hit_points: np.ndarray) -> None:
        """Places the goal marker (created with the others on the first call of an episode) and one
        small marker on each of the first ``MAX_HIT_MARKERS`` ray hits (k, 3)."""
        c = self.client
        if not self._bodies:
            goal_shape = c.createVisualShape(p.GEOM_SPHERE, radius=0.02, rgbaColor=[0.1, 0.8, 0.2, 1])
            self._bodies.append(c.createMultiBody(0, -1, goal_shape, basePosition=list(map(float, goal))))
            hit_shape = c.createVisualShape(p.GEOM_SPHERE, radius=0.008, rgbaColor=[1, 0.9, 0.1, 1])
            self._hits = [c.createMultiBody(0, -1, hit_shape, basePosition=[0, 0, -10])
                          for _ in range(MAX_HIT_MARKERS)]
            self._bodies += self._hits
            # visual only: the arm cannot touch it
            floor = c.createVisualShape(p.GEOM_BOX, halfExtents=[1.2, 1.2, 0.005], rgbaColor=[0.8, 0.8, 0.78, 1])
            self._bodies.append(c.createMultiBody(0, -1, floor, basePosition=[0.3, 0.0, -0.006]))
        hits = hit_points[:MAX_HIT_MARKERS]
        for k, body in enumerate(self._hits):
            position = hits[k].tolist() if k < len(hits) else [0.0, 0.0, -10.0]
            c.resetBasePositionAndOrientation(body, position, [0, 0, 0, 1])

    def frame(self) -> np.ndarray:
        """Returns an RGB frame (240, 320, 3) uint8 of the world (TinyRenderer)."""
        c = self.client
        view = c.computeViewMatrixFromYawPitchRoll(cameraTargetPosition=self.target, distance=1.8, yaw=50, pitch=-35,
                                                   roll=0, upAxisIndex=2)
        proj = c.computeProjectionMatrixFOV(fov=60, aspect=4 / 3, nearVal=0.05, farVal=10.0)
        _, _, rgba, _, _ = c.getCameraImage(_WIDTH, _HEIGHT, view, proj, renderer=p.ER_TINY_RENDERER)
        return np.asarray(rgba, dtype=np.uint8).reshape(_HEIGHT, _WIDTH, 4)[:, :, :3].copy()
