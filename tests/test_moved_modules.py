"""Module paths of the earlier flat layout keep working (nav_gym._moved), and the public names are where users
import them from."""

from __future__ import annotations

import importlib
import importlib.util
import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

from nav_gym._moved import MOVED
from subprocess_env import python_env

ROOT = Path(__file__).resolve().parents[1]


def _file_of(module: str) -> Path:
    return ROOT / (module.replace(".", "/") + ".py")


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # the alias warns; test_an_old_path_warns_once checks it
@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_path_is_gone_and_imports_as_its_new_module(old):
    new = MOVED[old]
    assert not _file_of(old).exists() and not (ROOT / old.replace(".", "/")).is_dir(), f"{old} still exists"
    assert _file_of(new).is_file(), f"{new} is not a module of the repo"
    assert importlib.import_module(old) is importlib.import_module(new)
    assert importlib.import_module(new).__spec__.name == new  # the module keeps its own spec


def test_an_old_path_warns_once_naming_the_new_one():
    code = ("import warnings; warnings.simplefilter('error', DeprecationWarning)\n"
            "import nav_gym\n"
            "try:\n    from nav_gym.config import EnvConfig\nexcept DeprecationWarning as w:\n    print(w)")
    result = subprocess.run([sys.executable, "-c", code], env=python_env(), capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "nav_gym.config is now nav_gym.envs.config: import it from there"


def test_an_object_pickled_under_an_old_path_loads():
    # protocol 0 names the class by module and name, as a model saved before the move does
    from agents.rl.run_files import RunFiles

    assert pickle.loads(b"cagents.run_dir\nRunFiles\np0\n.") is RunFiles


def test_python_dash_m_of_an_old_path_names_the_new_place():
    result = subprocess.run([sys.executable, "-m", "agents.study_cli", "--help"], env=python_env(),
                            capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert "agents.study_cli is now agents.study.compare" in result.stderr and "nav-gym" in result.stderr


def test_an_unknown_path_is_still_an_import_error():
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("nav_gym.no_such_module")
    assert importlib.util.find_spec("agents.no_such_module") is None


def test_public_names():
    import agents
    import baselines
    import nav_gym
    from nav_gym.envs.env import RedundantArmNavEnv

    assert nav_gym.RedundantArmNavEnv is RedundantArmNavEnv
    for env_id in (nav_gym.ENV_ID, nav_gym.ENV_ID_V0):
        env = gym.make(env_id)
        try:
            assert isinstance(env.unwrapped, RedundantArmNavEnv)
        finally:
            env.close()
    for package in (nav_gym, baselines, agents):
        for name in package.__all__:
            assert getattr(package, name) is not None, f"{package.__name__}.{name}"
    from baselines.reference.policy import ReferencePolicy

    assert baselines.ReferencePolicy is ReferencePolicy
    # packages that stand where a module was re-export its names
    from nav_gym.evaluation import evaluate
    from nav_gym.evaluation.evaluator import evaluate as evaluator_evaluate
    from nav_gym.sim import Simulation
    from nav_gym.sim.simulation import Simulation as SimulationClass

    assert evaluate is evaluator_evaluate and Simulation is SimulationClass


@pytest.mark.parametrize("module, name, new", [
    ("agents.training", "main", "agents.cli.train_main"),
    ("agents.training.settings", "Train", "agents.training.settings.TrainSettings"),
    ("agents.study.compare", "main", "agents.cli.compare_main"),
    ("agents.train_args", "Train", "agents.training.settings.TrainSettings"),  # through the old module path
])
def test_a_moved_name_fails_naming_its_new_place(module, name, new):
    with pytest.raises(ImportError, match=f"is now {new}"):
        exec(f"from {module} import {name}", {})
    with pytest.raises(AttributeError):
        getattr(importlib.import_module(module), "no_such_name")
