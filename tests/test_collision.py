"""v2's solid floor and solid arm: the allowed-collision matrix, the kinds of collision, the reset's checks, v1 unchanged."""

import gymnasium as gym
import numpy as np
import pytest

import nav_gym
from nav_gym.sim.bullet_client import BulletClient
from nav_gym.sim.collision import (ALLOWED_COLLISIONS, FLOOR, FLOOR_ALLOWED, SELF, CollisionChecker, add_floor,
                               derive_allowed_collisions, link_indices)
from nav_gym.envs.config import EnvConfig
from nav_gym.envs.env import RedundantArmNavEnv
from nav_gym.evaluation import evaluate
from nav_gym.evaluation.episode import RECORD_KEYS
from nav_gym.robots import ROBOTS
from nav_gym.sim.obstacles import box, sphere
from nav_gym.control.modes import JOINT_LIMIT_MARGIN
from nav_gym.sim.scenes import CONTACT_CLEARANCE, GOAL_JOINT_MARGIN, SceneContext, sample_scene
from nav_gym.versions import ENV_ID_V1, V1_SETTINGS

ROBOT_NAMES = sorted(ROBOTS)


def _rollout(env_id, robot, action, steps, seed=0, scenario="empty"):
    env = gym.make(env_id, robot=robot, scenario=scenario)
    try:
        obs, _ = env.reset(seed=seed)
        trace = [obs]
        for _ in range(steps):
            obs, _, terminated, truncated, info = env.step(action)
            trace.append(obs)
            if terminated or truncated:
                break
        return trace, info, terminated
    finally:
        env.close()


@pytest.mark.parametrize("robot", ROBOT_NAMES)
def test_the_documented_acm_is_the_derived_one_and_holds_every_pair_of_neighbours(robot):
    description = ROBOTS[robot]
    client = BulletClient()
    try:
        body = client.loadURDF(str(description.urdf_path), useFixedBase=True)
        floor = add_floor(client)
        pairs, on_floor = derive_allowed_collisions(client, body, description, floor)
        assert pairs == {frozenset(pair) for pair in ALLOWED_COLLISIONS[robot]}
        assert on_floor == set(FLOOR_ALLOWED[robot]) == {"base"}
        names = {index: name for name, index in link_indices(client, body).items()}
        for j in range(client.getNumJoints(body)):
            parent = client.getJointInfo(body, j)[16]
            if client.getCollisionShapeData(body, j) and client.getCollisionShapeData(body, parent):
                assert frozenset((names[parent], names[j])) in pairs, (names[parent], names[j])
        # Only neighbours: no other pair touches at home, so the matrix is no larger than the tree's edges.
        assert len(pairs) == sum(1 for j in range(client.getNumJoints(body)) if client.getCollisionShapeData(body, j))
    finally:
        client.disconnect()


def test_the_measured_floor_case_is_a_floor_collision_on_v2_and_unflagged_on_v1():
    # iiwa in empty, +1 on joint 2 and +0.5 on joint 4: on v1 x_e goes below the floor after 30 steps.
    action = np.zeros(7, dtype=np.float32)
    action[1], action[3] = 1.0, 0.5
    trace, info, terminated = _rollout(ENV_ID_V1, "kuka_iiwa", action, 30)
    assert len(trace) == 31 and trace[-1]["achieved_goal"][2] < -0.15
    assert not (info["collision"] or terminated) and "collision_floor" not in info
    trace, info, terminated = _rollout(nav_gym.ENV_ID, "kuka_iiwa", action, 30)
    assert terminated and len(trace) < 31
    assert info["collision"] and info["collision_floor"] and not info["collision_self"]
    assert not info["collision_obstacle"] and not info["is_success"]


@pytest.mark.parametrize("robot, joint_6", [("kuka_iiwa", -1.0), ("panda", -1.0)])
def test_folding_joints_4_and_6_is_a_self_collision_on_v2_only(robot, joint_6):
    action = np.zeros(7, dtype=np.float32)
    action[3], action[5] = -1.0, joint_6
    _, info, terminated = _rollout(ENV_ID_V1, robot, action, 60, seed=1)
    assert not info["collision"] and not terminated
    _, info, terminated = _rollout(nav_gym.ENV_ID, robot, action, 60, seed=1)
    assert terminated and info["collision"] and info["collision_self"] and not info["collision_floor"]


