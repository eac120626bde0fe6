"""The kinematic model known to controllers: detection points, their Jacobians and their frames.

Paper Section II-A: nd detection points x_i = f_i(q) (1) sit on the arm, equidistant along it,
the last one on the end-effector (x_nd = x_e), with Jacobians J_i = df_i/dq (3).

This module is computable without the simulator: it parses the robot's URDF once (joint
origins, axes, limits) and evaluates forward kinematics and geometric Jacobians with numpy.
Controllers receive a :class:`KinematicModel` (``env.unwrapped.kinematic_model``) and may use
nothing else about the arm. The tests check it against PyBullet's own forward kinematics and
``calculateJacobian``.

Sensor layouts (``layout=``, the environment's ``sensor_layout``):

* ``"axis"`` (v0; our reading of "equidistant ... uniformly distributed over the links"): at
  the zero configuration, the polyline through the actuated joints' origins from the shoulder
  (second joint) to the end-effector point is cut into nd arcs of equal length; detection
  point i sits at the end of arc i, rigidly attached to the link that carries that segment.
* ``"surface"``: nd - 1 points on the moving links' collision surfaces, placed so that every
  collision-mesh vertex is within ``covering_distance`` of a point on its own link, each with
  its outward normal (``mount_normals``), and x_e last (``nav_gym.kinematics.layouts``).

What the sensors at those points see is not kinematics: the ray fans are in ``nav_gym.sensing.rays``,
built from ``mount_normals``; this model gives each point's frame rotation, which turns them.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np

from nav_gym.kinematics.kernels import _points_and_jacobians, _world_transforms
from nav_gym.robots import RobotDescription
from nav_gym.kinematics.layouts import covering_distance, farthest_point_cover, link_vertices

__all__ = ["KinematicModel", "KinematicState", "SENSOR_LAYOUTS"]

SENSOR_LAYOUTS = ("axis", "surface")


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """Returns the rotation matrix of URDF roll-pitch-yaw angles (R = Rz(y) Ry(p) Rx(r))."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclasses.dataclass(frozen=True)
class _Joint:
    """One URDF joint on the chain from the base to the end-effector link."""

    name: str
    child: str
    origin_rotation: np.ndarray
    origin_translation: np.ndarray
    axis: np.ndarray
    actuated_index: int  # index into q, or -1 for a joint held fixed


@dataclasses.dataclass(frozen=True)
class KinematicState:
    """The kinematic quantities of one configuration q, all in the world frame.

    Attributes:
        x_points: detection points x_i, shape (nd, 3); the last row is x_e (1).
        jacobians: J_i, shape (nd, 3, n) (3).
        rotations: world rotation of the frame that carries each point, shape (nd, 3, 3).
    """

    x_points: np.ndarray
    jacobians: np.ndarray
    rotations: np.ndarray

    @property
    def x_ee(self) -> np.ndarray:
        """Returns the end-effector position x_e = x_nd, shape (3,)."""
        return self.x_points[-1]

    @property
    def J_ee(self) -> np.ndarray:
        """Returns the end-effector Jacobian J_e = J_nd, shape (3, n)."""
        return self.jacobians[-1]


