"""Every path the code cites resolves inside the repository, and nothing cites a file outside it.

The sources (*.py, *.sh, *.toml) and the notes in docs/ are scanned for repo-relative paths
(``docs/...``, ``scripts/...``, ``results/...``, ``tests/...`` and the packages): each must exist
(a glob must match; a template such as ``results/reference_suite/<version>`` or
``tests/test_<name>.py`` needs the folders before its first placeholder; an output after ``--out`` needs only its parent folder). A section cited as
``docs/x.md's "Heading"`` or ``docs/x.md, "Heading"`` must be a heading of that file (or
the start of one, as "Trajectory generator (24)" is of "Trajectory generator (24): read as ..."). Paths to
notes that were never part of the repo (``facts.md``, ``../shared``, a machine's ``/work``
folder) fail wherever they appear.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOP_LEVEL = ("docs", "scripts", "results", "tests", "baselines", "agents", "nav_gym")
PATH = re.compile(r"(?<![\w./-])(?P<option>--out(?:-dir)?[ =])?(?P<path>(?:%s)/[\w./*{}<>-]*)" % "|".join(TOP_LEVEL))
SECTION = re.compile(r"(?<![\w./-])(docs/[\w-]+\.md)(?:'s|,) \"([^\"]+)\"")
OUTSIDE = re.compile(r"facts\.md|\.\./shared|(?<![\w.])/work/")


SOURCE_DIRS = ("nav_gym", "baselines", "agents", "scripts", "tests", ".ci")
"""The folders of the repo's own sources (not build/ or a venv that an install may leave in the checkout)."""


def _scanned() -> list[Path]:
    patterns = ("*.py", "*.sh", "*.toml")
    files = [p for pattern in patterns for p in ROOT.glob(pattern)]
    files += [p for folder in SOURCE_DIRS for pattern in patterns for p in (ROOT / folder).rglob(pattern)]
    files += [ROOT / ".ci" / "run"] if (ROOT / ".ci" / "run").is_file() else []
    files += list((ROOT / "docs").glob("*.md"))
    return sorted({p for p in files if "__pycache__" not in p.parts and p.name != Path(__file__).name})


def _resolves(path: str, output: bool) -> bool:
    placeholder = re.search(r"[{<]", path)
    if placeholder:  # the folders before the first placeholder's component must exist
        return (ROOT / path[:placeholder.start()].rpartition("/")[0]).is_dir()
    if "*" in path:
        return any(ROOT.glob(path))
    if output:
        return (ROOT / path).parent.is_dir()
    return (ROOT / path).exists()


def _headings(path: Path) -> set[str]:
    return {line.lstrip("#").strip() for line in path.read_text().splitlines() if line.startswith("#")}


FILES = _scanned()


def test_the_scan_sees_the_code_and_the_notes() -> None:
    names = {p.relative_to(ROOT).as_posix() for p in FILES}
    assert {"baselines/reference/policy.py", "nav_gym/envs/env.py", "docs/paper-notes.md", "pyproject.toml"} <= names


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_cited_path_resolves_inside_the_repo(path: Path) -> None:
    text = path.read_text(errors="replace")
    missing = []
    for number, line in enumerate(text.splitlines(), 1):
        for match in PATH.finditer(line):
            cited = match["path"].rstrip(".,:;)'\"`")
            if not _resolves(cited, output=match["option"] is not None):
                missing.append(f"line {number}: {cited}")
        for match in SECTION.finditer(line):
            notes = ROOT / match[1]
            if notes.is_file() and not any(heading.startswith(match[2]) for heading in _headings(notes)):
                missing.append(f"line {number}: no heading {match[2]!r} in {match[1]}")
        if OUTSIDE.search(line):
            missing.append(f"line {number}: cites a path outside the repo: {line.strip()}")
    assert not missing, "\n".join(missing)


def test_the_checks_catch_what_they_are_for(tmp_path: Path) -> None:
    assert not _resolves("docs/no-such-notes.md", output=False)
    assert _resolves("docs/paper-notes.md", output=False)
    assert _resolves("tests/golden/*.csv", output=False) and not _resolves("tests/golden/*.xyz", output=False)
    assert _resolves("results/reference_suite/<version>/x.csv", output=False)
    assert _resolves("tests/test_<name>_sensor.py", output=False) and not _resolves("nope/<name>.py", output=False)
    assert _resolves("results/go_no_go/new_run", output=True) and not _resolves("results/none/new", output=True)
    assert [m["path"] for m in PATH.finditer("see docs/a.md and scripts/b.py, not mydocs/c.md")] == \
        ["docs/a.md", "scripts/b.py"]
    assert SECTION.search('docs/paper-notes.md\'s "Scale and conditioning"')[2] in \
        _headings(ROOT / "docs" / "paper-notes.md")
    assert OUTSIDE.search("see ../shared/notes") and OUTSIDE.search("(facts.md)") and not OUTSIDE.search("fact.md")
