"""nav_gym.validation: the one check of a setting's value, naming the parameter and the allowed range."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav_gym.validation import (allowed_range, fraction, integer, non_negative, non_negative_int, number, positive,
                                positive_array, positive_int)


@pytest.mark.parametrize("check, value, message", [
    (positive, 0.0, "x must be a finite number > 0, got 0.0"),
    (positive, -1, "x must be a finite number > 0, got -1"),
    (positive, math.inf, "x must be a finite number > 0, got inf"),
    (positive, math.nan, "x must be a finite number > 0, got nan"),
    (positive, True, "x must be a finite number > 0, got True"),  # a bool is not a number here
    (positive, "1", "x must be a finite number > 0, got '1'"),
    (non_negative, -0.5, "x must be a finite number >= 0, got -0.5"),
    (positive_int, 0, "x must be an integer >= 1, got 0"),
    (positive_int, 2.0, "x must be an integer >= 1, got 2.0"),
    (positive_int, False, "x must be an integer >= 1, got False"),
    (non_negative_int, -1, "x must be an integer >= 0, got -1"),
    (fraction, 0.0, "x must be a finite number in (0, 1], got 0.0"),
    (fraction, 1.5, "x must be a finite number in (0, 1], got 1.5"),
])
def test_a_bad_value_is_a_value_error_naming_the_parameter_and_the_range(check, value, message):
    with pytest.raises(ValueError) as error:
        check("x", value)
    assert str(error.value) == message


def test_a_good_value_comes_back_typed():
    assert positive("x", 3) == 3.0 and isinstance(positive("x", 3), float)
    assert positive("x", np.float32(0.5)) == 0.5 and non_negative("x", 0) == 0.0
    assert positive_int("x", np.int64(4)) == 4 and type(positive_int("x", np.int64(4))) is int
    assert fraction("x", 1.0) == 1.0 and fraction("x", 0.0, open_at_zero=False) == 0.0
    assert number("x", 1.0, at_least=1) == 1.0 and integer("x", 5, at_most=5) == 5


def test_ranges_read_as_written():
    assert allowed_range(above=0) == "> 0" and allowed_range(at_least=1) == ">= 1"
    assert allowed_range(at_least=0, below=1) == "in [0, 1)" and allowed_range(above=0, at_most=1) == "in (0, 1]"
    assert allowed_range() == ""
    with pytest.raises(ValueError, match=r"^h must be a finite number in \[0, 1\), got 1.0$"):
        number("h", 1.0, at_least=0, below=1)


def test_arrays_are_checked_entry_by_entry():
    np.testing.assert_array_equal(positive_array("k_h", [1.0, 2.0]), [1.0, 2.0])
    with pytest.raises(ValueError, match=r"^k_h must be finite numbers > 0, got \[1.0, 0.0\]$"):
        positive_array("k_h", [1.0, 0.0])
    with pytest.raises(ValueError, match=r"^k_h must have shape \(3,\), got \(2,\)$"):
        positive_array("k_h", [1.0, 2.0], shape=(3,))


def test_the_configurations_use_it():
    from agents.rl.hyperparameters import SACHyperparameters
    from baselines.reference import ReferenceConfig
    from nav_gym.envs.config import EnvConfig

    for make, message in ((lambda: EnvConfig(sensor_range_max=0.0), "sensor_range_max must be a finite number > 0"),
                          (lambda: ReferenceConfig(kappa=-1.0), "kappa must be a finite number > 0"),
                          (lambda: SACHyperparameters(gamma=1.5), "gamma must be a finite number in (0, 1]")):
        with pytest.raises(ValueError) as error:
            make()
        assert str(error.value).startswith(message)
