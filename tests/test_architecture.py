"""The import graph of nav_gym, baselines and agents: acyclic, and every import points down the floors.

Floors, top to bottom (a module may import its own floor's modules and any floor below, never one above)::

    agents.cli > agents.study > agents.training > agents.rl > baselines > nav_gym.cli > nav_gym.evaluation
    > nav_gym.reporting > nav_gym.envs > nav_gym.control, nav_gym.sensing > nav_gym.sim > nav_gym.kinematics
    > nav_gym.robots > nav_gym.versions, nav_gym.validation

so nav_gym never imports baselines or agents, and baselines never imports agents. The graph is read
with ``ast`` from the sources: module-level imports AND imports inside functions. A function-level
import is allowed only where it points down: the code imports there to keep a heavy dependency
(torch, stable-baselines3, Ray, matplotlib) out of import time, never to get around a cycle.
Imports under ``if TYPE_CHECKING:`` are left out: they exist for annotations and never run.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("nav_gym", "baselines", "agents")

FLOORS: tuple[tuple[str, ...], ...] = (
    ("agents.cli",),
    ("agents.study",),
    ("agents.training",),
    ("agents.rl", "agents"),
    ("baselines",),
    ("nav_gym.cli",),
    ("nav_gym.evaluation",),
    ("nav_gym.reporting",),
    ("nav_gym.envs", "nav_gym"),
    ("nav_gym.control", "nav_gym.sensing"),
    ("nav_gym.sim",),
    ("nav_gym.kinematics",),
    ("nav_gym.robots",),
    ("nav_gym.versions", "nav_gym.validation", "nav_gym._moved"),
)
"""Top to bottom. A name is a module or a package with all its modules; the three package roots
(``agents``, ``nav_gym``: their ``__init__``) stand only for themselves, ``baselines`` for all of it."""
_ROOTS_ONLY = {"agents", "nav_gym"}

MAX_MODULES_PER_FOLDER = 15


def _modules() -> dict[str, Path]:
    modules = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """Returns the repo module an imported name lands in (the longest module prefix), or None (another package)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(module: str, path: Path) -> list[tuple[str, int, bool]]:
    """Returns (imported repo module, line, inside a function) for every import of `module`."""
    found: list[tuple[str, int, bool]] = []
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for other in child.orelse:
                    visit(other, in_function)
                continue
            targets: list[str] = []
            if isinstance(child, ast.Import):
                targets = [alias.name for alias in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = package
                    for _ in range(child.level - 1):
                        anchor = anchor.rpartition(".")[0]
                    base = f"{anchor}.{base}" if base else anchor
                # `from package import module` imports that module; `from module import name` the module
                targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base for alias in child.names]
            for target in targets:
                resolved = _resolve(target)
                if resolved is not None and resolved != module:
                    found.append((resolved, child.lineno, in_function))
            visit(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    visit(ast.parse(path.read_text(), str(path)), False)
    return found


GRAPH = {module: _imports(module, path) for module, path in MODULES.items()}


def floor_of(module: str) -> int:
    """Returns the floor index of `module` (0 the top)."""
    best, best_length = None, -1
    for index, names in enumerate(FLOORS):
        for name in names:
            exact = module == name
            inside = module.startswith(name + ".") and name not in _ROOTS_ONLY
            if (exact or inside) and len(name) > best_length:
                best, best_length = index, len(name)
    if best is None:
        raise AssertionError(f"{module} is on no floor: add it to FLOORS")
    return best


def test_the_graph_sees_every_module_and_its_function_level_imports():
    assert {"nav_gym.envs.env", "baselines.reference.policy", "agents.cli", "agents.study.run"} <= set(MODULES)
    # agents.cli imports the training run inside Train.run (torch stays out of `nav-gym --help`)
    assert any(target == "agents.training.run" and inside for target, _, inside in GRAPH["agents.cli"])
    assert all(target != "nav_gym.envs.config" for target, _, _ in GRAPH["nav_gym.sim.scenes"])  # TYPE_CHECKING only


LAZY = {
    ("agents.cli", "agents.training.run"): "torch and SB3 load when `nav-gym train` runs, not for --help or evaluate",
    ("agents.cli", "agents.training.selection"): "torch and SB3 load when `nav-gym select` runs",
    ("agents.study.compare", "agents.study.run"): "Ray, SB3 and torch load when a study runs",
    ("agents.study.compare", "agents.training.signals"): "SB3 (its callback base class) loads when a study runs",
    ("agents.study.adapter", "agents.training.run"): "torch and SB3 load in the worker that trains",
    ("agents.study.config", "agents.rl.hyperparameters"): "torch loads when a study plans its runs",
    ("agents.rl.loading", "agents.rl.hyperparameters"): "torch loads with a model, not with `import agents`",
}
"""The function-level imports of the repo's own modules, each with the heavy dependency it keeps out of import time."""


def test_function_level_imports_of_the_repo_are_the_known_lazy_ones():
    lazy = {(module, target) for module, imports in GRAPH.items() for target, _, inside in imports if inside}
    assert lazy == set(LAZY)


def test_every_module_is_on_a_floor():
    for module in MODULES:
        floor_of(module)


def upward_imports(graph: dict[str, list[tuple[str, int, bool]]]) -> list[str]:
    """Returns the imports of `graph` that point up the floors."""
    return [f"{module}:{line} imports {target}{' (in a function)' if inside else ''}: "
            f"{FLOORS[floor_of(module)][0]} is below {FLOORS[floor_of(target)][0]}"
            for module, imports in graph.items() for target, line, inside in imports
            if floor_of(target) < floor_of(module)]


def cycles(graph: dict[str, list[tuple[str, int, bool]]]) -> list[str]:
    """Returns one cycle per back edge of a depth-first search of `graph`."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []
    found: list[str] = []

    def visit(module: str) -> None:
        state[module] = 1
        path.append(module)
        for target in dict.fromkeys(target for target, _, _ in graph.get(module, [])):
            if state.get(target) == 1:
                found.append(" -> ".join(path[path.index(target):] + [target]))
            elif target not in state:
                visit(target)
        path.pop()
        state[module] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module)
    return found


def test_every_import_points_down_the_floors():
    upward = upward_imports(GRAPH)
    assert not upward, "\n".join(upward)


def test_the_import_graph_is_acyclic():
    found = cycles(GRAPH)
    assert not found, "\n".join(found)


def test_the_checks_find_an_upward_import_and_a_cycle():
    graph = {"nav_gym.envs.env": [("nav_gym.sim.simulation", 1, False)],
             "nav_gym.sim.simulation": [("nav_gym.sim.scenes", 1, False)],
             "nav_gym.sim.scenes": [("nav_gym.envs.env", 9, True)]}
    assert upward_imports(graph) == ["nav_gym.sim.scenes:9 imports nav_gym.envs.env (in a function): "
                                     "nav_gym.sim is below nav_gym.envs"]
    assert cycles(graph) == ["nav_gym.envs.env -> nav_gym.sim.simulation -> nav_gym.sim.scenes -> nav_gym.envs.env"]
    assert upward_imports({"baselines.ablations": [("agents.rl.residual", 3, False)]})
    assert not upward_imports({"agents.cli": [("nav_gym.envs.config", 3, True)]})


@pytest.mark.parametrize("folder", sorted({p.parent for p in MODULES.values()}), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_folder_holds_more_than_15_modules(folder):
    modules = [p for p in folder.glob("*.py") if p.name not in ("__init__.py", "__main__.py")]
    assert len(modules) <= MAX_MODULES_PER_FOLDER, f"{folder.relative_to(ROOT)}: {len(modules)} modules"
