"""The PyBullet physics world: one DIRECT client per environment, torque-controlled arm.

Ground truth lives here (contacts, clearance, the randomised dynamics); it feeds the metrics in
``info`` and is never part of an observation. Every PyBullet call goes through the
world's client (``nav_gym.sim.bullet_client``).

The world is built (``resetSimulation``, load the URDF: 30 ms for the iiwa, 90 ms for the Panda)
and saved (``saveState``). A later episode removes the obstacles (last created first, so that
the next ones get the same body ids again), restores that saved state and creates its own
obstacles. ``removeBody`` leaves a body's collision shape behind (3.5 kB; PyBullet cannot free
one short of ``resetSimulation``), so after ``MAX_SHAPES_BEFORE_REBUILD`` obstacles the world is
built afresh, which keeps memory flat. ``tests/test_speed_paths.py`` checks that restored and
fresh worlds give bit-identical rollouts for a given seed and actions, whatever ran before.
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np
import pybullet as p
from nav_gym.sim.bullet_client import BulletClient

from nav_gym.sim.collision import CollisionChecker, add_floor
from nav_gym.sim.obstacles import Obstacle, create_obstacle_body
from nav_gym.robots import RobotDescription

__all__ = ["DynamicsParameters", "Simulation", "MAX_SHAPES_BEFORE_REBUILD", "FRICTION_MODELS"]

MAX_SHAPES_BEFORE_REBUILD = 1000  # obstacle shapes after which build() starts afresh (RSS grows ~60 kB a cluttered reset)
FRICTION_MODELS = ("constraint", "smooth")
SMOOTH_FRICTION_SPEED = 0.01  # rad/s: v_s of the smooth friction model, at least
_BOX_SLACK = 1e-3  # m taken off the bounding-box distance, so that it stays a lower bound


@dataclasses.dataclass(frozen=True)
class DynamicsParameters:
    """One draw of the uncertain dynamics (applied at reset, reported in ``info``, read by no policy).

    Attributes:
        mass_scale: factor on each arm link's URDF mass, shape (n,).
        inertia_scale: factor on each arm link's URDF inertia diagonal, shape (n,).
        joint_damping: viscous joint damping (N m s/rad), shape (n,).
        joint_friction: Coulomb joint friction (N m), shape (n,), realised per the simulation's
            ``friction_model`` (see ``Simulation._set_friction``).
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


@numba.njit(cache=True)
def _with_smooth_friction(tau, dq, friction, speed):
    """Returns tau - F sat(dq / v_s) (compiled: one call instead of five numpy calls per physics step)."""
    out = np.empty_like(tau)
    for i in range(tau.shape[0]):
        ratio = dq[i] / speed[i]
        ratio = 1.0 if ratio > 1.0 else (-1.0 if ratio < -1.0 else ratio)
        out[i] = tau[i] - friction[i] * ratio
    return out


def with_armature(inertia_diagonal: np.ndarray, armature: float) -> np.ndarray:
    """Returns a link's inertia diagonal with the armature of its joint added as a thin disk about the
    joint (z) axis, (A/2, A/2, A) (see ``Simulation._link_inertia``)."""
    inertia = np.asarray(inertia_diagonal, dtype=np.float64)
    return inertia + (0.5 * armature, 0.5 * armature, armature) if armature > 0.0 else inertia


