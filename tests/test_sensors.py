"""The sensors: rays cast in the sensing world against geometry computed by hand, the ray fans'
geometry, and the seam (a sensor type registered by name, the observation assembled from the
sensors' own spaces)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import nav_gym
from nav_gym.envs.config import EnvConfig
from nav_gym.kinematics.model import KinematicModel
from nav_gym.sim.obstacles import box, sphere
from nav_gym.sensing.rays import RangeSensor, RayFans, fibonacci_sphere
from nav_gym.robots import ROBOTS
from nav_gym.sensing.world import MAX_RAYS_PER_BATCH, SensingWorld
from nav_gym.sensing.sensor import SENSOR_TYPES, Sensor


class _World(SensingWorld):
    """The sensing world with rays of 0.4 m, as the hand computations below assume."""

    def cast(self, origins, directions, length=0.4):
        return super().cast(origins, directions, length)


@pytest.fixture
def sensors():
    s = _World()
    yield s
    s.close()


def test_ray_against_sphere_at_known_distance(sensors):
    sensors.set_obstacles([sphere((0.5, 0.0, 0.0), 0.1)])
    origin = np.zeros(3)
    # Surface at x = 0.4 -> out of range (exactly r_s,max is not a hit), at 0.3 from (0.1, 0, 0).
    readings = sensors.cast(np.array([[0.1, 0, 0], [0.0, 0, 0], [0.1, 0, 0]]),
                            np.array([[1.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0]]))
    np.testing.assert_allclose(readings[0] * 0.4, 0.3, atol=5e-5)
    assert readings[1] == 1.0  # 0.4 m away: nothing within r_s,max
    assert readings[2] == 1.0  # pointing away
    # An oblique ray: distance to the sphere along d from the origin, solved by hand.
    d = np.array([1.0, 0.1, 0.0]) / np.linalg.norm([1.0, 0.1, 0.0])
    start = np.array([0.15, 0.0, 0.0])
    c = np.array([0.5, 0.0, 0.0]) - start
    b = d @ c
    expected = b - np.sqrt(b * b - (c @ c - 0.01))
    np.testing.assert_allclose(sensors.cast(start, d[None])[0] * 0.4, expected, atol=5e-5)
    del origin


def test_ray_against_yawed_box(sensors):
    centre = np.array([0.3, 0.1, 0.0])
    sensors.set_obstacles([box(centre, (0.05, 0.08, 0.05), yaw=np.pi / 4)])
    normal = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])  # the box's +x face, turned
    side = np.array([-normal[1], normal[0], 0.0])
    # A ray 0.2 m out along the face normal, slightly off-centre, pointing back: it meets the
    # face 0.05 m from the centre, i.e. after 0.15 m. Along the box's y (half extent 0.08) the
    # face is 0.08 from the centre.
    readings = sensors.cast(np.array([centre + 0.2 * normal + 0.02 * side, centre + 0.2 * side]),
                            np.array([-normal, -side]))
    np.testing.assert_allclose(readings * 0.4, [0.15, 0.12], atol=5e-5)


def test_more_rays_than_one_batch(sensors):
    sensors.set_obstacles([sphere((0.0, 0.0, 0.0), 0.1)])
    n = MAX_RAYS_PER_BATCH + 500
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    origins = -0.3 * directions  # every ray starts 0.3 m out and points at the centre
    readings = sensors.cast(origins, directions)
    assert readings.shape == (n,)
    np.testing.assert_allclose(readings, 0.2 / 0.4, atol=1e-5)


def test_no_obstacles_reads_one(sensors):
    sensors.set_obstacles([])
    readings = sensors.cast(np.zeros((2, 1, 3)), np.tile([[[1.0, 0, 0]]], (2, 3, 1)))
    assert readings.shape == (2, 3) and np.all(readings == 1.0)


def test_noise_and_dropout_touch_only_hits_and_are_seeded():
    config = EnvConfig(sensor_range_max=0.4, sensor_noise_std=0.01, sensor_dropout=0.2)
    world = SensingWorld()
    try:
        s = RangeSensor(config, KinematicModel(ROBOTS["kuka_iiwa"], config.n_sensors), world)
        ranges = np.where(np.arange(4000) % 2 == 0, 0.5, 1.0)
        a = s.corrupt(ranges, np.random.default_rng(1))
        b = s.corrupt(ranges, np.random.default_rng(1))
        np.testing.assert_array_equal(a, b)
        assert np.all(a[1::2] == 1.0)  # no hit stays no hit
        hits = a[0::2]
        dropped = hits == 1.0
        assert 0.15 < dropped.mean() < 0.25
        np.testing.assert_allclose(np.std(hits[~dropped] - 0.5) * 0.4, 0.01, rtol=0.1)
        assert np.all((a >= 0) & (a <= 1))
    finally:
        world.close()


# ----------------------------------------------------------------------------- the ray fans


def test_ray_directions_are_unit_and_rotate_with_their_link():
    model = KinematicModel(ROBOTS["kuka_iiwa"], 4)
    fans = RayFans(model.mount_normals, 20, 0.3)
    q = np.zeros(7)
    d0 = fans.directions(model.kinematic_state(q).rotations)
    np.testing.assert_allclose(np.linalg.norm(d0, axis=-1), 1.0, atol=1e-12)
    q[0] = 0.7  # the base joint turns every link about the vertical axis
    d1 = fans.directions(model.kinematic_state(q).rotations)
    c, s = np.cos(0.7), np.sin(0.7)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(d1, d0 @ Rz.T, atol=1e-12)
    directions = fibonacci_sphere(200)
    assert abs(directions.mean(axis=0)).max() < 0.02  # near-uniform: no preferred direction


def test_hit_points_from_ranges():
    model = KinematicModel(ROBOTS["kuka_iiwa"], 3)
    fans = RayFans(model.mount_normals, 5, 0.4)
    state = model.kinematic_state(np.zeros(7))
    ranges = np.full((3, 5), 1.0)
    ranges[1, 2] = 0.25
    points, mask = fans.ray_points(state.x_points, state.rotations, ranges)
    assert mask.sum() == 1 and mask[1, 2]
    expected = state.x_points[1] + 0.1 * fans.directions(state.rotations)[1, 2]
    np.testing.assert_allclose(points[1, 2], expected, atol=1e-12)
    # the compiled path of controllers gives the hit points alone, the same ones
    np.testing.assert_allclose(fans.hit_points(state.x_points, state.rotations, ranges.ravel()), [expected],
                               atol=1e-12)


# ----------------------------------------------------------------------------- the seam


class NearestRange(Sensor):
    """A sensor type of the tests' own: per detection point, the smallest range of its fan."""

    def __init__(self, config, kinematic_model, world):
        self.geometry = RayFans(kinematic_model.mount_normals, config.rays_per_sensor, config.sensor_range_max)
        self.space = spaces.Box(0.0, 1.0, shape=(kinematic_model.n_sensors,), dtype=np.float32)
        self.world = world

    def read(self, x_points, rotations, rng):
        fans = self.geometry
        return self.world.cast(x_points[:, None, :], fans.directions(rotations), fans.sensor_range_max).min(axis=1)


