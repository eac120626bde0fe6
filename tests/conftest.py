"""Shared fixtures: small, fast environment settings for tests."""

import gymnasium as gym
import pytest

import nav_gym  # noqa: F401  (registers the ids)


@pytest.fixture
def make_env():
    """Returns a factory for environments that are closed at teardown."""
    envs = []

    def factory(**kwargs):
        kwargs.setdefault("max_episode_steps", 30)
        env = gym.make(nav_gym.ENV_ID, **kwargs)
        envs.append(env)
        return env

    yield factory
    for env in envs:
        env.close()