class Simulation:
    """A PyBullet DIRECT world holding one fixed-base arm and static obstacles.

    ``armature`` (kg m^2) is added on every arm joint's axis (``_link_inertia``). Obstacles get
    visual shapes only with ``visual`` (for rendering). ``build`` starts an episode's world;
    ``step(tau)`` applies joint torques for one physics step. The robot's default velocity motors
    are disabled (or, with ``friction_model="constraint"``, set to the joint's Coulomb friction),
    so torque control is effective. With ``floor`` or ``self_collision`` (v2) the world holds the
    floor plane and a :class:`nav_gym.sim.collision.CollisionChecker` attached to it
    (``collision_checker``): :meth:`solid_contacts` says whether the arm touches the floor or itself.
    """

    def __init__(self, robot: RobotDescription, physics_dt: float, gravity: float = -9.81,
                 gui: bool = False, armature: float = 0.0, visual: bool = False,
                 friction_model: str = "constraint", floor: bool = False, self_collision: bool = False) -> None:
        if friction_model not in FRICTION_MODELS:
            raise ValueError(f"friction_model must be one of {list(FRICTION_MODELS)}, got {friction_model!r}")
        if friction_model == "smooth" and not armature > 0.0:
            raise ValueError("friction_model='smooth' needs armature > 0 (its stability rests on it)")
        self.friction_model = friction_model
        self._smooth_friction = False
        self._friction = np.zeros(robot.n_joints)
        self._friction_speed = np.ones(robot.n_joints)
        self.robot = robot
        self.physics_dt = float(physics_dt)
        self.armature = float(armature)
        self.gravity = gravity
        self.client = BulletClient(p.GUI if gui else p.DIRECT)
        self.robot_id = -1
        self.obstacle_ids: list[int] = []
        self._joints = list(robot.arm_joints)
        self._n = robot.n_joints
        self._nominal_mass: np.ndarray | None = None
        self._nominal_inertia: np.ndarray | None = None
        self._nominal_damping: np.ndarray | None = None
        self.ee_link_index = -1
        self._all_links: list[int] = []
        self._carried: list[np.ndarray] = []
        self._link_mass = np.zeros(0)
        self._world_state = -1
        self._shapes_created = 0
        self._obstacle_boxes = np.zeros((0, 2, 3))
        self._collision_links: list[int] = []
        self.visual = bool(visual or gui)
        self.floor = bool(floor)
        self.self_collision = bool(self_collision)
        self.collision_checker: CollisionChecker | None = None
        self._closed = False

    # ----------------------------------------------------------------- lifecycle
    def build(self, obstacles: list[Obstacle]) -> None:
        """Starts an episode's world: robot at its zero pose at rest, motors off, the given obstacles.

        The first call builds the world and saves it; later calls restore the saved state."""
        if self._world_state >= 0 and self._shapes_created < MAX_SHAPES_BEFORE_REBUILD:
            self.remove_obstacles()
            self.client.restoreState(stateId=self._world_state)
            self._set_inertia(np.ones(self._n), np.ones(self._n), damping=self._nominal_damping)
            self._set_friction(np.zeros(self._n))
            self.add_obstacles(obstacles)
            return
        self._rebuild()
        self._world_state = self.client.saveState()
        self.add_obstacles(obstacles)

    def _rebuild(self) -> None:
        """Builds the world from scratch: robot at its zero pose, motors off, no obstacles."""
        c = self.client
        c.resetSimulation()
        c.setPhysicsEngineParameter(fixedTimeStep=self.physics_dt, deterministicOverlappingPairs=1)
        c.setGravity(0.0, 0.0, self.gravity)
        self.robot_id = c.loadURDF(str(self.robot.urdf_path), useFixedBase=True,
                                   flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_ENABLE_CACHED_GRAPHICS_SHAPES)
        infos = [c.getJointInfo(self.robot_id, j) for j in range(c.getNumJoints(self.robot_id))]
        self.ee_link_index = [i[12].decode() for i in infos].index(self.robot.ee_link)
        # Links carried by each arm joint (its child link and every descendant), for gravity_torque.
        self._all_links = list(range(len(infos)))
        parent = [i[16] for i in infos]

        def carried_by(joint: int) -> list[int]:
            links = [joint]
            for link in self._all_links:
                up = parent[link]
                while up >= 0 and up != joint:
                    up = parent[up]
                if up == joint:
                    links.append(link)
            return links

        self._carried = [np.array(carried_by(j)) for j in self._joints]
        self._link_mass = np.array([c.getDynamicsInfo(self.robot_id, j)[0] for j in self._all_links])
        for joint, position in self.robot.held_joints:
            c.resetJointState(self.robot_id, joint, position)
            c.setJointMotorControl2(self.robot_id, joint, p.POSITION_CONTROL, targetPosition=position, force=50.0)
        self._set_friction(np.zeros(self._n))
        if self._nominal_mass is None:
            info = [c.getDynamicsInfo(self.robot_id, j) for j in self._joints]
            self._nominal_mass = np.array([i[0] for i in info])
            self._nominal_inertia = np.array([i[2] for i in info])
            self._nominal_damping = np.array([infos[j][6] for j in self._joints])
        if self.armature > 0.0:
            self._set_inertia(np.ones(self._n), np.ones(self._n))
        self.obstacle_ids = []
        self._obstacle_boxes = np.zeros((0, 2, 3))
        self._shapes_created = 0
        self._collision_links = [-1] + [link for link in self._all_links
                                        if c.getCollisionShapeData(self.robot_id, link)]
        if self.floor or self.self_collision:
            self.collision_checker = CollisionChecker(self.robot, self.floor, self.self_collision, client=c,
                                                      body=self.robot_id,
                                                      floor_body=add_floor(c) if self.floor else None)

    def add_obstacles(self, obstacles: list[Obstacle]) -> None:
        """Adds static obstacle bodies to the world."""
        bodies = [create_obstacle_body(ob, self.client, visual=self.visual) for ob in obstacles]
        self.obstacle_ids += bodies
        self._shapes_created += len(obstacles)
        boxes = [self.client.getAABB(body, -1) for body in bodies]
        self._obstacle_boxes = np.concatenate([self._obstacle_boxes, np.array(boxes).reshape(-1, 2, 3)])

    def remove_obstacles(self) -> None:
        """Removes every obstacle body from the world, the last created first."""
        for body in reversed(self.obstacle_ids):
            self.client.removeBody(body)
        self.obstacle_ids = []
        self._obstacle_boxes = np.zeros((0, 2, 3))

    def close(self) -> None:
        """Disconnects the client; safe to call more than once."""
        if not self._closed:
            self.client.disconnect()
            self._closed = True

    # ----------------------------------------------------------------- dynamics
    def _set_friction(self, friction: np.ndarray) -> None:
        """Sets the joints' Coulomb friction (N m), per ``friction_model``:

        * ``"constraint"``: zero-velocity motors of that maximum force, solved by PyBullet with the
          contacts (exact stiction; about half the cost of a physics step).
        * ``"smooth"``: the torque -F sat(dq / v_s) added to every ``step``, with dq of that step's
          start and v_s = max(``SMOOTH_FRICTION_SPEED``, F dt / armature), so that its slope F / v_s
          stays within what an explicit step of the joint's inertia (>= the armature) keeps stable.
        """
        friction = np.asarray(friction, dtype=np.float64)
        motor_force = friction if self.friction_model == "constraint" else np.zeros(self._n)
        if self.friction_model == "smooth":
            self._friction = friction.copy()
            self._friction_speed = np.maximum(SMOOTH_FRICTION_SPEED, friction * self.physics_dt / self.armature)
            self._smooth_friction = bool(np.any(friction > 0.0))
        self.client.setJointMotorControlArray(self.robot_id, self._joints, p.VELOCITY_CONTROL,
                                              targetVelocities=[0.0] * self._n, forces=list(map(float, motor_force)))

    def nominal_masses(self) -> np.ndarray:
        """Returns the URDF masses of the arm links (kg), shape (n,)."""
        return self._nominal_mass.copy()

    def _link_inertia(self, k: int, inertia_scale: float) -> list[float]:
        """Returns arm link k's inertia diagonal: the URDF's times ``inertia_scale``, plus the armature
        on the joint's own axis.

        Armature (reflected rotor inertia, I_rotor times the gear ratio squared) belongs to the
        joint, not the link; PyBullet has no such field, so it is carried in the inertia of the
        joint's child link: a thin disk spinning about the joint axis, (A/2, A/2, A) for armature
        A. Both arms' joint axes are the z axes of their links and their URDF inertial frames are
        unrotated, so A lands on the third diagonal entry. The disk's A/2 about the other two
        axes keeps the tensor physical (I_xx + I_yy >= I_zz, which PyBullet's inverse dynamics
        checks); it is the approximation's price, with the fact that the rotor then also turns
        with the upstream joints: a real rotor's inertia is multiplied by the gear ratio squared
        only about its own axis.
        """
        return list(with_armature(self._nominal_inertia[k] * inertia_scale, self.armature))

    def _set_inertia(self, mass_scale: np.ndarray, inertia_scale: np.ndarray,
                     damping: np.ndarray | None = None) -> None:
        """Sets every arm link's mass and inertia from the URDF values, the scales and the armature
        (and the joints' damping, if given)."""
        for k, j in enumerate(self._joints):
            extra = {} if damping is None else {"jointDamping": float(damping[k])}
            self._link_mass[j] = self._nominal_mass[k] * mass_scale[k]
            self.client.changeDynamics(self.robot_id, j, mass=float(self._nominal_mass[k] * mass_scale[k]),
                                       localInertiaDiagonal=self._link_inertia(k, inertia_scale[k]), **extra)

    def apply_dynamics(self, params: DynamicsParameters) -> None:
        """Applies one draw of masses, inertias, damping, friction and payload to the arm."""
        c = self.client
        for k, j in enumerate(self._joints):
            mass = self._nominal_mass[k] * params.mass_scale[k]
            if k == self._n - 1:  # the payload rides on the last arm link, at its centre of mass
                mass += params.payload_mass
            self._link_mass[j] = mass
            c.changeDynamics(self.robot_id, j, mass=float(mass),
                             localInertiaDiagonal=self._link_inertia(k, params.inertia_scale[k]),
                             jointDamping=float(params.joint_damping[k]))
        self._set_friction(params.joint_friction)

    def link_masses(self) -> np.ndarray:
        """Returns the current masses of the arm links as PyBullet reports them (kg)."""
        return np.array([self.client.getDynamicsInfo(self.robot_id, j)[0]
                         for j in self._joints])

    # ----------------------------------------------------------------- state and stepping
    def reset_joints(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Teleports the arm to q (and dq, default zero)."""
        dq = np.zeros(self._n) if dq is None else dq
        for k, j in enumerate(self._joints):
            self.client.resetJointState(self.robot_id, j, float(q[k]), float(dq[k]))

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Returns (q, dq) of the arm joints."""
        q, dq, _, _ = zip(*self.client.getJointStates(self.robot_id, self._joints))
        return np.array(q), np.array(dq)

    def step(self, tau: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Applies joint torques tau (N m) and advances one physics step; ``dq``, the joint speeds
        at the step's start if the caller has just read them, saves reading them again for the
        smooth friction model."""
        if self._smooth_friction:
            if dq is None:
                dq = self.joint_state()[1]
            tau = _with_smooth_friction(tau, dq, self._friction, self._friction_speed)
        self.client.setJointMotorControlArray(self.robot_id, self._joints, p.TORQUE_CONTROL, forces=tau.tolist())
        self.client.stepSimulation()

    def gravity_torque(self) -> np.ndarray:
        """Returns the arm's joint torques (N m) that hold it still against gravity at its current
        configuration, with its current (true) masses, payload included:

            g_i(q) = -z_i . sum over links l carried by joint i of (c_l - o_i) x (m_l g),

        with o_i, z_i joint i's origin and axis and c_l, m_l link l's centre of mass and mass
        (``getLinkStates``). PyBullet's ``calculateInverseDynamics`` is not used: it caches a copy
        of the body's masses at its first call and ignores later ``changeDynamics``, which would
        make the result depend on the episodes before.
        """
        states = self.client.getLinkStates(self.robot_id, self._all_links, computeForwardKinematics=1)
        com = np.array([st[0] for st in states])
        weight = self._link_mass[:, None] * np.array([0.0, 0.0, self.gravity])
        tau = np.empty(self._n)
        for k, j in enumerate(self._joints):
            origin = np.array(states[j][4])
            axis = np.array(p.getMatrixFromQuaternion(states[j][5])).reshape(3, 3)[:, 2]
            carried = self._carried[k]
            moment = np.cross(com[carried] - origin, weight[carried]).sum(axis=0)
            tau[k] = -axis @ moment
        return tau

    # ----------------------------------------------------------------- ground truth
    def in_contact(self) -> bool:
        """Returns True when the arm touches any obstacle (PyBullet contact points)."""
        return len(self.client.getContactPoints(self.robot_id)) > 0  # bodyA; positional, which the client passes on at no extra cost

    def solid_contacts(self, q: np.ndarray) -> int:
        """Returns ``nav_gym.sim.collision.FLOOR | SELF`` for the arm's contacts with the floor and with itself at its
        current configuration q (0: none, and always 0 in a world where neither is solid)."""
        return 0 if self.collision_checker is None else self.collision_checker.contact_mask(q)

    def min_clearance(self, max_distance: float) -> float:
        """Returns the true minimum distance (m) between the arm and the obstacles, capped at
        ``max_distance``; negative values are penetration depths.

        (link, obstacle) pairs are queried (``getClosestPoints``, the expensive part) nearest first
        by a lower bound, the distance between their axis-aligned bounding boxes (PyBullet's,
        margins included), and the rest skipped once that bound reaches the best distance so far:
        they cannot lower it, so the result is the same as querying every pair. (Obstacles are
        static: their boxes are read when they are created.)
        """
        c = self.client
        if not self.obstacle_ids:
            return float(max_distance)
        arm = np.array([c.getAABB(self.robot_id, link) for link in self._collision_links])
        gaps = np.maximum(np.maximum(self._obstacle_boxes[:, None, 0] - arm[None, :, 1],
                                     arm[None, :, 0] - self._obstacle_boxes[:, None, 1]), 0.0)
        bounds = np.sqrt((gaps * gaps).sum(axis=2)) - _BOX_SLACK  # per (obstacle, link)
        bounds = np.where(bounds > 0.0, bounds, -np.inf).ravel()  # boxes that overlap bound no penetration
        best = max_distance
        n_links = len(self._collision_links)
        for pair in np.argsort(bounds, kind="stable"):
            if bounds[pair] >= best:
                break
            ob, link = divmod(int(pair), n_links)
            for point in c.getClosestPoints(self.robot_id, self.obstacle_ids[ob], max_distance,
                                            linkIndexA=self._collision_links[link]):
                best = min(best, point[8])
        return float(best)
