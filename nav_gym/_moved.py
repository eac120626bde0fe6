"""Module paths that moved, and the import hook that keeps code written against them working.

:data:`MOVED` maps each module path that no longer exists to the module that now holds its code.
Importing an old path gives the new module itself (the same object: classes compare equal and
models pickled under an old path, an SB3 ``model.zip`` of an earlier run, still load) and warns
once with a DeprecationWarning naming the new path. ``python -m <old path>`` is refused with a
message naming the new one. A module that became a package of the same name (``nav_gym.sim``,
``nav_gym.evaluation``, ``baselines.reference``, ``agents.study``, ...) is not listed: the
package re-exports that module's public names.

Importing :mod:`nav_gym` installs the hook (:func:`install`), and ``baselines`` and ``agents``
import nav_gym first, so an old path of any of the three packages resolves. The hook is the last
finder on ``sys.meta_path``: a module that exists under a listed path is always found first.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings
from collections.abc import Callable
from typing import Any

__all__ = ["MOVED", "MOVED_NAMES", "install", "moved_names"]

MOVED: dict[str, str] = {
    "nav_gym.env": "nav_gym.envs.env",
    "nav_gym.config": "nav_gym.envs.config",
    "nav_gym.reward": "nav_gym.envs.reward",
    "nav_gym.reset_options": "nav_gym.envs.reset_options",
    "nav_gym.bullet_client": "nav_gym.sim.bullet_client",
    "nav_gym.obstacles": "nav_gym.sim.obstacles",
    "nav_gym.scenes": "nav_gym.sim.scenes",
    "nav_gym.rendering": "nav_gym.sim.rendering",
    "nav_gym.actuation": "nav_gym.control.actuation",
    "nav_gym.control_modes": "nav_gym.control.modes",
    "nav_gym.stability": "nav_gym.control.stability",
    "nav_gym.sensors": "nav_gym.sensing.sensor",
    "nav_gym.ray_sensor": "nav_gym.sensing.rays",
    "nav_gym.sensing_world": "nav_gym.sensing.world",
    "nav_gym.kinematics_kernels": "nav_gym.kinematics.kernels",
    "nav_gym.sensor_layout": "nav_gym.kinematics.layouts",
    "nav_gym.policies": "nav_gym.evaluation.policies",
    "nav_gym.episode": "nav_gym.evaluation.episode",
    "nav_gym.runner": "nav_gym.evaluation.runner",
    "nav_gym.suites": "nav_gym.evaluation.suites",
    "nav_gym.eval_output": "nav_gym.evaluation.output",
    "nav_gym.progress": "nav_gym.evaluation.progress",
    "nav_gym.statistics": "nav_gym.reporting.statistics",
    "nav_gym.summary": "nav_gym.reporting.summary",
    "nav_gym.result_files": "nav_gym.reporting.result_files",
    "nav_gym.episode_plot": "nav_gym.reporting.plots",
    "nav_gym.video": "nav_gym.reporting.video",
    "nav_gym.bench": "nav_gym.cli.bench",
    "baselines.navigation_kernels": "baselines.navigation.kernels",
    "baselines.reference_config": "baselines.reference.config",
    "baselines.reference_kernels": "baselines.reference.kernels",
    "agents.residual": "agents.rl.residual",
    "agents.observation": "agents.rl.observation",
    "agents.algorithms": "agents.rl.algorithms",
    "agents.relabelling": "agents.rl.relabelling",
    "agents.hyperparameters": "agents.rl.hyperparameters",
    "agents.run_dir": "agents.rl.run_files",
    "agents.loading": "agents.rl.loading",
    "agents.rl.reference_share": "agents.rl.batch_shares",
    "agents.sb3": "agents.training.sb3",
    "agents.train_args": "agents.training.settings",
    "agents.checkpoints": "agents.training.checkpoints",
    "agents.resume": "agents.training.resume",
    "agents.signals": "agents.training.signals",
    "agents.periodic_evaluation": "agents.training.periodic_evaluation",
    "agents.study_tasks": "agents.study.tasks",
    "agents.study_ray": "agents.study.scheduling",
    "agents.study_curves": "agents.study.curves",
    "agents.study_videos": "agents.study.videos",
    "agents.study_report": "agents.study.report",
    "agents.study_run": "agents.study.run",
    "agents.study_adapter": "agents.study.adapter",
    "agents.study_cli": "agents.study.compare",
}
"""Old module path -> the module that holds its code now."""

MOVED_NAMES: dict[str, dict[str, str]] = {
    "agents.training": {"main": "agents.cli.train_main"},
    "agents.training.settings": {"Train": "agents.training.settings.TrainSettings (the command: agents.cli.Train)"},
    "agents.study.compare": {"main": "agents.cli.compare_main"},
}
"""Module -> {a name it no longer has: where that is now}, for the names code imported from the old paths."""


def _importer_stacklevel() -> int:
    """Returns the warnings stacklevel of the code that imports: the first frame outside this module and the
    import system (whose frames ``warnings`` itself skips, so they are not counted)."""
    frame, level = sys._getframe(1), 1
    while frame is not None:
        name = frame.f_code.co_filename
        if "importlib" in name and "_bootstrap" in name:  # skipped by warnings: not counted
            frame = frame.f_back
            continue
        if name != __file__ and name != importlib.__file__:
            return level
        frame, level = frame.f_back, level + 1
    return level


class _Alias(importlib.abc.Loader):
    """Loads an old path as the module that replaced it."""

    def __init__(self, new: str) -> None:
        self.new = new
        self._spec: importlib.machinery.ModuleSpec | None = None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        warnings.warn(f"{spec.name} is now {self.new}: import it from there", DeprecationWarning,
                      stacklevel=_importer_stacklevel())
        module = importlib.import_module(self.new)
        self._spec = module.__spec__
        return module

    def exec_module(self, module: types.ModuleType) -> None:
        module.__spec__ = self._spec  # the import system set the old path's spec on it; the module keeps its own

    def get_code(self, fullname: str) -> None:
        """``python -m <old path>`` (runpy asks for the code): refused, naming the new place."""
        raise ImportError(f"{fullname} is now {self.new}; the commands are `nav-gym evaluate|train|compare|bench` "
                          "(python -m agents.cli ...)")


class _MovedFinder(importlib.abc.MetaPathFinder):
    """Finds the paths of :data:`MOVED`."""

    def find_spec(self, fullname: str, path: object = None, target: object = None
                  ) -> importlib.machinery.ModuleSpec | None:
        new = MOVED.get(fullname)
        return None if new is None else importlib.machinery.ModuleSpec(fullname, _Alias(new))


def moved_names(module: str) -> Callable[[str], Any]:
    """Returns the module ``__getattr__`` of `module` that answers a name of :data:`MOVED_NAMES` with an
    ImportError naming its new place (``from agents.training import main`` says where ``main`` went)."""
    moved = MOVED_NAMES[module]

    def __getattr__(name: str) -> Any:
        if name in moved:
            raise ImportError(f"{module}.{name} is now {moved[name]}")
        raise AttributeError(f"module {module!r} has no attribute {name!r}")

    return __getattr__


def install() -> None:
    """Appends the finder of moved paths to ``sys.meta_path`` (once)."""
    if not any(isinstance(finder, _MovedFinder) for finder in sys.meta_path):
        sys.meta_path.append(_MovedFinder())
