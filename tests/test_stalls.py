"""The reference's stalls and how a method's paired episodes end, counted against a hand-made table."""

from __future__ import annotations

import pandas as pd
import pytest

from agents.study.stalls import stall_escapes


def _episodes(policy: str, outcomes: list[str], finals: list[float], scenario: str = "shelf") -> pd.DataFrame:
    return pd.DataFrame({"policy": policy, "scenario": scenario, "seed": range(100000, 100000 + len(outcomes)),
                         "outcome": outcomes, "final_distance": finals})


def test_each_paired_episode_of_a_stall_is_counted_by_how_it_ends():
    reference = _episodes("reference", ["timeout", "timeout", "success", "collision", "timeout", "timeout"],
                          [0.50, 0.40, 0.01, 0.30, 0.60, 0.20])
    # Two training seeds of the method: A escapes two stalls; B collides near the goal once (not "nearer": it did
    # not stall) and stalls 0.10 m nearer once.
    method_a = _episodes("m", ["success", "timeout", "timeout", "timeout", "success", "timeout"],
                         [0.01, 0.39, 0.40, 0.10, 0.02, 0.21])
    method_b = _episodes("m", ["collision", "timeout", "success", "success", "timeout", "joint_limit"],
                         [0.44, 0.30, 0.01, 0.01, 0.58, 0.20])
    episodes = pd.concat([reference, method_a, method_b, _episodes("m", ["success"], [0.0], scenario="sparse")])
    result = stall_escapes(episodes, "shelf", "m")
    assert result["stalls"] == 4 and result["pairs"] == 8  # seeds 100000, 100001, 100004, 100005, twice
    assert (result["escaped"], result["collided"], result["stalled"], result["other"]) == (2, 1, 4, 1)
    # Stalled too and >= 0.05 m nearer: B's 0.30 against 0.40 (seed 100001) only; A's 0.39 and 0.21 are not.
    assert result["closer"] == 1
    assert result["median_final_distance_reference"] == pytest.approx(0.45)  # of 0.50, 0.40, 0.60, 0.20
    # 0.01 0.02 0.20 0.21 | 0.30 0.39 0.44 0.58
    assert result["median_final_distance"] == pytest.approx((0.21 + 0.30) / 2)


def test_no_episodes_of_either_side_is_none():
    reference = _episodes("reference", ["timeout"], [0.5])
    assert stall_escapes(reference, "shelf", "m") is None
    assert stall_escapes(_episodes("m", ["success"], [0.0]), "shelf", "m") is None
