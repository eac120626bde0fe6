"""The reference's episodes on fixed seeds are those recorded before the architecture moves.

tests/golden/*.csv were written by ``python scripts/make_golden.py`` at commit 2e1fcfd, before
issue 10's refactors (client wrapper, sensor seam, scenario registry, CLI). Code that only moves
must replay every episode: same outcome, same step count, same metrics to 1e-9 relative.
"""

import csv
import importlib.util
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("make_golden", ROOT / "scripts" / "make_golden.py")
make_golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_golden)


def _same(expected: str, actual) -> bool:
    if expected == str(actual):
        return True
    try:
        a, b = float(expected), float(actual)
    except (TypeError, ValueError):
        return False
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)


@pytest.mark.parametrize("name", sorted(make_golden.CASES))
def test_reference_replays_its_golden_episodes(name):
    with open(ROOT / "tests" / "golden" / f"{name}.csv", newline="") as f:
        golden = list(csv.DictReader(f))
    records = make_golden.run(name)
    assert len(records) == len(golden)
    for expected, record in zip(golden, records):
        assert set(expected) == set(record), "the episodes.csv columns changed"
        wrong = {k: (v, record[k]) for k, v in expected.items()
                 if not _same(v, "" if record[k] is None else record[k])}
        assert not wrong, f"{name} {expected['scenario']} episode {expected['episode']}: {wrong}"
