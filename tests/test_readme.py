"""The README and docs/ agree with the code and the committed results, and stay a user's documents.

The settings and versions tables live in docs/environment.md; the README carries the quick start
(the command CI runs), the headline rows of the reference suite (checked against the suite's
committed table) and the study's answer (checked against the study's summary.json).
"""

import ast
import dataclasses
import json
import re
from pathlib import Path

import pytest

from nav_gym.envs.config import EnvConfig

ROOT = Path(__file__).resolve().parents[1]
README_PATH = ROOT / "README.md"
README = README_PATH.read_text()
ENVIRONMENT = (ROOT / "docs" / "environment.md").read_text()
DOCS = sorted((ROOT / "docs").glob("*.md"))
MAX_README_LINES = 200

LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
PROCESS_WORDS = re.compile(
    r"\bsessions?\b|\bthis round\b|\b(?:first|second|third|last|next|previous) round\b|\bissues? #?[0-9]+\b"
    r"|\bpre-merge\b|\bsince-removed\b", re.I)


def _table(text: str, header: str) -> list[list[str]]:
    """Returns the rows (cells stripped) of the markdown table whose header line starts with ``header``."""
    start = text.index(header)
    lines = text[start:].split("\n\n", 1)[0].splitlines()
    return [[cell.strip() for cell in line.strip().strip("|").split("|")] for line in lines[2:]]


def _section(text: str, heading: str) -> str:
    """Returns the text under the markdown heading ``heading`` up to the next heading of any level."""
    start = text.index(heading) + len(heading)
    following = re.search(r"^#", text[start:], flags=re.M)
    return text[start:start + following.start()] if following else text[start:]


def test_settings_table_defaults_match_envconfig():
    defaults = {f.name: f.default for f in dataclasses.fields(EnvConfig)}
    rows = re.findall(r"^\| `([a-z_]+)`(?:, `[a-z_]+`)? \| `([^`]+)` \|", ENVIRONMENT, flags=re.M)
    documented = {name: value for name, value in rows if name in defaults}
    assert len(documented) >= 25
    for name, text in documented.items():
        assert ast.literal_eval(text) == defaults[name], name
    missing = set(defaults) - set(documented) - {"pd_gains"}
    assert not missing, f"settings missing from the docs/environment.md table: {sorted(missing)}"
    assert "| `rise_gains`, `pd_gains` |" in ENVIRONMENT


def test_ci_runs_the_readme_test_command():
    command = 'pip install ".[test]" && python -m pytest -q'
    assert command in README
    assert command in (ROOT / ".ci" / "run").read_text()


def test_quick_start_is_the_two_commands():
    blocks = re.findall(r"```bash\n(.*?)```", _section(README, "## Quick start"), flags=re.S)
    assert [block.strip() for block in blocks] == ["pip install . && nav-gym evaluate",
                                                   'pip install ".[test]" && python -m pytest -q']


def test_versions_table_lists_every_changed_default_with_both_values():
    from nav_gym.versions import V0_SETTINGS

    table = ENVIRONMENT[ENVIRONMENT.index("| setting | v0 -> v1 | why |"):]
    table = table[: table.index("\n\n")]
    v1 = EnvConfig()
    for name, v0_value in V0_SETTINGS.items():
        (row,) = [line for line in table.splitlines() if line.startswith(f"| `{name}` |")]
        v0_text, v1_text = re.search(r"v0 `([^`]+)`, v1 `([^`]+)`", row).groups()
        assert ast.literal_eval(v0_text) == v0_value and ast.literal_eval(v1_text) == getattr(v1, name), name
    assert len(table.splitlines()) == 2 + len(V0_SETTINGS), "a row for a setting v1 did not change"


def test_scenario_tables_name_the_registered_scenarios_in_order():
    """The built-in scenarios, in registration order; a scenario added later needs no row (docs/extending.md)."""
    from nav_gym.envs.config import SCENARIOS

    for name, text in (("README.md", README), ("docs/environment.md", ENVIRONMENT)):
        documented = [row[0].strip("`") for row in _table(text, "| scenario | obstacles |")]
        assert len(documented) >= 4 and documented == list(SCENARIOS)[:len(documented)], name


def test_the_readme_stays_short():
    lines = len(README.splitlines())
    assert lines <= MAX_README_LINES, f"README.md has {lines} lines; move detail into docs/"


def _suite_table_rows() -> dict[tuple[str, str, str], list[str]]:
    """The committed suite table the README's key results cite, by (robot, policy, scenario)."""
    cited = re.search(r"python (?:scripts)/suite_table\.py (results/reference_suite/[\w./-]+)", README)
    assert cited, "the README's key results name the command that made the reference suite table"
    rows = _table((ROOT / cited[1] / "table.md").read_text(), "| env | robot | policy | scenario |")
    return {(row[1], row[2], row[3]): row for row in rows}


