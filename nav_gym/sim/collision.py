"""What counts as a collision: the obstacles, the floor, and the arm itself (an allowed-collision matrix).

``NavGym/RedundantArmNav-v2`` (``floor_collision``, ``self_collision``) makes the floor a collision
body and contact between two links that are not allowed to touch a collision. Which pairs may
touch is the robot's *allowed-collision matrix* (ACM), kept as MoveIt keeps one: two links that
are neighbours in the kinematic tree (a link without collision geometry, such as the Panda's
``panda_link8``, is skipped, so its parent and child are neighbours), and any pair already in
contact in the robot's home pose. The floor may touch the links that stand on it in the home
pose (the base). :data:`ALLOWED_COLLISIONS` lists them per robot (by URDF link name) and
:func:`derive_allowed_collisions` derives them from the URDF; ``tests/test_collision.py`` checks
that the two agree.

=========  ====================================================================================
robot      allowed pairs (every other pair of links with collision geometry is a collision)
=========  ====================================================================================
kuka_iiwa  base-link_1, link_1-link_2, ..., link_6-link_7 (neighbours); floor-base
panda      base-link1, link1-link2, ..., link6-link7, link7-hand (through the geometry-less
           link8), hand-leftfinger, hand-rightfinger (neighbours); floor-base
=========  ====================================================================================

No pair of non-neighbours is in contact at either robot's home pose (the closest are the iiwa's
link_5-link_7 at 29 mm and the Panda's link5-link7 at 20 mm), so the ACM holds the neighbours only.

Contact with the floor or between non-ACM links is found geometrically, not by the physics: once
per control step, at the configuration the step ends in, :meth:`CollisionChecker.contact_mask`
reads the links' bounding boxes and asks ``getClosestPoints`` only about the link-floor and
link-link pairs whose boxes touch. The floor is a plane z = 0 that collides with nothing in the
physics (collision filter group and mask 0), so it adds nothing to ``stepSimulation``; the arm is
stopped by the episode's end (``terminate_on_collision``), not by a contact force.
``scripts/bench_collision.py`` measured the physics alternative (a colliding plane and PyBullet's
own self-collision with the ACM pairs filtered out) at about 13 us more per physics step on the
iiwa (+0.27 ms a control step of 20 physics steps, +28 %), and this query at about 0.02-0.05 ms a
control step.

:class:`CollisionChecker` serves two consumers:

* the physics world (:class:`nav_gym.sim.Simulation` with ``floor`` / ``self_collision``), which
  attaches one to its own client: the contact mask of every control step, and the reset's
  feasibility checks of q(0) and the goal witness (v2);
* the oracle planner (``baselines.oracle``), which builds one in its own DIRECT client with the
  true obstacles (:meth:`CollisionChecker.set_obstacles`): privileged ground truth for its validity
  checker. No policy that acts from observations may use it.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence

import numba
import numpy as np
import pybullet as p

from nav_gym.sim.bullet_client import BulletClient
from nav_gym.sim.obstacles import Obstacle, create_obstacles_body
from nav_gym.sim.pair_bounds import PairBounds, boxes_near, candidate_pairs
from nav_gym.robots import RobotDescription

__all__ = ["OBSTACLE", "FLOOR", "SELF", "KIND_NAMES", "ALLOWED_COLLISIONS", "FLOOR_ALLOWED", "Clearances",
           "CollisionChecker", "derive_allowed_collisions", "link_indices", "allowed_pairs", "floor_allowed_links",
           "kinds_of", "add_floor"]

OBSTACLE, FLOOR, SELF = 1, 2, 4
"""Bits of a contact mask: the arm touched an obstacle, the floor, or itself (a pair outside the ACM)."""

KIND_NAMES: dict[int, str] = {OBSTACLE: "obstacle", FLOOR: "floor", SELF: "self"}
"""Bit -> name, as ``info["collision_<name>"]`` and the evaluation's columns spell it."""

HOME_CONTACT_DISTANCE = 1e-3
"""Two bodies whose closest points are nearer than this (m) in the home pose are "in contact" there."""

