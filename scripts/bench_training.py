"""Measure the env-step throughput of SB3 SAC training on nav_gym with 1 and 2 envs.

For each number of envs, one SAC model (agents/sb3.py defaults: HER, VecNormalize, (256, 256)
networks, batch 256, one gradient step per env step) is built on the residual-wrapped env and
timed in two phases: the first ``--learning-starts`` steps (random residuals, no gradient
steps: the cost of the env + reference + SB3's collection) and then ``--steps`` steps of
training. Prints env steps/s of both phases and the wall time (construction included).

    PYTHONPATH=. python scripts/bench_training.py                       # 1 and 2 envs
    PYTHONPATH=. python scripts/bench_training.py --n-envs 2 --steps 2000 --scenario cluttered
"""

from __future__ import annotations

import dataclasses
import time

import tyro


@dataclasses.dataclass
class Args:
    """Time SAC training on NavGym/RedundantArmNav-v0."""

    n_envs: tuple[int, ...] = (1, 2)
    """Numbers of envs to time (SubprocVecEnv when > 1)."""
    steps: int = 600
    """Env steps of the training phase (after learning starts)."""
    learning_starts: int = 300
    """Env steps of the collection phase (random actions, no gradient steps); >= n_envs * max_episode_steps for HER."""
    max_episode_steps: int = 50
    """Episode length (control steps)."""
    scenario: str = "sparse"
    """Scenario."""
    residual: bool = True
    """Residual wrapper (the reference runs at every step) or pure RL."""
    batch_size: int = 256
    """Minibatch size (the SAC default)."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layers (the SAC default)."""
    buffer_size: int = 20_000
    """Replay buffer size (small: only memory depends on it)."""
    torch_threads: int = 1
    """torch.set_num_threads (train.py's default)."""
    seed: int = 0
    """Seed."""


def main(args: Args) -> None:
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from agents.loading import make_env_id
    from agents.residual import ResidualActionWrapper
    from agents.sb3 import SACHyperparameters, make_model, make_vec_normalize

    torch.set_num_threads(args.torch_threads)
    rows = []
    for n_envs in args.n_envs:
        start = time.perf_counter()
        learning_starts = max(args.learning_starts, n_envs * args.max_episode_steps)
        hp = SACHyperparameters(learning_starts=learning_starts, batch_size=args.batch_size,
                                net_arch=tuple(args.net_arch), buffer_size=args.buffer_size)
        wrapper = dict(wrapper_class=ResidualActionWrapper, wrapper_kwargs={"scale": 0.5}) if args.residual else {}
        venv = make_vec_env(make_env_id(), n_envs=n_envs, seed=args.seed,
                            env_kwargs={"scenario": args.scenario, "max_episode_steps": args.max_episode_steps},
                            vec_env_cls=SubprocVecEnv if n_envs > 1 else DummyVecEnv, **wrapper)
        venv = make_vec_normalize(venv, normalize_reward=False, gamma=hp.gamma)
        model = make_model("sac", venv, hp, residual=args.residual, seed=args.seed)
        t0 = time.perf_counter()
        model.learn(learning_starts)
        t1 = time.perf_counter()
        done_before = model.num_timesteps
        model.learn(args.steps, reset_num_timesteps=False)
        t2 = time.perf_counter()
        venv.close()
        collect_rate = done_before / (t1 - t0)
        train_rate = (model.num_timesteps - done_before) / (t2 - t1)
        rows.append((n_envs, done_before, collect_rate, model.num_timesteps - done_before, train_rate,
                     time.perf_counter() - start))
        print(f"n_envs={n_envs}: collection {collect_rate:.1f} steps/s, training {train_rate:.1f} steps/s", flush=True)

    print()
    print(f"SAC on {args.scenario} ({'residual' if args.residual else 'pure RL'}), net {list(args.net_arch)}, "
          f"batch {args.batch_size}, torch threads {args.torch_threads}")
    print(f"{'n_envs':>6} {'collect steps':>13} {'steps/s':>8} {'train steps':>11} {'steps/s':>8} {'wall s':>7}")
    for n_envs, n_collect, collect_rate, n_train, train_rate, wall in rows:
        print(f"{n_envs:>6} {n_collect:>13} {collect_rate:>8.1f} {n_train:>11} {train_rate:>8.1f} {wall:>7.1f}")


if __name__ == "__main__":
    main(tyro.cli(Args))