def test_v2_moves_as_v1_until_the_contact():
    # A solid floor and arm change no dynamics: the same scene and actions give the same states up to the contact.
    action = np.zeros(7, dtype=np.float32)
    action[1], action[3] = 1.0, 0.5
    options = {"q_start": list(ROBOTS["kuka_iiwa"].home), "goal": [0.5, 0.0, 0.6]}
    envs = [gym.make(ENV_ID_V1, scenario="empty"), gym.make(nav_gym.ENV_ID, scenario="empty")]
    try:
        obs = [env.reset(seed=3, options=options)[0] for env in envs]
        for step in range(40):
            np.testing.assert_array_equal(obs[0]["observation"], obs[1]["observation"])
            results = [env.step(action) for env in envs]
            obs = [r[0] for r in results]
            if results[1][2]:
                break
        assert results[1][4]["collision_floor"] and step > 5
    finally:
        for env in envs:
            env.close()


def test_v1_is_registered_with_the_settings_that_restore_it():
    assert nav_gym.ENV_ID == "NavGym/RedundantArmNav-v2"
    v1 = gym.make(ENV_ID_V1).unwrapped.config
    v2 = gym.make(nav_gym.ENV_ID).unwrapped.config
    for name, value in V1_SETTINGS.items():
        assert getattr(v1, name) == value and getattr(v2, name) != value, name
    assert not v1.solid_world and v2.solid_world and EnvConfig().solid_world


@pytest.mark.parametrize("robot", ROBOT_NAMES)
def test_the_contact_query_agrees_with_every_pair_queried(robot):
    # The bounding boxes and the tabulated bounds only skip pairs that cannot be nearer than asked: the pruned
    # queries give what one query of every pair gives, for the arm itself, the floor and obstacles.
    checker = CollisionChecker(ROBOTS[robot])
    try:
        info = [checker.client.getJointInfo(checker.body, j) for j in ROBOTS[robot].arm_joints]
        lower, upper = np.array([i[8] for i in info]), np.array([i[9] for i in info])
        rng = np.random.default_rng(0)
        checker.set_obstacles([sphere(rng.uniform(-0.6, 0.6, 3) + (0, 0, 0.5), 0.08) for _ in range(4)]
                              + [box(rng.uniform(-0.6, 0.6, 3) + (0, 0, 0.5), (0.1, 0.05, 0.2), yaw=0.4)])
        contacts = 0
        for _ in range(300):
            q = rng.uniform(lower, upper)
            for cap in (0.0, 0.01, 0.05):
                got = checker.clearances(q, cap)
                every = [point[8] for a, b in checker._pairs.tolist()
                         for point in checker.client.getClosestPoints(checker.body, checker.body, cap,
                                                                      linkIndexA=a, linkIndexB=b)]
                floor = [point[8] for point in checker.client.getClosestPoints(checker.body, checker.floor, cap)
                         if point[3] != -1]
                near = [point[8] for point in checker.client.getClosestPoints(checker.body, checker._obstacles, cap)]
                assert got.obstacle == pytest.approx(min(near + [cap])), (q, cap)
                assert got.self == pytest.approx(min(every + [cap])), (q, cap)
                assert got.floor == pytest.approx(min(floor + [cap])), (q, cap)
            mask = checker.contact_mask(q)
            contacts += mask != 0
            assert bool(mask & SELF) == (checker.clearances(q, 0.0).self < 0.0)
            assert bool(mask & FLOOR) == (checker.clearances(q, 0.0).floor < 0.0)
        assert contacts > 0  # the draws do reach contacts
    finally:
        checker.close()


