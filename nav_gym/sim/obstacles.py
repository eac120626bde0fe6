"""Obstacles as data: primitive spheres and boxes, shared by the physics and sensing worlds.

The paper's obstacles are unknown to the controller; here they are the environment's ground
truth, built into PyBullet twice (physics world for contact and clearance, sensing world for
the rays) from the same records, and never put in an observation.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pybullet as p

from nav_gym.sim.bullet_client import BulletClient

__all__ = ["Obstacle", "sphere", "box", "create_obstacle_body", "create_obstacles_body", "distance_to_point"]

_OBSTACLE_RGBA = (0.85, 0.35, 0.2, 1.0)


@dataclasses.dataclass(frozen=True)
class Obstacle:
    """A static obstacle: ``kind`` is "sphere" (``size`` = (radius,)) or "box" (``size`` = half
    extents in the box frame, turned by ``yaw`` rad about the world z axis)."""

    kind: str
    center: tuple[float, float, float]
    size: tuple[float, ...]
    yaw: float = 0.0

    def as_dict(self) -> dict:
        """Returns a JSON-friendly description (used by plots and ``info``)."""
        if self.kind == "sphere":
            return {"kind": "sphere", "center": list(self.center), "radius": self.size[0]}
        return {"kind": "box", "center": list(self.center), "half_extents": list(self.size), "yaw": self.yaw}


def sphere(center, radius: float) -> Obstacle:
    """Returns a sphere obstacle."""
    return Obstacle("sphere", tuple(float(c) for c in center), (float(radius),))


def box(center, half_extents, yaw: float = 0.0) -> Obstacle:
    """Returns a box obstacle, turned by ``yaw`` about the world z axis."""
    return Obstacle("box", tuple(float(c) for c in center), tuple(float(h) for h in half_extents), float(yaw))


def create_obstacle_body(obstacle: Obstacle, client: BulletClient, visual: bool = True) -> int:
    """Returns the id of a static (mass 0) PyBullet body for ``obstacle`` in ``client``."""
    if obstacle.kind == "sphere":
        shape = client.createCollisionShape(p.GEOM_SPHERE, radius=obstacle.size[0])
        vis = (client.createVisualShape(p.GEOM_SPHERE, radius=obstacle.size[0], rgbaColor=_OBSTACLE_RGBA)
               if visual else -1)
    elif obstacle.kind == "box":
        shape = client.createCollisionShape(p.GEOM_BOX, halfExtents=list(obstacle.size))
        vis = (client.createVisualShape(p.GEOM_BOX, halfExtents=list(obstacle.size), rgbaColor=_OBSTACLE_RGBA)
               if visual else -1)
    else:
        raise ValueError(f"obstacle kind must be 'sphere' or 'box', got {obstacle.kind!r}")
    return client.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape, baseVisualShapeIndex=vis,
                                  basePosition=list(obstacle.center),
                                  baseOrientation=p.getQuaternionFromEuler([0.0, 0.0, obstacle.yaw]))


def create_obstacles_body(obstacles: list[Obstacle], client: BulletClient) -> int:
    """Returns the id of one static PyBullet body holding every obstacle as a collision shape of its
    own (fixed links of an empty base at the origin, no visual shapes): one ``createMultiBody`` call,
    about 1 ms, instead of one per obstacle. Each link sits at its obstacle's exact pose (the base
    frame is the identity), so rays read what they read against separate bodies."""
    shapes = []
    for ob in obstacles:
        if ob.kind == "sphere":
            shapes.append(client.createCollisionShape(p.GEOM_SPHERE, radius=ob.size[0]))
        elif ob.kind == "box":
            shapes.append(client.createCollisionShape(p.GEOM_BOX, halfExtents=list(ob.size)))
        else:
            raise ValueError(f"obstacle kind must be 'sphere' or 'box', got {ob.kind!r}")
    k = len(obstacles)
    return client.createMultiBody(
        baseMass=0.0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=-1, basePosition=[0.0, 0.0, 0.0],
        linkMasses=[0.0] * k, linkCollisionShapeIndices=shapes, linkVisualShapeIndices=[-1] * k,
        linkPositions=[list(ob.center) for ob in obstacles],
        linkOrientations=[p.getQuaternionFromEuler([0.0, 0.0, ob.yaw]) for ob in obstacles],
        linkInertialFramePositions=[[0.0, 0.0, 0.0]] * k, linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * k,
        linkParentIndices=[0] * k, linkJointTypes=[p.JOINT_FIXED] * k, linkJointAxis=[[0.0, 0.0, 1.0]] * k)


def distance_to_point(obstacles: list[Obstacle], points: np.ndarray) -> np.ndarray:
    """Returns the signed distance (m) from each point (k, 3) to the nearest obstacle surface (k,).

    Exact for spheres and (yawed) boxes; +inf when there are no obstacles.
    """
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    best = np.full(len(points), np.inf)
    for ob in obstacles:
        c = np.asarray(ob.center)
        if ob.kind == "sphere":
            d = np.linalg.norm(points - c, axis=1) - ob.size[0]
        else:
            cy, sy = np.cos(ob.yaw), np.sin(ob.yaw)
            rel = points - c
            local = np.stack([cy * rel[:, 0] + sy * rel[:, 1], -sy * rel[:, 0] + cy * rel[:, 1], rel[:, 2]], axis=1)
            offset = np.abs(local) - np.asarray(ob.size)
            outside = np.linalg.norm(np.maximum(offset, 0.0), axis=1)
            inside = np.minimum(offset.max(axis=1), 0.0)
            d = outside + inside
        best = np.minimum(best, d)
    return best
