"""The privileged oracle: seeded plans, densely clear paths, honest timeouts, settings named, the registry, no OMPL."""

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import nav_gym
from baselines.oracle import INSTALL_HINT, OraclePolicy, OracleSettings, OracleUnavailable, have_ompl, require_ompl
from nav_gym.evaluation import policies
from nav_gym.sim.collision import CollisionChecker
from nav_gym.evaluation import builtin_policy_names, evaluate
from nav_gym.sim.obstacles import box

REPO = Path(__file__).resolve().parents[1]
needs_ompl = pytest.mark.skipif(not have_ompl(), reason=f"OMPL is missing: {INSTALL_HINT}")


@pytest.fixture
def env():
    e = gym.make(nav_gym.ENV_ID, scenario="sparse")
    yield e
    e.close()


def _plan(env, reset_seed, **settings):
    policy = OraclePolicy.from_env(env, **settings)
    obs, _ = env.reset(seed=reset_seed)
    action, _ = policy.predict(obs)
    return policy, action


def test_the_registry_lists_the_oracle_as_privileged():
    assert "oracle" in builtin_policy_names() and "oracle" in policies.PRIVILEGED_POLICIES
    assert policies.load_policy_factory("oracle") == OraclePolicy.from_env
    assert policies.PRIVILEGED_POLICIES == {"oracle"}  # every other policy acts from observations alone


@needs_ompl
def test_the_same_episode_gives_the_same_plan_and_another_seed_another(env):
    first, _ = _plan(env, 100001)
    second, _ = _plan(env, 100001)  # a fresh policy, after other plans have drawn OMPL's numbers
    assert first.plan.solved and np.array_equal(first.plan.path, second.plan.path)
    assert np.array_equal(first.plan.goals, second.plan.goals)
    other, _ = _plan(env, 100001, seed=7)
    assert other.plan.solved and not np.array_equal(other.plan.path, first.plan.path)


@needs_ompl
@pytest.mark.parametrize("scenario, seed", [("sparse", 100002), ("cluttered", 100000), ("shelf", 100005)])
def test_a_found_path_rechecked_densely_keeps_every_clearance(scenario, seed):
    env = gym.make(nav_gym.ENV_ID, scenario=scenario)
    checker = CollisionChecker(env.unwrapped.robot)
    try:
        policy, _ = _plan(env, seed)
        plan = policy.plan
        assert plan.solved, plan.status
        checker.set_obstacles(env.unwrapped.scene.obstacles)
        lower, upper = policy.planner.lower, policy.planner.upper
        nearest = np.inf
        for a, b in zip(plan.path[:-1], plan.path[1:]):
            for t in np.linspace(0.0, 1.0, max(2, int(np.ceil(np.linalg.norm(b - a) / 1e-3)) + 1)):
                q = a + t * (b - a)
                assert (q >= lower - 1e-12).all() and (q <= upper + 1e-12).all()
                nearest = min(nearest, checker.clearances(q, 0.05).minimum())
        assert nearest >= 0.01 - 2e-4, nearest  # 0.01 m, to the distance query's tolerance
        end = env.unwrapped.kinematic_model.end_effector(plan.path[-1])
        assert np.linalg.norm(end - env.unwrapped.scene.goal) <= policy.settings.ik_tolerance
    finally:
        checker.close()
        env.close()


@needs_ompl
def test_the_oracle_follows_its_plan_to_the_goal_without_a_collision():
    records, rows = evaluate("oracle", "sparse", "kuka_iiwa", episodes=3, video=False, plots=False, progress=False)
    assert all(r["success"] and not r["collision"] for r in records), [r["outcome"] for r in records]
    assert rows[0]["privileged"] is True


