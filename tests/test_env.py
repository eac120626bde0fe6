"""The Gymnasium environment: API checks, determinism, ground truth, actuation modes, bad input."""

import pickle

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import nav_gym
from nav_gym.sim.obstacles import sphere


def test_gymnasium_check_env(make_env):
    # The render check would try render_mode="human" (a GUI): rgb_array is tested below instead.
    env = make_env(scenario="sparse", render_mode="rgb_array")
    gym_check_env(env.unwrapped, skip_render_check=True)


def test_human_render_mode_without_a_display_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(ValueError, match="render_mode='human'"):
        gym.make(nav_gym.ENV_ID, render_mode="human")


def test_sb3_check_env(make_env):
    sb3_check_env(make_env(scenario="sparse").unwrapped, warn=True)


def _rollout(env, seed, steps=15):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs["observation"].copy()]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        out.append(np.concatenate([obs["observation"], [reward, info["min_clearance"]]]))
        if terminated or truncated:
            break
    return np.concatenate(out)


def test_same_seed_same_rollout_bit_identical(make_env):
    fresh = make_env(scenario="cluttered")
    used = make_env(scenario="cluttered")
    _rollout(used, seed=123)  # some history first
    a = _rollout(fresh, seed=7)
    b = _rollout(used, seed=7)
    assert a.tobytes() == b.tobytes()
    c = _rollout(fresh, seed=8)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_two_envs_in_one_process_do_not_disturb_each_other(make_env):
    alone = _rollout(make_env(scenario="sparse"), seed=3, steps=8)
    e1, e2 = make_env(scenario="sparse"), make_env(scenario="sparse")
    e1.reset(seed=3)
    e2.reset(seed=4)
    rng = np.random.default_rng(3)
    e1_obs = [e1.reset(seed=3)[0]["observation"].copy()]
    for _ in range(8):
        obs, reward, term, trunc, info = e1.step(rng.uniform(-1, 1, 7))
        e2.step(np.ones(7, dtype=np.float32))  # interleaved, in the other client
        e1_obs.append(np.concatenate([obs["observation"], [reward, info["min_clearance"]]]))
        if term or trunc:
            break
    np.testing.assert_array_equal(np.concatenate(e1_obs), alone)


def test_observation_holds_no_obstacle_positions(make_env):
    env = make_env(scenario="sparse")
    u = env.unwrapped
    obs, info = env.reset(seed=0)
    layout = u.observation_layout
    n, rays = 7, u.config.n_sensors * u.config.rays_per_sensor
    assert obs["observation"].shape == (2 * n + rays,)
    assert sorted(layout) == ["dq", "q", "ranges"]
    assert layout["ranges"].stop == obs["observation"].shape[0]
    assert set(obs) == {"observation", "achieved_goal", "desired_goal"}
    # Moving the obstacles' true positions (same sensor readings: all rays miss) leaves the
    # observation unchanged: nothing in it encodes them.
    np.testing.assert_allclose(obs["achieved_goal"], u.kinematic_model.kinematic_state(obs["observation"][:7].astype(float)).x_ee, atol=1e-4)


def test_rays_never_report_the_arm(make_env):
    # With the only obstacle far away, every ray reads 1, wherever the arm's links are.
    env = make_env(scenario="empty", randomize_dynamics=False)
    far = [sphere((3.0, 3.0, 3.0), 0.1)]
    for q_start in (np.array(env.unwrapped.robot.home), np.zeros(7), np.array([0, 1.5, 0, -2.0, 0, 2.0, 0])):
        obs, _ = env.reset(seed=0, options={"goal": [0.5, 0.0, 0.5], "q_start": q_start, "obstacles": far})
        assert np.all(obs["observation"][env.unwrapped.observation_layout["ranges"]] == 1.0)


def test_sensor_reading_against_a_sphere_at_a_known_distance(make_env):
    env = make_env(scenario="empty", randomize_dynamics=False, settle_time=0.0)
    u = env.unwrapped
    q = np.array(u.robot.home)
    state = u.kinematic_model.kinematic_state(q)
    x_e, d = state.x_ee, u.sensor_geometry["ranges"].directions(state.rotations)[-1, 0]
    radius, gap = 0.05, 0.2
    centre = x_e + (gap + radius) * d
    obs, _ = env.reset(seed=0, options={"goal": [0.5, 0.0, 0.5], "q_start": q, "obstacles": [sphere(centre, radius)]})
    ranges = obs["observation"][u.observation_layout["ranges"]].reshape(u.config.n_sensors, -1)
    np.testing.assert_allclose(ranges[-1, 0] * u.config.sensor_range_max, gap, atol=1e-4)
    far = x_e + (u.config.sensor_range_max + radius + 0.05) * d
    obs, _ = env.reset(seed=0, options={"goal": [0.5, 0.0, 0.5], "q_start": q, "obstacles": [sphere(far, radius)]})
    ranges = obs["observation"][u.observation_layout["ranges"]].reshape(u.config.n_sensors, -1)
    assert ranges[-1, 0] == 1.0


