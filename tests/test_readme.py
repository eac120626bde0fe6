"""The README's settings table and quick start agree with the code."""

import ast
import dataclasses
import re
from pathlib import Path

from nav_gym.envs.config import EnvConfig

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_settings_table_defaults_match_envconfig():
    defaults = {f.name: f.default for f in dataclasses.fields(EnvConfig)}
    rows = re.findall(r"^\| `([a-z_]+)`(?:, `[a-z_]+`)? \| `([^`]+)` \|", README, flags=re.M)
    documented = {name: value for name, value in rows if name in defaults}
    assert len(documented) >= 25
    for name, text in documented.items():
        assert ast.literal_eval(text) == defaults[name], name
    missing = set(defaults) - set(documented) - {"pd_gains"}
    assert not missing, f"settings missing from the README table: {sorted(missing)}"


def test_ci_runs_the_readme_test_command():
    command = 'pip install ".[test]" && python -m pytest -q'
    assert command in README
    assert command in (ROOT / ".ci" / "run").read_text()


def test_versions_table_lists_every_changed_default_with_both_values():
    from nav_gym.versions import V0_SETTINGS

    table = README[README.index("| setting | v0 -> v1 | why |"):]
    table = table[: table.index("\n\n")]
    v1 = EnvConfig()
    for name, v0_value in V0_SETTINGS.items():
        (row,) = [line for line in table.splitlines() if line.startswith(f"| `{name}` |")]
        v0_text, v1_text = re.search(r"v0 `([^`]+)`, v1 `([^`]+)`", row).groups()
        assert ast.literal_eval(v0_text) == v0_value and ast.literal_eval(v1_text) == getattr(v1, name), name
