"""Tests for baselines.navigation: eqs. (5)-(9), (8)'s gradient and (12), checked by properties."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.navigation import (
    BetaTerms,
    beta_and_gradient,
    detection_point_obstacle_function,
    navigation_function,
    navigation_gradient,
    obstacle_factors,
    smooth_bump,
    smooth_bump_derivative,
    task_space_controller,
    workspace_factors,
    workspace_function,
)

# Any numpy RuntimeWarning (division by zero, invalid value) is a failure.
pytestmark = pytest.mark.filterwarnings("error")

R_S_MIN, R_S_MAX, R_W = 0.05, 0.30, 1.0
X_W = np.zeros(3)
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


def central_fd(f, x: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """Central finite-difference gradient of a scalar function of a vector."""
    grad = np.zeros_like(x)
    for c in range(x.size):
        dx = np.zeros_like(x)
        dx[c] = step
        grad[c] = (f(x + dx) - f(x - dx)) / (2.0 * step)
    return grad


def random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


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


def band_points(rng: np.random.Generator, centre: np.ndarray, r_lo: float, r_hi: float, k: int) -> np.ndarray:
    """k points at distances uniform in (r_lo, r_hi) from centre."""
    return centre + rng.uniform(r_lo, r_hi, size=(k, 1)) * np.array([random_unit(rng) for _ in range(k)])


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


# ----------------------------------------------------------------------------
# beta (9), phi (8), grad phi
# ----------------------------------------------------------------------------


def scene(rng: np.random.Generator, where: str, nd: int = 8, no: int = 6):
    """A configuration whose end-effector (last point) is near an obstacle, near the wall, or free."""
    obstacles = rng.uniform(-0.6, 0.6, size=(no, 3))
    while True:
        pts = rng.uniform(-0.65, 0.65, size=(nd, 3))
        if where == "obstacle":
            pts[-1] = band_points(rng, obstacles[0], R_S_MIN + 0.01, R_S_MAX - 0.01, 1)[0]
        elif where == "wall":
            pts[-1] = band_points(rng, X_W, R_W - R_S_MAX + 0.01, R_W - R_S_MIN - 0.01, 1)[0]
        pts[0] = band_points(rng, X_W, R_W - R_S_MAX + 0.01, R_W - R_S_MIN - 0.01, 1)[0]  # a body point near the wall
        terms = beta_and_gradient(pts, obstacles, X_W, R_W, R_S_MIN, R_S_MAX)
        if terms.beta > 1e-3:
            return pts, obstacles, terms


def test_beta_terms_are_consistent() -> None:
    rng = np.random.default_rng(8)
    pts, obstacles, terms = scene(rng, "obstacle")
    assert isinstance(terms, BetaTerms)
    w, _ = workspace_factors(pts, X_W, R_W, R_S_MIN, R_S_MAX)
    beta_i, grad_beta_i = detection_point_obstacle_function(*obstacle_factors(pts, obstacles, R_S_MIN, R_S_MAX))
    assert terms.beta_w == pytest.approx(np.prod(w), rel=1e-14)
    assert terms.beta == pytest.approx(np.prod(w) * np.prod(beta_i), rel=1e-14)
    np.testing.assert_array_equal(terms.beta_i, beta_i)
    np.testing.assert_array_equal(terms.grad_beta_i, grad_beta_i)
    with pytest.raises(AttributeError):
        terms.beta = 0.0  # type: ignore[misc]


@pytest.mark.parametrize("where", ["obstacle", "wall", "free"])
def test_grad_beta_ee_matches_fd(where: str) -> None:
    rng = np.random.default_rng({"obstacle": 9, "wall": 10, "free": 11}[where])
    for _ in range(5):
        pts, obstacles, terms = scene(rng, where)

        def beta_of(x_e):
            p = pts.copy()
            p[-1] = x_e
            return beta_and_gradient(p, obstacles, X_W, R_W, R_S_MIN, R_S_MAX).beta

        np.testing.assert_allclose(terms.grad_beta_ee, central_fd(beta_of, pts[-1]), rtol=1e-6, atol=1e-8)
        if where != "free":
            assert np.linalg.norm(terms.grad_beta_ee) > 1e-3


@pytest.mark.parametrize("kappa", [2.0, 3.0, 4.0])
@pytest.mark.parametrize("where", ["obstacle", "wall", "free"])
def test_grad_phi_matches_fd_of_composition(where: str, kappa: float) -> None:
    rng = np.random.default_rng(int(kappa) * 10 + len(where))
    for _ in range(5):
        pts, obstacles, terms = scene(rng, where)
        x_goal = rng.uniform(-0.5, 0.5, size=3)

        def phi_of(x_e):
            p = pts.copy()
            p[-1] = x_e
            beta = beta_and_gradient(p, obstacles, X_W, R_W, R_S_MIN, R_S_MAX).beta
            return navigation_function(x_e, x_goal, beta, kappa)

        grad = navigation_gradient(pts[-1], x_goal, terms.beta, terms.grad_beta_ee, kappa)
        np.testing.assert_allclose(grad, central_fd(phi_of, pts[-1]), rtol=1e-5, atol=1e-8)


def test_phi_in_unit_interval_and_zero_only_at_goal() -> None:
    rng = np.random.default_rng(12)
    x_goal = np.array([0.3, -0.2, 0.1])
    for kappa in (1.0, 2.0, 4.0, 8.0):
        x_e = rng.uniform(-1.0, 1.0, size=(2000, 3))
        beta = rng.uniform(0.0, 1.0, size=2000)
        beta[:100] = 0.0
        phi = navigation_function(x_e, x_goal, beta, kappa)
        assert phi.shape == (2000,)
        assert np.all((phi > 0.0) & (phi <= 1.0))
        assert np.all(phi[:100] == 1.0)
        assert navigation_function(x_goal, x_goal, 0.5, kappa) == 0.0
    # with beta from real scenes as well
    for where in ("obstacle", "wall", "free"):
        pts, obstacles, terms = scene(rng, where)
        phi = navigation_function(pts[-1], x_goal, terms.beta, 2.0)
        assert 0.0 < phi <= 1.0


def test_phi_and_gradient_degenerate_points() -> None:
    x = np.array([0.1, 0.2, 0.3])
    g_beta = np.array([0.4, -0.3, 0.2])
    for kappa in (1.0, 2.5):
        # at the goal: phi = 0, gradient 0
        assert navigation_function(x, x, 0.7, kappa) == 0.0
        assert np.all(navigation_gradient(x, x, 0.7, g_beta, kappa) == 0.0)
        # goal and contact at once (outside the theory): finite, no warnings
        assert navigation_function(x, x, 0.0, kappa) == 0.0
        assert np.all(navigation_gradient(x, x, 0.0, np.zeros(3), kappa) == 0.0)
        # in contact away from the goal: phi = 1 exactly, and 0 gradient for a flat beta
        assert navigation_function(x + 0.1, x, 0.0, kappa) == 1.0
        assert np.all(navigation_gradient(x + 0.1, x, 0.0, np.zeros(3), kappa) == 0.0)
        # so close to the goal that d^(2 kappa) underflows, with beta = 0
        tiny = np.full(3, 1e-160)  # d^2 is subnormal, d^(2 kappa) is 0 for kappa > 1
        assert navigation_function(tiny, np.zeros(3), 0.0, kappa) == 1.0
        assert np.all(np.isfinite(navigation_gradient(tiny, np.zeros(3), 0.0, np.zeros(3), kappa)))
    with pytest.raises(ValueError, match="beta"):
        navigation_function(x, x + 1.0, -0.1, 2.0)
    with pytest.raises(ValueError, match="kappa"):
        navigation_gradient(x, x + 1.0, 0.5, g_beta, 0.0)


def test_gradient_is_zero_in_contact_from_geometry() -> None:
    # EE within r_s_min of an obstacle: beta = 0 and the bump's slope is 0, so grad phi = 0
    pts = np.array([[0.0, 0.0, 0.2], [0.3, 0.0, 0.2]])
    obstacles = pts[-1:] + np.array([[0.0, 0.03, 0.0]])
    terms = beta_and_gradient(pts, obstacles, X_W, R_W, R_S_MIN, R_S_MAX)
    assert terms.beta == 0.0 and np.all(terms.grad_beta_ee == 0.0)
    assert navigation_function(pts[-1], np.zeros(3), terms.beta, 2.0) == 1.0
    assert np.all(navigation_gradient(pts[-1], np.zeros(3), terms.beta, terms.grad_beta_ee, 2.0) == 0.0)


def test_task_space_controller_descends_phi() -> None:
    rng = np.random.default_rng(13)
    pts, obstacles, terms = scene(rng, "obstacle")
    x_goal = np.array([0.2, 0.1, -0.1])
    kappa = 2.0
    grad = navigation_gradient(pts[-1], x_goal, terms.beta, terms.grad_beta_ee, kappa)
    for K_e in (1.5, np.array([1.0, 2.0, 0.5])):
        u_e = task_space_controller(grad, K_e)
        np.testing.assert_allclose(u_e, -np.diag(np.broadcast_to(K_e, (3,))) @ grad, atol=1e-15)
        assert np.dot(grad, u_e) < 0.0
        p = pts.copy()
        p[-1] = pts[-1] + 1e-4 * u_e
        beta = beta_and_gradient(p, obstacles, X_W, R_W, R_S_MIN, R_S_MAX).beta
        assert navigation_function(p[-1], x_goal, beta, kappa) < navigation_function(pts[-1], x_goal, terms.beta, kappa)
    with pytest.raises(ValueError, match="K_e"):
        task_space_controller(grad, -1.0)
    with pytest.raises(ValueError, match="K_e"):
        task_space_controller(grad, np.ones(2))
