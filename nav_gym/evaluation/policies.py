"""Policies as nav_gym sees them: the protocol they follow and the registry of named ones.

The registry holds ``"module:attribute"`` entry points, imported only when used.

As ``gym.register`` names an environment by the string of its entry point, a policy is named
here by the string of a class (or function) with ``from_env(env) -> policy``; nothing is
imported until :func:`load_policy_factory` is called, so ``nav_gym`` never imports the packages
built on top of it (``baselines``, ``agents``): dependencies run one way, nav_gym <- baselines
<- agents <- the command line.

* :data:`POLICY_ENTRY_POINTS`: the built-in names (the reference controller, its ablations and the
  privileged oracle planner, :data:`PRIVILEGED_POLICIES`);
  :func:`register_policy` adds one.
* :data:`SAVED_POLICY_LOADER`: the entry point that loads a saved policy from a path (a training
  run of ``train.py``); it returns an object with ``predict`` and, optionally, ``env_id`` and
  ``env_kwargs``: the environment it was trained on, which the evaluation then uses.

The protocol every policy follows is :class:`Policy` (stable-baselines3's ``predict``); a policy
may add :class:`Diagnosed`'s ``diagnostics()``, which :func:`diagnostics_of` reads.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Policy", "Diagnosed", "diagnostics_of", "POLICY_ENTRY_POINTS", "PRIVILEGED_POLICIES", "SAVED_POLICY_LOADER",
           "register_policy", "load_entry_point", "load_policy_factory", "load_saved_policy"]


class Policy(Protocol):
    """The stable-baselines3 predictor protocol that every evaluated policy implements."""

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Returns (action, state) for one observation (or a batch: a leading axis on every key)."""


@runtime_checkable
class Diagnosed(Protocol):
    """A policy that reports the quantities behind its last action: the optional half of the protocol.

    ``diagnostics()`` returns a mapping from the paper's names to the values the last ``predict``
    computed (floats for one observation; arrays with a leading batch axis after a batch), and an
    empty mapping before the first call. It is read, never written: calling it changes nothing.
    The reference controller (``baselines.reference.policy.ReferencePolicy``) and its ablations report

    ==========  ==================================================================
    key         quantity
    ==========  ==================================================================
    phi         navigation function (8) at x_e
    beta        obstacle function beta = beta_w prod_i beta_i (9), with beta_w (6)
    y_a         sub-task function (14)
    u_e         end-effector command u_e = -K_e grad phi (12), (3,)
    u_m         null-space command (20), (n,)
    sigma_min   smallest singular value of J_e (Remark 4)
    ==========  ==================================================================

    A wrapper forwards its inner policy's (:func:`diagnostics_of`): the residual environment
    wrapper and a saved residual policy report their reference's, a saved pure-RL policy none.
    :func:`nav_gym.evaluation.episode.run_episode` records ``phi`` and ``y_a`` in the episode's trace.
    """

    def diagnostics(self) -> Mapping[str, Any]:
        """Returns the quantities behind the last ``predict`` call (empty before the first)."""


def diagnostics_of(policy: Any) -> Mapping[str, Any]:
    """Returns ``policy.diagnostics()``, or an empty mapping if the policy does not report any (:class:`Diagnosed`)."""
    return policy.diagnostics() if isinstance(policy, Diagnosed) else {}


POLICY_ENTRY_POINTS: dict[str, str] = {
    "reference": "baselines.reference:ReferencePolicy",
    "reference_as_printed": "baselines.ablations:AsPrintedPolicy",
    "no_null_space": "baselines.ablations:NoNullSpacePolicy",
    "no_obstacles": "baselines.ablations:NoObstaclesPolicy",
    "oracle": "baselines.oracle:OraclePolicy",
}
"""Built-in policy names and their entry points (an object with ``from_env(env)``)."""

PRIVILEGED_POLICIES: frozenset[str] = frozenset({"oracle"})
"""Registered policies that read the true scene (obstacles, start) instead of acting from observations alone:
results label them "privileged" (``nav_gym.reporting.summary.policy_label``). Every other policy sees only observations."""

SAVED_POLICY_LOADER = "agents.rl.loading:load_trained_policy"
"""Entry point of the function that loads a saved policy from a path."""


def register_policy(name: str, entry_point: str) -> None:
    """Registers ``name`` -> ``entry_point`` ("module:attribute"); raises ValueError for a malformed one."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"name must be an identifier, got {name!r}")
    module, sep, attribute = str(entry_point).partition(":")
    if not (module and sep and attribute):
        raise ValueError(f"entry_point must be 'module:attribute', got {entry_point!r}")
    POLICY_ENTRY_POINTS[name] = entry_point


def load_entry_point(entry_point: str) -> Any:
    """Returns the object an entry point "module:attribute[.attribute]" names, importing its module.

    Raises ImportError (one line) if the module or attribute does not exist.
    """
    module_name, _, attribute = entry_point.partition(":")
    try:
        target: Any = importlib.import_module(module_name)
    except ImportError as error:
        raise ImportError(f"cannot import {module_name!r} for the entry point {entry_point!r}: {error}") from None
    for part in attribute.split("."):
        try:
            target = getattr(target, part)
        except AttributeError:
            raise ImportError(f"{module_name!r} has no {attribute!r} (entry point {entry_point!r})") from None
    return target


def load_policy_factory(name: str) -> Callable[[Any], Any]:
    """Returns ``env -> policy`` for the built-in policy ``name`` (KeyError if it is not registered)."""
    return load_entry_point(POLICY_ENTRY_POINTS[name]).from_env


def load_saved_policy(path: str) -> Any:
    """Returns the policy saved at ``path`` through :data:`SAVED_POLICY_LOADER`."""
    return load_entry_point(SAVED_POLICY_LOADER)(path)
