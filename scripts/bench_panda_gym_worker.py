"""The worker of ``scripts/bench_panda_gym.py``: one environment, stepped on request (stdlib, gymnasium and numpy
only, so it runs in panda-gym's own virtual environment too).

Its first stdin line is a JSON job (``kind``: nav_gym or panda_gym, ``env_id``, ``env``: NavGym's
settings, already typed); then each line is a number of steps to take with uniformly random
actions, answered by a line "RESULT wall cpu" (seconds spent in ``step``), until "quit".
"""

from __future__ import annotations

import json
import sys
import time


def worker() -> None:
    """Runs one environment, as its first stdin line (JSON: kind, env_id, env) says; then reads a step count
    per line from stdin and answers "RESULT wall cpu" seconds. Runs in panda-gym's venv too: stdlib only here."""
    import gymnasium as gym
    import numpy as np

    job = json.loads(sys.stdin.readline())
    if job["kind"] == "nav_gym":
        import nav_gym  # noqa: F401  (registers the ids)

        env = gym.make(job["env_id"], **job["env"])
    else:
        import panda_gym  # noqa: F401

        env = gym.make("PandaReach-v3")
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    env.reset(seed=0)
    for line in sys.stdin:
        if line.strip() == "quit":
            break
        wall = cpu = 0.0
        for _ in range(int(line)):
            action = rng.uniform(low, high).astype(env.action_space.dtype)
            t0, c0 = time.perf_counter(), time.process_time()
            _, _, terminated, truncated, _ = env.step(action)
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
            if terminated or truncated:
                env.reset()
        print(f"RESULT {wall} {cpu}", flush=True)
    env.close()


if __name__ == "__main__":
    if sys.argv[1:]:  # it takes no arguments: its job comes on stdin
        print(f"usage: python scripts/bench_panda_gym_worker.py < job\n\n{__doc__}")
        sys.exit(0 if sys.argv[1:] in (["-h"], ["--help"]) else 2)
    worker()