@needs_ompl
def test_a_scene_without_a_solution_is_an_honest_timeout_holding_still(env):
    # The goal sits inside a closed box: no configuration reaches it clear of the walls.
    goal = np.array([0.0, 0.55, 0.45])  # beside the arm at its home pose
    cage = [box(goal + offset, size) for offset, size in (
        ((0.1, 0, 0), (0.01, 0.1, 0.1)), ((-0.1, 0, 0), (0.01, 0.1, 0.1)), ((0, 0.1, 0), (0.1, 0.01, 0.1)),
        ((0, -0.1, 0), (0.1, 0.01, 0.1)), ((0, 0, 0.1), (0.1, 0.1, 0.01)), ((0, 0, -0.1), (0.1, 0.1, 0.01)))]
    policy = OraclePolicy.from_env(env)
    obs, _ = env.reset(seed=0, options={"goal": goal.tolist(), "obstacles": cage})
    for _ in range(3):
        action, _ = policy.predict(obs)
        assert np.array_equal(action, np.zeros(7, dtype=np.float32))
        obs, *_ = env.step(action)
    assert policy.diagnostics()["plan_status"] == "no_goal_configuration"
    # A budget too small to plan in: "timeout", and the same zero action.
    policy = OraclePolicy.from_env(env, check_budget=50)
    obs, _ = env.reset(seed=100001)
    action, _ = policy.predict(obs)
    assert np.array_equal(action, np.zeros(7, dtype=np.float32))
    assert policy.diagnostics()["plan_status"] == "timeout" and policy.plan.ended_by == "checks"


@pytest.mark.parametrize("field, value", [
    ("planning_time", -1.0), ("planning_time", float("nan")), ("check_budget", 0), ("obstacle_clearance", 0.5),
    ("joint_margin", -0.01), ("motion_resolution", 0.0), ("goal_configurations", 0), ("speed_fraction", 1.5),
    ("feedback_gain", -1.0), ("planner", "prm"), ("seed", -3), ("ik_restarts", 2), ("restart_checks", True)])
def test_a_planner_setting_out_of_range_is_an_error_naming_it(field, value):
    with pytest.raises(ValueError, match=field):
        OracleSettings(**{field: value})


@needs_ompl
def test_from_env_checks_its_settings_once(env):
    with pytest.raises(ValueError, match="speed_fraction"):
        OraclePolicy.from_env(env, speed_fraction=0.0)
    with pytest.raises(TypeError):
        OraclePolicy.from_env(env, no_such_setting=1)


def test_without_ompl_the_oracle_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ompl", None)  # import ompl now fails
    with pytest.raises(OracleUnavailable, match=r'pip install "\.\[oracle\]"'):
        require_ompl()
    e = gym.make(nav_gym.ENV_ID, scenario="empty")
    try:
        with pytest.raises(ImportError, match="OMPL"):
            OraclePolicy.from_env(e)
    finally:
        e.close()
    script = ("import sys; sys.modules['ompl'] = None\n"
              "from agents.cli import main\n"
              "sys.exit(main(['evaluate', '--policy', 'oracle', '--episodes', '1', '--quiet', '--no-video']))")
    result = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=300,
                            env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install ".[oracle]"' in lines[0] and "Traceback" not in result.stderr


def test_the_follower_rests_at_every_waypoint_and_keeps_its_speed_and_time_budget():
    from baselines.oracle import PathFollower

    path = np.array([[0.0, 0.0], [1.0, -0.5], [1.0, 0.5], [0.2, 0.5]])
    limits = np.array([2.0, 1.0])
    fast = PathFollower(path, limits, speed_fraction=0.7, feedback_gain=0.0, slowest_fraction=0.25, time_budget=0.0)
    slow = PathFollower(path, limits, speed_fraction=0.7, feedback_gain=0.0, slowest_fraction=0.25, time_budget=6.0)
    for follower in (fast, slow):
        for t, q in zip(follower.times, path):
            q_r, dq_r = follower.reference(t)
            assert np.allclose(q_r, q) and np.allclose(dq_r, 0.0, atol=1e-9)
        speeds = np.array([np.abs(follower.reference(t)[1]) / limits for t in np.linspace(0, follower.duration, 2001)])
        assert speeds.max() <= 0.7 + 1e-9
        # On the segment between two waypoints the reference stays on their straight line (no corner is cut).
        for t in np.linspace(follower.times[1], follower.times[2], 50):
            q_r = follower.reference(t)[0]
            assert np.isclose(q_r[0], 1.0)
    assert slow.duration == pytest.approx(6.0) and fast.duration < 6.0
    assert np.array_equal(slow.action(slow.duration + 1.0, path[-1]), np.zeros(2))
