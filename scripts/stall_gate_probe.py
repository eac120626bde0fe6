"""How often the stall gate would open on the reference's own episodes: a lower bound on what it leaves untouched.

Runs the reference on validation seeds (agents.rl.validation) and, for each episode, whether and when the stall
gate (agents.rl.stall_gate, W and epsilon as given) would open, split by the episode's outcome. An episode that
succeeds without the gate opening is the reference's under a stall-gated residual whatever the residual does.

    python scripts/stall_gate_probe.py --scenarios sparse cluttered --episodes 50 --windows 25 50 --min-progress 0.01
"""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import tyro


@dataclasses.dataclass
class Args:
    scenarios: tuple[str, ...] = ("sparse", "cluttered")
    episodes: int = 50
    windows: tuple[int, ...] = (25, 50)
    min_progress: tuple[float, ...] = (0.01, 0.02)
    goal_radius: float = 0.1
    robot: str = "kuka_iiwa"


def main(args: Args) -> None:
    import nav_gym  # noqa: F401
    from agents.rl.loading import make_env_id
    from agents.rl.stall_gate import StallGate, StallGateSettings
    from agents.rl.validation import validation_seeds
    from baselines.reference import ReferencePolicy

    for scenario in args.scenarios:
        env = gym.make(make_env_id(), scenario=scenario, robot=args.robot)
        policy = ReferencePolicy.from_env(env)
        gates = {(w, e): StallGate(StallGateSettings(window=w, min_progress=e), args.goal_radius)
                 for w in args.windows for e in args.min_progress}
        rows = []
        for seed in validation_seeds(args.episodes):
            obs, _ = env.reset(seed=seed)
            d = lambda o: float(np.linalg.norm(o["achieved_goal"] - o["desired_goal"]))  # noqa: E731
            for g in gates.values():
                g.reset(d(obs))
            done = False
            while not done:
                action, _ = policy.predict(obs)
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
                for g in gates.values():
                    g.update(d(obs))
            rows.append({"success": bool(info["is_success"]), "collision": bool(info["collision"]),
                         "opened": {f"W{w}_eps{e}": g.opened_at for (w, e), g in gates.items()}})
        env.close()
        n_success = sum(r["success"] for r in rows)
        print(f"{scenario}: reference {n_success}/{len(rows)} successes, "
              f"{sum(r['collision'] for r in rows)} collisions")
        for key in rows[0]["opened"]:
            opened_success = sum(r["success"] and r["opened"][key] is not None for r in rows)
            fails = [r for r in rows if not r["success"]]
            opened_fail = [r["opened"][key] for r in fails if r["opened"][key] is not None]
            print(f"  {key}: opens in {opened_success}/{n_success} successes and {len(opened_fail)}/{len(fails)} "
                  f"failures (median step {np.median(opened_fail) if opened_fail else float('nan'):.0f})")
        print(json.dumps({"scenario": scenario, "episodes": rows}))


if __name__ == "__main__":
    main(tyro.cli(Args))
