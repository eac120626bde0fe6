"""Tests of nav_gym/control/actuation.py: Sat (25), the trajectory generator (24), RISE (26)-(28), PD."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

import nav_gym.control.actuation as actuation
from nav_gym.control.actuation import PDController, RiseController, TrajectoryGenerator, saturate
from nav_gym.robots import ROBOTS, PDGains, RiseGains

# ---------------------------------------------------------------------------------- generator


def _run_steps(gen: TrajectoryGenerator, inputs: np.ndarray) -> dict[str, np.ndarray]:
    """Returns q_d and its three derivatives after each step of ``inputs`` (steps, n)."""
    out = {k: np.empty_like(inputs) for k in ("q_d", "dq_d", "ddq_d", "dddq_d")}
    for k, w in enumerate(inputs):
        gen.step(w)
        for name in out:
            out[name][k] = getattr(gen, name)
    return out


def test_generator_starts_at_q0() -> None:
    gen = TrajectoryGenerator(4, 1e-3, 1e-3, 20.0, 10)
    q0 = np.array([0.3, -1.2, 2.0, 0.0])
    gen.reset(q0)
    np.testing.assert_array_equal(gen.q_d, q0)
    for name in ("dq_d", "ddq_d", "dddq_d"):
        np.testing.assert_array_equal(getattr(gen, name), np.zeros(4))
    gen.step(np.ones(4))  # relative degree 4: after one step q_d has barely moved (~ (wf dt)^3 dt / 24)
    np.testing.assert_allclose(gen.q_d, q0, atol=1e-9)
    gen.reset(q0)  # reset clears the state again
    np.testing.assert_array_equal(gen.q_d, q0)
    np.testing.assert_array_equal(gen.dq_d, np.zeros(4))


def test_generator_derivatives_match_finite_differences() -> None:
    # A large leak (eps = 0.5) so a missing "- eps z" term would show.
    dt, eps, wf = 1e-3, 0.5, 20.0
    gen = TrajectoryGenerator(3, dt, eps, wf, 1)
    gen.reset(np.array([0.1, -0.2, 0.3]))
    t = np.arange(3000) * dt
    inputs = np.stack([np.sin(3.0 * t), np.cos(1.3 * t) - 0.5, 0.7 * np.tanh(5.0 * np.sin(2.0 * t))], axis=1)
    traj = _run_steps(gen, inputs)
    chain = [("q_d", "dq_d"), ("dq_d", "ddq_d"), ("ddq_d", "dddq_d")]
    for base, derivative in chain:
        fd = (traj[base][2:] - traj[base][:-2]) / (2.0 * dt)
        reported = traj[derivative][1:-1]
        scale = np.abs(reported).max()
        assert scale > 0.1
        assert np.abs(fd - reported).max() < 2e-3 * scale, (base, derivative, np.abs(fd - reported).max(), scale)


def test_generator_constant_command_gives_the_exact_leaky_velocity() -> None:
    # dq_d(s) = w / (s (s + eps) (s/wf + 1)^3) * s: the residue at s = -eps gives, once the
    # e^{-wf t} terms have died out, dq_d(t) = w e^{-eps t} / (1 - eps/wf)^3 (-> 0 as t -> inf,
    # the leak) and z(t) = (w/eps) (1 - e^{-eps t} / (1 - eps/wf)^3). ZOH is exact for constant w.
    dt, eps, wf, duration = 1e-3, 1e-3, 20.0, 4.0
    w = np.array([1.0, -0.5, 2.0])
    q0 = np.array([0.2, 0.0, -1.0])
    gen = TrajectoryGenerator(3, dt, eps, wf, 50)
    gen.reset(q0)
    for _ in range(int(round(duration / dt / 50))):
        gen.block(w)
    factor = np.exp(-eps * duration) / (1.0 - eps / wf) ** 3
    np.testing.assert_allclose(gen.dq_d, w * factor, rtol=1e-9)
    np.testing.assert_allclose(gen.q_d - q0, w / eps * (1.0 - factor), rtol=1e-7)
    np.testing.assert_allclose(gen.ddq_d, -eps * w * factor, rtol=1e-7)
    # The leak is what separates dq_d from w: 0.4 % after 4 s at eps = 1e-3.
    assert np.all(np.abs(gen.dq_d - w) > 1e-3 * np.abs(w))
    # eps = 0 is an exact integrator: dq_d -> w and q_d -> q0 + w (t - 3/wf).
    gen = TrajectoryGenerator(3, dt, 0.0, wf, 1)
    gen.reset(q0)
    for _ in range(int(round(duration / dt))):
        gen.step(w)
    np.testing.assert_allclose(gen.dq_d, w, rtol=1e-12)
    np.testing.assert_allclose(gen.q_d, q0 + w * (duration - 3.0 / wf), rtol=1e-9)


def test_block_equals_repeated_step() -> None:
    n, block = 7, 40
    rng = np.random.default_rng(3)
    q0 = rng.uniform(-1.0, 1.0, n)
    by_block = TrajectoryGenerator(n, 1e-3, 1e-3, 25.0, block)
    by_step = TrajectoryGenerator(n, 1e-3, 1e-3, 25.0, block)
    by_block.reset(q0)
    by_step.reset(q0)
    for _ in range(20):
        w = rng.uniform(-2.0, 2.0, n)
        q_blk, dq_blk = by_block.block(w)
        assert q_blk.shape == (block, n) and dq_blk.shape == (block, n)
        for j in range(block):
            by_step.step(w)
            np.testing.assert_allclose(q_blk[j], by_step.q_d, rtol=0, atol=1e-12)
            np.testing.assert_allclose(dq_blk[j], by_step.dq_d, rtol=0, atol=1e-12)
        for name in ("q_d", "dq_d", "ddq_d", "dddq_d"):  # ddq_d ~ wf |w|, dddq_d ~ wf^2 |w|: relative
            np.testing.assert_allclose(getattr(by_block, name), getattr(by_step, name), rtol=1e-12, atol=1e-12)


def test_generator_stable_where_explicit_euler_diverges() -> None:
    dt, eps, wf = 1e-3, 1e-3, 3000.0  # wf * dt = 3 > 2
    w = np.array([0.5, -1.0])
    gen = TrajectoryGenerator(2, dt, eps, wf, 1)
    gen.reset(np.zeros(2))
    peak = 0.0
    for _ in range(1000):
        gen.step(w)
        peak = max(peak, float(np.abs(gen.dq_d).max()))
    assert peak <= 1.0 + 1e-9  # the filter is monotone: never above |w|
    factor = np.exp(-eps * 1.0) / (1.0 - eps / wf) ** 3
    np.testing.assert_allclose(gen.dq_d, w * factor, rtol=1e-9)

    # Explicit Euler of the same state equations: x <- x + dt (A x + B w), per joint.
    a = np.array([[-wf, 0, 0, 0], [wf, -wf, 0, 0], [0, wf, -wf, 0], [0, 0, 1.0, -eps]])
    b = np.array([wf, 0.0, 0.0, 0.0])
    x = np.zeros((4, 2))
    for _ in range(100):
        x = x + dt * (a @ x + np.outer(b, w))
    assert not np.all(np.isfinite(x)) or np.abs(x).max() > 1e6


# ---------------------------------------------------------------------------------- saturate


def test_saturate_clips_and_keeps_in_range_values() -> None:
    limits = np.array([1.0, 2.0, 0.5])
    u = np.array([-3.0, 1.5, 0.7])
    np.testing.assert_array_equal(saturate(u, limits), [-1.0, 1.5, 0.5])
    inside = np.array([0.999, -1.999, 0.0])
    np.testing.assert_array_equal(saturate(inside, limits), inside)
    batch = np.array([[5.0, -5.0, 0.1], [0.2, 0.3, -0.4]])
    np.testing.assert_array_equal(saturate(batch, limits), [[1.0, -2.0, 0.1], [0.2, 0.3, -0.4]])


@pytest.mark.parametrize("u, limits", [
    (np.zeros(3), np.ones(4)),
    (np.zeros((2, 3)), np.ones((2, 3))),
    (np.float64(1.0), np.ones(1)),
    (np.zeros(3), -np.ones(3)),
])
def test_saturate_rejects_bad_shapes_and_limits(u: np.ndarray, limits: np.ndarray) -> None:
    with pytest.raises(ValueError, match="saturate"):
        saturate(u, limits)


# ---------------------------------------------------------------------------------- bad inputs


@pytest.mark.parametrize("kwargs, message", [
    (dict(dt=0.0), r"dt must be a finite number > 0"),
    (dict(dt=-1e-3), r"dt must be a finite number > 0"),
    (dict(eps=-1e-3), r"eps must be a finite number >= 0"),
    (dict(filter_bandwidth=0.0), r"filter_bandwidth must be a finite number > 0"),
    (dict(filter_bandwidth=-5.0), r"filter_bandwidth must be a finite number > 0"),
    (dict(block_size=0), r"block_size must be an integer >= 1"),
    (dict(n_joints=0), r"n_joints must be an integer >= 1"),
])
def test_generator_rejects_bad_parameters(kwargs: dict, message: str) -> None:
    args = dict(n_joints=3, dt=1e-3, eps=1e-3, filter_bandwidth=20.0, block_size=10) | kwargs
    with pytest.raises(ValueError, match=message):
        TrajectoryGenerator(**args)


def test_generator_rejects_wrong_q0_shape() -> None:
    gen = TrajectoryGenerator(3, 1e-3, 1e-3, 20.0, 10)
    with pytest.raises(ValueError, match=r"q0 must have shape \(3,\)"):
        gen.reset(np.zeros(4))


_RISE = ROBOTS["kuka_iiwa"].rise_gains
_PD = ROBOTS["kuka_iiwa"].pd_gains
_LIMITS = ROBOTS["kuka_iiwa"].torque_limit_array()


@pytest.mark.parametrize("change, message", [
    (dict(k_c=(1.0,) * 6), r"gains.k_c must have one entry per joint \(length 7\)"),
    (dict(lambda_=(1.0,) * 8), r"gains.lambda_ must have one entry per joint \(length 7\)"),
    (dict(torque_scale=(1.0,) * 3), r"gains.torque_scale must have one entry per joint \(length 7\)"),
    (dict(k_c=(-1.0,) + (1.0,) * 6), r"gains.k_c must be finite and >= 0"),
    (dict(torque_scale=(0.0,) * 7), r"gains.torque_scale must be finite and > 0"),
    (dict(upsilon_1=0.0), r"gains.upsilon_1 must be a finite number > 0"),
    (dict(upsilon_2=-1.0), r"gains.upsilon_2 must be a finite number > 0"),
])
def test_rise_rejects_bad_gains(change: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        RiseController(dataclasses.replace(_RISE, **change), 1e-3, _LIMITS)


@pytest.mark.parametrize("cls, gains", [(RiseController, _RISE), (PDController, _PD)])
def test_controllers_reject_bad_dt_and_limits(cls: type, gains: RiseGains | PDGains) -> None:
    with pytest.raises(ValueError, match=r"dt must be a finite number > 0"):
        cls(gains, 0.0, _LIMITS)
    with pytest.raises(ValueError, match=r"torque_limits must be finite and > 0"):
        cls(gains, 1e-3, np.zeros(7))
    with pytest.raises(ValueError, match=r"must have one entry per joint \(length 6\)"):
        cls(gains, 1e-3, _LIMITS[:6])


@pytest.mark.parametrize("change, message", [
    (dict(kp=(1.0,) * 6), r"gains.kp must have one entry per joint \(length 7\)"),
    (dict(kd=(1.0,) * 8), r"gains.kd must have one entry per joint \(length 7\)"),
    (dict(kd=(-1.0,) * 7), r"gains.kd must be finite and >= 0"),
])
def test_pd_rejects_bad_gains(change: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        PDController(dataclasses.replace(_PD, **change), 1e-3, _LIMITS)


def test_controllers_reject_wrong_state_shapes() -> None:
    z = np.zeros(7)
    for controller in (RiseController(_RISE, 1e-3, _LIMITS), PDController(_PD, 1e-3, _LIMITS)):
        with pytest.raises(ValueError, match=r"dq must have shape \(7,\)"):
            controller.reset(z, np.zeros(6), z, z)


# ---------------------------------------------------------------------------------- RISE, unit


def _reference_rise(gains: RiseGains, dt: float, samples: list[tuple[np.ndarray, ...]]) -> list[np.ndarray]:
    """Returns eq. (28) evaluated with a plain loop (left Riemann sums, no clipping)."""
    k_c, lam, s = (np.asarray(v, dtype=np.float64) for v in (gains.k_c, gains.lambda_, gains.torque_scale))
    n = len(k_c)
    out = []
    int_e2 = np.zeros(n)
    int_sgn = np.zeros(n)
    e2_0 = None
    for q, dq, q_d, dq_d in samples:
        e2 = np.array([(dq_d[i] - dq[i]) + gains.upsilon_1 * (q_d[i] - q[i]) for i in range(n)])
        if e2_0 is None:
            e2_0 = e2.copy()
        tau = np.array([s[i] * ((k_c[i] + 1.0) * (e2[i] - e2_0[i] + gains.upsilon_2 * int_e2[i])
                                + lam[i] * int_sgn[i]) for i in range(n)])
        out.append(tau)
        int_e2 += e2 * dt
        int_sgn += np.sign(e2) * dt
    return out


def test_rise_matches_a_loop_implementation_of_eq_28() -> None:
    rng = np.random.default_rng(5)
    dt = 1e-3
    gains = ROBOTS["panda"].rise_gains
    samples = [tuple(rng.normal(0.0, 0.05, 7) for _ in range(4)) for _ in range(200)]
    rise = RiseController(gains, dt, np.full(7, 1e9))
    rise.reset(*samples[0])
    expected = _reference_rise(gains, dt, samples)
    for sample, tau_ref in zip(samples, expected):
        np.testing.assert_allclose(rise.torque(*sample), tau_ref, rtol=1e-10, atol=1e-12)
        assert not rise.saturated.any()
    assert np.abs(expected[0]).max() == 0.0  # tau(t0) = 0
    assert np.abs(expected[-1]).max() > 1.0


def test_rise_anti_windup_freezes_integrals_only_while_clipped_in_their_direction() -> None:
    dt = 1e-3
    gains = RiseGains(k_c=(10.0, 10.0), upsilon_1=20.0, upsilon_2=5.0, lambda_=(5.0, 5.0), torque_scale=(1.0, 1.0))
    rise = RiseController(gains, dt, np.array([1.0, 1e6]))
    z = np.zeros(2)
    # e2(t0) = -1 on both joints, so tau = 11 (e2 + 1) + ... stays clipped positive on joint 0
    # for any small e2, whichever its sign; joint 1 is never clipped.
    rise.reset(np.array([0.05, 0.05]), z, z, z)
    grow = np.array([-0.001, -0.001])  # e2 = +0.02: the integrals would push tau further up
    for _ in range(10):
        tau = rise.torque(grow, z, z, z)
        assert tau[0] == 1.0 and tau[1] > 1.0
        np.testing.assert_array_equal(rise.saturated, [True, False])
    assert rise.integral_e2[0] == 0.0 and rise.integral_sgn[0] == 0.0  # frozen
    assert rise.integral_sgn[1] == pytest.approx(10 * dt)  # integrating
    assert rise.integral_e2[1] == pytest.approx(10 * dt * 0.02)
    unwind = np.array([0.001, 0.001])  # e2 = -0.02: still clipped, but the integrals pull tau back
    tau = rise.torque(unwind, z, z, z)
    assert tau[0] == 1.0 and rise.saturated[0]
    assert rise.integral_sgn[0] == pytest.approx(-dt)
    assert rise.integral_e2[0] == pytest.approx(-0.02 * dt)
    # Clipped in the negative direction with e2 < 0: frozen again.
    rise.reset(np.array([-0.05, -0.05]), z, z, z)
    for _ in range(5):
        tau = rise.torque(unwind, z, z, z)
    assert tau[0] == -1.0 and rise.integral_sgn[0] == 0.0
    assert rise.integral_sgn[1] == pytest.approx(-5 * dt)


def test_pd_torque_and_saturation() -> None:
    gains = PDGains(kp=(100.0, 10.0), kd=(2.0, 1.0))
    pd = PDController(gains, 1e-3, np.array([5.0, 5.0]))
    z = np.zeros(2)
    pd.reset(z, z, z, z)
    tau = pd.torque(np.array([0.0, 0.1]), np.array([0.5, 0.0]), np.array([0.1, 0.0]), z)
    np.testing.assert_allclose(tau, [5.0, -1.0])  # 100 * 0.1 - 2 * 0.5 = 9, clipped to 5
    np.testing.assert_array_equal(pd.saturated, [True, False])


def test_actuation_does_not_touch_the_dynamics_model() -> None:
    source = Path(actuation.__file__).read_text()
    imported: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            imported.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            imported.add(node.module or "")
    assert not any(name.split(".")[0] == "pybullet" or name == "nav_gym.sim.simulation" for name in imported), imported
    assert "pybullet" not in source.lower()
    for name in ("getDynamicsInfo", "calculateMassMatrix", "calculateInverseDynamics"):
        assert name not in source
