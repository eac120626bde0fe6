"""Screen residual-learning levers side by side: named train configurations x scenarios x seeds, two at a time.

Each run is ``python train.py`` (niced, one torch thread) with the screening's common settings (5e4 env
steps, a curve point every 1e4 steps from step 0 on the first 50 validation seeds, agents.rl.validation)
plus its configuration's own arguments (:data:`CONFIGS`). When a run finishes, one JSON line is appended
to ``<out>/runs.jsonl``: the configuration, scenario, seed, env id, the git commit the code ran at, the
command, every curve point (validation success, collision, |a_res| statistics) and the |a_res|
statistics of the data the critic was burnt in on (the replay buffer's actions up to
``critic_burn_in_until``; the buffer is deleted afterwards), and its episodes go to
``<out>/<scenario>/<config>/seed<k>/episodes.csv``. A run already in ``runs.jsonl`` is skipped; one
that stopped is continued with ``--resume``. ``summary`` prints the table of a results file.

    python scripts/residual_levers.py run --configs default l2_slow --scenarios cluttered --seeds 0 1
    python scripts/residual_levers.py summary
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import json
import os
import pickle
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import tyro

REPO = Path(__file__).resolve().parents[1]

COMMON = ["--total-timesteps", "50000", "--eval-freq", "10000", "--eval-episodes", "50", "--checkpoint-freq", "0",
          "--select-episodes", "0",
          "--no-progress-bar", "--no-tensorboard", "--verbose", "0"]
"""Arguments of every screening run (its configuration's come after them and win)."""

UNREGULARISED = ["--actor-l2-weight", "0", "--actor-learning-rate-factor", "0.1"]
"""The residual SAC defaults before the L2 term and the slower actor became the defaults."""

CONFIGS: dict[str, list[str]] = {
    "default": UNREGULARISED,  # the name its records carry: the defaults of the time
    "l2_slow": ["--actor-l2-weight", "1.0", "--actor-learning-rate-factor", "0.02"],
    "td3bc_slow": ["--actor-l2-weight", "0.4", "--actor-q-normalised", "--actor-learning-rate-factor", "0.02"],
    "l2_slow_ln": ["--actor-l2-weight", "1.0", "--actor-learning-rate-factor", "0.02", "--critic-layer-norm"],
    "l2_slow_stall": ["--actor-l2-weight", "1.0", "--actor-learning-rate-factor", "0.02", "--stall-gate"],
    "stall": [*UNREGULARISED, "--stall-gate"],
    # its hyperparameters are the set-point family's own defaults (agents/rl/residual_family.py), written out
    "setpoint": [*UNREGULARISED, "--residual-family", "setpoint", "--warmup-noise-std", "0.5", "--log-std-init",
                 "-0.7"],
    "setpoint_l2_slow": ["--residual-family", "setpoint", "--warmup-noise-std", "0.5", "--log-std-init", "-0.7",
                         "--actor-l2-weight", "1.0", "--actor-learning-rate-factor", "0.02"],
    # the third family at its own defaults: a reach of 0.8 m and the sensing range in [0.2, 0.35] m
    "setpoint_range": ["--residual-family", "setpoint_range"],
    # a measured release: the actor waits, after the burn-in, for a critic-return correlation of 0.5 at a curve point
    "release_corr05": ["--release-critic-corr", "0.5"],
    "setpoint_release_corr05": ["--residual-family", "setpoint", "--release-critic-corr", "0.5"],
    # oracle demonstrations: 50 guided episodes in the replay buffer before learning (privileged in training only)
    "setpoint_demos": ["--residual-family", "setpoint", "--oracle-demonstrations", "50"],
    "setpoint_range_demos": ["--residual-family", "setpoint_range", "--oracle-demonstrations", "50"],
    # ... with half of every batch drawn from them (a fixed share, where a plain buffer's share shrinks)
    "setpoint_demos_share05": ["--residual-family", "setpoint", "--oracle-demonstrations", "50",
                               "--demonstration-batch-share", "0.5"],
    # progressive exploration over 3e4 env steps after the warm-up (Policy Decorator)
    "progressive_3e4": ["--progressive-exploration-steps", "30000"],
    # a quarter of every batch from the reference's own transitions
    "reference_share_025": ["--reference-batch-share", "0.25"],
}
"""Named screening configurations: train arguments on top of :data:`COMMON`."""


@dataclasses.dataclass
class Run:
    """Run the named configurations (skipping finished runs, resuming stopped ones), at most ``parallel`` at once."""

    configs: tuple[str, ...] = ("default",)
    scenarios: tuple[str, ...] = ("cluttered",)
    seeds: tuple[int, ...] = (0, 1)
    parallel: int = 2
    """Training processes at once (each niced, one torch thread)."""
    out: str = "results/residual_levers"
    """Results folder (runs.jsonl, per-run episodes)."""
    runs_dir: str = "runs/residual_levers"
    """Where the run directories go (models and buffers stay there, uncommitted)."""
    robot: str = "kuka_iiwa"
    extra: str = ""
    """Further train arguments for every run, one string (e.g. --extra "--total-timesteps 100000")."""
    tag: str = ""
    """Suffix of the run names (to keep a variant of COMMON apart)."""


@dataclasses.dataclass
class Summary:
    """Print the screening table of a results file: per configuration and scenario, the seeds' curves."""

    out: str = "results/residual_levers"


def _commit() -> str:
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO, capture_output=True,
                           text=True, check=True).stdout.strip()
    return head.stdout.strip() + ("-dirty" if dirty else "")


