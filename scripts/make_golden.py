"""Writes tests/golden/*.csv: the reference's episodes.csv on fixed seeds, kept from before a refactor.

    python scripts/make_golden.py                 # regenerates tests/golden/
    python scripts/make_golden.py --out /tmp/g    # writes the same files elsewhere (to compare)

tests/test_golden.py replays the same cases and requires the same records, so a change that is
meant to move code without changing behaviour proves it. Regenerate only for a change that is
meant to move results, and say so in its commit message.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from pathlib import Path

from nav_gym.evaluation import evaluate
from nav_gym.versions import ENV_ID_V0, ENV_ID_V1, settings_of

GOLDEN = Path(__file__).resolve().parents[1] / "tests" / "golden"

# name -> (policy, scenarios, robot, episodes, env_kwargs): each case on the settings of its id
CASES = {
    "reference-iiwa-v1": ("reference", ["sparse", "cluttered", "shelf"], "kuka_iiwa", 3, settings_of(ENV_ID_V1)),
    "reference-panda-v1": ("reference", ["sparse", "cluttered"], "panda", 2, settings_of(ENV_ID_V1)),
    "reference_as_printed-iiwa-v1": ("reference_as_printed", ["cluttered"], "kuka_iiwa", 2, settings_of(ENV_ID_V1)),
    "reference-iiwa-v0": ("reference", ["sparse"], "kuka_iiwa", 2, settings_of(ENV_ID_V0)),
}
SEED = 100000


def run(name: str) -> list[dict]:
    policy, scenarios, robot, episodes, env_kwargs = CASES[name]
    records, _ = evaluate(policy, scenarios, robot, episodes=episodes, seed=SEED, workers=1,
                          env_kwargs=env_kwargs, video=False, plots=False, progress=False)
    return records


def main(argv: Sequence[str] | None = None) -> int:
    # argparse, not a dataclass: tests/test_golden.py loads this file as a module outside sys.modules
    parser = argparse.ArgumentParser(description="Regenerate the golden episodes (the reference's records on fixed "
                                                 "seeds) that tests/test_golden.py replays.")
    parser.add_argument("--out", type=Path, default=GOLDEN, help="folder the CSV files are written to "
                                                                 "(default: tests/golden)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in CASES:
        records = run(name)
        path = args.out / f"{name}.csv"
        tmp = path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(records[0]))
            writer.writeheader()
            writer.writerows(records)
        tmp.replace(path)
        print(f"{path}: {len(records)} episodes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
