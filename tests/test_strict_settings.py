"""Settings are never silently wrong: bools are bools, numeric ranges come from the stability of the
inner loop (checked against the physics here), reset options are checked, a closed env says so."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import nav_gym
from nav_gym import cli
from nav_gym.control.actuation import PDController
from nav_gym.envs.config import MAX_SETTLE_STEPS, EnvConfig, parse_setting
from nav_gym.sim.obstacles import sphere
from nav_gym.robots import get_robot
from nav_gym.sim.simulation import DynamicsParameters, Simulation
from nav_gym.control.stability import MAX_MARGIN, inner_loop_margin


@pytest.mark.parametrize("field", ["randomize_dynamics", "terminate_on_collision"])
@pytest.mark.parametrize("value", ["False", "false", "True", 0, 1, None])
def test_a_bool_setting_is_a_bool(field, value):
    with pytest.raises(ValueError, match=field):
        gym.make(nav_gym.ENV_ID, **{field: value})


@pytest.mark.parametrize("text, value", [("False", False), ("false", False), ("0", False), ("off", False),
                                         ("True", True), ("true", True), ("1", True), ("YES", True)])
def test_command_line_bools_parse_by_meaning(text, value):
    assert parse_setting("randomize_dynamics", text) is value
    assert cli.parse_env_setting(f"randomize_dynamics={text}") == ("randomize_dynamics", value)
    assert EnvConfig(randomize_dynamics=parse_setting("randomize_dynamics", text)).randomize_dynamics is value


def test_command_line_bool_that_means_nothing_is_refused():
    with pytest.raises(ValueError, match="randomize_dynamics must be true or false"):
        parse_setting("randomize_dynamics", "maybe")
    assert parse_setting("n_sensors", "6") == 6 and parse_setting("workspace_center", "[0, 0, 1]") == (0, 0, 1)


@pytest.mark.parametrize("kwargs, field", [
    ({"n_sensors": True}, "n_sensors"),
    ({"control_frequency": True}, "control_frequency"),
    ({"mass_scale_range": (True, 1.2)}, "mass_scale_range"),
    ({"workspace_center": (0.0, 0.0, False)}, "workspace_center"),
    ({"scenario": ["sparse"]}, "scenario"),
    ({"unstable_velocity_factor": 0.5}, "unstable_velocity_factor"),
    ({"settle_time": MAX_SETTLE_STEPS / EnvConfig().physics_frequency + 1.0}, "settle_time"),
    ({"trajectory_bandwidth": 3200.0}, "trajectory_bandwidth"),
    ({"trajectory_eps": 30.0}, "trajectory_eps"),
    ({"sensor_noise_std": 0.5}, "sensor_noise_std"),
    ({"workspace_radius": 1e39}, "workspace_radius"),
    ({"distance_weight": 1e38}, "distance_weight"),
    ({"success_reward": 3.5e38}, "success_reward"),
])
def test_numbers_outside_their_derived_range_are_refused(kwargs, field):
    with pytest.raises(ValueError, match=field):
        EnvConfig(**kwargs)


def test_the_largest_noise_still_gives_finite_observations(make_env):
    env = make_env(scenario="sparse", sensor_noise_std=0.35)  # the bound itself
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        obs, reward, *_ = env.step(np.zeros(7, dtype=np.float32))
    assert np.all(np.isfinite(obs["observation"])) and np.isfinite(reward)


@pytest.mark.parametrize("kwargs, field", [
    ({"physics_frequency": 500.0}, "physics_frequency"),
    ({"robot": "panda", "physics_frequency": 500.0}, "physics_frequency"),
    ({"inner_loop": "pd", "physics_frequency": 500.0}, "physics_frequency"),
    ({"mass_scale_range": (0.4, 1.2)}, "mass_scale_range"),
    ({"inertia_scale_range": (0.3, 1.2)}, "inertia_scale_range"),
    ({"joint_damping_range": (0.1, 3.0)}, "joint_damping_range"),
])
def test_an_unstable_inner_loop_is_refused_naming_the_setting(kwargs, field):
    """On v0's settings (1 kHz, no armature), where 2 ms and these ranges are outside the bound."""
    from nav_gym.versions import V0_SETTINGS

    with pytest.raises(ValueError, match=field):
        EnvConfig(**{**V0_SETTINGS, **kwargs})


