"""The environment's fast paths give the results of the slow ones, bit for bit where they claim it.

World reuse (restored saved state instead of a rebuild), the compiled RISE step, the ray and
clearance pruning, the gravity torque, the armature, the warm start, and the v1 torque mode.
"""

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest

import nav_gym
import nav_gym.sensing.world
import nav_gym.sim.simulation
from nav_gym.control.actuation import RiseController
from nav_gym.sim.obstacles import box, sphere
from nav_gym.robots import ROBOTS
from nav_gym.sensing.world import SensingWorld
from nav_gym.sim.simulation import DynamicsParameters, Simulation
from nav_gym.versions import V0_SETTINGS


def _rollout(env, seed, steps=12, scale=1.0):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs["observation"], obs["achieved_goal"], [info["settle_error"]]]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(scale * rng.uniform(-1, 1, env.action_space.shape))
        out += [obs["observation"], obs["achieved_goal"],
                [reward, info["min_clearance"], info["control_effort"], info["squared_tracking_error"],
                 float(terminated), float(truncated)]]
        if terminated or truncated:
            break
    return np.concatenate([np.asarray(x, dtype=np.float64).ravel() for x in out])


@pytest.mark.parametrize("env_id", [nav_gym.ENV_ID, nav_gym.ENV_ID_V0])
@pytest.mark.parametrize("robot", ["kuka_iiwa", "panda"])
def test_same_seed_and_actions_give_the_same_rollout_whatever_ran_before(env_id, robot, monkeypatch):
    # A small rebuild threshold, so that the used environment's history crosses a full rebuild too.
    monkeypatch.setattr(nav_gym.sim.simulation, "MAX_SHAPES_BEFORE_REBUILD", 25)
    monkeypatch.setattr(nav_gym.sensing.world, "MAX_SHAPES_BEFORE_REBUILD", 25)
    fresh = gym.make(env_id, robot=robot, scenario="cluttered")
    used = gym.make(env_id, robot=robot, scenario="cluttered")
    other = gym.make(env_id, robot=robot, scenario="shelf")
    try:
        # History: other scenes and seeds, a scene given in options, a touched obstacle, another client.
        for seed in (11, 12, 13, 14):
            _rollout(used, seed, steps=6)
            _rollout(other, seed, steps=3)
        q = np.array(used.unwrapped.robot.home)
        x_e = used.unwrapped.kinematic_model.end_effector(q)
        used.reset(seed=0, options={"goal": x_e + 0.3, "q_start": q, "obstacles": [sphere(x_e, 0.05)]})
        used.step(np.zeros(7))
        assert used.unwrapped.sim.in_contact()  # the history held a contact
        for seed in (7, 8):
            a, b = _rollout(fresh, seed), _rollout(used, seed)
            assert a.tobytes() == b.tobytes(), seed
        assert used.unwrapped.sim._shapes_created < nav_gym.sim.simulation.MAX_SHAPES_BEFORE_REBUILD + 12
    finally:
        for env in (fresh, used, other):
            env.close()


def test_v0_settings_are_v0s_defaults():
    v0 = gym.make(nav_gym.ENV_ID_V0).unwrapped.config
    v1 = gym.make(nav_gym.ENV_ID).unwrapped.config
    for name, value in V0_SETTINGS.items():
        assert getattr(v0, name) == value and getattr(v1, name) != value, name
    assert (v0.physics_frequency, v0.armature, v0.settle_time) == (1000.0, 0.0, 1.0)
    assert (v1.physics_frequency, v1.armature, v1.settle_time) == (500.0, 0.1, 0.2)


def _numpy_rise(rise, q, dq, q_d, dq_d):
    """The numpy expressions the compiled RISE step replaced (state updated in place)."""
    e2 = q_d - q
    e2 *= rise.upsilon_1
    e2 += dq_d - dq
    tau = e2 - rise._e2_0
    tau *= rise._kc1
    tau += rise._kc1_u2_dt * rise._sum_e2
    tau += rise._lam_dt * rise._sum_sgn
    clipped = tau.clip(-rise.torque_limits, rise.torque_limits)
    sat = tau != clipped
    sgn = np.sign(e2)
    grow = (tau * e2 > 0.0) & sat
    sgn[grow] = 0.0
    e2[grow] = 0.0
    rise._sum_e2 += e2
    rise._sum_sgn += sgn
    return clipped, sat


def test_compiled_rise_step_is_bit_identical_to_the_numpy_expressions():
    rng = np.random.default_rng(3)
    gains = ROBOTS["kuka_iiwa"].rise_gains_armature
    limits = np.full(7, 60.0)  # low enough that clipping happens
    fast, slow = RiseController(gains, 2e-3, limits), RiseController(gains, 2e-3, limits)
    start = tuple(rng.normal(0.0, 0.05, 7) for _ in range(4))
    fast.reset(*start)
    slow.reset(*start)
    clipped_steps = 0
    for _ in range(400):
        sample = tuple(rng.normal(0.0, 0.05, 7) for _ in range(4))
        tau_fast = fast.torque(*sample)
        tau_slow, sat = _numpy_rise(slow, *sample)
        assert tau_fast.tobytes() == tau_slow.tobytes()
        np.testing.assert_array_equal(fast.saturated, sat)
        assert fast._sum_e2.tobytes() == slow._sum_e2.tobytes()
        assert fast._sum_sgn.tobytes() == slow._sum_sgn.tobytes()
        clipped_steps += sat.any()
    assert 50 < clipped_steps < 400  # both branches exercised


