"""Measure the env-step throughput of a residual training recipe, alone and as two seeds side by side.

One run builds the learner exactly as ``nav-gym train`` would for ``--train-args`` (default: the
residual defaults; agents/training/run.py builds the hyperparameters, the residual family and the model)
on the residual-wrapped env and times two phases: the reference warm-up (no gradient steps: the env,
the reference and SB3's collection) and ``--steps`` env steps of learning (actor and critics, after
the burn-in). ``--processes 1 2`` times one run alone, then two runs at once in two processes (two
seeds on two cores), and prints env steps/s per run and in total, and what a 1e5-step run costs at
those rates (5e3 warm-up steps, the rest learning; the periodic evaluation comes on top), by wall clock
and by the run's own CPU time (which other processes on a loaded machine do not inflate).

    python scripts/bench_training.py                              # 1 and 2 processes, the defaults
    python scripts/bench_training.py --processes 1 --train-args="--residual-family setpoint"
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import time

import tyro


@dataclasses.dataclass
class Args:
    """Time a residual training recipe on the current env id (nav_gym.ENV_ID)."""

    processes: tuple[int, ...] = (1, 2)
    """Numbers of runs to time side by side, one process each."""
    warmup: int = 1000
    """Env steps of the warm-up phase (reference data, no gradient steps)."""
    steps: int = 3000
    """Env steps of the learning phase (after the warm-up; the critic burn-in is skipped here)."""
    scenario: str = "cluttered"
    """Scenario."""
    train_args: str = ""
    """The recipe: nav-gym train arguments, one string (e.g. --train-args="--actor-l2-weight 1 --critic-layer-norm", with "=" since the value starts with --)."""
    torch_threads: int = 1
    """torch.set_num_threads (train.py's default)."""


def _one_run(args: Args, seed: int, queue: multiprocessing.Queue) -> None:
    import shlex

    import torch

    from agents.training.sb3 import make_model, make_training_venv
    from agents.training.settings import parse_argv
    from agents.training.run import _hyperparameters, learner_hyperparameters, residual_settings

    torch.set_num_threads(args.torch_threads)
    train = parse_argv(["--scenario", args.scenario, "--seed", str(seed), *shlex.split(args.train_args)])
    settings = residual_settings(train)
    k = settings.steps_per_decision
    hp = dataclasses.replace(_hyperparameters(train), learning_starts=args.warmup, critic_burn_in_until=args.warmup,
                             buffer_size=args.warmup + args.steps + 10)
    learner_hp = learner_hyperparameters(hp, k)
    venv = make_training_venv({"scenario": args.scenario, "max_episode_steps": train.max_episode_steps}, 1, seed,
                              residual=True, scale=train.residual_scale, observation=hp.observation,
                              goal_gate_radius=train.goal_gate_radius, family=settings.family,
                              stall_gate=settings.stall_gate, setpoint=settings.setpoint, gamma=hp.gamma)
    model = make_model(train.algo, venv, learner_hp, residual=True, seed=seed)
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(-(-args.warmup // k))
    t1, c1 = time.perf_counter(), time.process_time()
    model.learn(-(-args.steps // k), reset_num_timesteps=False)
    t2, c2 = time.perf_counter(), time.process_time()
    venv.close()
    queue.put((args.warmup / (t1 - t0), args.steps / (t2 - t1), learner_hp, args.warmup / (c1 - c0),
               args.steps / (c2 - c1)))


def main(args: Args) -> None:
    context = multiprocessing.get_context("spawn")
    print(f"residual learner on {args.scenario} ({args.train_args or 'the defaults'}): warm-up {args.warmup} steps, "
          f"learning {args.steps} steps")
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
        warm_cpu = [r[3] for r in results]
        learn_cpu = [r[4] for r in results]
        projected = 5000 / min(warm) + 95_000 / min(learn)
        projected_cpu = 5000 / min(warm_cpu) + 95_000 / min(learn_cpu)
        print(f"{n} process(es): warm-up {min(warm):.0f}-{max(warm):.0f} env steps/s per run; learning "
              f"{min(learn):.0f}-{max(learn):.0f} env steps/s per run, {sum(learn):.0f} in total "
              f"(net {list(hp.net_arch)}, batch {hp.batch_size}, one gradient step per {hp.train_freq} learner "
              f"steps, {args.torch_threads} torch thread(s)); a 1e5-step run: {projected / 60:.1f} min of training "
              f"per run at these rates; per CPU second of a run: warm-up {min(warm_cpu):.0f}, learning "
              f"{min(learn_cpu):.0f} env steps, so a 1e5-step run needs {projected_cpu / 60:.1f} min of one core "
              "(the figure a loaded machine does not inflate)", flush=True)


if __name__ == "__main__":
    main(tyro.cli(Args))
