"""The one syntax of environment settings on the command line, and the error every command raises for a
bad argument.

Every command that takes environment settings takes them as ``--env KEY=VALUE`` (repeatable, the
:data:`EnvSettings` option type), typed by :func:`parse_env_setting` (through
:func:`nav_gym.envs.config.parse_setting`, the same typing the environment's own settings use).
A :class:`CommandError` is reported by :func:`nav_gym.cli.dispatch.run_commands` as one line on
stderr naming the parameter, with exit status 2.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from typing import Annotated, Any

import tyro

from nav_gym.envs.config import parse_setting
from nav_gym.envs.env import DEFAULT_MAX_EPISODE_STEPS
from nav_gym.validation import positive_int

__all__ = ["EnvSettings", "CommandError", "parse_env_setting", "env_settings", "options_of"]

EnvSettings = Annotated[tuple[str, ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="KEY=VALUE")]
"""The type of an ``--env`` option: KEY=VALUE texts, repeatable; :func:`env_settings` types them."""


class CommandError(ValueError):
    """A bad argument: reported as one line on stderr naming the parameter, exit status 2."""


def parse_env_setting(text: str) -> tuple[str, Any]:
    """Returns (key, value) of a ``KEY=VALUE`` setting, typed by :func:`nav_gym.envs.config.parse_setting`
    (JSON if it parses, else a Python literal, lists as tuples: a pair is ``(0.4,1.2)`` or ``[0.4,1.2]``; a bool
    setting from true/false/1/0/yes/no/on/off).

    Raises CommandError naming ``--env`` for text that is not KEY=VALUE, a bool that means nothing, or a
    ``max_episode_steps`` that is not a time limit (an integer >= 1).
    """
    key, sep, raw = str(text).partition("=")
    key = key.strip()
    if not sep or not key.isidentifier():
        raise CommandError(f"--env expects KEY=VALUE (e.g. sensor_noise_std=0.01), got {text!r}")
    try:
        value = parse_setting(key, raw)
    except ValueError as error:
        raise CommandError(f"--env {text}: {error}") from None
    if key == "max_episode_steps":  # gym.make reads None or a count <= 0 as no time limit: a stall never ends
        try:
            positive_int("--env max_episode_steps", value)
        except ValueError:
            raise CommandError(f"--env max_episode_steps must be an integer >= 1 (control steps; the env id's "
                               f"default is {DEFAULT_MAX_EPISODE_STEPS}), got {raw!r}") from None
    return key, value


def env_settings(texts: Iterable[str]) -> dict[str, Any]:
    """Returns the settings of repeated ``--env KEY=VALUE`` texts as a dict (a later KEY wins)."""
    return dict(parse_env_setting(text) for text in texts)



def options_of(chosen: Any, defaults: Any, skip: Sequence[str] = (), repeated: Sequence[str] = ()) -> list[str]:
    """Returns the options of a command dataclass `chosen` that differ from `defaults`: the command line that asks
    for it (``--flag`` / ``--no-flag`` for booleans; a field in `repeated`, such as ``env``, once per value)."""
    argv: list[str] = []
    for field in dataclasses.fields(chosen):
        value = getattr(chosen, field.name)
        if field.name in skip or value == getattr(defaults, field.name):
            continue
        flag = f"--{field.name.replace('_', '-')}"
        if isinstance(value, bool):
            argv.append(flag if value else f"--no-{flag[2:]}")
        elif isinstance(value, tuple) and field.name in repeated:
            argv += [part for item in value for part in (flag, str(item))]
        elif isinstance(value, tuple):
            argv += [flag, *map(str, value)]
        else:
            argv += [flag, str(value)]
    return argv