def test_preload_makes_the_first_torque_the_given_one():
    gains = ROBOTS["panda"].rise_gains
    no_lambda = gains.__class__(gains.k_c, gains.upsilon_1, gains.upsilon_2, (0.0,) * 6 + (30.0,), gains.torque_scale)
    for g in (gains, no_lambda):
        rise = RiseController(g, 2e-3, np.full(7, 1e3))
        q = np.linspace(-0.5, 0.5, 7)
        rise.reset(q, np.zeros(7), q, np.zeros(7))
        hold = np.array([0.0, -20.0, 1.0, 15.0, -0.5, 2.0, 0.1])
        rise.preload(hold)
        np.testing.assert_allclose(rise.torque(q, np.zeros(7), q, np.zeros(7)), hold, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_gravity_torque_matches_inverse_dynamics_of_a_fresh_world(robot):
    rng = np.random.default_rng(1)
    params = DynamicsParameters(rng.uniform(0.8, 1.2, 7), rng.uniform(0.8, 1.2, 7), np.zeros(7), np.zeros(7), 0.7)
    used = Simulation(ROBOTS[robot], 2e-3, armature=0.1)
    used.build([])
    used.gravity_torque()  # a first call with the nominal masses
    used.apply_dynamics(params)
    for seed in range(3):
        q = np.array(ROBOTS[robot].home) + np.random.default_rng(seed).uniform(-0.5, 0.5, 7)
        fresh = Simulation(ROBOTS[robot], 2e-3, armature=0.1)
        fresh.build([])
        fresh.apply_dynamics(params)
        fresh.reset_joints(q)
        used.reset_joints(q)
        movable = [j for j in range(fresh.client.getNumJoints(fresh.robot_id))
                   if fresh.client.getJointInfo(fresh.robot_id, j)[2] != p.JOINT_FIXED]
        positions = [s[0] for s in fresh.client.getJointStates(fresh.robot_id, movable)]
        zeros = [0.0] * len(movable)
        expected = fresh.client.calculateInverseDynamics(fresh.robot_id, positions, zeros, zeros)[:7]
        np.testing.assert_allclose(used.gravity_torque(), expected, atol=1e-5)
        assert np.abs(expected).max() > 5.0
        fresh.close()
    used.close()


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_armature_adds_to_each_joints_own_inertia(robot):
    desc = ROBOTS[robot]
    q = list(desc.home) + [pos for _, pos in sorted(desc.held_joints)]
    diagonals = []
    for armature in (0.0, 0.1):
        sim = Simulation(desc, 2e-3, armature=armature)
        sim.build([])
        diagonals.append(np.diag(np.array(sim.client.calculateMassMatrix(sim.robot_id, q)))[:7])
        sim.close()
    added = diagonals[1] - diagonals[0]
    assert added[-1] == pytest.approx(0.1, abs=1e-9)  # the last joint carries only its own rotor
    assert np.all(added >= 0.1 - 1e-9)  # upstream joints also carry the rotors downstream


def test_ray_pruning_reads_what_casting_every_ray_reads():
    sensors = SensingWorld()
    try:
        rng = np.random.default_rng(0)
        sensors.set_obstacles([sphere((0.5, 0.0, 0.4), 0.08), box((0.3, 0.3, 0.5), (0.05, 0.1, 0.04), yaw=0.6),
                               sphere((0.2, -0.3, 0.3), 0.05)])
        origins = rng.uniform((0.0, -0.5, 0.1), (0.8, 0.5, 0.8), size=(40, 1, 3))
        directions = rng.normal(size=(40, 64, 3))
        directions /= np.linalg.norm(directions, axis=2, keepdims=True)
        pruned = sensors.cast(origins, directions, 0.35)
        starts = np.broadcast_to(origins, directions.shape).reshape(-1, 3)
        ends = starts + 0.35 * directions.reshape(-1, 3)
        every = np.array([r[2] if r[0] >= 0 else 1.0 for r in sensors.client.rayTestBatch(
            starts.tolist(), ends.tolist(), numThreads=1)])
        assert pruned.ravel().tobytes() == every.tobytes()
        assert 50 < np.count_nonzero(every < 1.0) < every.size // 2
    finally:
        sensors.close()


def test_clearance_pruning_gives_the_minimum_over_every_pair(make_env):
    env = make_env(scenario="cluttered")
    u = env.unwrapped
    rng = np.random.default_rng(2)
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(5):
            q = np.clip(u.scene.q_start + rng.uniform(-0.4, 0.4, 7), u.kinematic_model.joint_lower,
                        u.kinematic_model.joint_upper)
            u.sim.reset_joints(q)
            every = [pt[8] for ob in u.sim.obstacle_ids
                     for pt in u.sim.client.getClosestPoints(u.sim.robot_id, ob, 0.5)]
            assert u.sim.min_clearance(0.5) == (min(every + [0.5]))


def test_no_clearance_metric_gives_nan_and_contacts_still_count(make_env):
    env = make_env(scenario="sparse", clearance_metric=False)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(7))
    assert np.isnan(info["min_clearance"]) and not info["collision"]
    q = np.array(env.unwrapped.robot.home)
    x_e = env.unwrapped.kinematic_model.end_effector(q)
    env.reset(seed=0, options={"goal": x_e + 0.3, "q_start": q, "obstacles": [sphere(x_e, 0.05)]})
    _, _, terminated, _, info = env.step(np.zeros(7))
    assert info["collision"] and terminated


