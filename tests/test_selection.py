"""The model selection (agents.training.selection): the reference unless a candidate beats it on the validation episodes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.rl.run_files import run_files
from agents.training.selection import Outcomes, choose, select_run
from nav_gym.reporting.statistics import exact_mcnemar

REPO = Path(__file__).resolve().parents[1]
SEEDS = tuple(range(50_000, 50_200))


def _outcomes(steps, successes, collisions=()):
    success = tuple(i in successes for i in range(len(SEEDS)))
    collision = tuple(i in collisions for i in range(len(SEEDS)))
    return Outcomes(steps, f"model_{steps}", SEEDS, success, collision)


def test_exact_mcnemar_is_the_binomial_tail_of_the_discordant_episodes():
    assert exact_mcnemar(0, 0, "greater") == 1.0
    assert exact_mcnemar(5, 0, "greater") == pytest.approx(0.5 ** 5)
    assert exact_mcnemar(8, 2, "greater") == pytest.approx(sum(__import__("math").comb(10, k) for k in (8, 9, 10)) / 1024)
    with pytest.raises(ValueError, match="gains"):
        exact_mcnemar(-1, 2)


def test_the_reference_is_chosen_when_no_candidate_beats_it():
    reference = _outcomes(0, set(range(100)))
    same = _outcomes(10_000, set(range(100)))
    worse = _outcomes(20_000, set(range(90)))
    slightly = _outcomes(30_000, set(range(104)))  # 4 gains, 0 losses: p = 1/16, not < 0.05 / 3
    chosen, verdicts, reason = choose(reference, [same, worse, slightly])
    assert chosen is reference and "reference" in reason
    assert [v.qualifies for v in verdicts] == [False, False, False]
    assert (verdicts[2].gains, verdicts[2].losses) == (4, 0)


def test_a_candidate_that_beats_the_reference_is_chosen_and_the_best_of_several():
    reference = _outcomes(0, set(range(60)))
    better = _outcomes(10_000, set(range(80)))  # 20 gains, 0 losses
    best = _outcomes(20_000, set(range(5, 95)))  # 35 gains, 5 losses
    chosen, verdicts, _ = choose(reference, [better, best])
    assert chosen is best and all(v.qualifies for v in verdicts)


def test_a_candidate_with_more_collisions_than_the_margin_is_not_chosen():
    reference = _outcomes(0, set(range(60)), collisions={199})
    reckless = _outcomes(10_000, set(range(90)), collisions={190, 191, 192, 199})  # +1.5 pp collisions
    chosen, verdicts, _ = choose(reference, [reckless])
    assert chosen is reference and not verdicts[0].qualifies and verdicts[0].p_value < 1e-6


def test_bonferroni_raises_the_bar_with_the_number_of_candidates():
    reference = _outcomes(0, set(range(60)))
    candidate = _outcomes(10_000, set(range(66)))  # 6 gains: p = 1/64 = 0.0156
    assert choose(reference, [candidate])[0] is candidate
    assert choose(reference, [candidate] + [_outcomes(s, set(range(60))) for s in (1, 2, 3, 4)])[0] is reference


def test_candidates_screened_out_still_count_in_the_correction():
    reference = _outcomes(0, set(range(60)))
    candidate = _outcomes(10_000, set(range(66)))  # p = 1/64: enough alone, not against m = 5
    assert choose(reference, [candidate], family_size=1)[0] is candidate
    assert choose(reference, [candidate], family_size=5)[0] is reference
    with pytest.raises(ValueError, match="family_size"):
        choose(reference, [candidate, candidate], family_size=1)


def test_select_run_writes_the_choice_that_the_run_directory_then_means(tmp_path):
    run = tmp_path / "run"
    result = subprocess.run([sys.executable, str(REPO / "train.py"), "--total-timesteps", "200", "--eval-freq", "100",
                             "--eval-episodes", "1", "--select-episodes", "0", "--max-episode-steps", "30",
                             "--out-dir", str(run), "--no-progress-bar", "--no-tensorboard", "--verbose", "0"],
                            capture_output=True, text=True, cwd=REPO, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert run_files(run).model == str(run / "model.zip")  # no selection yet: the final model
    selection = select_run(str(run), episodes=3, progress=lambda _: None)
    # an untrained residual (200 steps < warm-up) is the reference: its curve points equal the step-0 point, so
    # both candidates (the final model is the 200-step point) are screened out by the curve, m stays 2
    assert selection["candidates"] == [] and selection["family_size"] == 2
    assert [c["steps"] for c in selection["screened_out_by_the_curve"]] == [100, 200]
    assert selection["reference"]["model"] == "eval/models/model_0_steps.zip"
    assert selection["chosen"]["model"] == "eval/models/model_0_steps.zip"
    assert json.loads((run / "selection.json").read_text())["chosen"]["steps"] == 0
    assert run_files(run).model == str(run / "eval" / "models" / "model_0_steps.zip")
    assert run_files(run / "model.zip").model == str(run / "model.zip")
    assert selection["final"]["steps"] == 200 and "screened out" in selection["final"]["note"]
    assert np.isclose(selection["final"]["curve_success_rate"], selection["reference"]["success_rate"])
