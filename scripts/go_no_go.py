"""The go/no-go checks of a residual run on one scenario: its curve from step 0, and two checkpoints on the held-out suite.

Evaluates the reference and the run's checkpoints at ``--collision-step`` (default 2e4) and
``--success-step`` (5e4) env steps on the same held-out episodes (seeds 100000 + i), then writes
to ``--out``: each evaluation's folder (``nav-gym evaluate``'s files), ``curve.csv`` (the run's
periodic evaluation from step 0), ``learning_curve.png`` (with the reference's held-out success
as a line) and ``summary.json`` with the checks:

1. at the collision step, collisions <= the reference's + 2 percentage points;
2. at the success step, success above the reference's;

each with its rate, its 95 % Wilson interval and the number of episodes, plus the env id, the git
commit and the command. Paths in the results are relative to ``--out``.

    python scripts/go_no_go.py runs/gonogo_flat_v1 --out results/go_no_go/flat
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import tyro


@dataclasses.dataclass
class Args:
    """Check a residual run against the reference on the held-out suite."""

    run: tyro.conf.Positional[Path]
    """The run directory (train.py's --out-dir)."""
    out: Path = Path("results/go_no_go")
    """Output folder."""
    scenario: str = "cluttered"
    """Scenario of the run and of the evaluations."""
    episodes: int = 100
    """Held-out episodes per evaluation."""
    collision_step: int = 20_000
    """Env steps of the checkpoint whose collisions are checked."""
    success_step: int = 50_000
    """Env steps of the checkpoint whose success is checked."""
    workers: int | None = None
    """Evaluation processes (None: every core)."""
    overwrite: bool = False
    """Replace evaluations in --out made with other settings (else they are refused; the same settings resume)."""
    best: bool = True
    """Also evaluate the run's best model (best/best_model.zip, chosen on its training-seed curve), reported
    beside the checks (not one of them)."""


def _checkpoint(run: Path, steps: int) -> Path:
    """Returns the run's model saved at ``steps`` env steps (the final model if it is the one)."""
    from agents.rl.run_files import run_files

    candidate = run / "checkpoints" / f"model_{steps}_steps.zip"
    if candidate.is_file():
        return candidate
    final = Path(run_files(run).model)
    from agents.rl.loading import load_trained_policy

    if load_trained_policy(final).model.num_timesteps >= steps:
        return final
    raise SystemExit(f"go_no_go.py: error: no model at {steps} steps in {run} (checkpoints/model_{steps}_steps.zip)")


def _evaluate(policy: str, out: Path, args: Args) -> dict:
    """Evaluates ``policy`` (a name, or a model path labelled by its path relative to the run's parent)."""
    from nav_gym.evaluation.evaluator import PolicySpec, evaluate

    spec: str | PolicySpec = policy
    if Path(policy).exists():
        spec = PolicySpec(str(Path(policy).resolve().relative_to(args.run.resolve().parent)), "saved", policy)
    _, (row,) = evaluate(spec, scenario=args.scenario, episodes=args.episodes, workers=args.workers,
                         out_dir=out, video=False, plots=False, progress=False, overwrite=args.overwrite)
    n = row["n"]
    return {"episodes": n, **{key: {"rate": row[f"{key}_rate"], "interval": [row[f"{key}_rate_low"],
                                    row[f"{key}_rate_high"]], "count": round(n * row[f"{key}_rate"])}
                              for key in ("success", "collision")}}


def _plot(curve: list[dict], reference_success: float, path: Path, title: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    steps = [r["timesteps"] for r in curve]
    ax.plot(steps, [r["success_rate"] for r in curve], marker="o", label="residual SAC, success (training seeds)")
    ax.plot(steps, [r["collision_rate"] for r in curve], marker="x", label="residual SAC, collisions")
    ax.axhline(reference_success, color="k", linestyle="--", label="reference, success (held-out)")
    ax.set_xlabel("env steps")
    ax.set_ylabel("rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title)
    ax.legend(fontsize=8)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def main(args: Args) -> int:
    import nav_gym
    from agents.training.periodic_evaluation import read_curve
    from agents.rl.run_files import CONFIG_NAME
    from nav_gym.reporting.result_files import write_text_atomic

    args.out.mkdir(parents=True, exist_ok=True)
    config = json.loads((args.run / CONFIG_NAME).read_text())
    results = {"reference": _evaluate("reference", args.out / "reference", args)}
    for name, steps in (("collision_step", args.collision_step), ("success_step", args.success_step)):
        model = _checkpoint(args.run, steps)
        results[name] = {"steps": steps, **_evaluate(str(model), args.out / f"residual_{steps}", args)}
    curve = read_curve(str(args.run / "eval" / "curve.csv"))
    best_model = args.run / "best" / "best_model.zip"
    if args.best and best_model.is_file():
        from agents.training.periodic_evaluation import score

        chosen = max(curve, key=score)  # the first row of the best score: the one best_model.zip was saved at
        chosen = next(r for r in curve if score(r) == score(chosen))
        results["best"] = {"steps": int(chosen["timesteps"]), "curve_success": chosen["success_rate"],
                           **_evaluate(str(best_model), args.out / "residual_best", args)}
    ref, early, late = results["reference"], results["collision_step"], results["success_step"]
    checks = {
        "collisions_at_collision_step": {
            "passed": early["collision"]["rate"] <= ref["collision"]["rate"] + 0.02,
            "rule": f"collisions at {args.collision_step} steps <= the reference's + 2 pp"},
        "success_at_success_step": {
            "passed": late["success"]["rate"] > ref["success"]["rate"],
            "rule": f"success at {args.success_step} steps above the reference's"},
    }
    shutil.copyfile(args.run / "eval" / "curve.csv", args.out / "curve.csv")
    _plot(curve, ref["success"]["rate"], args.out / "learning_curve.png",
          f"{config.get('algorithm', 'sac')} residual on {args.scenario}")
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).resolve().parents[1]).stdout.strip()
    summary = {
        "env_id": config.get("env_id", nav_gym.ENV_ID).split(":", 1)[-1], "scenario": args.scenario,
        "episodes": args.episodes, "eval_seeds": "100000 + i", "results": results, "checks": checks,
        "run": {"command": ["train.py", *config.get("command", [])[1:]], "git_commit": config.get("versions", {}).get(
            "git_commit"), "hyperparameters": config.get("hyperparameters"), "goal_gate_radius":
            config.get("goal_gate_radius"), "residual_scale": config.get("residual_scale"),
            "observation": config.get("observation")},
        "command": ["python", "scripts/go_no_go.py", *sys.argv[1:]], "git_commit": commit,
    }
    text = json.dumps(summary, indent=2)
    for absolute in {str(args.run.resolve()), str(args.out.resolve())}:
        text = text.replace(absolute, Path(absolute).name)
    write_text_atomic(args.out / "summary.json", text + "\n")
    for name, check in checks.items():
        print(f"{name}: {'passed' if check['passed'] else 'FAILED'} ({check['rule']})")
    print(f"reference: success {ref['success']['rate']:.2f}, collisions {ref['collision']['rate']:.2f}; "
          f"at {args.collision_step}: collisions {early['collision']['rate']:.2f}; at {args.success_step}: success "
          f"{late['success']['rate']:.2f} {late['success']['interval']}")
    if "best" in results:
        best = results["best"]
        print(f"best model (step {best['steps']}): success {best['success']['rate']:.2f} {best['success']['interval']}, "
              f"collisions {best['collision']['rate']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(tyro.cli(Args)))