def test_sensor_names_are_checked_against_the_registry():
    assert EnvConfig().sensors == ("ranges",) and set(EnvConfig().sensors) <= set(SENSOR_TYPES)
    with pytest.raises(ValueError, match="sensors"):
        EnvConfig(sensors=("sonar",))
    with pytest.raises(ValueError, match="sensors"):
        EnvConfig(sensors=("ranges", "ranges"))
    for bad in ("ranges", (["ranges"],), None):
        with pytest.raises(ValueError, match="sensors"):
            EnvConfig(sensors=bad)


def test_a_registered_sensor_type_joins_the_observation_with_its_own_space(monkeypatch):
    monkeypatch.setitem(SENSOR_TYPES, "nearest", f"{__name__}:NearestRange")
    env = gym.make(nav_gym.ENV_ID, scenario="cluttered", sensors=("ranges", "nearest"), n_sensors=6, rays_per_sensor=8)
    try:
        u = env.unwrapped
        n, nd = u.robot.n_joints, 6
        layout = u.observation_layout
        assert list(layout) == ["q", "dq", "ranges", "nearest"]
        assert layout["ranges"] == slice(2 * n, 2 * n + nd * 8)
        assert layout["nearest"] == slice(2 * n + nd * 8, 2 * n + nd * 9)
        box_ = u.observation_space["observation"]
        assert box_.shape == (2 * n + nd * 9,)
        assert np.all(box_.low[layout["nearest"]] == 0.0) and np.all(box_.high[layout["nearest"]] == 1.0)
        assert isinstance(u.sensor_geometry["nearest"], RayFans)
        seen = 0
        for seed in range(3):
            obs, _ = env.reset(seed=seed)
            for _ in range(5):
                flat = obs["observation"]
                assert box_.contains(flat)
                ranges = flat[layout["ranges"]].reshape(nd, 8)
                np.testing.assert_array_equal(flat[layout["nearest"]], ranges.min(axis=1))
                seen += int(np.any(ranges < 1.0))
                obs, *_ = env.step(env.action_space.sample())
        assert seen > 0  # some reading saw an obstacle, so the comparison above was not all ones
    finally:
        env.close()


def test_without_sensors_the_observation_is_proprioception_alone():
    env = gym.make(nav_gym.ENV_ID, scenario="empty", sensors=())
    try:
        obs, _ = env.reset(seed=0)
        n = env.unwrapped.robot.n_joints
        assert obs["observation"].shape == (2 * n,) and list(env.unwrapped.observation_layout) == ["q", "dq"]
    finally:
        env.close()


def test_a_sensor_without_read_says_so():
    class NoRead(Sensor):
        pass

    with pytest.raises(TypeError, match="read"):  # at construction, before any episode runs
        NoRead()
