"""The reward (nav_gym.envs.reward): v1's progress reward never pays for ending an episode by a collision or a boundary exit.

The claim is checked on the environment's own ``compute_reward``: an episode that ends at step T by
a collision (or a boundary exit) is compared with the same episode holding still from step T-1 to
the time limit, for every T, four discounts and the start distances of every scenario.
"""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import nav_gym
from nav_gym.envs.config import SCENARIOS, EnvConfig
from nav_gym.envs.reward import PREVIOUS_GOAL_KEY, compute_reward
from nav_gym.versions import V0_SETTINGS

GAMMAS = (0.9, 0.95, 0.99, 0.999)
HORIZON = 250  # the id's default max_episode_steps


def _discounted(rewards, gamma):
    return float(sum(r * gamma ** t for t, r in enumerate(rewards)))


def _episode_rewards(config, path, goal, event_step, event):
    """Rewards of an episode whose x_e follows ``path`` (x_e(0) .. x_e(T)); at step ``event_step`` the event
    ("collision", "boundary" or None) happens and, if any, ends the episode."""
    rewards = []
    for t in range(1, len(path)):
        info = {"collision": event == "collision" and t == event_step,
                "boundary_violation": event == "boundary" and t == event_step,
                PREVIOUS_GOAL_KEY: path[t - 1]}
        rewards.append(compute_reward(config, path[t], goal, info))
        if event is not None and t == event_step:
            break
    return rewards


def _approach(start, goal, steps, fraction):
    """x_e moving in a straight line from ``start`` over ``fraction`` of the way to the goal in ``steps`` steps, then still."""
    path = [start + (goal - start) * fraction * min(t / max(steps, 1), 1.0) for t in range(HORIZON + 1)]
    return np.array(path)


def _start_distances():
    """|x_e(0) - x*| of real resets: 4 seeds of every scenario."""
    out = []
    for scenario in SCENARIOS:
        env = gym.make(nav_gym.ENV_ID, scenario=scenario)
        for seed in range(4):
            obs, _ = env.reset(seed=seed)
            out.append(float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])))
        env.close()
    return out


@pytest.mark.parametrize("event", ["collision", "boundary"])
def test_ending_early_never_beats_holding_still(event):
    config = EnvConfig()
    assert config.reward_type == "progress"
    rng = np.random.default_rng(0)
    distances = _start_distances() + [config.max_goal_distance * 0.999]
    assert max(distances[:-1]) < config.max_goal_distance
    checked = 0
    for d0 in distances:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        goal = np.zeros(3)
        start = goal + d0 * direction
        for approach_steps, fraction in ((1, 0.0), (40, 0.6), (200, 0.99)):
            base = _approach(start, goal, approach_steps, fraction)
            for T in (1, 2, 10, 41, 120, 249, HORIZON):
                ending = base[: T + 1].copy()
                ending[T] = goal  # the worst case: the event happens with x_e on the goal (no success in contact)
                early = _episode_rewards(config, ending, goal, T, event)
                still = base[: T + 1].tolist() + [base[T - 1]] * (HORIZON - T)
                still = np.array(still)
                still[T:] = base[T - 1]
                held = _episode_rewards(config, still, goal, None, None)
                assert len(held) == HORIZON and len(early) == T
                for gamma in GAMMAS:
                    assert _discounted(early, gamma) < _discounted(held, gamma), (d0, approach_steps, T, gamma)
                    checked += 1
    assert checked > 500


def test_v0_reward_pays_for_colliding_from_far():
    """The same comparison fails on v0's dense reward (what v1 fixes), so the check above can fail."""
    config = EnvConfig(**V0_SETTINGS)
    goal, start = np.zeros(3), np.array([1.0, 0.0, 0.0])
    path = np.array([start] * (HORIZON + 1))
    early = _episode_rewards(config, path, goal, 1, "collision")
    held = _episode_rewards(config, path, goal, None, None)
    assert _discounted(early, 0.95) > _discounted(held, 0.95)


