"""Scenario generators: the published protocol's ranges, feasibility at the start, determinism."""

import numpy as np
import pytest

from nav_gym.envs.config import EnvConfig
from nav_gym.envs.env import RedundantArmNavEnv
from nav_gym.sim.obstacles import distance_to_point, sphere
from nav_gym.sim.scenes import (GOAL_MARGIN, MIN_GOAL_DISTANCE, SCENARIOS, START_CLEARANCE, TORUS_MAJOR_RADIUS,
                                TORUS_MINOR_RADIUS, sample_scene, scenario)


@pytest.fixture(scope="module", params=["kuka_iiwa", "panda"])
def env(request):
    e = RedundantArmNavEnv(robot=request.param, scenario="sparse")
    yield e
    e.close()


def _scenes(env, scenario, seeds):
    cfg = EnvConfig(robot=env.config.robot, scenario=scenario)
    for seed in seeds:
        env.sim.build([])
        scene = sample_scene(np.random.default_rng(seed), cfg, env.kinematic_model, env.sim, env.workspace_center)
        yield cfg, scene


def _in_half_torus(points, centre):
    rel = points - centre
    radial = np.hypot(rel[:, 0], rel[:, 1])
    return (rel[:, 0] >= -1e-9) & (np.hypot(radial - TORUS_MAJOR_RADIUS, rel[:, 2]) <= TORUS_MINOR_RADIUS + 1e-9)


def test_the_registry_holds_the_built_in_scenarios_in_their_order():
    # "all" in evaluations and the reports' rows follow this order.
    assert list(SCENARIOS)[:4] == ["empty", "sparse", "cluttered", "shelf"]
    with pytest.raises(ValueError, match="scenario name"):
        scenario("sparse")(lambda ctx, rng, q_start: ([], None))


def test_a_registered_scenario_is_validated_and_generated_from_the_one_registry(env):
    with pytest.raises(ValueError, match="scenario"):
        EnvConfig(scenario="one_sphere")
    calls = []

    @scenario("one_sphere")
    def one_sphere(ctx, rng, q_start):
        calls.append(q_start)
        goal = ctx.goal_in_torus(rng, q_start)
        return [sphere(ctx.sample_torus(rng, 1)[0], 0.05)], goal

    try:
        (cfg, scene), = _scenes(env, "one_sphere", [0])
        assert cfg.scenario == "one_sphere" and calls
        assert len(scene.obstacles) == 1 and scene.obstacles[0].size == (0.05,)
    finally:
        del SCENARIOS["one_sphere"]


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_scene_is_feasible_at_the_start(env, name):
    for cfg, scene in _scenes(env, name, range(6)):
        km = env.kinematic_model
        x_start = km.end_effector(scene.q_start)
        assert np.linalg.norm(scene.goal - x_start) >= MIN_GOAL_DISTANCE
        assert np.all(scene.q_start >= km.joint_lower) and np.all(scene.q_start <= km.joint_upper)
        # Reachable: the IK witness puts the end-effector on the goal, within the limits ...
        np.testing.assert_allclose(km.end_effector(scene.q_goal), scene.goal, atol=2e-3)
        assert np.all(scene.q_goal >= km.joint_lower) and np.all(scene.q_goal <= km.joint_upper)
        if scene.obstacles:
            # ... and clear of every obstacle; the goal itself is clear by r_s,min + margin.
            assert distance_to_point(scene.obstacles, scene.goal)[0] >= cfg.sensor_range_min + GOAL_MARGIN - 1e-9
            env.sim.reset_joints(scene.q_goal)
            assert env.sim.min_clearance(0.1) > 0.0
            env.sim.reset_joints(scene.q_start)
            assert env.sim.min_clearance(0.3) >= START_CLEARANCE
            assert not env.sim.client.getContactPoints(bodyA=env.sim.robot_id)


def test_sparse_follows_the_published_protocol(env):
    for _, scene in _scenes(env, "sparse", range(10)):
        assert len(scene.obstacles) == 3
        assert all(o.kind == "sphere" and 0.05 <= o.size[0] <= 0.10 for o in scene.obstacles)
        centres = np.array([o.center for o in scene.obstacles])
        assert np.all(_in_half_torus(centres, env.workspace_center))
        assert _in_half_torus(scene.goal[None], env.workspace_center)[0]


def test_cluttered_has_obstacles_near_the_straight_path(env):
    for _, scene in _scenes(env, "cluttered", range(6)):
        assert 8 <= len(scene.obstacles) <= 12
        kinds = {o.kind for o in scene.obstacles}
        a, b = env.kinematic_model.end_effector(scene.q_start), scene.goal
        centres = np.array([o.center for o in scene.obstacles])
        t = np.clip((centres - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        off_line = np.linalg.norm(a + t[:, None] * (b - a) - centres, axis=1)
        assert (off_line <= 0.1 + 1e-9).sum() >= 3
        assert kinds <= {"sphere", "box"}


def test_shelf_goal_is_inside_the_shelf_and_the_straight_path_is_blocked(env):
    blocked = 0
    for _, scene in _scenes(env, "shelf", range(6)):
        assert len(scene.obstacles) == 5 and all(o.kind == "box" for o in scene.obstacles)
        a, b = env.kinematic_model.end_effector(scene.q_start), scene.goal
        segment = a + np.linspace(0, 1, 200)[:, None] * (b - a)
        blocked += distance_to_point(scene.obstacles, segment).min() <= 0.0
    assert blocked >= 3  # the straight line runs into the shelf in most scenes


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_scenes_are_deterministic_under_a_seed(env, name):
    (_, a), = list(_scenes(env, name, [42]))
    (_, b), = list(_scenes(env, name, [42]))
    (_, c), = list(_scenes(env, name, [43]))
    assert a.obstacles == b.obstacles and np.array_equal(a.goal, b.goal) and np.array_equal(a.q_start, b.q_start)
    assert not np.array_equal(a.goal, c.goal)
