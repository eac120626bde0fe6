"""Tests for baselines.null_space: eqs. (11), (14), (18), (20), (21), (30)-(33), checked by properties."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.navigation.function import detection_point_obstacle_function, obstacle_factors
from baselines.null_space import (
    kinematic_command,
    null_space_controller,
    null_space_projector,
    pseudo_inverse,
    smallest_singular_value,
    sub_task_function,
    sub_task_jacobian,
)

pytestmark = pytest.mark.filterwarnings("error")

R_S_MIN, R_S_MAX = 0.05, 0.30
N, M = 7, 3


def random_jacobians(seed: int, count: int = 20) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(M, N)) for _ in range(count)]


# ----------------------------------------------------------------------------
# a toy kinematic model: x_i(q) = c_i + A_i sin(q) + B_i cos(q) / 10, J_i = dx_i/dq
# ----------------------------------------------------------------------------


class ToyArm:
    def __init__(self, rng: np.random.Generator, nd: int = 6) -> None:
        self.c = rng.uniform(-0.3, 0.3, size=(nd, M))
        self.A = 0.1 * rng.normal(size=(nd, M, N))
        self.B = 0.1 * rng.normal(size=(nd, M, N))

    def points(self, q: np.ndarray) -> np.ndarray:
        return self.c + self.A @ np.sin(q) + 0.1 * self.B @ np.cos(q)

    def jacobians(self, q: np.ndarray) -> np.ndarray:
        return self.A * np.cos(q) - 0.1 * self.B * np.sin(q)


def beta_i_of(x_points: np.ndarray, x_obstacles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return detection_point_obstacle_function(*obstacle_factors(x_points, x_obstacles, R_S_MIN, R_S_MAX))


def toy_setup(seed: int, in_range: bool = True):
    """A toy arm at q with obstacle points in the sensing band of some detection points (or all out of range)."""
    rng = np.random.default_rng(seed)
    arm = ToyArm(rng)
    q = rng.uniform(-1.0, 1.0, size=N)
    x = arm.points(q)
    if in_range:
        dirs = rng.normal(size=(3, M))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        obstacles = x[[0, 2, 5]] + rng.uniform(R_S_MIN + 0.02, R_S_MAX - 0.02, size=(3, 1)) * dirs
    else:
        obstacles = x.mean(axis=0) + np.array([[2.0, 0.0, 0.0], [0.0, -2.0, 0.0], [0.0, 0.0, 2.5]])
    return arm, q, obstacles


def y_a_of_q(arm: ToyArm, q: np.ndarray, obstacles: np.ndarray, k_h, alpha) -> float:
    beta_i, _ = beta_i_of(arm.points(q), obstacles)
    return sub_task_function(beta_i, k_h, alpha)


def sub_task_terms(arm: ToyArm, q: np.ndarray, obstacles: np.ndarray, k_h, alpha):
    beta_i, grad_beta_i = beta_i_of(arm.points(q), obstacles)
    y_a = sub_task_function(beta_i, k_h, alpha)
    J_s = sub_task_jacobian(beta_i, grad_beta_i, arm.jacobians(q), k_h, alpha)
    J_e = arm.jacobians(q)[-1]
    J_pinv = pseudo_inverse(J_e)
    P = null_space_projector(J_e, J_pinv)
    return y_a, J_s, J_e, J_pinv, P


# ----------------------------------------------------------------------------
# pseudo-inverse (30), Moore-Penrose (32), projector (33)
# ----------------------------------------------------------------------------


def test_moore_penrose_conditions() -> None:
    for J in random_jacobians(0):
        Jp = pseudo_inverse(J)
        assert Jp.shape == (N, M)
        np.testing.assert_allclose(J @ Jp @ J, J, atol=1e-12)
        np.testing.assert_allclose(Jp @ J @ Jp, Jp, atol=1e-12)
        np.testing.assert_allclose((Jp @ J).T, Jp @ J, atol=1e-12)
        np.testing.assert_allclose((J @ Jp).T, J @ Jp, atol=1e-12)
        np.testing.assert_allclose(J @ Jp, np.eye(M), atol=1e-12)
        np.testing.assert_allclose(Jp, np.linalg.pinv(J), atol=1e-12)


def test_projector_identities() -> None:
    for J in random_jacobians(1):
        Jp = pseudo_inverse(J)
        for P in (null_space_projector(J), null_space_projector(J, Jp)):
            assert P.shape == (N, N)
            np.testing.assert_allclose(P @ P, P, atol=1e-12)
            np.testing.assert_allclose(P.T, P, atol=1e-12)
            np.testing.assert_allclose(J @ P, np.zeros((M, N)), atol=1e-12)
            np.testing.assert_allclose(P @ Jp, np.zeros((N, M)), atol=1e-12)
            assert np.trace(P) == pytest.approx(N - M, abs=1e-10)  # rank n - m


def test_null_space_term_does_not_move_end_effector() -> None:
    rng = np.random.default_rng(2)
    for J in random_jacobians(3):
        Jp = pseudo_inverse(J)
        P = null_space_projector(J, Jp)
        u_e = rng.normal(size=M)
        reference = J @ kinematic_command(Jp, P, u_e, np.zeros(N))
        for scale in (1.0, 10.0, 100.0):
            u_m = scale * rng.normal(size=N)
            u = kinematic_command(Jp, P, u_e, u_m)
            np.testing.assert_allclose(u, Jp @ u_e + P @ u_m, atol=1e-12)
            np.testing.assert_allclose(J @ u, J @ Jp @ u_e, atol=1e-12 * max(1.0, scale))
            np.testing.assert_allclose(J @ u, reference, atol=1e-12 * max(1.0, scale))
            np.testing.assert_allclose(J @ u, u_e, atol=1e-12 * max(1.0, scale))


def test_smallest_singular_value() -> None:
    rng = np.random.default_rng(4)
    for J in random_jacobians(5):
        assert smallest_singular_value(J) == pytest.approx(np.linalg.svd(J)[1].min(), rel=1e-12)
    # a Jacobian built with known singular values
    U, _ = np.linalg.qr(rng.normal(size=(M, M)))
    V, _ = np.linalg.qr(rng.normal(size=(N, N)))
    for sigma in ([3.0, 1.0, 0.2], [2.0, 0.5, 1e-6], [1.0, 1.0, 0.0]):
        J = U @ np.diag(sigma) @ V[:M]
        assert smallest_singular_value(J) == pytest.approx(min(sigma), abs=1e-12)


def test_pseudo_inverse_rank_deficient_and_damped() -> None:
    J = np.random.default_rng(6).normal(size=(M, N))
    J[1] = 0.0
    with pytest.raises(ValueError, match="Remark 4"):
        pseudo_inverse(J)
    assert smallest_singular_value(J) == pytest.approx(0.0, abs=1e-12)
    for lam in (0.01, 0.1, 1.0):
        Jp = pseudo_inverse(J, damping=lam)
        assert np.all(np.isfinite(Jp))
        assert np.linalg.norm(Jp, 2) <= 1.0 / (2.0 * lam) + 1e-12  # sigma / (sigma^2 + lam^2) <= 1 / (2 lam)
    J_full = random_jacobians(7, 1)[0]
    np.testing.assert_allclose(pseudo_inverse(J_full, damping=1e-9), pseudo_inverse(J_full), atol=1e-12)
    with pytest.raises(ValueError, match="damping"):
        pseudo_inverse(J_full, damping=-1.0)
    with pytest.raises(ValueError, match="J_e"):
        pseudo_inverse(np.ones((N, M)))
    with pytest.raises(ValueError, match="J_pinv"):
        null_space_projector(J_full, np.ones((M, N)))


# ----------------------------------------------------------------------------
# sub-task function (14), its Jacobian (18), the null-space controller (20), (21)
# ----------------------------------------------------------------------------


def test_sub_task_function_matches_loop() -> None:
    rng = np.random.default_rng(8)
    beta_i = rng.uniform(0.0, 1.0, size=9)
    k_h = rng.uniform(0.5, 2.0, size=9)
    alpha = rng.uniform(0.5, 5.0, size=9)
    expected = sum(k_h[i] * math.exp(-alpha[i] * beta_i[i] ** 2) for i in range(9))
    assert sub_task_function(beta_i, k_h, alpha) == pytest.approx(expected, rel=1e-14)
    assert sub_task_function(beta_i, 1.5, 2.0) == pytest.approx(
        sum(1.5 * math.exp(-2.0 * b**2) for b in beta_i), rel=1e-14
    )
    # all detection points clear of obstacles: the minimum nd k_h exp(-alpha), still positive
    assert sub_task_function(np.ones(9), 1.5, 2.0) == pytest.approx(9 * 1.5 * math.exp(-2.0), rel=1e-14)
    with pytest.raises(ValueError, match="k_h"):
        sub_task_function(beta_i, 0.0, 1.0)
    with pytest.raises(ValueError, match="alpha"):
        sub_task_function(beta_i, 1.0, -np.ones(9))


def test_sub_task_jacobian_matches_loop() -> None:
    rng = np.random.default_rng(9)
    nd = 6
    beta_i = rng.uniform(0.0, 1.0, size=nd)
    grad_beta_i = rng.normal(size=(nd, M))
    jacobians = rng.normal(size=(nd, M, N))
    k_h, alpha = rng.uniform(0.5, 2.0, size=nd), 3.0
    expected = np.zeros(N)
    for i in range(nd):
        dh = -2.0 * alpha * k_h[i] * beta_i[i] * math.exp(-alpha * beta_i[i] ** 2)
        for j in range(N):
            for c in range(M):
                expected[j] += dh * grad_beta_i[i, c] * jacobians[i, c, j]
    J_s = sub_task_jacobian(beta_i, grad_beta_i, jacobians, k_h, alpha)
    assert J_s.shape == (N,)
    np.testing.assert_allclose(J_s, expected, atol=1e-13)
    with pytest.raises(ValueError, match="shapes"):
        sub_task_jacobian(beta_i, grad_beta_i, jacobians[:, :2], k_h, alpha)


@pytest.mark.parametrize("seed", [10, 11, 12])
def test_sub_task_jacobian_is_gradient_of_y_a(seed: int) -> None:
    arm, q, obstacles = toy_setup(seed)
    k_h, alpha = 1.3, 4.0
    y_a, J_s, *_ = sub_task_terms(arm, q, obstacles, k_h, alpha)
    assert np.linalg.norm(J_s) > 1e-3  # obstacles really are in range
    step = 1e-6
    fd = np.array(
        [
            (y_a_of_q(arm, q + step * e, obstacles, k_h, alpha) - y_a_of_q(arm, q - step * e, obstacles, k_h, alpha))
            / (2.0 * step)
            for e in np.eye(N)
        ]
    )
    np.testing.assert_allclose(J_s, fd, rtol=1e-6, atol=1e-9)  # (17): dy_a/dt = J_s u


@pytest.mark.parametrize("seed", [13, 14, 15])
def test_null_space_controller_decreases_y_a(seed: int) -> None:
    arm, q, obstacles = toy_setup(seed)
    k_h, alpha, k_m = 1.0, 3.0, 2.5
    y_a, J_s, J_e, J_pinv, P = sub_task_terms(arm, q, obstacles, k_h, alpha)
    u_m = null_space_controller(J_s, P, y_a, k_m)
    assert u_m.shape == (N,)
    np.testing.assert_allclose(null_space_controller(J_s[None, :], P, y_a, k_m), u_m, atol=0)
    # (20): u_m = -k_m (J_s P)^T y_a is itself a null-space motion
    np.testing.assert_allclose(u_m, -k_m * y_a * (P.T @ J_s), atol=1e-14)
    np.testing.assert_allclose(P @ u_m, u_m, atol=1e-12)
    np.testing.assert_allclose(J_e @ u_m, np.zeros(M), atol=1e-12)
    assert np.linalg.norm(J_e @ (y_a * J_s)) > 1e-6  # so the projection in (20) matters here
    # (21) with u_e = 0: dy_a/dt = J_s P u_m = -k_m ||J_s P||^2 y_a <= 0
    rate = J_s @ P @ u_m
    expected = -k_m * np.dot(J_s @ P, J_s @ P) * y_a
    assert rate == pytest.approx(expected, rel=1e-12)
    assert rate < 0.0
    # (21) in full: dy_a/dt = J_s J^+ u_e - k_m ||J_s P||^2 y_a along u of (11)
    u_e = np.random.default_rng(seed).normal(size=M)
    u = kinematic_command(J_pinv, P, u_e, u_m)
    assert J_s @ u == pytest.approx(J_s @ J_pinv @ u_e + expected, rel=1e-10, abs=1e-14)
    # and y_a really drops along q' = P u_m, while the end-effector stays put to first order
    dt = 1e-5
    assert y_a_of_q(arm, q + dt * P @ u_m, obstacles, k_h, alpha) < y_a
    np.testing.assert_allclose(J_e @ P @ u_m, np.zeros(M), atol=1e-12)


def test_u_m_is_exactly_zero_without_obstacles_in_range() -> None:
    for seed in (16, 17):
        arm, q, obstacles = toy_setup(seed, in_range=False)
        x = arm.points(q)
        assert np.min(np.linalg.norm(x[:, None] - obstacles[None], axis=2)) > R_S_MAX
        for obs in (obstacles, np.zeros((0, M))):
            y_a, J_s, _, _, P = sub_task_terms(arm, q, obs, 1.0, 3.0)
            assert y_a > 0.0
            assert np.all(J_s == 0.0)
            assert np.all(null_space_controller(J_s, P, y_a, 5.0) == 0.0)
        # the same arm with one obstacle point moved into range: u_m is no longer 0
        near = np.vstack([obstacles, x[3] + np.array([0.0, 0.0, 0.5 * (R_S_MIN + R_S_MAX)])])
        y_a, J_s, _, _, P = sub_task_terms(arm, q, near, 1.0, 3.0)
        assert np.linalg.norm(null_space_controller(J_s, P, y_a, 5.0)) > 0.0


def test_null_space_controller_validation() -> None:
    P = np.eye(N)
    with pytest.raises(ValueError, match="k_m"):
        null_space_controller(np.ones(N), P, 1.0, 0.0)
    with pytest.raises(ValueError, match="J_s"):
        null_space_controller(np.ones(N + 1), P, 1.0, 1.0)
    with pytest.raises(ValueError, match="P"):
        null_space_controller(np.ones(N), np.ones((N, N + 1)), 1.0, 1.0)
