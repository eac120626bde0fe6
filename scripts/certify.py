"""Certifies a held-out suite: which episodes the privileged oracle planner solves (``nav_gym.evaluation.certificates``).

Usage: python scripts/certify.py [--robot kuka_iiwa] [--scenarios empty sparse cluttered shelf]
       [--episodes 100] [--seed 100000] [--oracle KEY=VALUE ...] [--env KEY=VALUE ...] [--overwrite]
       python scripts/certify.py --table   (the table of every certificate: results/certified/table.md)
       python scripts/certify.py --robot panda --verify 5   (plan 5 episodes of each certificate again, compare)

For each scenario, episode i resets ``NavGym/RedundantArmNav-v2`` (the current id) with seed
``seed + i``, exactly as ``nav-gym evaluate`` does, and the oracle (``baselines.oracle``) plans from
the observed start with its settings (``--oracle``: fields of ``OracleSettings``). The result is
``results/certified/<env name>/<robot>/<scenario>.json``: the env id, robot, scenario and settings,
the planner and its settings, the git commit, the command, and per episode ``solvable``, ``status``,
``plan_time``, ``checks``, the plan's shape and the commit it was planned at; ``solved`` / ``n`` with
its 95 % Wilson interval.

The file is rewritten (atomically) after every episode, so an interrupted run keeps what it
finished and the same command resumes it; a file made with other settings is refused unless
``--overwrite``, except one made with smaller budgets only (``check_budget``, ``planning_time``):
its solved episodes are kept (a larger budget finds the same plans) and the others planned again. ``nav-gym evaluate`` reads the file of its suite and reports ``solvable``.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import tyro

import nav_gym
from baselines.oracle import OraclePolicy, OracleSettings
from nav_gym.evaluation.certificates import certificate_path
from nav_gym.cli.settings import EnvSettings, env_settings, parse_setting
from nav_gym.reporting.result_files import write_json, write_text_atomic
from nav_gym.reporting.statistics import wilson_interval

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass(frozen=True)
class Args:
    """Certify which held-out episodes the oracle planner solves."""

    robot: str = "kuka_iiwa"
    """Robot of the suite."""
    scenarios: tuple[str, ...] = ("empty", "sparse", "cluttered", "shelf")
    """Scenarios to certify, one file each."""
    episodes: int = 100
    """Episodes per scenario."""
    seed: int = 100_000
    """Seed of episode 0 (the held-out suite's)."""
    oracle: tuple[str, ...] = ()
    """An oracle setting KEY=VALUE (a field of baselines.oracle.OracleSettings), repeatable."""
    env: EnvSettings = ()
    """An environment setting KEY=VALUE, repeatable (the certificate applies only to evaluations with them)."""
    root: Path = ROOT
    """Checkout whose results/certified/ receives the files."""
    overwrite: bool = False
    """Replace a file made with other settings."""
    verify: int = 0
    """Plan nothing new: plan again this many solved episodes of each certificate (spread over its seeds) with
    its settings and say whether every plan is the one recorded (the same checks, attempts, waypoints, length)."""
    table: bool = False
    """Plan nothing: print the markdown table of the certificates under results/certified/ (and write it to
    results/certified/table.md)."""


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _summary(entries: list[dict]) -> dict:
    solved = sum(e["solvable"] for e in entries)
    low, high = wilson_interval(solved, len(entries)) if entries else (float("nan"), float("nan"))
    times = [e["plan_time"] for e in entries if e["solvable"]]
    return {"n": len(entries), "solved": solved, "solvable_share": solved / len(entries) if entries else None,
            "solvable_share_wilson_95": [low, high],
            "plan_time_median_s": float(np.median(times)) if times else None,
            "plan_time_max_s": float(np.max(times)) if times else None}


BUDGETS = ("check_budget", "planning_time")
FOLLOWING = ("speed_fraction", "slowest_fraction", "time_share", "feedback_gain")
"""OracleSettings fields of the path follower: they change no plan, so a certificate does not record them."""


def _larger_budget(earlier: dict, header: dict) -> bool:
    """Returns True if ``earlier`` was made with the settings of ``header`` but smaller budgets: its solved
    episodes are then exactly what the larger budget finds (the same seeds, the same restarts every
    ``restart_checks``; a larger budget only continues a search where the smaller one stopped)."""
    if {k: v for k, v in earlier.items() if k in header and k != "planner_settings"} != \
            {k: v for k, v in header.items() if k != "planner_settings"}:
        return False
    old, new = earlier.get("planner_settings", {}), header["planner_settings"]
    if {k: v for k, v in old.items() if k not in BUDGETS} != {k: v for k, v in new.items() if k not in BUDGETS}:
        return False
    return all(new[k] >= old.get(k, float("inf")) for k in BUDGETS)


def certify(scenario: str, args: Args, settings: OracleSettings, env_kwargs: dict, command: str) -> dict:
    """Certifies one scenario and returns its certificate (also written to its file as it goes)."""
    path = certificate_path(args.root, nav_gym.ENV_ID, args.robot, scenario)
    header = {
        "env_id": nav_gym.ENV_ID, "robot": args.robot, "scenario": scenario, "env_kwargs": env_kwargs,
        "seeds": [args.seed, args.seed + args.episodes - 1],
        "planner": f"baselines.oracle: OMPL {importlib.metadata.version('ompl')} RRT-Connect in joint space",
        "planner_settings": {k: v for k, v in settings.as_dict().items() if k not in FOLLOWING},
        "solvable_means": "a path from the observed start to a goal configuration was found and re-checked "
                          "densely under the planner's rules",
    }
    entries: list[dict] = []
    if path.is_file():
        earlier = json.loads(path.read_text(encoding="utf-8"))
        same = json.loads(json.dumps(header))
        if {k: earlier.get(k) for k in header} == same:
            entries = earlier["episodes"]
        elif _larger_budget(earlier, same):  # a solved plan is the same plan under a larger budget: redo the rest
            entries = [{**e, "git_commit": e.get("git_commit", earlier.get("git_commit"))}
                       for e in earlier["episodes"] if e["solvable"]]
        elif not args.overwrite:
            raise SystemExit(f"{path} holds a certificate made with other settings; pass --overwrite to replace it")
    done = {e["seed"] for e in entries}
    commit = _git("rev-parse", "HEAD")

    def save() -> None:
        entries.sort(key=lambda e: e["seed"])
        write_json({**header, "git_commit": commit,
                    "working_tree_dirty": bool(_git("status", "--porcelain", "--untracked-files=no", "--", ".",
                                                                 ":!results")),
                    "command": command, "complete": len(entries) == args.episodes, **_summary(entries),
                    "episodes": entries}, path)

    env = gym.make(nav_gym.ENV_ID, robot=args.robot, scenario=scenario, **env_kwargs)
    policy = OraclePolicy.from_env(env, **dataclasses.asdict(settings))
    try:
        for seed in range(args.seed, args.seed + args.episodes):
            if seed in done:
                continue
            obs, _ = env.reset(seed=seed)
            policy.predict(obs)
            plan = policy.plan
            steps = np.diff(plan.path, axis=0)
            entries.append({"seed": seed, "git_commit": commit, "solvable": plan.solved, "status": plan.status,
                            "ended_by": plan.ended_by, "plan_time": round(plan.plan_time, 4), "checks": plan.checks,
                            "attempts": plan.attempts, "goal_configurations": int(len(plan.goals)),
                            "waypoints": int(len(plan.path)),
                            "path_length_rad": float(np.linalg.norm(steps, axis=1).sum()) if len(steps) else None})
            save()
            print(f"{scenario} seed {seed}: {plan.status} in {plan.plan_time:.2f} s ({plan.checks} checks)", flush=True)
        save()
    finally:
        policy.close()
        env.close()
    return json.loads(path.read_text(encoding="utf-8"))


def table(root: Path) -> str:
    """Returns the markdown table of every certificate under ``root``/results/certified/."""
    lines = ["| env | robot | scenario | solvable | 95 % Wilson | plan time median / max s | checks median / max | "
             "commit |\n", "|---|---|---|---|---|---|---|---|\n"]
    order = {name: k for k, name in enumerate(("empty", "sparse", "cluttered", "shelf"))}
    paths = sorted((root / "results" / "certified").glob("*/*/*.json"),
                   key=lambda p: (p.parts[-3], p.parts[-2], order.get(p.stem, len(order)), p.stem))
    for path in paths:
        data = json.loads(path.read_text(encoding="utf-8"))
        low, high = data["solvable_share_wilson_95"]
        checks = [e["checks"] for e in data["episodes"] if e["solvable"]]
        commits = sorted({e.get("git_commit", data["git_commit"])[:7] for e in data["episodes"]})
        lines.append(f"| {data['env_id'].split('/')[-1]} | {data['robot']} | {data['scenario']} | "
                     f"{data['solved']}/{data['n']} | [{low:.2f}, {high:.2f}] | "
                     f"{data['plan_time_median_s']:.2f} / {data['plan_time_max_s']:.1f} | "
                     f"{int(np.median(checks))} / {max(checks)} | {', '.join(commits)} |\n")
    return "".join(lines)


COMPARED = ("solvable", "status", "checks", "attempts", "goal_configurations", "waypoints", "path_length_rad")
"""The fields of an episode that a plan made again must reproduce."""


def verify(scenario: str, args: Args) -> tuple[int, int]:
    """Plans ``args.verify`` solved episodes of a certificate again; returns (identical, planned)."""
    path = certificate_path(args.root, nav_gym.ENV_ID, args.robot, scenario)
    data = json.loads(path.read_text(encoding="utf-8"))
    solved = [e for e in data["episodes"] if e["solvable"]]
    picked = [solved[int(k)] for k in np.linspace(0, len(solved) - 1, min(args.verify, len(solved)))]
    env = gym.make(nav_gym.ENV_ID, robot=args.robot, scenario=scenario, **data["env_kwargs"])
    policy = OraclePolicy.from_env(env, **data["planner_settings"])
    same = 0
    try:
        for entry in picked:
            obs, _ = env.reset(seed=entry["seed"])
            policy.predict(obs)
            plan = policy.plan
            steps = np.diff(plan.path, axis=0)
            again = {"solvable": plan.solved, "status": plan.status, "checks": plan.checks, "attempts": plan.attempts,
                     "goal_configurations": int(len(plan.goals)), "waypoints": int(len(plan.path)),
                     "path_length_rad": float(np.linalg.norm(steps, axis=1).sum()) if len(steps) else None}
            differ = {k: (entry[k], again[k]) for k in COMPARED if entry[k] != again[k]}
            same += not differ
            print(f"{args.robot} {scenario} seed {entry['seed']}: " + ("the same plan" if not differ else
                                                                      f"differs: {differ}"), flush=True)
    finally:
        policy.close()
        env.close()
    return same, len(picked)


def main(args: Args) -> None:
    if args.verify:
        results = [verify(scenario, args) for scenario in args.scenarios]
        same, planned = (sum(r[k] for r in results) for k in (0, 1))
        print(f"{same}/{planned} plans identical to the certificates' at {_git('rev-parse', 'HEAD')[:7]}")
        sys.exit(0 if same == planned else 1)
    if args.table:
        text = table(args.root)
        write_text_atomic(args.root / "results" / "certified" / "table.md", text)
        print(text)
        return
    oracle = {}
    for text in args.oracle:
        key, sep, value = text.partition("=")
        if not sep:
            raise SystemExit(f"--oracle expects KEY=VALUE, got {text!r}")
        oracle[key] = parse_setting(key, value)
    settings = OracleSettings(**oracle)
    env_kwargs = env_settings(args.env)
    command = "python scripts/certify.py " + " ".join(sys.argv[1:])
    for scenario in args.scenarios:
        started = time.perf_counter()
        certificate = certify(scenario, args, settings, env_kwargs, command.strip())
        low, high = certificate["solvable_share_wilson_95"]
        print(f"{nav_gym.ENV_ID} {args.robot} {scenario}: {certificate['solved']}/{certificate['n']} solvable "
              f"[{low:.2f}, {high:.2f}], plan time median {certificate['plan_time_median_s']} s, "
              f"max {certificate['plan_time_max_s']} s ({time.perf_counter() - started:.0f} s)", flush=True)


if __name__ == "__main__":
    main(tyro.cli(Args))