ALLOWED_COLLISIONS: dict[str, tuple[tuple[str, str], ...]] = {
    "kuka_iiwa": (("base", "lbr_iiwa_link_1"), ("lbr_iiwa_link_1", "lbr_iiwa_link_2"),
                  ("lbr_iiwa_link_2", "lbr_iiwa_link_3"), ("lbr_iiwa_link_3", "lbr_iiwa_link_4"),
                  ("lbr_iiwa_link_4", "lbr_iiwa_link_5"), ("lbr_iiwa_link_5", "lbr_iiwa_link_6"),
                  ("lbr_iiwa_link_6", "lbr_iiwa_link_7")),
    "panda": (("base", "panda_link1"), ("panda_link1", "panda_link2"), ("panda_link2", "panda_link3"),
              ("panda_link3", "panda_link4"), ("panda_link4", "panda_link5"), ("panda_link5", "panda_link6"),
              ("panda_link6", "panda_link7"), ("panda_link7", "panda_hand"), ("panda_hand", "panda_leftfinger"),
              ("panda_hand", "panda_rightfinger")),
}
"""Each robot's ACM: the link pairs (URDF names; "base" is the root link) that may touch."""

FLOOR_ALLOWED: dict[str, tuple[str, ...]] = {"kuka_iiwa": ("base",), "panda": ("base",)}
"""The links of each robot that may touch the floor (those standing on it in the home pose)."""


def link_indices(client: BulletClient, body: int) -> dict[str, int]:
    """Returns URDF link name -> PyBullet link index of ``body`` ("base" -> -1)."""
    names = {"base": -1}
    for j in range(client.getNumJoints(body)):
        names[client.getJointInfo(body, j)[12].decode()] = j
    return names


def _set_pose(client: BulletClient, body: int, robot: RobotDescription, q: Sequence[float]) -> None:
    """Puts ``body`` at q, the held joints at their positions, at rest (one call: a third of seven resetJointState)."""
    joints = list(robot.arm_joints) + [j for j, _ in robot.held_joints]
    values = [[float(v)] for v in q] + [[float(position)] for _, position in robot.held_joints]
    client.resetJointStatesMultiDof(body, joints, values)


def derive_allowed_collisions(client: BulletClient, body: int, robot: RobotDescription,
                              floor: int | None = None) -> tuple[set[frozenset[str]], set[str]]:
    """Returns (link pairs that may touch, links that may touch the floor) of ``robot`` loaded as ``body``,
    derived from the URDF: neighbours (skipping links without collision geometry) and pairs in contact
    at the home pose; the floor links are those within ``HOME_CONTACT_DISTANCE`` of the plane ``floor``.
    Leaves the arm in its home pose."""
    names = {index: name for name, index in link_indices(client, body).items()}
    solid = [index for index in names if client.getCollisionShapeData(body, index)]
    parent = {j: client.getJointInfo(body, j)[16] for j in names if j >= 0}
    pairs: set[frozenset[str]] = set()
    for link in solid:
        up = parent.get(link, None)
        while up is not None and up >= 0 and up not in solid:
            up = parent[up]
        if up is not None and up in solid:
            pairs.add(frozenset((names[up], names[link])))
    _set_pose(client, body, robot, robot.home)
    for a, b in itertools.combinations(solid, 2):
        if client.getClosestPoints(body, body, HOME_CONTACT_DISTANCE, linkIndexA=a, linkIndexB=b):
            pairs.add(frozenset((names[a], names[b])))
    on_floor: set[str] = set()
    if floor is not None:
        for point in client.getClosestPoints(body, floor, HOME_CONTACT_DISTANCE):
            on_floor.add(names[point[3]])
    return pairs, on_floor


def allowed_pairs(client: BulletClient, body: int, robot: RobotDescription) -> set[tuple[int, int]]:
    """Returns the ACM of ``robot`` (:data:`ALLOWED_COLLISIONS`) as (lower, higher) link-index pairs of ``body``."""
    index = link_indices(client, body)
    return {tuple(sorted((index[a], index[b]))) for a, b in ALLOWED_COLLISIONS[robot.name]}


def floor_allowed_links(client: BulletClient, body: int, robot: RobotDescription) -> set[int]:
    """Returns the link indices of ``body`` that may touch the floor (:data:`FLOOR_ALLOWED`)."""
    index = link_indices(client, body)
    return {index[name] for name in FLOOR_ALLOWED[robot.name]}


def add_floor(client: BulletClient) -> int:
    """Returns the id of a static plane z = 0 (the floor) created in ``client``, which collides with nothing in the
    physics (filter group and mask 0) and is seen by ``getClosestPoints`` only."""
    body = client.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=client.createCollisionShape(p.GEOM_PLANE),
                                  baseVisualShapeIndex=-1)
    client.setCollisionFilterGroupMask(body, -1, 0, 0)
    return body


