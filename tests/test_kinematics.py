"""The kinematic model against PyBullet's forward kinematics, Jacobians and finite differences."""

import numpy as np
import pybullet as p
import pytest

from nav_gym.kinematics.model import KinematicModel
from nav_gym.robots import ROBOTS


@pytest.fixture(params=sorted(ROBOTS))
def robot_and_client(request):
    robot = ROBOTS[request.param]
    client = p.connect(p.DIRECT)
    body = p.loadURDF(str(robot.urdf_path), useFixedBase=True, physicsClientId=client)
    yield robot, client, body
    p.disconnect(physicsClientId=client)


def _movable(body, client):
    return [j for j in range(p.getNumJoints(body, physicsClientId=client))
            if p.getJointInfo(body, j, physicsClientId=client)[2] != p.JOINT_FIXED]


def test_end_effector_and_jacobian_match_pybullet(robot_and_client):
    robot, client, body = robot_and_client
    model = KinematicModel(robot, 8)
    links = [p.getJointInfo(body, j, physicsClientId=client)[12].decode() for j in range(p.getNumJoints(body, physicsClientId=client))]
    ee = links.index(robot.ee_link)
    movable = _movable(body, client)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(model.joint_lower, model.joint_upper)
        for k, j in enumerate(robot.arm_joints):
            p.resetJointState(body, j, q[k], physicsClientId=client)
        state = model.kinematic_state(q)
        link = p.getLinkState(body, ee, computeForwardKinematics=1, physicsClientId=client)
        R = np.array(p.getMatrixFromQuaternion(link[5])).reshape(3, 3)
        np.testing.assert_allclose(state.x_ee, np.array(link[4]) + R @ np.array(robot.ee_offset), atol=1e-6)
        positions = [p.getJointState(body, j, physicsClientId=client)[0] for j in movable]
        J_lin, _ = p.calculateJacobian(body, ee, list(map(float, robot.ee_offset)), positions,
                                       [0.0] * len(movable), [0.0] * len(movable), physicsClientId=client)
        np.testing.assert_allclose(state.J_ee, np.asarray(J_lin)[:, : robot.n_joints], atol=1e-6)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_jacobians_match_finite_differences(name):
    model = KinematicModel(ROBOTS[name], 10)
    q = np.random.default_rng(0).uniform(model.joint_lower, model.joint_upper)
    state = model.kinematic_state(q)
    h = 1e-6
    for k in range(model.n_joints):
        dq = np.zeros(model.n_joints)
        dq[k] = h
        fd = (model.kinematic_state(q + dq).x_points - model.kinematic_state(q - dq).x_points) / (2 * h)
        np.testing.assert_allclose(state.jacobians[:, :, k], fd, atol=1e-7)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_detection_points_are_equidistant_along_the_arm_and_end_on_the_end_effector(name):
    robot = ROBOTS[name]
    model = KinematicModel(robot, 8)
    q0 = np.zeros(robot.n_joints)
    points = model.kinematic_state(q0).x_points
    np.testing.assert_allclose(points[-1], model.end_effector(q0), atol=1e-12)
    # Arc length along the joint-origin polyline from the shoulder, recomputed here.
    _, origins = model.frames(q0)
    knots = np.vstack([origins[1:robot.n_joints], model.end_effector(q0)])
    seg = np.linalg.norm(np.diff(knots, axis=0), axis=1)
    total = seg.sum()
    expected = total * np.arange(1, 9) / 8

    def arc_length(x):
        best, s = (np.inf, 0.0), 0.0
        for a, b, length in zip(knots[:-1], knots[1:], seg):
            if length > 0:
                t = np.clip((x - a) @ (b - a) / length**2, 0, 1)
                d = np.linalg.norm(a + t * (b - a) - x)
                if d < best[0]:
                    best = (d, s + t * length)
            s += length
        assert best[0] < 1e-9, "detection point is not on the arm's polyline"
        return best[1]

    np.testing.assert_allclose([arc_length(x) for x in points], expected, atol=1e-9)


def test_inverse_kinematics_reaches_a_reachable_point():
    model = KinematicModel(ROBOTS["kuka_iiwa"], 8)
    q_true = np.array([0.3, 0.6, -0.2, -1.1, 0.1, 0.8, 0.0])
    target = model.end_effector(q_true)
    q, residual = model.inverse_kinematics(target, np.array(ROBOTS["kuka_iiwa"].home))
    assert residual < 1e-3
    np.testing.assert_allclose(model.end_effector(q), target, atol=1e-3)
    assert np.all(q >= model.joint_lower) and np.all(q <= model.joint_upper)
