"""Oracle demonstrations for the set-point residuals (agents.rl.demonstrations) and the guidance they follow
(baselines.oracle.guidance): the action sets the carrot as the sub-goal, the transitions enter the buffer in order,
and a run with --oracle-demonstrations starts from them."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

import nav_gym  # noqa: F401  (registers the env ids)
from agents.rl.batch_shares import BatchShareBuffer
from agents.rl.demonstrations import (DEMONSTRATION_GUIDANCE, DEMONSTRATION_SEED, Demonstrations,
                                      add_to_replay_buffer, collect_demonstrations, setpoint_action)
from agents.rl.loading import make_env_id
from agents.rl.residual_family import FAMILY_SETPOINT
from agents.rl.setpoint import SetpointResidualWrapper, SetpointSettings, offset, subgoal
from baselines.oracle import INSTALL_HINT, have_ompl

REPO = Path(__file__).resolve().parents[1]
needs_ompl = pytest.mark.skipif(not have_ompl(), reason=f"OMPL is missing: {INSTALL_HINT}")


def _subgoal_of(action, x_e, goal, settings):
    obs = {"desired_goal": goal, "achieved_goal": x_e}
    return subgoal(obs, offset(action[:3], settings.max_offset), settings.radius, -10 * np.ones(3), 10 * np.ones(3))


@pytest.mark.parametrize("family", ["setpoint", "setpoint_range"])
def test_the_demonstrators_action_sets_the_carrot_as_the_subgoal_or_the_nearest_point_of_the_reach(family):
    settings = FAMILY_SETPOINT[family]
    goal = np.array([0.5, 0.0, 0.5])
    rng = np.random.default_rng(0)
    for _ in range(50):
        x_e = goal + rng.normal(0.0, 0.6, 3)
        target = goal + rng.normal(0.0, 0.4, 3)
        a = setpoint_action(target, x_e, goal, settings)
        assert a.shape == (settings.action_dim,) and np.linalg.norm(a[:3]) <= 1 + 1e-12
        reach = min(1.0, np.linalg.norm(x_e - goal) / settings.radius) * settings.max_offset
        sub = _subgoal_of(a, x_e, goal, settings)
        if np.linalg.norm(target - goal) <= reach:
            np.testing.assert_allclose(sub, target, atol=1e-6)  # within reach: exactly the carrot
        else:  # the point of the reach towards it
            np.testing.assert_allclose(sub - goal, (target - goal) / np.linalg.norm(target - goal) * reach, atol=1e-6)
    if family == "setpoint_range":
        assert setpoint_action(goal + 0.1, goal + 1.0, goal, settings)[3] == 1.0  # the shortest sensing range
    np.testing.assert_array_equal(setpoint_action(goal + 0.1, goal, goal, settings)[:3], np.zeros(3))  # at x*: no offset


def test_demonstrations_enter_the_buffer_in_order_with_their_ends_and_time_limits():
    space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    buffer = ReplayBuffer(20, space, spaces.Box(-1.0, 1.0, (3,), np.float32), n_envs=1, handle_timeout_termination=True)
    n = 5
    demos = Demonstrations(observations=np.arange(2 * n, dtype=np.float32).reshape(n, 2) / 10,
                           next_observations=np.arange(2, 2 * n + 2, dtype=np.float32).reshape(n, 2) / 10,
                           actions=np.full((n, 3), 0.5, np.float32), rewards=np.arange(n, dtype=np.float32),
                           terminated=np.array([0, 0, 1, 0, 0], bool), truncated=np.array([0, 0, 0, 0, 1], bool),
                           episodes=2, unplanned=0, successes=1)
    add_to_replay_buffer(buffer, demos)
    assert buffer.pos == n
    np.testing.assert_array_equal(buffer.observations[:n, 0], demos.observations)
    np.testing.assert_array_equal(buffer.next_observations[:n, 0], demos.next_observations)
    np.testing.assert_array_equal(buffer.rewards[:n, 0], demos.rewards)
    np.testing.assert_array_equal(buffer.dones[:n, 0], [0, 0, 1, 0, 1])
    np.testing.assert_array_equal(buffer.timeouts[:n, 0], [0, 0, 0, 0, 1])  # a time limit is bootstrapped
    two = ReplayBuffer(20, space, spaces.Box(-1.0, 1.0, (3,), np.float32), n_envs=2)
    with pytest.raises(ValueError, match="one training env, got n_envs=2"):
        add_to_replay_buffer(two, demos)
    small = ReplayBuffer(7, space, spaces.Box(-1.0, 1.0, (3,), np.float32), n_envs=1)
    add_to_replay_buffer(small, demos)
    with pytest.raises(ValueError, match="holds 2 more rows, fewer than the 5 demonstration transitions"):
        add_to_replay_buffer(small, demos)  # they would overwrite the first ones
    shares = BatchShareBuffer(20, space, spaces.Box(-1.0, 1.0, (3,), np.float32), n_steps=1, demonstration_share=0.5)
    shares.add(demos.observations[:1], demos.next_observations[:1], np.zeros((1, 3), np.float32), np.zeros(1),
               np.array([True]), [{}])
    add_to_replay_buffer(shares, demos)  # after one row of the run's own: rows 1-5 are marked, no other
    np.testing.assert_array_equal(np.flatnonzero(shares.demonstration), np.arange(1, 6))


@needs_ompl
def test_the_guidance_carrot_runs_ahead_along_the_oracles_path_and_ends_at_the_goal():
    from baselines.oracle.guidance import GuidanceSettings, OracleGuidance

    env = gym.make(make_env_id(), scenario="cluttered")
    guidance = OracleGuidance.from_env(env, GuidanceSettings(lookahead=4))
    try:
        observation, _ = env.reset(seed=DEMONSTRATION_SEED)
        assert guidance.start_episode(env, observation)
        waypoints = guidance.waypoints
        np.testing.assert_array_equal(waypoints[-1], np.asarray(observation["desired_goal"], np.float64))
        assert np.all(np.linalg.norm(np.diff(waypoints, axis=0), axis=1) <= 0.05 + 1e-9)
        np.testing.assert_array_equal(guidance.carrot(waypoints[0]), waypoints[4])  # nearest is 0, 4 ahead
        np.testing.assert_array_equal(guidance.carrot(waypoints[6]), waypoints[10])
        np.testing.assert_array_equal(guidance.carrot(waypoints[0]), waypoints[10])  # progress never goes back
        assert np.array_equal(guidance.carrot(waypoints[-1]), waypoints[-1]) or len(waypoints) > 16  # window of 10
    finally:
        guidance.close()
        env.close()


@needs_ompl
def test_collected_demonstrations_replay_to_the_same_rewards_through_the_learners_wrapper():
    from baselines.oracle.guidance import OracleGuidance

    env = SetpointResidualWrapper(gym.make(make_env_id(), scenario="sparse"), SetpointSettings(), gamma=0.99)
    guidance = OracleGuidance.from_env(env, DEMONSTRATION_GUIDANCE["setpoint"])
    try:
        demos = collect_demonstrations(env, guidance, 2)
        assert demos.episodes + demos.unplanned == 2 and len(demos) > 0
        ends = np.flatnonzero(demos.terminated | demos.truncated)
        assert len(ends) == demos.episodes and ends[-1] == len(demos) - 1
        np.testing.assert_array_equal(demos.observations[1:ends[0] + 1], demos.next_observations[:ends[0]])  # chained
        # the first episode's actions, played again from its seed, give the same rewards (determinism)
        env.reset(seed=DEMONSTRATION_SEED)
        rewards = [env.step(demos.actions[t].astype(np.float64))[1] for t in range(ends[0] + 1)]
        np.testing.assert_allclose(rewards, demos.rewards[:ends[0] + 1], rtol=1e-6)
    finally:
        guidance.close()
        env.close()


@needs_ompl
def test_a_run_with_oracle_demonstrations_starts_from_them(tmp_path):
    run = tmp_path / "run"
    result = subprocess.run([sys.executable, str(REPO / "train.py"), "--residual-family", "setpoint", "--scenario",
                             "sparse", "--oracle-demonstrations", "2", "--demonstration-batch-share", "0.5",
                             "--total-timesteps", "300", "--eval-freq", "0",
                             "--select-episodes", "0", "--out-dir", str(run), "--no-progress-bar", "--no-tensorboard",
                             "--verbose", "0", "--checkpoint-freq", "0"], capture_output=True, text=True, cwd=REPO,
                            timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    record = json.loads((run / "config.json").read_text())["demonstrations"]
    assert record["episodes"] == 2 and record["first_seed"] == DEMONSTRATION_SEED and record["transitions"] > 0
    with open(run / "replay_buffer.pkl", "rb") as f:
        buffer = pickle.load(f)
    # the demonstrations, then the run's own 60 decisions, in a buffer sized for both: it has just filled (none was
    # overwritten), where a buffer of the run's 60 alone would have overwritten them
    assert buffer.buffer_size == record["transitions"] + 300 // 5 and buffer.full and buffer.pos == 0
    assert isinstance(buffer, BatchShareBuffer) and buffer.demonstration_share == 0.5  # half of every batch from them
    np.testing.assert_array_equal(np.flatnonzero(buffer.demonstration), np.arange(record["transitions"]))
    assert f"{record['transitions']} transitions in the replay buffer" in result.stdout


@pytest.mark.parametrize("argv, message", [
    (["--oracle-demonstrations", "5"], "applies to the setpoint and setpoint_range families"),
    (["--residual-family", "setpoint", "--oracle-demonstrations", "5", "--n-envs", "2"], "--n-envs 1"),
    (["--residual-family", "setpoint", "--oracle-demonstrations", "1001"], "--oracle-demonstrations must be"),
    (["--residual-family", "setpoint", "--oracle-demonstrations", "5", "--seed", "45000"], "--seed must be < 45000"),
    (["--no-residual", "--oracle-demonstrations", "5"], "apply to residual runs only"),
    (["--residual-family", "setpoint", "--demonstration-batch-share", "0.5"], "needs --oracle-demonstrations > 0"),
    (["--residual-family", "setpoint", "--oracle-demonstrations", "5", "--demonstration-batch-share", "1.5"],
     "demonstration_batch_share must be"),
    (["--no-residual", "--demonstration-batch-share", "0.5"], "apply to residual runs only"),
])
def test_oracle_demonstration_options_are_checked_at_the_command_line(argv, message):
    from agents.training.run import _hyperparameters, _validate
    from agents.training.settings import parse_argv
    from nav_gym.cli.settings import CommandError

    args = parse_argv(argv)
    with pytest.raises(CommandError, match=message):  # both run before anything is built
        _validate(args)
        _hyperparameters(args)


def test_the_demonstration_method_is_its_own_study_method_with_its_option():
    from agents.study.config import StudyConfig, plan

    config = StudyConfig(settings=("cluttered",), methods=("residual_sac_setpoint", "residual_sac_setpoint_demos"),
                         seeds=(0,), timesteps=1000)
    runs = {task.method: task.spec["train"] for task in plan(config) if task.seed is not None}
    assert runs["residual_sac_setpoint_demos"]["oracle_demonstrations"] == 50
    assert runs["residual_sac_setpoint"]["oracle_demonstrations"] == 0
    assert {k: v for k, v in runs["residual_sac_setpoint_demos"].items() if k != "oracle_demonstrations"} == \
        {k: v for k, v in runs["residual_sac_setpoint"].items() if k != "oracle_demonstrations"}