def test_the_reset_rejects_a_start_in_contact_with_the_floor_or_itself(monkeypatch):
    description = ROBOTS["kuka_iiwa"]
    folded = np.array(description.home)
    folded[3], folded[5] = -2.07, -2.07  # link_5 and link_7 interpenetrate
    for env_id, accepted in ((ENV_ID_V1, True), (nav_gym.ENV_ID, False)):
        env = gym.make(env_id, scenario="empty").unwrapped
        try:
            env.sim.build([])
            calls = {"n": 0}
            original = SceneContext.sample_start

            def first_folded(self, rng, base_yaw=None):
                calls["n"] += 1
                return folded.copy() if calls["n"] == 1 else original(self, rng, base_yaw)

            monkeypatch.setattr(SceneContext, "sample_start", first_folded)
            scene = sample_scene(np.random.default_rng(0), env.config, env.kinematic_model, env.sim,
                                 env.workspace_center, env.sim.collision_checker)
            assert np.array_equal(scene.q_start, folded) == accepted, env_id
            monkeypatch.undo()
        finally:
            env.close()


def test_the_goal_witness_keeps_clear_of_the_floor_and_the_arm():
    env = RedundantArmNavEnv(scenario="empty")
    try:
        env.sim.build([])
        ctx = SceneContext(env.config, env.kinematic_model, env.sim, env.workspace_center, env.sim.collision_checker)
        low_goal = np.array([0.55, 0.0, 0.02])  # reachable only with links at the floor
        q, residual = env.kinematic_model.inverse_kinematics(low_goal, np.array(env.robot.home), iterations=300)
        assert residual < 2e-3 and not ctx.clear_of_floor_and_self(q)
        assert ctx.reach(low_goal, [q]) is None
        assert SceneContext(env.config, env.kinematic_model, env.sim, env.workspace_center).reach(low_goal, [q]) is not None
    finally:
        env.close()


@pytest.mark.parametrize("scenario", ["empty", "sparse", "cluttered", "shelf"])
def test_v2_scenes_start_and_end_clear_of_the_floor_and_the_arm(scenario):
    env = RedundantArmNavEnv(scenario=scenario)
    checker = CollisionChecker(env.robot)
    try:
        checker.set_obstacles([])
        for seed in range(100000, 100006):
            env.reset(seed=seed)
            for q in (env.scene.q_start, env.scene.q_goal):
                clear = checker.clearances(q, 0.05)
                assert clear.floor >= CONTACT_CLEARANCE and clear.self >= CONTACT_CLEARANCE, (seed, clear)
            # The witness is one the oracle may aim at: clear of the obstacles, inside the band q_d is kept in.
            checker.set_obstacles(env.scene.obstacles)
            assert checker.clearances(env.scene.q_goal, 0.05).obstacle >= CONTACT_CLEARANCE
            q = env.scene.q_goal
            assert (q >= env.kinematic_model.joint_lower + GOAL_JOINT_MARGIN).all()
            assert (q <= env.kinematic_model.joint_upper - GOAL_JOINT_MARGIN).all()
    finally:
        checker.close()
        env.close()
    assert GOAL_JOINT_MARGIN == JOINT_LIMIT_MARGIN


def _dive(env):
    class Dive:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            action = np.zeros(7, dtype=np.float32)
            action[1], action[3] = 1.0, 0.5
            return action, state
    return Dive()


def test_the_evaluation_counts_each_kind_of_collision(tmp_path):
    records, rows = evaluate(_dive, "empty", "kuka_iiwa", episodes=2, out_dir=tmp_path / "v2", video=False,
                             plots=False, progress=False)
    assert all(r["collision_floor"] and not r["collision_self"] and r["outcome"] == "collision" for r in records)
    assert rows[0]["collision_floor_rate"] == 1.0 and rows[0]["collision_self_rate"] == 0.0
    header = (tmp_path / "v2" / "episodes.csv").read_text().splitlines()[0].split(",")
    assert header[len(RECORD_KEYS):len(RECORD_KEYS) + 3] == ["collision_obstacle", "collision_floor", "collision_self"]
    records, rows = evaluate(_dive, "empty", "kuka_iiwa", episodes=1, env_kwargs=dict(V1_SETTINGS),
                             video=False, plots=False, progress=False)
    assert "collision_floor" not in records[0] and "collision_floor_rate" not in rows[0]
    assert not records[0]["collision"]
