"""The surface sensor layout: detection points on the links' collision surfaces, checked against
the collision meshes themselves and against PyBullet's geometry; v0 keeps the axis layout."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest

import nav_gym
from nav_gym.envs.config import EnvConfig
from nav_gym.kinematics.model import KinematicModel
from nav_gym.sensing.rays import RayFans, fibonacci_hemisphere
from nav_gym.robots import ROBOTS
from nav_gym.kinematics.layouts import covering_distance, farthest_point_cover, read_mesh_vertices

SURFACE = {"sensor_layout": "surface", "n_sensors": 48, "rays_per_sensor": 16, "sensor_range_max": 0.25}
"""The surface layout's documented settings (README); r_s,min stays the default."""


def surface_model(name: str, n_sensors: int = SURFACE["n_sensors"]) -> KinematicModel:
    return KinematicModel(ROBOTS[name], n_sensors, layout="surface")


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_every_vertex_is_within_the_covering_distance_in_every_configuration(name: str) -> None:
    model = surface_model(name)
    assert 0.0 < model.covering_distance < np.inf
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = rng.uniform(model.joint_lower, model.joint_upper)
        vertices = model.collision_vertices(q)
        points = model.kinematic_state(q).x_points
        nearest = np.linalg.norm(vertices[:, None, :] - points[None, :, :], axis=2).min(axis=1)
        assert nearest.max() <= model.covering_distance + 1e-9


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_surface_covering_distance_is_within_r_s_min(name: str) -> None:
    # A contact anywhere on a link is at most covering_distance from a detection point, so with
    # covering_distance <= r_s,min every contact lies inside some detection point's beta_i = 0 ball (7).
    assert surface_model(name).covering_distance <= EnvConfig(**SURFACE).sensor_range_min


def test_more_points_cover_at_least_as_tightly() -> None:
    distances = [surface_model("panda", n).covering_distance for n in (8, 16, 32)]
    assert distances[0] >= distances[1] >= distances[2]


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_surface_points_lie_on_pybullets_collision_geometry(name: str) -> None:
    robot = ROBOTS[name]
    model = surface_model(name)
    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(robot.urdf_path), useFixedBase=True, physicsClientId=client)
        probe_shape = p.createCollisionShape(p.GEOM_SPHERE, radius=1e-3, physicsClientId=client)
        probe = p.createMultiBody(0, probe_shape, physicsClientId=client)
        q = np.asarray(robot.home) + 0.2
        for k, j in enumerate(robot.arm_joints):
            p.resetJointState(body, j, q[k], physicsClientId=client)
        for j, value in robot.held_joints:
            p.resetJointState(body, j, value, physicsClientId=client)
        for x in model.kinematic_state(q).x_points[:-1]:
            p.resetBasePositionAndOrientation(probe, x.tolist(), [0, 0, 0, 1], physicsClientId=client)
            closest = p.getClosestPoints(body, probe, 0.1, physicsClientId=client)
            # on the surface: within PyBullet's collision margin and mesh hull of it, not inside the link axis
            assert closest and min(c[8] for c in closest) < 0.01
    finally:
        p.disconnect(physicsClientId=client)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_surface_fans_look_outward_and_the_end_effector_sees_all_round(name: str) -> None:
    model = surface_model(name)
    state = model.kinematic_state(np.asarray(ROBOTS[name].home))
    directions = RayFans(model.mount_normals, 16, 0.35).directions(state.rotations)
    rotations, origins = model.frames(np.asarray(ROBOTS[name].home))
    # every ray of a surface point makes an acute angle with the first ray's hemisphere axis: the
    # fan is a hemisphere (the mean direction is the normal, every ray within 90 degrees of it)
    for i in range(model.n_sensors - 1):
        normal = directions[i].mean(axis=0)
        normal /= np.linalg.norm(normal)
        assert np.all(directions[i] @ normal > 0.0)
    assert abs(directions[-1].mean(axis=0)).max() < 0.1  # x_e keeps the full sphere
    assert np.all(model.mount_normals[-1] == 0.0) and np.allclose(np.linalg.norm(model.mount_normals[:-1], axis=1), 1.0)
    np.testing.assert_allclose(state.x_points[-1], model.end_effector(np.asarray(ROBOTS[name].home)), atol=1e-12)


def test_fibonacci_hemisphere_is_on_the_side_of_its_normal() -> None:
    normal = np.array([0.3, -0.5, 0.8])
    directions = fibonacci_hemisphere(64, normal)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0, atol=1e-12)
    assert np.all(directions @ normal > 0.0)
    mean = directions.mean(axis=0)
    np.testing.assert_allclose(mean / np.linalg.norm(mean), normal / np.linalg.norm(normal), atol=0.02)


def test_farthest_point_cover_by_hand() -> None:
    # two links: a unit segment's three vertices and a single vertex; distances count per link
    groups = [np.array([[0.0, 0, 0], [0.5, 0, 0], [1.0, 0, 0]]), np.array([[5.0, 0, 0]])]
    picks = farthest_point_cover(groups, 3)
    assert picks[0] == (0, 1) and picks[1] == (1, 0)  # centroid vertex of each uncovered link first
    assert picks[2] in ((0, 0), (0, 2))  # then the farthest vertex of link 0
    own = [[groups[0][1], groups[0][picks[2][1]]], [groups[1][0]]]
    assert covering_distance(groups, own) == pytest.approx(0.5)
    assert covering_distance(groups, [[groups[0][1]], []]) == np.inf


def test_read_mesh_vertices_rejects_an_empty_mesh(tmp_path) -> None:
    empty = tmp_path / "empty.obj"
    empty.write_text("# no vertices\n")
    with pytest.raises(ValueError, match="no vertices"):
        read_mesh_vertices(empty)


def test_layout_is_validated() -> None:
    with pytest.raises(ValueError, match="sensor_layout"):
        EnvConfig(sensor_layout="skin")
    with pytest.raises(ValueError, match="n_sensors"):
        EnvConfig(sensor_layout="surface", n_sensors=1)
    with pytest.raises(ValueError, match="layout"):
        KinematicModel(ROBOTS["panda"], 8, layout="ring")


def test_both_ids_default_to_the_axis_layout_and_the_surface_is_a_setting() -> None:
    v0 = gym.make(nav_gym.ENV_ID_V0, scenario="empty")
    v1 = gym.make(nav_gym.ENV_ID, scenario="empty")
    surface = gym.make(nav_gym.ENV_ID, scenario="empty", **SURFACE)
    try:
        q = np.asarray(ROBOTS["kuka_iiwa"].home)
        axis = KinematicModel(ROBOTS["kuka_iiwa"], 8)
        for env in (v0, v1):
            assert env.unwrapped.config.sensor_layout == "axis" and env.unwrapped.kinematic_model.layout == "axis"
            np.testing.assert_array_equal(env.unwrapped.kinematic_model.kinematic_state(q).x_points, axis.kinematic_state(q).x_points)
        model = surface.unwrapped.kinematic_model
        assert model.layout == "surface" and model.covering_distance <= surface.unwrapped.config.sensor_range_min
        obs, _ = surface.reset(seed=0)
        assert obs["observation"].shape == (14 + 48 * 16,)
    finally:
        v0.close()
        v1.close()
        surface.close()