def test_progress_terms_telescope_over_a_rollout():
    """Summed over an episode, the progress terms are k (d_0 - d_T): a return computed by hand."""
    env = gym.make(nav_gym.ENV_ID, scenario="empty", max_episode_steps=40)
    obs, _ = env.reset(seed=3)
    d0 = float(np.linalg.norm(obs["achieved_goal"].astype(np.float64) - obs["desired_goal"]))
    rng = np.random.default_rng(1)
    progress, total, rewards = 0.0, 0.0, []
    for _ in range(40):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-0.3, 0.3, size=7).astype(np.float32))
        progress += info["reward_terms"]["progress"]
        total += reward
        rewards.append(reward)
        if terminated or truncated:
            break
    dT = float(np.linalg.norm(obs["achieved_goal"].astype(np.float64) - obs["desired_goal"]))
    k = env.unwrapped.config.progress_weight
    assert progress == pytest.approx(k * (d0 - dT), abs=1e-9)
    assert total == pytest.approx(sum(rewards))
    env.close()


def test_compute_reward_relabels_with_the_previous_goal_in_info():
    """A relabelled desired goal gives k (|x_prev - g'| - |x - g'|), from info alone (what HER needs)."""
    config = EnvConfig()
    x_prev, x = np.array([0.5, 0.0, 0.4]), np.array([0.45, 0.05, 0.4])
    infos = [{PREVIOUS_GOAL_KEY: x_prev, "collision": False, "boundary_violation": False}] * 3
    goals = np.array([[0.3, 0.0, 0.4], [0.6, 0.1, 0.5], [0.45, 0.05, 0.4]])
    got = compute_reward(config, np.array([x] * 3), goals, infos)
    want = [config.progress_weight * (np.linalg.norm(x_prev - g) - np.linalg.norm(x - g)) for g in goals]
    want[2] += config.success_reward  # x is on the third goal
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_step_reward_equals_compute_reward_and_ends_on_boundary_exit():
    env = gym.make(nav_gym.ENV_ID, scenario="empty", max_episode_steps=60, workspace_radius=0.8,
                   collision_penalty=30.0, boundary_penalty=40.0, progress_weight=10.0)
    obs, _ = env.reset(seed=0)
    infos, achieved, desired, rewards = [], [], [], []
    ended_on_boundary = False
    for _ in range(60):
        # joint 4 at full speed unfolds the elbow out of the 0.8 m sphere (in about 20 steps)
        obs, reward, terminated, truncated, info = env.step(np.array([0, 0, 0, 1, 0, 0, 0], dtype=np.float32))
        infos.append(info)
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        rewards.append(reward)
        if terminated or truncated:
            ended_on_boundary = info["boundary_violation"] and terminated
            break
    batch = env.unwrapped.compute_reward(np.array(achieved), np.array(desired), infos)
    np.testing.assert_allclose(batch, rewards, atol=1e-9)
    assert ended_on_boundary and len(rewards) < 60
    assert infos[-1]["reward_terms"]["boundary"] == -40.0
    env.close()


@pytest.mark.parametrize("field", ["collision_penalty", "boundary_penalty"])
def test_penalty_that_lets_ending_early_pay_is_refused(field):
    bound = "25" if field == "collision_penalty" else "35"
    with pytest.raises(ValueError, match=f"{field} must be > progress_weight \\* 2 \\* workspace_radius.* = {bound}"):
        EnvConfig(**{field: float(bound)})
    flag = "terminate_on_collision" if field == "collision_penalty" else "terminate_on_boundary"
    EnvConfig(**{field: 25.0, flag: False})  # no episode end, no incentive: allowed
    EnvConfig(reward_type="dense", **{field: 1.0})  # the bound is the progress reward's


def test_v0_keeps_its_reward_and_v1_has_the_new_one():
    v0 = gym.make(nav_gym.ENV_ID_V0)
    v1 = gym.make(nav_gym.ENV_ID_V1)
    try:
        for key, value in V0_SETTINGS.items():
            assert getattr(v0.unwrapped.config, key) == value
        assert dataclasses.replace(v0.unwrapped.config, **{k: getattr(EnvConfig(), k) for k in V0_SETTINGS}) \
            == v1.unwrapped.config
        assert v1.unwrapped.config.reward_type == "progress" and v1.unwrapped.config.terminate_on_boundary
    finally:
        v0.close()
        v1.close()


def test_goal_outside_the_workspace_is_refused():
    env = gym.make(nav_gym.ENV_ID, scenario="empty")
    centre = env.unwrapped.workspace_center
    with pytest.raises(ValueError, match="options\\['goal'\\] must lie inside the workspace sphere"):
        env.reset(seed=0, options={"goal": (centre + np.array([0.0, 0.0, 1.3])).tolist()})
    env.close()
