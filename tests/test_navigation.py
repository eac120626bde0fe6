"""Tests for baselines.navigation.function: the bump (5), the workspace (6) and obstacle (7) factors, checked by properties
(beta (9), phi (8) and (12): tests/test_navigation_function.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.navigation.function import (
    detection_point_obstacle_function,
    obstacle_factors,
    smooth_bump,
    smooth_bump_derivative,
    workspace_factors,
    workspace_function,
)
from navigation_geometry import R_S_MAX, R_S_MIN, R_W, X_W, band_points, central_fd

# Any numpy RuntimeWarning (division by zero, invalid value) is a failure.
pytestmark = pytest.mark.filterwarnings("error")

HS = [0.0, 0.1, 0.25, 0.5, 0.9]


# ----------------------------------------------------------------------------
# loop references (plain Python over points, math module only)
# ----------------------------------------------------------------------------


def rho_ref(x: float, h: float) -> float:
    if x <= h:
        return 1.0
    if x < 1.0:
        return 0.5 * (1.0 + math.cos(math.pi * (x - h) / (1.0 - h)))
    return 0.0


def drho_ref(x: float, h: float) -> float:
    if h < x < 1.0:
        return -math.pi / (2.0 * (1.0 - h)) * math.sin(math.pi * (x - h) / (1.0 - h))
    return 0.0


def workspace_ref(x_points, x_w, r_w, r_s_min, r_s_max):
    scale = r_w - r_s_min
    h_w = (r_w - r_s_max) / scale
    nd = len(x_points)
    factors = np.zeros(nd)
    grads = np.zeros((nd, 3))
    for i in range(nd):
        diff = [x_points[i][c] - x_w[c] for c in range(3)]
        d = math.sqrt(sum(v * v for v in diff))
        factors[i] = rho_ref(d / scale, h_w)
        if d > 0.0:
            for c in range(3):
                grads[i, c] = drho_ref(d / scale, h_w) / scale * diff[c] / d
    return factors, grads


def obstacle_ref(x_points, x_obstacles, r_s_min, r_s_max):
    h_o = r_s_min / r_s_max
    nd, no = len(x_points), len(x_obstacles)
    factors = np.zeros((nd, no))
    grads = np.zeros((nd, no, 3))
    for i in range(nd):
        for o in range(no):
            diff = [x_points[i][c] - x_obstacles[o][c] for c in range(3)]
            d = math.sqrt(sum(v * v for v in diff))
            factors[i, o] = 1.0 - rho_ref(d / r_s_max, h_o)
            if d > 0.0:
                for c in range(3):
                    grads[i, o, c] = -drho_ref(d / r_s_max, h_o) / r_s_max * diff[c] / d
    return factors, grads


def product_rule_ref(factors, gradients):
    nd, no = factors.shape
    beta = np.ones(nd)
    grad = np.zeros((nd, gradients.shape[2]))
    for i in range(nd):
        for k in range(no):
            beta[i] *= factors[i, k]
            others = 1.0
            for j in range(no):
                if j != k:
                    others *= factors[i, j]
            grad[i] += others * gradients[i, k]
    return beta, grad


# ----------------------------------------------------------------------------
# smooth bump, eq. (5)
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("h", HS)
def test_bump_is_one_on_zero_to_h(h: float) -> None:
    x = np.linspace(0.0, h, 51)
    assert np.all(smooth_bump(x, h) == 1.0)


@pytest.mark.parametrize("h", HS)
def test_bump_is_zero_from_one_on(h: float) -> None:
    x = np.concatenate([np.linspace(1.0, 5.0, 41), [1e9, np.inf]])
    assert np.all(smooth_bump(x, h) == 0.0)


@pytest.mark.parametrize("h", HS)
def test_bump_transition_matches_formula(h: float) -> None:
    # thirds and half of the transition have exact values: cos(pi/3) = 1/2, cos(pi/2) = 0
    x = h + (1.0 - h) * np.array([1.0 / 3.0, 0.5, 2.0 / 3.0])
    np.testing.assert_allclose(smooth_bump(x, h), [0.75, 0.5, 0.25], rtol=0, atol=1e-14)
    xs = np.random.default_rng(0).uniform(h, 1.0, size=20)
    np.testing.assert_allclose(smooth_bump(xs, h), [rho_ref(v, h) for v in xs], rtol=0, atol=1e-15)


@pytest.mark.parametrize("h", HS)
def test_bump_is_c1_at_both_knots(h: float) -> None:
    t = 1e-8
    for knot in (h, 1.0):
        left = (smooth_bump(knot, h) - smooth_bump(max(knot - t, 0.0), h)) / t if knot > 0 else 0.0
        right = (smooth_bump(knot + t, h) - smooth_bump(knot, h)) / t
        slope = smooth_bump_derivative(knot, h)
        assert abs(left - right) < 1e-5
        assert abs(left - slope) < 1e-5 and abs(right - slope) < 1e-5
        # the derivative itself is continuous there
        assert abs(smooth_bump_derivative(knot + t, h) - slope) < 1e-5
        if knot > 0:
            assert abs(smooth_bump_derivative(knot - t, h) - slope) < 1e-5
    # the value is continuous at the knots too
    assert abs(smooth_bump(h + 1e-9, h) - 1.0) < 1e-9
    assert abs(smooth_bump(1.0 - 1e-9, h)) < 1e-9


@pytest.mark.parametrize("h", HS)
def test_bump_is_monotone_non_increasing(h: float) -> None:
    values = smooth_bump(np.linspace(0.0, 1.5, 20001), h)
    assert np.all(np.diff(values) <= 0.0)
    assert np.all((values >= 0.0) & (values <= 1.0))


@pytest.mark.parametrize("h", HS)
def test_bump_derivative_matches_central_fd(h: float) -> None:
    x = np.random.default_rng(1).uniform(h + 1e-3, 1.0 - 1e-3, size=50)
    step = 1e-7
    fd = (smooth_bump(x + step, h) - smooth_bump(x - step, h)) / (2.0 * step)
    np.testing.assert_allclose(smooth_bump_derivative(x, h), fd, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(smooth_bump_derivative(x, h), [drho_ref(v, h) for v in x], atol=1e-14)


def test_bump_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="h must"):
        smooth_bump(0.5, 1.0)
    with pytest.raises(ValueError, match="h must"):
        smooth_bump_derivative(0.5, -0.1)
    with pytest.raises(ValueError, match="non-negative"):
        smooth_bump(np.array([0.2, -0.1]), 0.5)
    with pytest.raises(ValueError, match="NaN"):
        smooth_bump(np.nan, 0.5)


# ----------------------------------------------------------------------------
# workspace (6) and obstacle (7) factors
# ----------------------------------------------------------------------------


def test_workspace_factor_gradients_match_fd() -> None:
    rng = np.random.default_rng(2)
    x_w = np.array([0.1, -0.2, 0.3])
    pts = np.vstack([band_points(rng, x_w, R_W - R_S_MAX, R_W - R_S_MIN, 10), rng.uniform(-0.5, 0.5, (4, 3))])
    _, grads = workspace_factors(pts, x_w, R_W, R_S_MIN, R_S_MAX)
    assert np.any(np.linalg.norm(grads, axis=1) > 0.1)  # the band is really exercised
    for i in range(len(pts)):

        def f(x, i=i):
            p = pts.copy()
            p[i] = x
            return workspace_factors(p, x_w, R_W, R_S_MIN, R_S_MAX)[0][i]

        np.testing.assert_allclose(grads[i], central_fd(f, pts[i]), rtol=1e-6, atol=1e-8)


def test_workspace_values_at_known_distances() -> None:
    # distances 0.6 (deep inside), 0.96 (within r_s_min of the wall), 0.825 (middle of the band)
    x_w = np.array([1.0, 2.0, 3.0])
    pts = x_w + np.array([[0.36, 0.48, 0.0], [0.0, 0.576, 0.768], [0.495, 0.0, 0.66]])
    factors, grads = workspace_factors(pts, x_w, R_W, R_S_MIN, R_S_MAX)
    np.testing.assert_allclose(factors, [1.0, 0.0, 0.5], atol=1e-12)
    assert np.all(grads[:2] == 0.0)
    assert np.dot(grads[2], pts[2] - x_w) < 0.0  # moving outwards lowers the factor
    assert workspace_function(pts[[0, 2]], x_w, R_W, R_S_MIN, R_S_MAX) == pytest.approx(0.5, abs=1e-12)
    assert workspace_function(pts, x_w, R_W, R_S_MIN, R_S_MAX) == 0.0


def test_workspace_vectorised_equals_loop() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1.1, 1.1, size=(40, 3))
    factors, grads = workspace_factors(pts, X_W, R_W, R_S_MIN, R_S_MAX)
    ref_f, ref_g = workspace_ref(pts.tolist(), X_W.tolist(), R_W, R_S_MIN, R_S_MAX)
    np.testing.assert_allclose(factors, ref_f, atol=1e-14)
    np.testing.assert_allclose(grads, ref_g, atol=1e-12)
    assert workspace_function(pts, X_W, R_W, R_S_MIN, R_S_MAX) == pytest.approx(np.prod(ref_f), abs=1e-15)


def test_obstacle_factor_gradients_match_fd() -> None:
    rng = np.random.default_rng(4)
    obstacles = rng.uniform(-0.5, 0.5, size=(3, 3))
    pts = np.vstack([band_points(rng, obstacles[k], R_S_MIN, R_S_MAX, 4) for k in range(3)])
    factors, grads = obstacle_factors(pts, obstacles, R_S_MIN, R_S_MAX)
    assert np.count_nonzero(np.linalg.norm(grads, axis=2) > 0.1) >= 12
    for i in range(len(pts)):
        for o in range(len(obstacles)):

            def f(x, i=i, o=o):
                p = pts.copy()
                p[i] = x
                return obstacle_factors(p, obstacles, R_S_MIN, R_S_MAX)[0][i, o]

            np.testing.assert_allclose(grads[i, o], central_fd(f, pts[i]), rtol=1e-6, atol=1e-8)


def test_obstacle_values_at_known_distances() -> None:
    # 3-4-5 triangles: distances 0.5 (> r_s_max), 0.03 (< r_s_min), 0.175 (middle of the band), 0
    x_i = np.array([[0.2, -0.1, 0.4]])
    offsets = np.array([[0.3, 0.4, 0.0], [0.0, 0.018, 0.024], [0.105, 0.0, 0.14], [0.0, 0.0, 0.0]])
    factors, grads = obstacle_factors(x_i, x_i + offsets, R_S_MIN, R_S_MAX)
    np.testing.assert_allclose(factors[0], [1.0, 0.0, 0.5, 0.0], atol=1e-12)
    assert factors[0, 0] == 1.0 and factors[0, 1] == 0.0 and factors[0, 3] == 0.0
    assert np.all(grads[0, [0, 1, 3]] == 0.0)
    # the factor grows when x_i moves away from the obstacle point: gradient along x_i - x_o
    assert np.dot(grads[0, 2], -offsets[2]) > 0.0


def test_obstacle_vectorised_equals_loop() -> None:
    rng = np.random.default_rng(5)
    pts = rng.uniform(-0.4, 0.4, size=(12, 3))
    obstacles = np.vstack([rng.uniform(-0.4, 0.4, size=(7, 3)), pts[:2]])  # includes distance 0
    factors, grads = obstacle_factors(pts, obstacles, R_S_MIN, R_S_MAX)
    ref_f, ref_g = obstacle_ref(pts.tolist(), obstacles.tolist(), R_S_MIN, R_S_MAX)
    assert factors.shape == (12, 9) and grads.shape == (12, 9, 3)
    np.testing.assert_allclose(factors, ref_f, atol=1e-14)
    np.testing.assert_allclose(grads, ref_g, atol=1e-12)
    beta_i, grad_beta_i = detection_point_obstacle_function(factors, grads)
    ref_b, ref_gb = product_rule_ref(ref_f, ref_g)
    np.testing.assert_allclose(beta_i, ref_b, atol=1e-14)
    np.testing.assert_allclose(grad_beta_i, ref_gb, atol=1e-12)


def test_no_obstacles() -> None:
    pts = np.random.default_rng(6).uniform(-0.5, 0.5, size=(5, 3))
    for empty in (np.zeros((0, 3)), []):
        factors, grads = obstacle_factors(pts, empty, R_S_MIN, R_S_MAX)
        assert factors.shape == (5, 0) and grads.shape == (5, 0, 3)
        beta_i, grad_beta_i = detection_point_obstacle_function(factors, grads)
        assert beta_i.shape == (5,) and grad_beta_i.shape == (5, 3)
        assert np.all(beta_i == 1.0) and np.all(grad_beta_i == 0.0)


def test_product_rule_with_an_exact_zero_factor() -> None:
    rng = np.random.default_rng(7)
    factors = rng.uniform(0.2, 1.0, size=(4, 5))
    gradients = rng.normal(size=(4, 5, 3))
    factors[1, 2] = 0.0  # one zero: gradient = (product of the others) * its gradient
    factors[2, [0, 3]] = 0.0  # two zeros: gradient = 0
    beta_i, grad_beta_i = detection_point_obstacle_function(factors, gradients)
    ref_b, ref_g = product_rule_ref(factors, gradients)
    assert np.all(np.isfinite(grad_beta_i))
    assert beta_i[1] == 0.0 and beta_i[2] == 0.0
    np.testing.assert_allclose(beta_i, ref_b, atol=1e-15)
    np.testing.assert_allclose(grad_beta_i, ref_g, atol=1e-14)
    np.testing.assert_allclose(grad_beta_i[1], np.prod(np.delete(factors[1], 2)) * gradients[1, 2], atol=1e-14)
    assert np.linalg.norm(grad_beta_i[1]) > 0.0
    assert np.all(grad_beta_i[2] == 0.0)


def test_sensor_range_validation() -> None:
    pts = np.zeros((2, 3))
    with pytest.raises(ValueError, match="r_s_min"):
        obstacle_factors(pts, pts, 0.3, 0.3)
    with pytest.raises(ValueError, match="r_s_max"):
        obstacle_factors(pts, pts, 0.0, -1.0)
    with pytest.raises(ValueError, match="r_w"):
        workspace_factors(pts, X_W, 0.2, R_S_MIN, R_S_MAX)
    with pytest.raises(ValueError, match="x_obstacles"):
        obstacle_factors(pts, np.zeros((2, 2)), R_S_MIN, R_S_MAX)
