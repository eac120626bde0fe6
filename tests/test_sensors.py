"""Ray sensors against geometry computed by hand."""

import numpy as np
import pytest

from nav_gym.obstacles import box, sphere
from nav_gym.sensors import MAX_RAYS_PER_BATCH, RaySensors


@pytest.fixture
def sensors():
    s = RaySensors(range_max=0.4)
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
    s = RaySensors(range_max=0.4, noise_std=0.01, dropout=0.2)
    try:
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
        s.close()