class KinematicModel:
    """Forward kinematics and Jacobians of the detection points of one robot (eq. 1-3).

    Built from the URDF alone. ``kinematic_state(q)`` gives the points, Jacobians and frames of one
    configuration; ``points_and_jacobians(q)`` the same as a tuple, on the controllers' hot path.
    """

    def __init__(self, robot: RobotDescription, n_sensors: int, layout: str = "axis") -> None:
        if layout not in SENSOR_LAYOUTS:
            raise ValueError(f"layout must be one of {list(SENSOR_LAYOUTS)}, got {layout!r}")
        self.robot = robot
        self.n_joints = robot.n_joints
        self.n_sensors = n_sensors
        self.layout = layout
        self._joints, self.joint_lower, self.joint_upper = self._parse_chain(robot)
        self._reduce_chain()
        self._actuated_frames = np.arange(self.n_joints, dtype=np.intp)
        ee_offset = np.asarray(robot.ee_offset, dtype=np.float64)
        self.covering_distance = float("nan")
        """Surface layout: the largest distance from a collision-mesh vertex of a moving link to
        the nearest detection point on the same link (m); NaN for the axis layout."""
        self.mount_normals = np.zeros((n_sensors, 3))
        """Outward unit normal of the link surface under each detection point, in the point's frame,
        (nd, 3); zero where a point has no surface under it (the axis layout, and x_e)."""
        if layout == "axis":
            self._sensor_frames, self._sensor_local = self._layout_sensors(ee_offset)
        else:
            self._sensor_frames, self._sensor_local, self.mount_normals[:-1] = self._layout_surface(ee_offset)
        # Upstream mask: joint j moves sensor i iff joint j's frame is at or before sensor i's frame.
        self._upstream = self._actuated_frames[None, :] <= self._sensor_frames[:, None]

    # ----------------------------------------------------------------- URDF parsing
    @staticmethod
    def _parse_chain(robot: RobotDescription) -> tuple[list[_Joint], np.ndarray, np.ndarray]:
        """Returns the joints from the root link to ``robot.ee_link`` and the actuated joints' limits."""
        root = ET.parse(robot.urdf_path).getroot()
        by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
        chain = []
        link = robot.ee_link
        while link in by_child:
            chain.append(by_child[link])
            link = by_child[link].find("parent").get("link")
        chain.reverse()
        # PyBullet numbers joints in URDF order; map that numbering to the actuated index.
        urdf_order = [j.get("name") for j in root.findall("joint")]
        actuated_names = [urdf_order[i] for i in robot.arm_joints]
        joints, lower, upper = [], [], []
        for element in chain:
            origin = element.find("origin")
            xyz = np.array([float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()])
            rpy = np.array([float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()])
            axis_el = element.find("axis")
            axis = np.array([float(v) for v in (axis_el.get("xyz") if axis_el is not None else "1 0 0").split()])
            name = element.get("name")
            index = actuated_names.index(name) if name in actuated_names else -1
            if index >= 0:
                if element.get("type") not in ("revolute", "continuous"):
                    raise ValueError(f"joint {name!r} of robot {robot.name!r} is not revolute")
                limit = element.find("limit")
                lower.append(float(limit.get("lower", -np.pi)))
                upper.append(float(limit.get("upper", np.pi)))
            norm = np.linalg.norm(axis)
            joints.append(_Joint(name, element.find("child").get("link"), _rpy_matrix(rpy), xyz, axis / norm if norm > 0 else axis, index))
        if len(lower) != robot.n_joints:
            raise ValueError(f"robot {robot.name!r}: {len(lower)} actuated joints on the chain to "
                             f"{robot.ee_link!r}, expected {robot.n_joints}")
        return joints, np.array(lower), np.array(upper)

    # ----------------------------------------------------------------- forward kinematics
    def _reduce_chain(self) -> None:
        """Folds fixed joints into constant transforms: frame k (k < n) is the child link of
        actuated joint k, frame n is the end-effector link; precomputes the Rodrigues terms."""
        pre_R, pre_t, axes = [], [], []
        R, t = np.eye(3), np.zeros(3)
        for joint in self._joints:
            t = t + R @ joint.origin_translation
            R = R @ joint.origin_rotation
            if joint.actuated_index >= 0:
                pre_R.append(R)
                pre_t.append(t)
                axes.append(joint.axis)
                R, t = np.eye(3), np.zeros(3)
        self._pre_R = np.array(pre_R)
        self._pre_t = np.array(pre_t)
        self._tail_R, self._tail_t = R, t
        self._axes = np.array(axes)
        x, y, z = self._axes.T
        zero = np.zeros_like(x)
        K = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], 1)
        n = len(pre_R)
        self._local_T = np.zeros((n + 1, 4, 4))
        self._local_T[:, 3, 3] = 1.0
        self._local_T[:n, :3, 3] = self._pre_t
        self._local_T[n, :3, :3] = self._tail_R
        self._local_T[n, :3, 3] = self._tail_t
        # R_k(q) = pre_R_k (I + sin q_k K_k + (1 - cos q_k) K_k^2) (Rodrigues), split into three constants
        self._rod_A = self._pre_R.copy()
        self._rod_B = self._pre_R @ K
        self._rod_C = self._pre_R @ (K @ K)

    def _world(self, q: np.ndarray) -> np.ndarray:
        """Returns the world transforms (n+1, 4, 4) of the frames at q (float64 (n,), unchecked)."""
        return _world_transforms(q, self._rod_A, self._rod_B, self._rod_C, self._local_T)

    def frames(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Returns the world rotation (n+1, 3, 3) and origin (n+1, 3) of the links of the
        actuated joints (frame k moves with joint k) and, last, the end-effector link."""
        world = self._world(np.asarray(q, dtype=np.float64))
        return world[:, :3, :3].copy(), world[:, :3, 3].copy()

    def _layout_sensors(self, ee_offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Returns each sensor's frame index (nd,) and its position in that frame (nd, 3)."""
        rotations, origins = self.frames(np.zeros(self.n_joints))
        ee_frame = self.n_joints
        knots = [origins[k] for k in self._actuated_frames[1:]]
        knot_frames = list(self._actuated_frames[1:])
        knots.append(origins[ee_frame] + rotations[ee_frame] @ ee_offset)
        knot_frames.append(ee_frame)
        knots = np.array(knots)
        seg_len = np.linalg.norm(np.diff(knots, axis=0), axis=1)
        cumulative = np.concatenate([[0.0], np.cumsum(seg_len)])
        targets = cumulative[-1] * np.arange(1, self.n_sensors + 1) / self.n_sensors
        frames = np.empty(self.n_sensors, dtype=np.intp)
        local = np.empty((self.n_sensors, 3))
        for i, s in enumerate(targets):
            if i == self.n_sensors - 1:
                frames[i], local[i] = ee_frame, ee_offset
                continue
            seg = int(np.clip(np.searchsorted(cumulative, s, side="right") - 1, 0, len(seg_len) - 1))
            while seg_len[seg] == 0.0:
                seg += 1
            fraction = (s - cumulative[seg]) / seg_len[seg]
            point = knots[seg] + fraction * (knots[seg + 1] - knots[seg])
            frame = knot_frames[seg]
            frames[i] = frame
            local[i] = rotations[frame].T @ (point - origins[frame])
        return frames, local

    def _chain_links(self) -> list[tuple[str, int, np.ndarray, np.ndarray]]:
        """Returns (link name, frame, R, t) for every link on the chain after the first actuated
        joint: the link's pose in the frame of the kinematic model that moves it."""
        out, frame = [], -1
        R, t = np.eye(3), np.zeros(3)
        for joint in self._joints:
            t = t + R @ joint.origin_translation
            R = R @ joint.origin_rotation
            if joint.actuated_index >= 0:
                frame += 1
                R, t = np.eye(3), np.zeros(3)
            if frame >= 0:
                out.append((joint.child, frame, R.copy(), t.copy()))
        return out

    def _layout_surface(self, ee_offset: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Returns frames (nd,), positions (nd, 3) and outward normals (nd - 1, 3) of the surface layout.

        The nd - 1 surface points are collision-mesh vertices chosen by farthest-point sampling
        per link (``nav_gym.kinematics.layouts``); x_e is added last and counts as covering the links
        that share its frame. Sets ``covering_distance``.
        """
        if self.n_sensors < 2:
            raise ValueError(f"n_sensors must be >= 2 for the surface layout, got {self.n_sensors}")
        meshes = link_vertices(self.robot.urdf_path, self._chain_links(), _rpy_matrix)
        frames_of = [min(frame, self.n_joints - 1) for frame, _ in meshes]
        groups = [v for _, v in meshes]
        # x_e in the frame of the last actuated joint (the end-effector frame is rigid to it)
        ee_in_last = self._tail_R @ ee_offset + self._tail_t
        fixed = [(g, ee_in_last) for g, f in enumerate(frames_of) if f == self.n_joints - 1]
        picks = farthest_point_cover(groups, self.n_sensors - 1, fixed)
        frames = np.array([frames_of[g] for g, _ in picks] + [self.n_joints], dtype=np.intp)
        local = np.array([groups[g][i] for g, i in picks] + [list(ee_offset)])
        normals = np.array([groups[g][i] - groups[g].mean(axis=0) for g, i in picks])
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
        own = [[groups[g][i] for gg, i in picks if gg == g] + [p for gg, p in fixed if gg == g]
               for g in range(len(groups))]
        self.covering_distance = covering_distance(groups, own)
        return frames, local, normals

    def points_and_jacobians(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Returns detection points x_i (nd, 3) (1), Jacobians J_i (nd, 3, n) (3) and the sensors'
        world rotations (nd, 3, 3) at q (float64 (n,), not checked: the hot path of controllers)."""
        world = _world_transforms(q, self._rod_A, self._rod_B, self._rod_C, self._local_T)
        return _points_and_jacobians(world, self._sensor_frames, self._sensor_local, self._axes, self._upstream)

    def kinematic_state(self, q: np.ndarray) -> KinematicState:
        """Returns the :class:`KinematicState` at configuration q: detection points (1), their
        Jacobians (3) and their frames' rotations."""
        return KinematicState(*self.points_and_jacobians(np.asarray(q, dtype=np.float64)))

    def collision_vertices(self, q: np.ndarray) -> np.ndarray:
        """Returns the collision-mesh vertices (k, 3) of every moving link on the chain, in the world at q."""
        if not hasattr(self, "_meshes"):
            self._meshes = link_vertices(self.robot.urdf_path, self._chain_links(), _rpy_matrix)
        rotations, origins = self.frames(q)
        return np.vstack([v @ rotations[f].T + origins[f] for f, v in self._meshes])

    def shoulder(self) -> np.ndarray:
        """Returns the origin of the second actuated joint at the zero pose (the default x_w)."""
        _, origins = self.frames(np.zeros(self.n_joints))
        return origins[1].copy()

    def end_effector(self, q: np.ndarray) -> np.ndarray:
        """Returns the end-effector position x_e at q, shape (3,)."""
        rotations, origins = self.frames(q)
        return origins[-1] + rotations[-1] @ self._sensor_local[-1]

    def inverse_kinematics(self, x_target: np.ndarray, q_init: np.ndarray, iterations: int = 100,
                           damping: float = 1e-2, tolerance: float = 1e-3) -> tuple[np.ndarray, float]:
        """Returns (q, residual): damped least-squares IK for the end-effector position, within limits."""
        q = np.clip(np.asarray(q_init, dtype=np.float64), self.joint_lower, self.joint_upper)
        lam2 = damping ** 2
        error = np.inf
        for _ in range(iterations):
            state = self.kinematic_state(q)
            e = np.asarray(x_target) - state.x_ee
            error = float(np.linalg.norm(e))
            if error < tolerance:
                break
            J = state.J_ee
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(3), e)
            q = np.clip(q + dq, self.joint_lower, self.joint_upper)
        return q, error
