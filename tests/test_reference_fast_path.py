"""The per-observation fast path of the reference policy against the composition of the validated,
one-per-equation functions, and the named deviations: what each one changes."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import nav_gym
from baselines import AsPrintedPolicy, ReferenceConfig, ReferencePolicy
from baselines.navigation.function import (
    beta_and_gradient,
    speed_floor_gain,
    navigation_function,
    navigation_gradient,
    task_space_controller,
)
from baselines.null_space import (
    kinematic_command,
    null_space_controller,
    null_space_projector,
    pseudo_inverse,
    pseudo_inverse_and_sigma_min,
    smallest_singular_value,
    sub_task_function,
    sub_task_jacobian,
)
from nav_gym.sim.obstacles import sphere


def observations(env: gym.Env, count: int = 60, seed: int = 1000) -> list[dict]:
    """Returns observations along reference episodes of ``env`` (some with ray hits)."""
    policy = ReferencePolicy.from_env(env)
    out, obs = [], env.reset(seed=seed)[0]
    while len(out) < count:
        out.append(obs)
        obs, _, terminated, truncated, _ = env.step(policy.predict(obs)[0])
        if terminated or truncated:
            seed += 1
            obs = env.reset(seed=seed)[0]
    return out


@pytest.fixture(scope="module", params=["kuka_iiwa", "panda"])
def recorded(request):
    env = gym.make(nav_gym.ENV_ID, scenario="cluttered", robot=request.param)
    yield env, observations(env)
    env.close()


def terms_of(policy: ReferencePolicy, obs: dict):
    """Returns the ControllerTerms behind ``policy.predict(obs)`` for one observation."""
    layout = policy.observation_layout
    return policy.controller_terms(obs["observation"][layout["q"]], obs["observation"][layout["ranges"]],
                                   obs["desired_goal"])


def composed(policy: ReferencePolicy, obs: dict) -> np.ndarray:
    """Returns u of (11) composed from the public, validated functions (no joint-limit clamping)."""
    cfg, layout = policy.config, policy.observation_layout
    q = obs["observation"][layout["q"]].astype(np.float64)
    ranges = obs["observation"][layout["ranges"]].astype(np.float64)
    state = policy.kinematic_model.kinematic_state(q)
    x_o = policy.obstacle_points(q, ranges)
    beta = beta_and_gradient(state.x_points, x_o, policy.x_w, policy.r_w, policy.r_s_min, policy.r_s_max)
    x_e, goal = state.x_ee, obs["desired_goal"].astype(np.float64)
    assert float(navigation_function(x_e, goal, beta.beta, cfg.kappa)) == pytest.approx(policy.diagnostics()["phi"], abs=1e-12)
    grad = navigation_gradient(x_e, goal, beta.beta, beta.grad_beta_ee, cfg.kappa)
    K = speed_floor_gain(float(np.linalg.norm(grad)), cfg.K_e, cfg.speed_floor, cfg.max_gain_ratio)
    u_e = task_space_controller(grad, K)
    J_e = state.J_ee
    J_pinv = pseudo_inverse(J_e)
    P = null_space_projector(J_e, J_pinv)
    y_a = sub_task_function(beta.beta_i, cfg.k_h, cfg.alpha)
    J_s = sub_task_jacobian(beta.beta_i, beta.grad_beta_i, state.jacobians, cfg.k_h, cfg.alpha)
    u_m = null_space_controller(J_s, P, y_a, cfg.k_m) if x_o.shape[0] else np.zeros_like(J_s)
    assert y_a == pytest.approx(policy.diagnostics()["y_a"], rel=1e-12)
    assert smallest_singular_value(J_e) == pytest.approx(policy.diagnostics()["sigma_min"], rel=1e-9)
    return kinematic_command(J_pinv, P, u_e, u_m)


@pytest.mark.parametrize("config", [ReferenceConfig.as_printed(),
                                    dataclasses.replace(ReferenceConfig(), joint_limit_margin=0.0)],
                         ids=["as_printed", "defaults_without_clamping"])
def test_fast_path_equals_the_composed_equations(recorded, config) -> None:
    env, obs_list = recorded
    policy = ReferencePolicy.from_env(env, config=config)
    sensed = 0
    for obs in obs_list:
        policy.predict(obs)
        terms = terms_of(policy, obs)
        if terms.singular:
            continue
        sensed += terms.x_obstacles.shape[0] > 0
        np.testing.assert_allclose(terms.u, composed(policy, obs), rtol=1e-8, atol=1e-10)
    assert sensed >= 10, "the recorded observations must include ray hits"


def test_pseudo_inverse_and_sigma_min_closed_form() -> None:
    rng = np.random.default_rng(11)
    for scale in (1.0, 1e-3):
        J = rng.normal(size=(3, 7)) * np.array([[1.0], [1.0], [scale]])
        J_pinv, sigma = pseudo_inverse_and_sigma_min(J)
        np.testing.assert_allclose(J_pinv, np.linalg.pinv(J), rtol=1e-7, atol=1e-9)
        assert sigma == pytest.approx(np.linalg.svd(J, compute_uv=False)[-1], rel=1e-6)
    rank_two = np.vstack([J[:2], J[0]])
    J_pinv, sigma = pseudo_inverse_and_sigma_min(rank_two)
    assert sigma < 1e-7  # exactly singular up to rounding
    J4 = rng.normal(size=(4, 7))  # other m go through eigh
    J_pinv, sigma = pseudo_inverse_and_sigma_min(J4)
    np.testing.assert_allclose(J_pinv, np.linalg.pinv(J4), atol=1e-9)


# ----------------------------------------------------------------------------
# named deviations
# ----------------------------------------------------------------------------


def test_as_printed_turns_every_deviation_off() -> None:
    printed = ReferenceConfig.as_printed()
    assert not printed.preserve_direction and printed.joint_limit_margin == 0.0
    assert printed.damping == 0.0 and printed.speed_floor == 0.0
    defaults = ReferenceConfig()
    for field in ("kappa", "K_e", "k_m", "k_h", "alpha", "delta"):  # same gains
        assert getattr(printed, field) == getattr(defaults, field)
    assert AsPrintedPolicy.default_config() == printed
    with pytest.raises(ValueError, match="speed_floor"):
        ReferenceConfig(speed_floor=-1.0)
    with pytest.raises(ValueError, match="max_gain_ratio"):
        ReferenceConfig(max_gain_ratio=0.5)


def test_speed_floor_gain_is_bounded_continuous_and_k_e_where_12_is_fast_enough() -> None:
    K, v, r = 0.35, 0.05, 20.0
    assert speed_floor_gain(1.0, K, v, r) == K  # K_e ||grad phi|| = 0.35 >= v: unchanged
    assert speed_floor_gain(v / K, K, v, r) == K  # at the floor exactly
    assert speed_floor_gain(0.1, K, v, r) == pytest.approx(v / 0.1)  # boosted to command speed v
    assert 0.1 * speed_floor_gain(0.1, K, v, r) == pytest.approx(v)  # the commanded speed K ||grad phi||
    assert speed_floor_gain(1e-9, K, v, r) == K * r and speed_floor_gain(0.0, K, v, r) == K * r  # capped
    assert speed_floor_gain(1e-9, K, 0.0, r) == K  # off
    g = np.geomspace(1e-6, 10.0, 2001)
    values = np.array([speed_floor_gain(x, K, v, r) for x in g])
    assert np.all(values >= K) and np.all(values <= r * K)
    assert np.all(np.diff(values) <= 1e-12)  # non-increasing in ||grad phi||
    assert np.max(np.abs(np.diff(values))) < 0.05 * K * r  # continuous: no jump on a fine grid
    for knot in (v / K, v / (K * r)):
        assert speed_floor_gain(knot * (1 - 1e-9), K, v, r) == pytest.approx(speed_floor_gain(knot * (1 + 1e-9), K, v, r))


def steps_to_tolerance(env: gym.Env, policy: ReferencePolicy, options: dict, steps: int = 125) -> int | None:
    obs, _ = env.reset(seed=4, options=options)
    for k in range(1, steps + 1):
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        if info["is_success"]:
            return k
        if terminated or truncated:
            return None
    return None


@pytest.mark.parametrize("robot", ["kuka_iiwa", "panda"])
def test_speed_floor_makes_a_run_near_the_goal_enter_the_tolerance(robot: str) -> None:
    env = gym.make(nav_gym.ENV_ID, scenario="empty", robot=robot)
    try:
        q = np.asarray(env.unwrapped.robot.home)
        goal = env.unwrapped.kinematic_model.end_effector(q) + np.array([0.03, -0.02, 0.02])
        options = {"goal": goal, "q_start": q, "obstacles": []}
        constant = steps_to_tolerance(env, ReferencePolicy.from_env(env, speed_floor=0.0), options)
        scheduled = steps_to_tolerance(env, ReferencePolicy.from_env(env), options)
        assert ReferenceConfig().speed_floor > 0.0
        # measured: 49 steps with (12) as printed, 20 with the floor, on both robots
        assert scheduled is not None, "with the schedule the run must enter the tolerance"
        assert constant is None or scheduled <= 0.6 * constant
    finally:
        env.close()


def test_a_contact_at_the_link_surface_gives_beta_i_zero() -> None:
    # A sphere touching the arm's surface at the vertex farthest from the axis layout's
    # detection points: with the surface layout some detection point lies within r_s,min of the
    # contact, so beta_i = 0 there (7), and beta = 0 in (9): phi = 1, the end-effector stops.
    # The axis layout's points (the default) are all farther than r_s,min from it: every beta_i > 0.
    v1 = gym.make(nav_gym.ENV_ID, scenario="empty", robot="panda", sensor_layout="surface", n_sensors=48,
                  rays_per_sensor=16, sensor_range_max=0.25)
    v0 = gym.make(nav_gym.ENV_ID, scenario="empty", robot="panda")
    try:
        q = np.asarray(v1.unwrapped.robot.home)
        model1, model0 = v1.unwrapped.kinematic_model, v0.unwrapped.kinematic_model
        vertices = model1.collision_vertices(q)
        axis_points = model0.kinematic_state(q).x_points
        far = np.linalg.norm(vertices[:, None] - axis_points[None], axis=2).min(axis=1)
        k = int(np.argmax(far))
        assert far[k] > v0.unwrapped.config.sensor_range_min
        outward = vertices[k] - vertices.mean(axis=0)
        radius = 0.05
        centre = vertices[k] + radius * outward / np.linalg.norm(outward)
        goal = model1.end_effector(q) + np.array([0.0, 0.3, 0.0])
        options = {"goal": goal, "q_start": q, "obstacles": [sphere(centre, radius)]}
        results = {}
        for name, env in (("v1", v1), ("v0", v0)):
            obs, _ = env.reset(seed=0, options=options)
            policy = AsPrintedPolicy.from_env(env)
            terms = terms_of(policy, obs)
            results[name] = (terms.beta.beta_i.min(), terms.x_obstacles.shape[0])
        assert results["v1"][1] > 0 and results["v1"][0] == 0.0
        assert results["v0"][0] > 0.0
        assert math.isfinite(results["v0"][0])
    finally:
        v1.close()
        v0.close()


def test_null_space_budget_keeps_the_task_speed_and_stays_in_the_box() -> None:
    env = gym.make(nav_gym.ENV_ID_V0, scenario="sparse")  # a geometry placed for v0's axis layout
    try:
        q = np.asarray(env.unwrapped.robot.home)
        state = env.unwrapped.kinematic_model.kinematic_state(q)
        goal = state.x_ee + np.array([0.0, 0.3, -0.1])
        obstacle = sphere(state.x_points[4] + np.array([0.0, 0.30, 0.0]), 0.05)  # in range, beta_i about 0.6
        obs, _ = env.reset(seed=0, options={"goal": goal, "q_start": q, "obstacles": [obstacle]})
        limits = env.unwrapped.velocity_limits
        gains = {"k_m": 1e6, "speed_floor": 0.0}  # a null-space term far outside the box
        uniform = ReferencePolicy.from_env(env, null_space_budget=False, **gains)
        budget = ReferencePolicy.from_env(env, null_space_budget=True, **gains)
        a_uniform, _ = uniform.predict(obs)
        a_budget, _ = budget.predict(obs)
        ev = terms_of(budget, obs)
        task = ev.J_pinv @ ev.u_e
        assert np.abs(task / limits).max() < 1.0 < np.abs((task + ev.P @ ev.u_m) / limits).max()
        assert np.abs(a_budget).max() == pytest.approx(1.0, abs=1e-6)  # the box is used to its edge
        J = ev.J_e
        # x_e moves exactly as (12) asks (J_e u = J_e J_e^+ u_e = u_e), with the budget ...
        np.testing.assert_allclose(J @ (a_budget.astype(np.float64) * limits), ev.u_e, rtol=1e-5, atol=1e-6)
        # ... and is slowed by the uniform scaling without it
        assert np.linalg.norm(J @ (a_uniform.astype(np.float64) * limits)) < 0.5 * np.linalg.norm(ev.u_e)
    finally:
        env.close()