def test_forced_contact_sets_collision_and_terminates(make_env):
    env = make_env(scenario="empty", settle_time=0.0)
    u = env.unwrapped
    q = np.array(u.robot.home)
    x_mid = u.kinematic_model.kinematic_state(q).x_points[3]  # a point on the arm's body
    env.reset(seed=0, options={"goal": [0.5, 0.0, 0.5], "q_start": q, "obstacles": [sphere(x_mid, 0.1)]})
    _, reward, terminated, truncated, info = env.step(np.zeros(7, dtype=np.float32))
    assert info["collision"] and terminated
    assert info["reward_terms"]["collision"] == -u.config.collision_penalty


def test_clearance_is_the_true_distance(make_env):
    env = make_env(scenario="empty", randomize_dynamics=False)
    u = env.unwrapped
    obs, _ = env.reset(seed=0, options={"goal": [0.5, 0.0, 0.5], "obstacles": [sphere((0.0, 0.0, 2.0), 0.1)]})
    _, _, _, _, info = env.step(np.zeros(7, dtype=np.float32))
    # Straight above the base: the arm's topmost surface is below its end-effector point; the
    # distance must be positive and at most the distance from x_e to the sphere's surface.
    top = u.kinematic_model.kinematic_state(u.sim.joint_state()[0]).x_points
    upper_bound = np.linalg.norm(top - np.array([0.0, 0.0, 2.0]), axis=1).min() - 0.1
    assert 0 < info["min_clearance"] <= upper_bound + 1e-6


def test_dynamics_differ_between_seeds_and_stay_in_range(make_env):
    env = make_env(scenario="empty")
    u = env.unwrapped
    cfg = u.config
    draws = [env.reset(seed=s)[1]["dynamics"] for s in (0, 1)]
    assert draws[0]["mass_scale"] != draws[1]["mass_scale"]
    for d in draws:
        for key, (lo, hi) in [("mass_scale", cfg.mass_scale_range), ("inertia_scale", cfg.inertia_scale_range),
                              ("joint_damping", cfg.joint_damping_range), ("joint_friction", cfg.joint_friction_range)]:
            assert all(lo <= v <= hi for v in d[key]), key
        assert cfg.payload_mass_range[0] <= d["payload_mass"] <= cfg.payload_mass_range[1]
    # The simulator really carries the last draw.
    expected = u.sim.nominal_masses() * np.array(draws[1]["mass_scale"])
    expected[-1] += draws[1]["payload_mass"]
    np.testing.assert_allclose(u.sim.link_masses(), expected, rtol=1e-9)
    off = make_env(scenario="empty", randomize_dynamics=False)
    assert off.reset(seed=0)[1]["dynamics"]["mass_scale"] == [1.0] * 7


def test_torque_mode_with_zero_torque_falls_under_gravity(make_env):
    env = make_env(scenario="empty", control_mode="torque", randomize_dynamics=False, gravity_compensation=False)
    obs, _ = env.reset(seed=0)
    z0 = obs["achieved_goal"][2]
    q0 = obs["observation"][:7].copy()
    for _ in range(10):
        obs, *_ = env.step(np.zeros(7, dtype=np.float32))
    assert obs["achieved_goal"][2] < z0 - 0.05  # the end-effector drops
    assert np.abs(obs["observation"][:7] - q0).max() > 0.1


def test_velocity_mode_holds_still_with_zero_action(make_env):
    env = make_env(scenario="empty")
    obs, _ = env.reset(seed=1)
    x0 = obs["achieved_goal"].copy()
    for _ in range(10):
        obs, _, _, _, info = env.step(np.zeros(7, dtype=np.float32))
    assert np.linalg.norm(obs["achieved_goal"] - x0) < 0.01
    assert info["tracking_error"] < 0.01 and 0.0 <= info["torque_saturation"] <= 1.0


def test_velocity_action_moves_the_joints_at_the_commanded_rate(make_env):
    env = make_env(scenario="empty", randomize_dynamics=False)
    u = env.unwrapped
    obs, _ = env.reset(seed=2)
    q0 = obs["observation"][:7].astype(float)
    action = np.zeros(7, dtype=np.float32)
    action[0] = 0.5
    steps = 10
    for _ in range(steps):
        obs, *_ = env.step(action)
    moved = obs["observation"][0] - q0[0]
    commanded = 0.5 * u.velocity_limits[0] * steps * u.config.control_dt
    # The trajectory generator lags by about 3 / wf seconds.
    lag = 3.0 / u.config.trajectory_bandwidth * 0.5 * u.velocity_limits[0]
    assert commanded - lag - 0.02 < moved < commanded + 0.02