def _finished(out: Path) -> set[str]:
    path = out / "runs.jsonl"
    if not path.is_file():
        return set()
    return {json.loads(line)["name"] for line in path.read_text().splitlines() if line.strip()}


def _name(config: str, scenario: str, seed: int, tag: str) -> str:
    return f"{scenario}/{config}{tag}/seed{seed}"


def _argv(args: Run, config: str, scenario: str, seed: int, run_dir: str) -> list[str]:
    if os.path.isfile(os.path.join(REPO, run_dir, "config.json")):
        return ["train.py", "--resume", run_dir]
    return ["train.py", *COMMON, *CONFIGS[config], "--scenario", scenario, "--robot", args.robot, "--seed", str(seed),
            "--out-dir", run_dir, *shlex.split(args.extra)]


def _norm_stats(norms: np.ndarray) -> dict[str, float]:
    if norms.size == 0:
        return {}
    return {"mean": float(norms.mean()), "median": float(np.median(norms)), "p95": float(np.percentile(norms, 95)),
            "p99": float(np.percentile(norms, 99)), "max": float(norms.max())}


def _burn_in_stats(run_dir: Path, burn_in_until: int) -> dict[str, float]:
    """Returns |a_res| statistics of the replay buffer's first ``burn_in_until`` actions (and deletes the buffer)."""
    path = run_dir / "replay_buffer.pkl"
    if not path.is_file():
        return {}
    with open(path, "rb") as f:
        buffer = pickle.load(f)
    n = min(int(burn_in_until), buffer.buffer_size if buffer.full else buffer.pos)
    actions = np.asarray(buffer.actions[:n]).reshape(n, -1)
    path.unlink()
    return _norm_stats(np.linalg.norm(actions, axis=1))