def test_readme_reference_rows_are_the_committed_suite_table():
    suite = _suite_table_rows()
    header = "| robot | scenario | success % | collision % |"
    assert "solvable" in README[README.index(header):].splitlines()[0], "the oracle's solvable share has a column"
    rows = _table(README, header)
    assert len(rows) >= 4
    for robot, scenario, success, collision, *_ in rows:
        suite_row = suite[(robot, "reference", scenario)]
        assert (success, collision) == (suite_row[5], suite_row[6]), (robot, scenario)


def test_reference_controller_page_carries_the_committed_tables():
    page = (ROOT / "docs" / "reference-controller.md").read_text()
    documented = {line for line in page.splitlines() if line.startswith("| v1 |")}
    committed = set()
    for folder in ("v1", "v1_surface_sensing"):
        table = (ROOT / "results" / "reference_suite" / folder / "table.md").read_text()
        committed |= {line for line in table.splitlines() if line.startswith("| v1 |")}
    assert documented == committed


def test_the_study_answer_quotes_the_study_summary():
    answer = _section(README, "### Does residual RL improve the reference?")
    cited = re.findall(r"\((results/\w+)/table\.md\)", answer)  # every study folder the answer links
    assert cited, "the study's answer links the table it quotes"
    rates = set()
    for folder in cited:
        summary = json.loads((ROOT / folder / "summary.json").read_text())
        for record in summary["records"]:  # a residual's shipped model, and its final model beside it
            for figures in (record, record.get("final") or {}):
                rates |= {f"{100 * figures[key]:.1f}" for key in ("success_rate", "collision_rate") if key in figures}
                rates |= {f"{100 * bound:.1f}" for key in ("success_ci95", "collision_ci95") for bound in figures.get(key, ())}
        # The figures' commit is the one the tasks ran at (the report may be written later, by newer code); a
        # report from before summary.json listed them (results/comparison_v1) names its own commit.
        commits = summary.get("commits") or [summary["git_commit"]]
        assert all(commit[:7] in answer for commit in commits), commits
        assert summary["command"].split()[:2] == ["nav-gym", "compare"]
        assert summary["command"] in answer
    quoted = re.findall(r"(\d+\.\d) %", answer)
    assert len(quoted) >= 4
    assert set(quoted) <= rates, sorted(set(quoted) - rates)


ENV_DOC_SECTIONS = ("Description", "Action Space", "Observation Space", "Rewards", "Starting State", "Episode End",
                    "Arguments", "Version History")


def test_the_env_docstring_is_the_manual():
    """Gymnasium's sections in order, every setting named, no default restated, every registered id's history."""
    from nav_gym.envs.env import RedundantArmNavEnv
    from nav_gym.versions import ENV_IDS

    doc = RedundantArmNavEnv.__doc__
    positions = [doc.index(f"## {section}\n") for section in ENV_DOC_SECTIONS]
    assert positions == sorted(positions)
    missing = [f.name for f in dataclasses.fields(EnvConfig) if f"``{f.name}``" not in doc]
    assert not missing, f"settings the env docstring does not name: {missing}"
    arguments = doc[doc.index("## Arguments\n"):doc.index("## Version History\n")]
    assert not re.search(r"\d", arguments), "the Arguments section names defaults, it does not restate them"
    history = doc[doc.index("## Version History\n"):]
    versions = {env_id.rsplit("-", 1)[-1] for env_id in ENV_IDS}
    assert versions == set(re.findall(r"^\s*\* (v\d+):", history, flags=re.M))
    assert "docs/environment.md" in doc


@pytest.mark.parametrize("path", [README_PATH, *DOCS], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves_inside_the_repo(path: Path):
    broken = []
    for target in LINK.findall(path.read_text()):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue  # a URL or an anchor of the same page
        resolved = (path.parent / target.split("#", 1)[0]).resolve()
        if not resolved.is_relative_to(ROOT) or not resolved.exists():
            broken.append(target)
    assert not broken, f"links that do not resolve inside the repo: {broken}"


def test_the_readme_cites_only_paths_that_exist():
    cited = re.findall(r"`((?:docs|scripts|results|tests|nav_gym|baselines|agents)/[\w./-]*)`", README)
    assert cited
    missing = [path for path in cited if not (ROOT / path.rstrip("/")).exists() and "<" not in path]
    assert not missing, missing


@pytest.mark.parametrize("path", [README_PATH, *DOCS], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_documents_speak_of_the_software_not_of_the_team(path: Path):
    hits = [f"line {n}: {line.strip()}" for n, line in enumerate(path.read_text().splitlines(), 1)
            if PROCESS_WORDS.search(line)]
    assert not hits, "\n".join(hits)


def test_the_checks_catch_what_they_are_for(tmp_path: Path):
    assert PROCESS_WORDS.search("in the third session") and PROCESS_WORDS.search("see issue 7")
    assert PROCESS_WORDS.search("the first round's suite") and not PROCESS_WORDS.search("--rounds 20")
    assert LINK.findall("see [the docs](docs/environment.md#spaces) and [Ray](https://docs.ray.io)") == ["docs/environment.md#spaces",
                                                                                         "https://docs.ray.io"]
    assert _table("x\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\nafter", "| a |") == [["1", "2"]]
    assert _section("## A\ntext\n### B\nmore", "## A").strip() == "text"
