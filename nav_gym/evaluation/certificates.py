"""Certified suites: which held-out episodes a privileged planner solved, read by the evaluation.

A certificate is a JSON file, ``results/certified/<env name>/<robot>/<scenario>.json`` (``<env name>``
is the id without its namespace, e.g. ``RedundantArmNav-v2``), written by ``scripts/certify.py``
with the oracle planner of ``baselines.oracle``. It holds the env id, robot, scenario and the
settings its scenes were drawn with (``env_kwargs``), the planner and its settings, the git
commit and the command, and one entry per episode: ``seed``, ``solvable`` (a path from q(0) to a
goal configuration was found and re-checked densely under the planner's rules), ``status``
("solved", "timeout" or "no_goal_configuration"), ``plan_time`` (s) and what the plan looked like.

An episode is *solvable* if its certificate says so: a found path is a proof that the scene can
be solved kinematically; an unsolved episode is "not shown solvable" (the planner may have run
out of time), which is why a scenario with a low solvable share is treated as a defect of its
sampler, not as a ceiling.

:func:`find_certificate` looks for the certificate of an evaluation's (env id, robot, scenario)
under ``results/certified`` of the working directory and of the source tree nav_gym was imported
from. It applies only if its scenes are the evaluation's: the same env id, robot and scenario,
and the same settings apart from those that never change a scene or its rules
(:data:`SCENE_NEUTRAL_SETTINGS`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["CERTIFIED_DIR", "SCENE_NEUTRAL_SETTINGS", "Certificate", "certificate_path", "certificate_roots",
           "find_certificate", "read_certificate"]

CERTIFIED_DIR = Path("results") / "certified"
"""Where certificates live, relative to a checkout's root."""

SCENE_NEUTRAL_SETTINGS: frozenset[str] = frozenset({
    "max_episode_steps", "sensor_noise_std", "sensor_dropout", "clearance_metric", "reward_type",
    "progress_weight", "distance_weight", "success_reward", "collision_penalty", "boundary_penalty",
    "terminate_on_collision", "terminate_on_boundary"})
"""Settings that change neither a scene (it is drawn at reset before anything they touch) nor what a
collision is, so a certificate made without them still applies."""


@dataclasses.dataclass(frozen=True)
class Certificate:
    """A certificate read from ``path`` (:attr:`relative` is its path under its checkout's root)."""

    path: Path
    relative: str
    data: dict[str, Any]

    @property
    def solvable(self) -> dict[int, bool]:
        """Returns seed -> solvable of every certified episode."""
        return {int(e["seed"]): bool(e["solvable"]) for e in self.data["episodes"]}

    @property
    def digest(self) -> str:
        """Returns the SHA-1 of the file's bytes (which certificate an evaluation read)."""
        return hashlib.sha1(self.path.read_bytes()).hexdigest()


def certificate_path(root: Path, env_id: str, robot: str, scenario: str) -> Path:
    """Returns where the certificate of (env_id, robot, scenario) lives under a checkout's ``root``."""
    return Path(root) / CERTIFIED_DIR / env_id.split(":", 1)[-1].split("/")[-1] / robot / f"{scenario}.json"


def certificate_roots() -> list[Path]:
    """Returns the checkouts searched for certificates: the working directory, then the source tree nav_gym
    was imported from (if it is one)."""
    roots = [Path.cwd().resolve(), Path(__file__).resolve().parents[2]]
    return list(dict.fromkeys(roots))


def read_certificate(path: Path, root: Path) -> Certificate:
    """Returns the certificate at ``path`` (``root``: its checkout). Raises ValueError naming the file if it is
    not a certificate."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
            raise ValueError("no episodes list")
        for entry in data["episodes"]:
            int(entry["seed"]), bool(entry["solvable"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{path} is not a certificate of nav_gym.evaluation.certificates: {error}") from None
    return Certificate(Path(path), Path(path).resolve().relative_to(Path(root).resolve()).as_posix(), data)


def _scene_settings(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in kwargs.items() if k not in SCENE_NEUTRAL_SETTINGS and k not in ("robot", "scenario")}


def find_certificate(env_id: str, robot: str, scenario: str, env_kwargs: Mapping[str, Any],
                     roots: list[Path] | None = None) -> Certificate | None:
    """Returns the certificate whose scenes are those of an evaluation of (env_id, robot, scenario) with
    ``env_kwargs`` (its settings; robot and scenario are ignored there), or None if there is none."""
    bare = env_id.split(":", 1)[-1]
    for root in roots if roots is not None else certificate_roots():
        path = certificate_path(root, bare, robot, scenario)
        if not path.is_file():
            continue
        certificate = read_certificate(path, root)
        data = certificate.data
        if (data.get("env_id") == bare and data.get("robot") == robot and data.get("scenario") == scenario
                and _scene_settings(data.get("env_kwargs") or {}) == _scene_settings(env_kwargs)):
            return certificate
    return None