def _record(args: Run, config: str, scenario: str, seed: int, run_dir: Path, command: list[str], commit: str,
            seconds: float) -> dict:
    from agents.training.periodic_evaluation import read_curve, read_episodes

    saved = json.loads((run_dir / "config.json").read_text())
    curve = read_curve(str(run_dir / "eval" / "curve.csv"))
    episodes = read_episodes(str(run_dir / "eval" / "episodes.csv"))
    hp = saved.get("hyperparameters", {})
    burn_in = _burn_in_stats(run_dir, int(hp.get("critic_burn_in_until", 0)))
    target = Path(args.out) / scenario / f"{config}{args.tag}" / f"seed{seed}"
    target.mkdir(parents=True, exist_ok=True)
    with open(target / "episodes.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(episodes[0]) if episodes else ["timesteps"])
        writer.writeheader()
        writer.writerows(episodes)
    return {"name": _name(config, scenario, seed, args.tag), "config": config + args.tag, "scenario": scenario,
            "seed": seed, "robot": args.robot, "env_id": saved.get("env_id"), "commit": commit,
            "command": "nice -n 10 python " + " ".join(command), "finished": datetime.datetime.now().isoformat(
                timespec="seconds"), "wall_seconds": round(seconds, 1),
            "hyperparameters": hp, "curve": curve, "burn_in_residual_norm": burn_in,
            "episodes_csv": str((target / "episodes.csv").relative_to(args.out))}


def run(args: Run) -> None:
    for config in args.configs:
        if config not in CONFIGS:
            raise SystemExit(f"--configs: {config!r} is not one of {sorted(CONFIGS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    commit = _commit()
    todo = [(c, s, k) for s in args.scenarios for c in args.configs for k in args.seeds
            if _name(c, s, k, args.tag) not in _finished(out)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    running: list[tuple[subprocess.Popen, tuple, list[str], Path, float]] = []
    while todo or running:
        while todo and len(running) < args.parallel:
            config, scenario, seed = todo.pop(0)
            run_dir = f"{args.runs_dir}/{scenario}/{config}{args.tag}/seed{seed}"
            argv = _argv(args, config, scenario, seed, run_dir)
            os.makedirs(REPO / run_dir, exist_ok=True)
            log = open(REPO / run_dir / "train.log", "a")
            proc = subprocess.Popen(["nice", "-n", "10", sys.executable, *argv], cwd=REPO, env=env, stdout=log,
                                    stderr=subprocess.STDOUT)
            print(f"started {run_dir} (pid {proc.pid})", flush=True)
            running.append((proc, (config, scenario, seed), argv, REPO / run_dir, time.time()))
        time.sleep(5)
        for item in list(running):
            proc, (config, scenario, seed), argv, run_dir, start = item
            if proc.poll() is None:
                continue
            running.remove(item)
            if proc.returncode != 0:
                print(f"FAILED {run_dir} (exit {proc.returncode}); see its train.log", flush=True)
                continue
            record = _record(args, config, scenario, seed, run_dir, argv, commit, time.time() - start)
            with open(out / "runs.jsonl", "a") as f:
                f.write(json.dumps(record) + "\n")
                f.flush()
                os.fsync(f.fileno())
            last = record["curve"][-1]
            print(f"finished {record['name']}: final success {last['success_rate']:.2f}, collisions "
                  f"{last['collision_rate']:.2f}", flush=True)


def summary(args: Summary) -> None:
    path = Path(args.out) / "runs.jsonl"
    records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        groups.setdefault((r["scenario"], r["config"]), []).append(r)
    print("scenario | config | seeds | success per point (mean over seeds) | collisions per point | "
          "min post-release success | |a_res| p95 at end | burn-in |a_res| p99")
    for (scenario, config), runs in sorted(groups.items()):
        points = sorted({int(p["timesteps"]) for r in runs for p in r["curve"]})
        success = [np.mean([p["success_rate"] for r in runs for p in r["curve"] if int(p["timesteps"]) == t])
                   for t in points]
        collision = [np.mean([p["collision_rate"] for r in runs for p in r["curve"] if int(p["timesteps"]) == t])
                     for t in points]
        release = max(int(r["hyperparameters"].get("critic_burn_in_until", 0)) for r in runs)
        post = [min(p["success_rate"] for p in r["curve"] if int(p["timesteps"]) > release) for r in runs
                if any(int(p["timesteps"]) > release for p in r["curve"])]
        end_norm = np.mean([r["curve"][-1].get("residual_norm_p95", np.nan) for r in runs])
        burn = np.mean([r["burn_in_residual_norm"].get("p99", np.nan) for r in runs])
        print(f"{scenario} | {config} | {len(runs)} | {' '.join(f'{s:.2f}' for s in success)} | "
              f"{' '.join(f'{c:.2f}' for c in collision)} | {' '.join(f'{p:.2f}' for p in post)} | "
              f"{end_norm:.3f} | {burn:.3f}")


if __name__ == "__main__":
    command = tyro.extras.subcommand_cli_from_dict({"run": Run, "summary": Summary})
    (run if isinstance(command, Run) else summary)(command)
