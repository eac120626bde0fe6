"""The PyBullet physics world: one DIRECT client per environment, torque-controlled arm.

Ground truth lives here (contacts, clearance, the randomised dynamics); it feeds the metrics in
``info`` and is never part of an observation. Every PyBullet call names its client.

Each episode rebuilds the world from scratch (``resetSimulation``, reload the URDF, create the
obstacles). That costs about 20 ms (iiwa) to 60 ms (Panda) but makes rollouts bit-identical
for a given seed whatever ran before, which saved states and re-used bodies do not guarantee
(body ids and broad-phase pairs would depend on the history).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pybullet as p

from nav_gym.obstacles import Obstacle, create_obstacle_body
from nav_gym.robots import RobotDescription

__all__ = ["DynamicsParameters", "Simulation"]


@dataclasses.dataclass(frozen=True)
class DynamicsParameters:
    """One draw of the uncertain dynamics (applied at reset, reported in ``info``, read by no policy).

    Attributes:
        mass_scale: factor on each arm link's URDF mass, shape (n,).
        inertia_scale: factor on each arm link's URDF inertia diagonal, shape (n,).
        joint_damping: viscous joint damping (N m s/rad), shape (n,).
        joint_friction: Coulomb joint friction (N m), shape (n,), realised by a zero-velocity
            motor of that maximum force.
        payload_mass: extra mass (kg) added to the last arm link (the one carrying the
            end-effector), at that link's centre of mass.
    """

    mass_scale: np.ndarray
    inertia_scale: np.ndarray
    joint_damping: np.ndarray
    joint_friction: np.ndarray
    payload_mass: float

    def as_dict(self) -> dict:
        """Returns the parameters as plain lists (for ``info`` and logs)."""
        return {k: (v.tolist() if isinstance(v, np.ndarray) else float(v))
                for k, v in dataclasses.asdict(self).items()}


class Simulation:
    """A PyBullet DIRECT world holding one fixed-base arm and static obstacles.

    ``build`` starts an episode's world; ``step(tau)`` applies joint torques for one physics
    step. The robot's default velocity motors are disabled (or set to the joint's Coulomb
    friction), so torque control is effective.
    """

    def __init__(self, robot: RobotDescription, physics_dt: float, gravity: float = -9.81,
                 gui: bool = False) -> None:
        self.robot = robot
        self.physics_dt = float(physics_dt)
        self.gravity = gravity
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        self.robot_id = -1
        self.obstacle_ids: list[int] = []
        self._joints = list(robot.arm_joints)
        self._n = robot.n_joints
        self._nominal_mass: np.ndarray | None = None
        self._nominal_inertia: np.ndarray | None = None
        self.ee_link_index = -1
        self._closed = False

    # ----------------------------------------------------------------- lifecycle
    def build(self, obstacles: list[Obstacle]) -> None:
        """Rebuilds the world: robot at its zero pose, motors off, the given obstacles."""
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=self.physics_dt, deterministicOverlappingPairs=1,
                                    physicsClientId=c)
        p.setGravity(0.0, 0.0, self.gravity, physicsClientId=c)
        self.robot_id = p.loadURDF(str(self.robot.urdf_path), useFixedBase=True,
                                   flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_ENABLE_CACHED_GRAPHICS_SHAPES,
                                   physicsClientId=c)
        names = [p.getJointInfo(self.robot_id, j, physicsClientId=c)[12].decode()
                 for j in range(p.getNumJoints(self.robot_id, physicsClientId=c))]
        self.ee_link_index = names.index(self.robot.ee_link)
        for joint, position in self.robot.held_joints:
            p.resetJointState(self.robot_id, joint, position, physicsClientId=c)
            p.setJointMotorControl2(self.robot_id, joint, p.POSITION_CONTROL, targetPosition=position,
                                    force=50.0, physicsClientId=c)
        self._set_friction(np.zeros(self._n))
        if self._nominal_mass is None:
            info = [p.getDynamicsInfo(self.robot_id, j, physicsClientId=c) for j in self._joints]
            self._nominal_mass = np.array([i[0] for i in info])
            self._nominal_inertia = np.array([i[2] for i in info])
        self.obstacle_ids = []
        self.add_obstacles(obstacles)

    def add_obstacles(self, obstacles: list[Obstacle]) -> None:
        """Adds static obstacle bodies to the world."""
        self.obstacle_ids += [create_obstacle_body(ob, self.client) for ob in obstacles]

    def remove_obstacles(self) -> None:
        """Removes every obstacle body from the world."""
        for body in self.obstacle_ids:
            p.removeBody(body, physicsClientId=self.client)
        self.obstacle_ids = []

    def close(self) -> None:
        """Disconnects the client; safe to call more than once."""
        if not self._closed:
            p.disconnect(physicsClientId=self.client)
            self._closed = True

    # ----------------------------------------------------------------- dynamics
    def _set_friction(self, friction: np.ndarray) -> None:
        """Sets the zero-velocity motors that model Coulomb friction (force 0 disables them)."""
        p.setJointMotorControlArray(self.robot_id, self._joints, p.VELOCITY_CONTROL,
                                    targetVelocities=[0.0] * self._n, forces=list(map(float, friction)),
                                    physicsClientId=self.client)

    def nominal_masses(self) -> np.ndarray:
        """Returns the URDF masses of the arm links (kg), shape (n,)."""
        return self._nominal_mass.copy()

    def apply_dynamics(self, params: DynamicsParameters) -> None:
        """Applies one draw of masses, inertias, damping, friction and payload to the arm."""
        c = self.client
        for k, j in enumerate(self._joints):
            mass = self._nominal_mass[k] * params.mass_scale[k]
            if k == self._n - 1:  # the payload rides on the last arm link, at its centre of mass
                mass += params.payload_mass
            p.changeDynamics(self.robot_id, j, mass=float(mass),
                             localInertiaDiagonal=list(self._nominal_inertia[k] * params.inertia_scale[k]),
                             jointDamping=float(params.joint_damping[k]), physicsClientId=c)
        self._set_friction(params.joint_friction)

    def link_masses(self) -> np.ndarray:
        """Returns the current masses of the arm links as PyBullet reports them (kg)."""
        return np.array([p.getDynamicsInfo(self.robot_id, j, physicsClientId=self.client)[0]
                         for j in self._joints])

    # ----------------------------------------------------------------- state and stepping
    def reset_joints(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Teleports the arm to q (and dq, default zero)."""
        dq = np.zeros(self._n) if dq is None else dq
        for k, j in enumerate(self._joints):
            p.resetJointState(self.robot_id, j, float(q[k]), float(dq[k]), physicsClientId=self.client)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Returns (q, dq) of the arm joints."""
        states = p.getJointStates(self.robot_id, self._joints, physicsClientId=self.client)
        q = np.fromiter((s[0] for s in states), dtype=np.float64, count=self._n)
        dq = np.fromiter((s[1] for s in states), dtype=np.float64, count=self._n)
        return q, dq

    def step(self, tau: np.ndarray) -> None:
        """Applies joint torques tau (N m) and advances one physics step."""
        p.setJointMotorControlArray(self.robot_id, self._joints, p.TORQUE_CONTROL, forces=tau.tolist(),
                                    physicsClientId=self.client)
        p.stepSimulation(physicsClientId=self.client)

    # ----------------------------------------------------------------- ground truth
    def in_contact(self) -> bool:
        """Returns True when the arm touches any obstacle (PyBullet contact points)."""
        return len(p.getContactPoints(bodyA=self.robot_id, physicsClientId=self.client)) > 0

    def min_clearance(self, max_distance: float) -> float:
        """Returns the true minimum distance (m) between the arm and the obstacles, capped at
        ``max_distance``; negative values are penetration depths."""
        best = max_distance
        for ob in self.obstacle_ids:
            for point in p.getClosestPoints(self.robot_id, ob, max_distance, physicsClientId=self.client):
                best = min(best, point[8])
        return float(best)

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Returns the end-effector link frame's world position and rotation matrix (simulator truth)."""
        state = p.getLinkState(self.robot_id, self.ee_link_index, computeForwardKinematics=1,
                               physicsClientId=self.client)
        return np.array(state[4]), np.array(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