def test_the_stability_bound_only_binds_the_inner_loop_it_concerns():
    EnvConfig()  # the defaults are inside the bound
    EnvConfig(control_mode="torque", physics_frequency=500.0)  # no inner loop in torque mode
    EnvConfig(physics_frequency=500.0, randomize_dynamics=False, joint_damping_range=(0.0, 0.7), armature=0.0,
              joint_friction_model="constraint", robot="panda")  # the nominal Panda at 500 Hz: inside (about 0.83)
    # v1's 500 Hz is inside the bound because of the armature (0.80 for the iiwa at 0.8 x its masses)
    assert inner_loop_margin("kuka_iiwa", "rise", None, 2e-3, 0.8, 0.7, 0.1) <= MAX_MARGIN
    assert inner_loop_margin("kuka_iiwa", "rise", None, 2e-3, 0.8, 0.7, 0.0) > 1.0
    assert inner_loop_margin("kuka_iiwa", "rise", None, 1e-3, 0.8, 0.7) <= MAX_MARGIN


def test_the_derived_bound_separates_stable_from_unstable_physics():
    """PD hold at the near-coaxial pose, nominal dynamics: it diverges just above margin 1 and holds below."""
    robot = get_robot("kuka_iiwa")
    n = robot.n_joints
    q0 = np.array([0.0, 0.1, 0.0, -0.1, 0.0, 0.1, 0.0])
    peaks = {}
    for frequency in (400.0, 500.0):
        margin = inner_loop_margin("kuka_iiwa", "pd", None, 1.0 / frequency, 1.0, 0.0)
        sim = Simulation(robot, 1.0 / frequency)
        try:
            sim.build([])
            sim.apply_dynamics(DynamicsParameters(np.ones(n), np.ones(n), np.zeros(n), np.zeros(n), 0.0))
            sim.reset_joints(q0 + np.random.default_rng(0).normal(0.0, 0.01, n))
            controller = PDController(robot.pd_gains, 1.0 / frequency, robot.torque_limit_array())
            controller.reset(q0, np.zeros(n), q0, np.zeros(n))
            peak = 0.0
            for k in range(int(2 * frequency)):
                q, dq = sim.joint_state()
                sim.step(controller.torque(q, dq, q0, np.zeros(n)))
                if k > frequency:
                    peak = max(peak, float(np.abs(dq).max()))
        finally:
            sim.close()
        peaks[frequency] = (margin, peak)
    (m_low, peak_low), (m_high, peak_high) = peaks[400.0], peaks[500.0]
    assert m_low > 1.0 > m_high
    assert peak_low > 1.0  # rad/s: an oscillation that grew from 10 mrad
    assert peak_high < 1e-4  # held still


# ------------------------------------------------------------------------------------------ reset options
GOAL = [0.5, 0.0, 0.5]


@pytest.mark.parametrize("options, key", [
    ({"gaol": GOAL}, "gaol"),
    ({"goal": GOAL, "seed": 3}, "seed"),
    ({"q_start": np.zeros(7)}, "q_start"),
    ({"obstacles": [sphere((0.5, 0.0, 0.5), 0.1)]}, "obstacles"),
    ({"goal": [0.5, 0.0]}, "goal"),
    ({"goal": [0.5, np.nan, 0.5]}, "goal"),
    ({"goal": "here"}, "goal"),
    ({"goal": GOAL, "q_start": np.zeros(6)}, "q_start"),
    ({"goal": GOAL, "q_start": np.full(7, 3.0)}, "q_start"),
    ({"goal": GOAL, "obstacles": [(0.5, 0.0, 0.5)]}, "obstacles"),
    ({"goal": GOAL, "obstacles": sphere((0.5, 0.0, 0.5), 0.1)}, "obstacles"),
])
def test_unknown_or_inconsistent_reset_options_name_the_key(make_env, options, key):
    env = make_env(scenario="empty")
    with pytest.raises(ValueError, match=key):
        env.reset(seed=0, options=options)


def test_reset_options_that_are_not_a_dict_are_refused_and_empty_ones_sample(make_env):
    env = make_env(scenario="empty")
    with pytest.raises(ValueError, match="options must be a dict"):
        env.reset(seed=0, options=[("goal", GOAL)])
    sampled, _ = env.reset(seed=4, options={})
    again, _ = env.reset(seed=4)
    np.testing.assert_array_equal(sampled["desired_goal"], again["desired_goal"])


def test_a_closed_env_says_it_is_closed(make_env):
    env = make_env(scenario="empty", render_mode="rgb_array")
    env.reset(seed=0)
    env.close()
    for target in (env, env.unwrapped):  # through gym.make's wrappers and bare
        with pytest.raises(RuntimeError, match="the environment is closed"):
            target.step(np.zeros(7, dtype=np.float32))
        with pytest.raises(RuntimeError, match="the environment is closed"):
            target.reset(seed=0)
    with pytest.raises(RuntimeError, match="the environment is closed"):
        env.unwrapped.render()
    env.close()  # still fine twice


def test_train_refuses_a_bool_setting_that_means_nothing(tmp_path, capsys):
    import train

    code = train.main(["--env", "randomize_dynamics=maybe", "--out-dir", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 2 and "randomize_dynamics must be true or false" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()
