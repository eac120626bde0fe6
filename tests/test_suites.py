"""nav_gym.evaluation.suites: the suites as data agree with the environment and with the committed reference results."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from nav_gym.envs.config import SCENARIOS, EnvConfig
from nav_gym.evaluation.suites import REFERENCE_SUITE, SETTINGS, Suite, setting

ROOT = Path(__file__).resolve().parents[1]


def test_every_setting_is_a_valid_environment_configuration():
    assert set(SCENARIOS) <= set(SETTINGS)
    for name in SETTINGS:
        scenario, fields = setting(name)
        assert EnvConfig(scenario=scenario, **fields).scenario == scenario
    assert setting("cluttered_noisy") == ("cluttered", {"sensor_noise_std": 0.01, "sensor_dropout": 0.05})
    with pytest.raises(ValueError, match="setting must be one of"):
        setting("moon")


def test_every_committed_reference_suite_run_is_one_of_the_reference_suite():
    runs = sorted((ROOT / "results" / "reference_suite").glob("*/*/*/summary.csv"))
    assert len(runs) >= 12  # v0: 2 robots x 3 policies; v1: 2 robots x 2 policies; v1_surface_sensing
    for path in runs:
        robot, policy = path.parent.parent.name, path.parent.name
        assert robot in REFERENCE_SUITE.robots and policy in REFERENCE_SUITE.policies, path
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        scenarios = {r["scenario"] for r in rows}
        assert scenarios <= set(REFERENCE_SUITE.settings), path
        if path.parents[2].name in ("v0", "v1"):  # the full suites (v1_surface_sensing ran a subset)
            assert scenarios == set(REFERENCE_SUITE.settings), path
        assert {int(r["n"]) for r in rows} == {REFERENCE_SUITE.episodes}, path


def test_the_reference_suite_script_reads_the_suite_from_the_package():
    script = (ROOT / "scripts" / "reference_suite.sh").read_text()
    assert "from nav_gym.evaluation.suites import REFERENCE_SUITE" in script
    assert "kuka_iiwa panda" not in script and "no_null_space no_obstacles" not in script


@pytest.mark.parametrize("field, value", [("robots", ("ur5",)), ("settings", ("moon",)), ("policies", ()),
                                          ("episodes", 0)])
def test_a_bad_suite_is_a_value_error_naming_the_field(field, value):
    kwargs = dict(robots=("kuka_iiwa",), settings=("sparse",), policies=("reference",))
    with pytest.raises(ValueError, match=field[:-1]):
        Suite(**{**kwargs, field: value})
