"""The go/no-go of a residual recipe on the held-out suite: pooled over training seeds, episode by episode against the reference.

For one scenario, evaluates the reference (as the first run's step-0 model, which is exactly the reference, on
the runs' env id and settings) and, for every given run directory, the model it ships (the run
directory: the model selection's choice, agents/training/selection.py) and its final model (model.zip) on
the same held-out episodes (seeds 100000 + i), with ``nav-gym evaluate``'s own output folders under
``--out`` (an evaluation that exists is resumed, not repeated). It then writes ``--out/summary.json``:

* pooled success and collision rates over the runs, with 95 % Wilson intervals, for the shipped and the final
  models, beside the reference's;
* per-episode gains (the run succeeds, the reference does not) and losses (the converse) against the
  reference, pooled over the runs, with the two-sided and one-sided ("greater") exact McNemar p-values;
* the stability check: every curve point after the critic burn-in (the run's eval/curve.csv, on the validation
  seeds) against the step-0 point (the reference), and the largest drop;
* for ``shelf``-like scenarios, how many of the reference's failures each model turns into successes.

Paths in the results are relative to ``--out``; the env id, the git commit and the command are recorded.

    python scripts/residual_go_no_go.py RUN_DIR [RUN_DIR ...] --scenario cluttered --out OUT_DIR
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import tyro


@dataclasses.dataclass
class Args:
    """Evaluate residual runs and the reference on the held-out suite and write the go/no-go figures."""

    runs: tyro.conf.Positional[tuple[Path, ...]]
    """Run directories of one recipe and scenario (one per training seed)."""
    out: Path
    """Output folder (the evaluations and summary.json)."""
    scenario: str = "cluttered"
    episodes: int = 100
    """Held-out episodes per evaluation (seeds 100000 + i)."""
    workers: int = 1
    """Evaluation processes."""


def _evaluate(policy: str, scenario: str, episodes: int, out: Path, workers: int) -> list[dict]:
    from nav_gym.evaluation.evaluator import evaluate

    records, _ = evaluate(policy, scenario, episodes=episodes, workers=workers, out_dir=out, video=False, plots=False,
                          progress=False)
    return records


def _rates(records: list[dict]) -> dict:
    from nav_gym.reporting.statistics import wilson_interval

    n = len(records)
    s = sum(bool(r["success"]) for r in records)
    c = sum(bool(r["collision"]) for r in records)
    return {"episodes": n, "successes": s, "success_rate": s / n, "success_wilson95": list(wilson_interval(s, n)),
            "collisions": c, "collision_rate": c / n, "collision_wilson95": list(wilson_interval(c, n))}


def _paired(records: list[dict], reference: dict[int, dict]) -> dict:
    from nav_gym.reporting.statistics import exact_mcnemar

    gains = sum(bool(r["success"]) and not bool(reference[r["seed"]]["success"]) for r in records)
    losses = sum(not bool(r["success"]) and bool(reference[r["seed"]]["success"]) for r in records)
    escapes = sum(bool(r["success"]) for r in records if not bool(reference[r["seed"]]["success"]))
    failures = sum(not bool(reference[r["seed"]]["success"]) for r in records)
    return {"gains": gains, "losses": losses, "mcnemar_p_two_sided": exact_mcnemar(gains, losses),
            "mcnemar_p_greater": exact_mcnemar(gains, losses, "greater"),
            "reference_failures_turned_into_successes": f"{escapes}/{failures}"}


def _stability(run: Path) -> dict:
    from agents.training.periodic_evaluation import read_curve

    curve = read_curve(str(run / "eval" / "curve.csv"))
    config = json.loads((run / "config.json").read_text())
    release = int(config["hyperparameters"]["critic_burn_in_until"])
    band = curve[0]["success_rate"] if curve else float("nan")
    after = [p for p in curve if p["timesteps"] > release]
    drop = max((band - p["success_rate"] for p in after), default=float("nan"))
    return {"step0_validation_success": band, "points_after_release": len(after),
            "largest_drop_below_step0": drop, "episodes_per_point": int(curve[0]["episodes"]) if curve else 0,
            "passes_10pp": bool(after) and drop <= 0.10 + 1e-12,
            "curve": [(int(p["timesteps"]), p["success_rate"], p["collision_rate"]) for p in curve]}


def main(args: Args) -> None:
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    # The reference is played as the first run's step-0 model: exactly the reference (an untrained residual), on the
    # env id and settings the runs were trained with, so every pair of episodes shares its scene and dynamics.
    step0 = args.runs[0] / "eval" / "models" / "model_0_steps.zip"
    reference = _evaluate(str(step0), args.scenario, args.episodes, out / "reference", args.workers)
    by_seed = {r["seed"]: r for r in reference}
    summary: dict = {"scenario": args.scenario, "episodes": args.episodes, "reference": _rates(reference),
                     "reference_model": os.path.relpath(step0, out), "runs": {}}
    pooled: dict[str, list[dict]] = {"shipped": [], "final": []}
    for run in args.runs:
        name = run.name
        entry: dict = {"run": os.path.relpath(run, out), "stability": _stability(run)}
        selection = run / "selection.json"
        if selection.is_file():
            chosen = json.loads(selection.read_text())["chosen"]
            entry["selection"] = {"model": chosen["model"], "steps": chosen["steps"], "reason": chosen["reason"]}
        for kind, policy in (("shipped", str(run)), ("final", str(run / "model.zip"))):
            records = _evaluate(policy, args.scenario, args.episodes, out / name / kind, args.workers)
            pooled[kind] += records
            entry[kind] = {**_rates(records), **_paired(records, by_seed)}
        summary["runs"][name] = entry
        config = json.loads((run / "config.json").read_text())
        summary.setdefault("env_id", config.get("env_id"))
    for kind, records in pooled.items():
        if records:
            summary[f"pooled_{kind}"] = {**_rates(records), **_paired(records, by_seed)}
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).resolve().parents[1]).stdout.strip()
    summary.update(commit=commit, command="python " + " ".join([os.path.relpath(sys.argv[0])] + sys.argv[1:]))
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}, indent=2))


if __name__ == "__main__":
    main(tyro.cli(Args))