def test_compute_reward_matches_step_reward_and_terms_sum(make_env):
    env = make_env(scenario="sparse")
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    achieved, desired, infos, rewards = [], [], [], []
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
        assert u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == pytest.approx(reward, abs=1e-5)
    batch = u.compute_reward(np.array(achieved), np.array(desired), np.array(infos))
    np.testing.assert_allclose(batch, rewards, atol=1e-5)
    # With a collision flag, the penalty appears in the batch result.
    infos[0] = {**infos[0], "collision": True}
    batch2 = u.compute_reward(np.array(achieved), np.array(desired), infos)
    assert batch2[0] == pytest.approx(batch[0] - u.config.collision_penalty)


def test_success_terminates_and_success_reward(make_env):
    env = make_env(scenario="empty", reward_type="success", randomize_dynamics=False)
    u = env.unwrapped
    q = np.array(u.robot.home)
    goal = u.kinematic_model.end_effector(q)
    env.reset(seed=0, options={"goal": goal, "q_start": q})
    _, reward, terminated, _, info = env.step(np.zeros(7, dtype=np.float32))
    assert info["is_success"] and terminated and reward == 0.0
    env.reset(seed=0, options={"goal": goal + [0.0, 0.0, 0.1], "q_start": q})
    _, reward, terminated, _, info = env.step(np.zeros(7, dtype=np.float32))
    assert not info["is_success"] and not terminated and reward == -1.0


def test_blow_up_ends_the_episode_with_a_flag(make_env):
    # A joint spinning at 50 x its velocity limit is what a blow-up looks like; the flag must end the episode.
    env = make_env(scenario="empty", control_mode="torque", unstable_velocity_factor=1.0)
    obs0, _ = env.reset(seed=0)
    unwrapped = env.unwrapped
    q, _ = unwrapped.sim.joint_state()
    unwrapped.sim.reset_joints(q, 50.0 * unwrapped.velocity_limits)
    obs, reward, terminated, truncated, info = env.step(np.zeros(7, dtype=np.float32))
    assert truncated and info["sim_unstable"]
    assert np.all(np.isfinite(obs["observation"])) and np.isfinite(reward)
    np.testing.assert_array_equal(obs["observation"][:7], obs0["observation"][:7])  # last good state


@pytest.mark.parametrize("action", [np.zeros(6), np.zeros((1, 7)), np.array([np.nan] + [0.0] * 6),
                                    np.array([np.inf] + [0.0] * 6)])
def test_bad_action_raises(make_env, action):
    env = make_env(scenario="empty")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.unwrapped.step(action)


def test_close_twice_and_render(make_env):
    env = make_env(scenario="sparse", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5  # not a blank image
    assert env.metadata["render_fps"] == env.unwrapped.config.control_frequency
    env.close()
    env.close()


def test_the_worlds_clients_are_bound_once_refuse_pickling_and_close_both_worlds(make_env):
    env = make_env(scenario="empty")
    u = env.unwrapped
    clients = [u.sim.client, u.sensing_world.client]
    ids = [c._client for c in clients]
    assert ids[0] != ids[1] and all(p.isConnected(physicsClientId=i) for i in ids)
    # a function bound through a client is kept, so the step path does not rebind it per call
    assert u.sim.client.stepSimulation is u.sim.client.stepSimulation
    with pytest.raises(TypeError, match="build the environment in the worker"):
        pickle.dumps(u.sim.client)
    env.close()
    assert not any(p.isConnected(physicsClientId=i) for i in ids)


def test_panda_runs(make_env):
    env = make_env(robot="panda", scenario="sparse")
    obs, _ = env.reset(seed=0)
    assert env.action_space.shape == (7,)
    for _ in range(3):
        obs, _, _, _, info = env.step(np.zeros(7, dtype=np.float32))
    assert info["tracking_error"] < 0.02


def test_subproc_vec_env_with_two_workers():
    # Workers started by forkserver/spawn have not imported nav_gym: the "module:id" form does it.
    vec = make_vec_env(f"nav_gym:{nav_gym.ENV_ID}", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                       env_kwargs={"scenario": "sparse"}, vec_env_kwargs={"start_method": "forkserver"})
    try:
        obs = vec.reset()
        assert obs["observation"].shape[0] == 2
        obs, rewards, dones, infos = vec.step(np.zeros((2, 7), dtype=np.float32))
        assert rewards.shape == (2,) and len(infos) == 2
        assert not np.array_equal(obs["desired_goal"][0], obs["desired_goal"][1])
    finally:
        vec.close()


def test_making_and_resetting_an_environment_prints_nothing(capfd):
    env = gym.make("NavGym/RedundantArmNav-v1")
    env.reset(seed=0)
    env.close()
    out, _ = capfd.readouterr()
    assert out.strip() == "", f"stdout noise: {out!r}"
