"""The stability check of a residual method (agents/study/stability.py): against hand-made curves and the committed study."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from agents.study.stability import TOLERANCE, method_stability, run_stability

REPO = Path(__file__).resolve().parents[1]


def _curve(points: dict[int, float]) -> pd.DataFrame:
    return pd.DataFrame({"timesteps": list(points), "success_rate": list(points.values())})


def test_a_drop_of_exactly_the_tolerance_passes_and_one_episode_more_fails():
    at_limit = run_stability(_curve({0: 0.72, 10000: 0.72, 20000: 0.62, 30000: 0.70}), release=15000)
    assert at_limit["passed"] and at_limit["drop"] == pytest.approx(0.10) and at_limit["lowest_at"] == 20000
    beyond = run_stability(_curve({0: 0.72, 10000: 0.72, 20000: 0.60, 30000: 0.70}), release=15000)
    assert not beyond["passed"] and beyond["drop"] == pytest.approx(0.12)


def test_points_up_to_the_release_do_not_count():
    # the burn-in's points are the reference's by construction; a low one there is noise of no residual
    check = run_stability(_curve({0: 0.5, 10000: 0.2, 20000: 0.5, 30000: 0.48}), release=15000)
    assert check["passed"] and check["points"] == 2 and check["lowest"] == pytest.approx(0.48)
    assert run_stability(_curve({0: 0.5, 10000: 0.5}), release=15000) is None  # nothing after the release
    assert run_stability(_curve({10000: 0.5, 20000: 0.5}), release=0) is None  # no step-0 point


def test_a_gain_is_no_drop():
    check = run_stability(_curve({0: 0.2, 20000: 0.4}), release=15000)
    assert check["passed"] and check["drop"] == pytest.approx(-0.2)


def _run(tmp: Path, seed: int, points: dict[int, float], release: int | None, finished: bool = True) -> None:
    run = tmp / "runs" / "cluttered" / "residual_sac" / f"seed{seed}"
    run.mkdir(parents=True)
    _curve(points).to_csv(run / "curve.csv", index=False)
    (run / "config.json").write_text(json.dumps({"hyperparameters": {"critic_burn_in_until": release}}))
    if finished:
        (run / "result.json").write_text("{}")


def test_a_method_passes_only_when_every_finished_seed_does(tmp_path):
    _run(tmp_path, 0, {0: 0.3, 20000: 0.28}, 15000)
    _run(tmp_path, 1, {0: 0.3, 20000: 0.1}, 15000, finished=False)  # unfinished: not counted
    check = method_stability(tmp_path, "cluttered", "residual_sac", [0, 1, 2])
    assert check["passed"] and list(check["seeds"]) == [0]
    _run(tmp_path, 2, {0: 0.3, 10000: 0.1, 20000: 0.25}, None)  # no burn-in: every point after step 0 counts
    check = method_stability(tmp_path, "cluttered", "residual_sac", [0, 1, 2])
    assert not check["passed"] and check["worst_drop"] == pytest.approx(0.2) and check["seeds"][2]["release"] == 0
    assert check["tolerance"] == TOLERANCE
    (tmp_path / "runs" / "cluttered" / "residual_sac" / "seed0" / "config.json").write_text("{}")  # an older run's config
    assert method_stability(tmp_path, "cluttered", "residual_sac", [0])["seeds"][0]["release"] == 0
    assert method_stability(tmp_path, "shelf", "residual_sac", [0]) is None


def test_the_committed_study_reads_as_the_curves_say(tmp_path):
    """sparse, default residual, seed 2: 36/50 at step 0, 28/50 at 3e4 (16 pp below): the check fails there."""
    study = tmp_path / "comparison"
    shutil.copytree(REPO / "results" / "comparison" / "runs" / "sparse" / "residual_sac", study / "runs" / "sparse" / "residual_sac")
    check = method_stability(study, "sparse", "residual_sac", [0, 1, 2])
    seed2 = check["seeds"][2]
    assert (seed2["reference"], seed2["lowest"], seed2["lowest_at"], seed2["release"]) == (0.72, 0.56, 30000, 15000)
    assert not seed2["passed"] and check["seeds"][0]["passed"] and not check["passed"]