def test_warm_start_holds_the_start_better_than_a_cold_one(make_env):
    errors = {}
    for warm in (True, False):
        env = make_env(scenario="empty", gravity_warm_start=warm, settle_time=0.0)
        _, info = env.reset(seed=4)
        _, _, _, _, step_info = env.step(np.zeros(7))
        errors[warm] = step_info["tracking_error"]
    assert errors[True] < 0.01 * errors[False] and errors[True] < 1e-3


def test_random_torque_policy_episodes_last_a_second_without_blowing_up(make_env):
    for robot in ("kuka_iiwa", "panda"):
        env = make_env(robot=robot, scenario="sparse", control_mode="torque", max_episode_steps=25)
        rng = np.random.default_rng(0)
        lengths, unstable = [], 0
        for seed in range(16):
            env.reset(seed=seed)
            for t in range(25):
                _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 7).astype(np.float32))
                unstable += info["sim_unstable"]
                if terminated or truncated:
                    break
            lengths.append(t + 1 if not info["sim_unstable"] else 0)
        assert unstable == 0, robot
        assert np.mean(np.array(lengths) >= 25) >= 0.75, (robot, lengths)


def test_too_fast_is_its_own_flag(make_env):
    env = make_env(scenario="empty", control_mode="torque", torque_action_scale=1.0, gravity_compensation=False,
                   unstable_velocity_factor=1e4)
    env.reset(seed=0)
    _, _, _, truncated, info = env.step(np.ones(7, dtype=np.float32))
    assert info["too_fast"] and not info["sim_unstable"] and not truncated
    env = make_env(scenario="empty")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(7, dtype=np.float32))
    assert not info["too_fast"] and not info["sim_unstable"]


def test_smooth_friction_decelerates_a_spinning_joint_as_the_constraint_model_does():
    robot = ROBOTS["kuka_iiwa"]
    friction = np.array([3.0, 0, 0, 0, 0, 0, 0])
    params = DynamicsParameters(np.ones(7), np.ones(7), np.zeros(7), friction, 0.0)
    speeds = {}
    for model in ("constraint", "smooth"):
        sim = Simulation(robot, 2e-3, armature=0.1, friction_model=model)
        sim.build([])
        sim.apply_dynamics(params)
        dq0 = np.array([0.5, 0, 0, 0, 0, 0, 0])
        sim.reset_joints(np.zeros(7), dq0)  # upright: gravity has no moment about joint 1's axis
        trace = []
        for _ in range(100):
            sim.step(np.zeros(7))
            trace.append(sim.joint_state()[1][0])
        speeds[model] = np.array(trace)
        sim.close()
    drop = {k: 0.5 - v[-1] for k, v in speeds.items()}
    assert drop["constraint"] > 0.05  # friction acts
    assert drop["smooth"] == pytest.approx(drop["constraint"], rel=0.05)


def test_smooth_friction_needs_armature():
    with pytest.raises(ValueError, match="joint_friction_model"):
        gym.make(nav_gym.ENV_ID, armature=0.0)
    gym.make(nav_gym.ENV_ID, armature=0.0, joint_friction_model="constraint", physics_frequency=1000.0).close()
    with pytest.raises(ValueError, match="physics_frequency 500.0 Hz is too low"):  # without armature, 2 ms is unstable
        gym.make(nav_gym.ENV_ID, armature=0.0, joint_friction_model="constraint")


def test_rendering_across_resets_leaves_the_rollouts_unchanged():
    plain = gym.make(nav_gym.ENV_ID, scenario="sparse")
    drawn = gym.make(nav_gym.ENV_ID, scenario="sparse", render_mode="rgb_array")
    try:
        for seed in (0, 1, 2):  # the second and third resets restore a world that held markers
            a = _rollout(plain, seed, steps=4)
            drawn.reset(seed=seed)
            assert drawn.render().std() > 5
            b = _rollout(drawn, seed, steps=4)
            drawn.render()
            assert a.tobytes() == b.tobytes()
    finally:
        plain.close()
        drawn.close()