def kinds_of(mask: int) -> dict[str, bool]:
    """Returns {"collision_obstacle": ..., "collision_floor": ..., "collision_self": ...} of a contact mask."""
    return {f"collision_{name}": bool(mask & bit) for bit, name in KIND_NAMES.items()}


@dataclasses.dataclass(frozen=True)
class Clearances:
    """The smallest distances (m) of a configuration, each capped at the query's ``cap``; negative = penetration."""

    obstacle: float
    floor: float
    self: float

    def minimum(self) -> float:
        """Returns the smallest of the three."""
        return min(self.obstacle, self.floor, self.self)


class CollisionChecker:
    """Privileged ground truth: contacts and clearances of the arm with the obstacles, the floor and itself.

    Built on its own PyBullet DIRECT client (the default: it loads the robot and the floor), or
    attached to an existing world's ``client``, robot ``body`` and ``floor_body`` (which it then does
    not own). Self-clearance is the smallest distance between two links outside the ACM; the floor
    clearance skips the links that may stand on it. Pairs whose bounding boxes lie farther apart
    than the query's distance are skipped (they cannot be nearer; PyBullet's boxes include its
    collision margin, so the bound is safe), and so are the pairs that at most two joints
    separate whose tabulated lower bound (:class:`nav_gym.sim.pair_bounds.PairBounds`) is above it. Obstacles exist only in a checker's own client, given
    to :meth:`set_obstacles` (one multi-shape body).

    Args:
        robot: the arm.
        floor: whether the floor counts (False: the ``floor`` clearance is always the cap).
        self_collision: whether contact between the arm's links counts (False: ``self`` is always the cap).
        client, body, floor_body: an existing world to attach to (all three, or none).
    """

    def __init__(self, robot: RobotDescription, floor: bool = True, self_collision: bool = True,
                 client: BulletClient | None = None, body: int | None = None, floor_body: int | None = None) -> None:
        self.robot = robot
        self._owned = client is None
        if self._owned:
            client = BulletClient(p.DIRECT)
            body = client.loadURDF(str(robot.urdf_path), useFixedBase=True)
            floor_body = add_floor(client) if floor else None
        self.client, self.body = client, int(body)
        self.floor = floor_body if floor else None
        names = link_indices(client, self.body)
        solid = sorted(index for index in names.values() if client.getCollisionShapeData(self.body, index))
        allowed = allowed_pairs(client, self.body, robot)
        self._links = solid  # the base (-1) first
        self._moving = [link for link in solid if link >= 0]
        self._base_box = [client.getAABB(self.body, -1)] if solid[0] == -1 else []
        slot = {link: k for k, link in enumerate(solid)}
        pairs = [pair for pair in itertools.combinations(solid, 2) if pair not in allowed] if self_collision else []
        self._pairs = np.array(pairs, dtype=int).reshape(-1, 2)
        self._pair_slots = np.array([(slot[a], slot[b]) for a, b in pairs], dtype=int).reshape(-1, 2)
        self._bounds = PairBounds(robot, self._pairs) if pairs else None
        self._candidates = np.zeros(len(pairs), dtype=np.int64)
        standing = floor_allowed_links(client, self.body, robot)
        self._floor_slots = np.array([slot[link] for link in solid if link not in standing], dtype=int)
        self._obstacles: int | None = None
        self._obstacle_boxes = np.zeros((0, 2, 3))
        self._near = np.zeros((0, 2), dtype=np.int64)
        self._closed = False
        if self._owned:
            _set_pose(client, self.body, robot, robot.home)

    # ----------------------------------------------------------------- the scene
    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Replaces the obstacles of a checker's own client (an empty sequence removes them)."""
        if not self._owned:
            raise RuntimeError("set_obstacles needs a checker with its own client (this one is attached to a world)")
        if self._obstacles is not None:
            self.client.removeBody(self._obstacles)
            self._obstacles = None
        self._obstacle_boxes = np.zeros((0, 2, 3))
        if obstacles:
            self._obstacles = create_obstacles_body(list(obstacles), self.client)
            self._obstacle_boxes = np.array([self.client.getAABB(self._obstacles, k) for k in range(len(obstacles))])
        self._near = np.zeros((len(self._links) * len(self._obstacle_boxes), 2), dtype=np.int64)

    def set_configuration(self, q: Sequence[float]) -> None:
        """Puts the arm at q (the held joints at their positions)."""
        _set_pose(self.client, self.body, self.robot, q)

    # ----------------------------------------------------------------- queries at the current configuration
    def _boxes(self) -> np.ndarray:
        """Returns the bounding boxes (links, 2, 3) of the links with collision geometry (the fixed base's read once)."""
        c, body = self.client, self.body
        return np.array(self._base_box + [c.getAABB(body, link) for link in self._moving])

    def _obstacle_distance(self, cap: float, boxes: np.ndarray) -> float:
        if self._obstacles is None:
            return cap
        c, body, obstacles, links = self.client, self.body, self._obstacles, self._links
        best = cap
        for k in range(_near_boxes(boxes, self._obstacle_boxes, float(cap), self._near)):
            link, shape = self._near[k]
            for point in c.getClosestPoints(body, obstacles, best, linkIndexA=links[link], linkIndexB=int(shape)):
                best = min(best, point[8])
        return best

    def _floor_distance(self, cap: float, boxes: np.ndarray) -> float:
        if self.floor is None or boxes[self._floor_slots, 0, 2].min() >= cap:
            return cap
        c, body, floor = self.client, self.body, self.floor
        best = cap
        for k in self._floor_slots[boxes[self._floor_slots, 0, 2] < cap]:
            for point in c.getClosestPoints(body, floor, best, linkIndexA=self._links[k]):
                best = min(best, point[8])
        return best

    def _self_distance(self, cap: float, boxes: np.ndarray, q: Sequence[float]) -> float:
        bounds = self._bounds
        if bounds is None:
            return cap
        count = candidate_pairs(boxes, self._pair_slots, np.asarray(q, dtype=np.float64), float(cap), bounds.covered,
                                bounds.joint, bounds.low, bounds.count, bounds.offset, bounds.error, bounds.flat,
                                bounds.step, self._candidates)
        c, body = self.client, self.body
        best = cap
        for k in self._candidates[:count]:
            for point in c.getClosestPoints(body, body, best, linkIndexA=int(self._pairs[k, 0]),
                                            linkIndexB=int(self._pairs[k, 1])):
                best = min(best, point[8])
        return best

    def contact_mask(self, q: Sequence[float]) -> int:
        """Returns FLOOR | SELF for the contacts of the arm, which is at q, with the floor and between non-ACM
        links (0: none); obstacles are the physics' (``Simulation.in_contact``)."""
        boxes = self._boxes()
        mask = FLOOR if self.floor is not None and self._floor_distance(0.0, boxes) < 0.0 else 0
        return mask | (SELF if self._self_distance(0.0, boxes, q) < 0.0 else 0)

    def clearances(self, q: Sequence[float], cap: float = 0.5) -> Clearances:
        """Returns the obstacle, floor and self clearances (m, each capped at ``cap``) of configuration q."""
        self.set_configuration(q)
        boxes = self._boxes()
        return Clearances(float(self._obstacle_distance(cap, boxes)), float(self._floor_distance(cap, boxes)),
                          float(self._self_distance(cap, boxes, q)))

    def is_clear(self, q: Sequence[float], obstacle: float, floor: float, self_: float) -> bool:
        """Returns True if q keeps at least ``obstacle`` m from every obstacle, ``floor`` m from the floor and
        ``self_`` m between links outside the ACM (stopping at the first failure)."""
        self.set_configuration(q)
        boxes = self._boxes()
        return (self._floor_distance(floor, boxes) >= floor and self._obstacle_distance(obstacle, boxes) >= obstacle
                and self._self_distance(self_, boxes, q) >= self_)

    def close(self) -> None:
        """Disconnects a checker's own client (an attached one leaves its world alone); safe to call more than once."""
        if self._owned and not self._closed:
            self.client.disconnect()
        self._closed = True


@numba.njit(cache=True)
def _near_boxes(a, b, cap, out):
    """Writes into ``out`` the (i, j) with box a[i] nearer than ``cap`` to box b[j] (touching, for cap 0) and
    returns their number."""
    m = 0
    for i in range(a.shape[0]):
        for j in range(b.shape[0]):
            if boxes_near(a[i], b[j], cap):
                out[m, 0] = i
                out[m, 1] = j
                m += 1
    return m
