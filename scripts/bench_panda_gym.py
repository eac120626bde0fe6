"""Benchmark: step throughput of NavGym beside panda-gym 3.0.7's PandaReach-v3, interleaved in one run.

Usage: python scripts/bench_panda_gym.py [--env-id NavGym/RedundantArmNav-v2] [--rounds 20]
       [--steps 250] [--venv DIR] [--env KEY=VALUE] ... (``--help`` lists them)

Both environments run at their default settings and a 25 Hz control rate (PandaReach-v3: 20
PyBullet steps of 2 ms per step), with uniformly random actions, each in its own worker process.
The workers take turns, ``--steps`` steps at a time for ``--rounds`` rounds (the order swapped
every round), so both see the same machine load; only ``step`` is timed (resets excluded). The
script prints steps/s (wall clock and process CPU time) of each and the ratio NavGym / panda-gym,
and the load average it ran under.

panda-gym goes into its own virtual environment (``--venv``, default
``~/.cache/nav_gym/panda-gym-3.0.7``), created with ``pip install panda-gym==3.0.7`` on the first
run; the project's environment never sees it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import tyro

import nav_gym
from nav_gym.cli.settings import EnvSettings, env_settings

PANDA_GYM = "panda-gym==3.0.7"
DEFAULT_VENV = Path.home() / ".cache" / "nav_gym" / "panda-gym-3.0.7"


def ensure_venv(venv: Path) -> Path:
    """Returns the Python of ``venv``, creating it with panda-gym installed if it cannot import panda_gym."""
    python = venv / "bin" / "python"
    if python.exists() and subprocess.run([python, "-c", "import panda_gym"], capture_output=True).returncode == 0:
        return python
    print(f"creating {venv} with {PANDA_GYM} (once)", flush=True)
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([python, "-m", "pip", "install", "-q", PANDA_GYM], check=True)
    return python


@dataclasses.dataclass(frozen=True)
class Args:
    """Step throughput of NavGym beside panda-gym 3.0.7's PandaReach-v3, interleaved in one run."""

    env_id: str = nav_gym.ENV_ID
    """NavGym's env id."""
    rounds: int = 20
    """Rounds of turns."""
    steps: int = 250
    """Steps per worker per round."""
    venv: Path = DEFAULT_VENV
    """Virtual environment of panda-gym (created on the first run)."""
    env: EnvSettings = ()
    """A NavGym setting KEY=VALUE, repeatable (nav_gym.cli.settings.parse_env_setting)."""


def main() -> None:
    args = tyro.cli(Args)
    settings = env_settings(args.env)
    panda_python = ensure_venv(args.venv)
    env = {**os.environ, "PYTHONPATH": str(Path(nav_gym.__file__).resolve().parents[1])}  # this nav_gym
    script = str(Path(__file__).resolve().with_name("bench_panda_gym_worker.py"))
    workers = {
        "nav_gym": subprocess.Popen([sys.executable, script], stdin=subprocess.PIPE,
                                    stdout=subprocess.PIPE, text=True, env=env),
        # The panda-gym worker runs in its own venv, without the project on its path.
        "panda_gym": subprocess.Popen([str(panda_python), script], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True),
    }
    for name, proc in workers.items():
        proc.stdin.write(json.dumps({"kind": name, "env_id": args.env_id, "env": settings}) + "\n")

    def run(name: str, steps: int) -> tuple[float, float]:
        proc = workers[name]
        proc.stdin.write(f"{steps}\n")
        proc.stdin.flush()
        line = proc.stdout.readline()
        while not line.startswith("RESULT "):  # PyBullet prints to stdout too (argv[0]=...)
            if not line:
                raise RuntimeError(f"the {name} worker died")
            line = proc.stdout.readline()
        _, wall, cpu = line.split()
        return float(wall), float(cpu)

    for name in workers:  # warm-up
        run(name, 50)
    totals = {name: [0.0, 0.0] for name in workers}
    load_before = os.getloadavg()[0]
    order = list(workers)
    for _ in range(args.rounds):
        for name in order:
            wall, cpu = run(name, args.steps)
            totals[name][0] += wall
            totals[name][1] += cpu
        order.reverse()
    load_after = os.getloadavg()[0]
    for proc in workers.values():
        proc.stdin.write("quit\n")
        proc.stdin.flush()
        proc.wait()

    steps = args.rounds * args.steps
    rate = {name: (steps / wall, steps / cpu) for name, (wall, cpu) in totals.items()}
    print(f"{steps} steps each, interleaved in {args.rounds} rounds; load average {load_before:.2f} -> {load_after:.2f} "
          f"on {os.cpu_count()} cores")
    print(f"{'env':36s} {'steps/s (wall)':>15s} {'steps/s (CPU)':>15s}")
    print(f"{args.env_id + ' ' + ' '.join(args.env):36s} {rate['nav_gym'][0]:15.1f} {rate['nav_gym'][1]:15.1f}")
    print(f"{'panda-gym 3.0.7 PandaReach-v3':36s} {rate['panda_gym'][0]:15.1f} {rate['panda_gym'][1]:15.1f}")
    print(f"ratio NavGym / panda-gym: {rate['nav_gym'][0] / rate['panda_gym'][0]:.2f} (wall), "
          f"{rate['nav_gym'][1] / rate['panda_gym'][1]:.2f} (CPU)")


if __name__ == "__main__":
    main()
