"""Lower bounds on the distance between two links of the arm that at most two joints separate, from a table.

The distance between links a and b depends only on the arm joints on the path between them. For
a pair that two joints (or one, or none) separate, :class:`PairBounds` tabulates that distance
(``getClosestPoints``) on a grid of those joints' angles, ``step`` rad apart, and bounds the
distance at any q from the nearest grid point: a rotation dq about joint k moves no point of the
far link by more than R_k |dq|, R_k its largest distance from the joint's origin (taken from the
corners of its bounding box, which contains it), so

    d(q) >= table(nearest grid point) - sum_k R_k step / 2 - SLACK.

:class:`nav_gym.sim.collision.CollisionChecker` skips the exact query of a pair whose bound is above
the distance asked about: the iiwa's neighbours-but-one (link_5-link_7 always have overlapping
bounding boxes) cost a table lookup instead of about 10 us of ``getClosestPoints`` each.

Tables are built once per process and robot (about 1-3 s) in a client of their own and kept in
memory; ``NAV_GYM_CACHE`` (default ``~/.cache/nav_gym``) keeps them on disk between processes,
keyed by the URDF's bytes, the pairs and the step (a folder that cannot be written is skipped).
"""

from __future__ import annotations

import hashlib
import itertools
import os
from pathlib import Path

import numba
import numpy as np
import pybullet as p

from nav_gym.sim.bullet_client import BulletClient
from nav_gym.robots import RobotDescription

__all__ = ["PairBounds", "STEP", "SLACK", "boxes_near", "candidate_pairs"]

STEP = 0.05
"""Grid spacing of the tables (rad)."""

SLACK = 1e-3
"""m taken off every bound for the distance query's own tolerance."""

_MEMORY: dict[str, dict[str, np.ndarray]] = {}


def _cache_dir() -> Path:
    return Path(os.environ.get("NAV_GYM_CACHE", Path.home() / ".cache" / "nav_gym"))


def _path_joints(parent: dict[int, int], a: int, b: int) -> tuple[list[int], bool]:
    """Returns (the joints on the tree path between links a and b, whether a is an ancestor of b)."""
    def up(link: int) -> list[int]:
        chain = []
        while link >= 0:
            chain.append(link)
            link = parent[link]
        return chain

    above_a, above_b = up(a), up(b)
    common = set(above_a) & set(above_b)
    joints = [j for j in above_a if j not in common] + [j for j in above_b if j not in common]
    return sorted(joints), a in above_b or a == -1


