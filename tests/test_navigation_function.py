"""Tests for baselines.navigation.function's eq. (9) beta, eq. (8) phi and its gradient, and eq. (12), checked by properties."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.navigation.function import (
    BetaTerms,
    beta_and_gradient,
    detection_point_obstacle_function,
    navigation_function,
    navigation_gradient,
    obstacle_factors,
    task_space_controller,
    workspace_factors,
)
from navigation_geometry import R_S_MAX, R_S_MIN, R_W, X_W, band_points, central_fd

# Any numpy RuntimeWarning (division by zero, invalid value) is a failure.
pytestmark = pytest.mark.filterwarnings("error")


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
