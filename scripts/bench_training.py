"""Measure the env-step throughput of the default residual SAC learner, alone and as two seeds side by side.

One run builds the default residual SAC (agents/training/sb3.py: flat observation, 3-step returns, (256, 256)
networks, batch 256, one gradient step per ``train_freq`` = 2 env steps, one torch thread) on the
residual-wrapped env and times two phases: the reference warm-up (no gradient steps: the env,
the reference and SB3's collection) and ``--steps`` env steps of learning (actor and critics).
``--processes 1 2`` times one run alone, then two runs at once in two processes (two seeds on two
cores), and prints env steps/s per run and in total.

    python scripts/bench_training.py                              # 1 and 2 processes, the defaults
    python scripts/bench_training.py --processes 2 --train-freq 1  # what one update per env step costs
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import time

import tyro


@dataclasses.dataclass
class Args:
    """Time the default residual SAC learner on the current env id (nav_gym.ENV_ID)."""

    processes: tuple[int, ...] = (1, 2)
    """Numbers of runs to time side by side, one process each."""
    warmup: int = 1000
    """Env steps of the warm-up phase (reference data, no gradient steps)."""
    steps: int = 3000
    """Env steps of the learning phase (after the warm-up; the critic burn-in is skipped here)."""
    scenario: str = "cluttered"
    """Scenario."""
    train_freq: int | None = None
    """Override env steps per gradient step (default: the SAC default)."""
    batch_size: int | None = None
    """Override the minibatch size."""
    net_arch: tuple[int, ...] | None = None
    """Override the hidden layers."""
    torch_threads: int = 1
    """torch.set_num_threads (train.py's default)."""


def _one_run(args: Args, seed: int, queue: multiprocessing.Queue) -> None:
    import torch
    from stable_baselines3.common.env_util import make_vec_env

    import functools

    from agents.rl.loading import make_env_id
    from agents.training.sb3 import SACHyperparameters, learner_env, make_model

    torch.set_num_threads(args.torch_threads)
    overrides = {k: v for k, v in (("train_freq", args.train_freq), ("batch_size", args.batch_size),
                                    ("net_arch", args.net_arch)) if v is not None}
    hp = SACHyperparameters(learning_starts=args.warmup, critic_burn_in_until=args.warmup,
                            buffer_size=args.warmup + args.steps + 10, **overrides)
    wrapper = functools.partial(learner_env, residual=True, scale=0.5, observation=hp.observation)
    venv = make_vec_env(make_env_id(), n_envs=1, seed=seed, env_kwargs={"scenario": args.scenario},
                        wrapper_class=wrapper)
    model = make_model("sac", venv, hp, residual=True, seed=seed)
    t0 = time.perf_counter()
    model.learn(args.warmup)
    t1 = time.perf_counter()
    model.learn(args.steps, reset_num_timesteps=False)
    t2 = time.perf_counter()
    venv.close()
    queue.put((args.warmup / (t1 - t0), args.steps / (t2 - t1), hp))


def main(args: Args) -> None:
    context = multiprocessing.get_context("spawn")
    print(f"residual SAC on {args.scenario}: warm-up {args.warmup} steps, learning {args.steps} steps")
    for n in args.processes:
        queue = context.Queue()
        workers = [context.Process(target=_one_run, args=(args, seed, queue)) for seed in range(n)]
        for w in workers:
            w.start()
        results = [queue.get() for _ in workers]
        for w in workers:
            w.join()
        hp = results[0][2]
        warm = [r[0] for r in results]
        learn = [r[1] for r in results]
        print(f"{n} process(es): warm-up {min(warm):.0f}-{max(warm):.0f} env steps/s per run; learning "
              f"{min(learn):.0f}-{max(learn):.0f} env steps/s per run, {sum(learn):.0f} in total "
              f"(net {list(hp.net_arch)}, batch {hp.batch_size}, one gradient step per {hp.train_freq} env steps, "
              f"{args.torch_threads} torch thread(s))", flush=True)


if __name__ == "__main__":
    main(tyro.cli(Args))