class PairBounds:
    """Distance tables of the link pairs (of ``pairs``) that at most two arm joints separate.

    Attributes:
        covered: (len(pairs),) bool, the pairs with a table (the others' bound is -inf).
    """

    def __init__(self, robot: RobotDescription, pairs: np.ndarray, step: float = STEP) -> None:
        self.pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
        self.step = float(step)
        data = self._load_or_build(robot)
        self.covered = np.ascontiguousarray(data["covered"], dtype=np.bool_)
        self.joint = np.ascontiguousarray(data["joint"], dtype=np.int64)  # (pairs, 2) arm-joint slots, -1: none
        self.low = np.ascontiguousarray(data["low"], dtype=np.float64)  # (pairs, 2) the grid's first angle
        self.count = np.ascontiguousarray(data["count"], dtype=np.int64)  # (pairs, 2) grid points (1: no joint)
        self.offset = np.ascontiguousarray(data["offset"], dtype=np.int64)  # (pairs,) start in flat
        self.error = np.ascontiguousarray(data["error"], dtype=np.float64)  # (pairs,) the bound's allowance
        self.flat = np.ascontiguousarray(data["flat"], dtype=np.float64)  # every table, raveled

    # ----------------------------------------------------------------- building
    def _key(self, robot: RobotDescription) -> str:
        digest = hashlib.sha1(robot.urdf_path.read_bytes())
        digest.update(repr((robot.name, robot.arm_joints, robot.held_joints, self.pairs.tolist(), self.step,
                            SLACK)).encode())
        return digest.hexdigest()[:16]

    def _load_or_build(self, robot: RobotDescription) -> dict[str, np.ndarray]:
        key = self._key(robot)
        if key in _MEMORY:
            return _MEMORY[key]
        path = _cache_dir() / f"pair-bounds-{robot.name}-{key}.npz"
        data = None
        if path.is_file():
            try:
                with np.load(path) as stored:
                    data = {name: stored[name] for name in stored.files}
            except (OSError, ValueError):
                data = None
        if data is None:
            data = self._build(robot)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
                np.savez(tmp, **data)
                os.replace(tmp, path)
            except OSError:
                pass
        _MEMORY[key] = data
        return data

    def _build(self, robot: RobotDescription) -> dict[str, np.ndarray]:
        c = BulletClient(p.DIRECT)
        try:
            body = c.loadURDF(str(robot.urdf_path), useFixedBase=True)
            n_links = c.getNumJoints(body)
            parent = {j: c.getJointInfo(body, j)[16] for j in range(n_links)}
            lower = np.array([c.getJointInfo(body, j)[8] for j in robot.arm_joints])
            upper = np.array([c.getJointInfo(body, j)[9] for j in robot.arm_joints])
            slot = {j: k for k, j in enumerate(robot.arm_joints)}
            home = list(robot.home)
            joints_all = list(robot.arm_joints) + [j for j, _ in robot.held_joints]

            def pose(q):
                c.resetJointStatesMultiDof(body, joints_all, [[float(v)] for v in q] +
                                           [[float(x)] for _, x in robot.held_joints])

            pose(home)
            m = len(self.pairs)
            covered = np.zeros(m, dtype=bool)
            joint = np.full((m, 2), -1, dtype=int)
            low = np.zeros((m, 2))
            count = np.ones((m, 2), dtype=int)
            offset = np.zeros(m, dtype=int)
            error = np.zeros(m)
            tables = []
            start = 0
            for k, (a, b) in enumerate(self.pairs):
                path, ancestor = _path_joints(parent, int(a), int(b))
                arm = [slot[j] for j in path if j in slot]
                if len(arm) > 2 or (arm and not ancestor):
                    continue
                pose(home)
                box = np.array(c.getAABB(body, int(b)))
                corners = np.array(list(itertools.product(*box.T)))
                grids = [np.arange(lower[s], upper[s] + self.step, self.step) for s in arm]
                values = np.empty([len(g) for g in grids] or [1])
                q = np.array(home, dtype=np.float64)
                for index in itertools.product(*[range(len(g)) for g in grids]):
                    for s, g, i in zip(arm, grids, index):
                        q[s] = g[i]
                    pose(q)
                    points = c.getClosestPoints(body, body, 10.0, linkIndexA=int(a), linkIndexB=int(b))
                    values[index if index else 0] = min(point[8] for point in points)
                pose(home)
                # R_k: the far link's (b's) largest distance from joint k's origin. For the joint next to b it is
                # rigid (read at the home pose from b's box corners); the other joint's origin is a fixed
                # distance from that one, which bounds its R by the sum.
                origins = [np.array(c.getLinkState(body, robot.arm_joints[s])[4]) for s in arm]
                radii = []
                if arm:
                    last = float(np.linalg.norm(corners - origins[-1], axis=1).max())
                    radii = [last + float(np.linalg.norm(origins[-1] - o)) for o in origins[:-1]] + [last]
                covered[k] = True
                joint[k, :len(arm)] = arm
                low[k, :len(arm)] = [g[0] for g in grids]
                count[k, :len(arm)] = [len(g) for g in grids]
                offset[k] = start
                error[k] = sum(radii) * self.step / 2 + SLACK
                tables.append(values.ravel())
                start += values.size
            flat = np.concatenate(tables) if tables else np.zeros(0)
            return {"covered": covered, "joint": joint, "low": low, "count": count, "offset": offset,
                    "error": error, "flat": flat}
        finally:
            c.disconnect()

    # ----------------------------------------------------------------- queries
    def lower_bounds(self, q: np.ndarray) -> np.ndarray:
        """Returns a lower bound on each pair's distance at q (m; -inf for the pairs without a table)."""
        q = np.asarray(q, dtype=np.float64)
        return np.array([_bound(k, q, self.joint, self.low, self.count, self.offset, self.error, self.flat, self.step)
                         if self.covered[k] else -np.inf for k in range(len(self.pairs))])


@numba.njit(cache=True)
def _bound(k, q, joint, low, count, offset, error, flat, step):
    """Returns pair k's lower bound at q (its table at the nearest grid point less its allowance)."""
    index = offset[k]
    stride = 1
    for d in (1, 0):
        if joint[k, d] >= 0:
            i = int(np.rint((q[joint[k, d]] - low[k, d]) / step))
            i = min(max(i, 0), count[k, d] - 1)
            index += i * stride
        stride *= count[k, d]
    return flat[index] - error[k]


@numba.njit(cache=True)
def boxes_near(a, b, cap):
    """Returns True if the boxes a and b ((2, 3): low and high corners) are nearer than ``cap`` (touch, for cap 0)."""
    squared = 0.0
    apart = False
    for d in range(3):
        gap = max(a[0, d] - b[1, d], b[0, d] - a[1, d], 0.0)
        squared += gap * gap
        apart = apart or gap > 0.0
    return squared < cap * cap if cap > 0.0 else not apart


@numba.njit(cache=True)
def candidate_pairs(boxes, pair_slots, q, cap, covered, joint, low, count, offset, error, flat, step, out):
    """Writes into ``out`` the pairs whose distance may be below ``cap`` (contact if cap is 0) and returns their
    number: those whose bounding boxes (``boxes[pair_slots]``) are nearer than cap (overlap, for cap 0), less
    those whose table bound is at least cap."""
    m = 0
    for k in range(pair_slots.shape[0]):
        if not boxes_near(boxes[pair_slots[k, 0]], boxes[pair_slots[k, 1]], cap):
            continue
        if covered[k] and _bound(k, q, joint, low, count, offset, error, flat, step) >= cap:
            continue
        out[m] = k
        m += 1
    return m
