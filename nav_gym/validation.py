"""The one check of a setting's value where it enters, and the one error message of a bad value.

Settings are checked once, at the boundary where they enter: a typed configuration's construction
(:class:`nav_gym.envs.config.EnvConfig`, :class:`baselines.reference.config.ReferenceConfig`, the
hyperparameters of :mod:`agents.rl.hyperparameters`, the study), a public class's constructor or a
command's options. Code below that boundary, per step and per substep, checks nothing again.

Every error is a ValueError that names the parameter and the allowed range, in one form::

    kappa must be a finite number > 0, got -1.0
    n_envs must be an integer >= 1, got 0
    gamma must be a finite number in (0, 1], got 1.5
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["number", "integer", "positive", "non_negative", "positive_int", "non_negative_int", "fraction",
           "positive_array", "allowed_range"]


def allowed_range(above: float | None = None, at_least: float | None = None, below: float | None = None,
                  at_most: float | None = None) -> str:
    """Returns the range text of an error: "> 0", ">= 1", "in (0, 1]", "in [0, 1)" ("" when unbounded)."""
    low = f"> {above:g}" if above is not None else f">= {at_least:g}" if at_least is not None else ""
    high = f"< {below:g}" if below is not None else f"<= {at_most:g}" if at_most is not None else ""
    if low and high:
        left = "(" if above is not None else "["
        right = ")" if below is not None else "]"
        lo = above if above is not None else at_least
        hi = below if below is not None else at_most
        return f"in {left}{lo:g}, {hi:g}{right}"
    return low or high


def _inside(value: float, above: float | None, at_least: float | None, below: float | None,
            at_most: float | None) -> bool:
    return ((above is None or value > above) and (at_least is None or value >= at_least)
            and (below is None or value < below) and (at_most is None or value <= at_most))


def _is_real(value: Any) -> bool:
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))


def number(name: str, value: Any, *, above: float | None = None, at_least: float | None = None,
           below: float | None = None, at_most: float | None = None) -> float:
    """Returns `value` as a float; raises ValueError naming `name` and the range unless it is a finite real
    number (not a bool) inside the range."""
    if not (_is_real(value) and math.isfinite(value) and _inside(value, above, at_least, below, at_most)):
        rule = allowed_range(above, at_least, below, at_most)
        raise ValueError(f"{name} must be a finite number{' ' + rule if rule else ''}, got {value!r}")
    return float(value)


def integer(name: str, value: Any, *, at_least: int | None = None, at_most: int | None = None) -> int:
    """Returns `value` as an int; raises ValueError naming `name` and the range unless it is an integer (not a
    bool) inside the range."""
    if not (_is_real(value) and isinstance(value, (int, np.integer)) and _inside(value, None, at_least, None, at_most)):
        rule = allowed_range(at_least=at_least, at_most=at_most)
        raise ValueError(f"{name} must be an integer{' ' + rule if rule else ''}, got {value!r}")
    return int(value)


def positive(name: str, value: Any) -> float:
    """Returns `value` as a float; raises ValueError unless it is a finite number > 0."""
    return number(name, value, above=0)


def non_negative(name: str, value: Any) -> float:
    """Returns `value` as a float; raises ValueError unless it is a finite number >= 0."""
    return number(name, value, at_least=0)


def positive_int(name: str, value: Any) -> int:
    """Returns `value` as an int; raises ValueError unless it is an integer >= 1."""
    return integer(name, value, at_least=1)


def non_negative_int(name: str, value: Any) -> int:
    """Returns `value` as an int; raises ValueError unless it is an integer >= 0."""
    return integer(name, value, at_least=0)


def fraction(name: str, value: Any, *, open_at_zero: bool = True) -> float:
    """Returns `value` as a float; raises ValueError unless it lies in (0, 1] (`open_at_zero`) or [0, 1]."""
    return number(name, value, above=0, at_most=1) if open_at_zero else number(name, value, at_least=0, at_most=1)


def positive_array(name: str, value: Any, shape: Sequence[int] | None = None) -> np.ndarray:
    """Returns `value` as a float64 array; raises ValueError naming `name` unless every entry is a finite number
    > 0 (and, given `shape`, the array has that shape)."""
    array = np.asarray(value, dtype=np.float64)
    if shape is not None and array.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {array.shape}")
    if not (np.all(np.isfinite(array)) and np.all(array > 0.0)):
        entries = array.tolist() if array.ndim else float(array)
        raise ValueError(f"{name} must be finite numbers > 0, got {entries}")
    return array
