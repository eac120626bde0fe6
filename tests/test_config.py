"""Every invalid setting raises ValueError naming the parameter."""

import gymnasium as gym
import numpy as np
import pytest

import nav_gym
from nav_gym.envs.config import EnvConfig

BAD = [
    ({"robot": "ur5"}, "robot"),
    ({"scenario": "maze"}, "scenario"),
    ({"control_mode": "position"}, "control_mode"),
    ({"inner_loop": "mpc"}, "inner_loop"),
    ({"reward_type": "shaped"}, "reward_type"),
    ({"n_sensors": 0}, "n_sensors"),
    ({"rays_per_sensor": 0}, "rays_per_sensor"),
    ({"n_sensors": 2.5}, "n_sensors"),
    ({"sensor_range_min": 0.4, "sensor_range_max": 0.3}, "sensor_range_min"),
    ({"sensor_range_min": -0.1}, "sensor_range_min"),
    ({"workspace_radius": 0.2}, "workspace_radius"),
    ({"workspace_center": (0, 0)}, "workspace_center"),
    ({"control_frequency": 0.0}, "control_frequency"),
    ({"physics_frequency": -1.0}, "physics_frequency"),
    ({"physics_frequency": 1010.0}, "physics_frequency"),
    ({"control_frequency": float("nan")}, "control_frequency"),
    ({"mass_scale_range": (1.2, 0.8)}, "mass_scale_range"),
    ({"mass_scale_range": (-1.0, 0.8)}, "mass_scale_range"),
    ({"joint_damping_range": (0.5,)}, "joint_damping_range"),
    ({"payload_mass_range": (-0.1, 0.2)}, "payload_mass_range"),
    ({"sensor_noise_std": -0.01}, "sensor_noise_std"),
    ({"sensor_dropout": 1.0}, "sensor_dropout"),
    ({"goal_tolerance": 0.0}, "goal_tolerance"),
    ({"trajectory_bandwidth": 0.0}, "trajectory_bandwidth"),
    ({"trajectory_eps": -1e-3}, "trajectory_eps"),
    ({"collision_penalty": -1.0}, "collision_penalty"),
]


@pytest.mark.parametrize("kwargs, field", BAD, ids=[b[1] + str(i) for i, b in enumerate(BAD)])
def test_bad_setting_names_the_parameter(kwargs, field):
    with pytest.raises(ValueError, match=field):
        EnvConfig(**kwargs)


def test_bad_setting_through_gym_make():
    with pytest.raises(ValueError, match="scenario"):
        gym.make(nav_gym.ENV_ID, scenario="maze")
    with pytest.raises(ValueError, match="render_mode"), pytest.warns(UserWarning):
        gym.make(nav_gym.ENV_ID, render_mode="ascii")


def test_a_renamed_value_is_an_error_naming_its_new_name():
    # "sparse" was both a scenario and a reward type; the reward type is now "success".
    with pytest.raises(ValueError, match="reward_type='sparse' is now reward_type='success'"):
        EnvConfig(reward_type="sparse")
    assert EnvConfig(reward_type="success").reward_type == "success"
    assert EnvConfig(scenario="sparse").scenario == "sparse"


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError):
        EnvConfig(n_sensor=3)


def test_defaults_are_valid_and_rates_divide():
    cfg = EnvConfig()
    assert cfg.substeps * cfg.physics_dt == pytest.approx(cfg.control_dt)
    assert cfg.physics_frequency >= 500 and cfg.control_frequency == 25
    assert cfg.n_sensors * cfg.rays_per_sensor >= 100
    assert np.isfinite(cfg.goal_tolerance)
