"""Rows appended to a CSV file: the header once, the rows in order, on disk after each call."""

from __future__ import annotations

import csv

import pytest

from agents.training.csv_rows import append_rows

FIELDS = ("seed", "success", "return")


def test_rows_from_several_calls_read_back_under_one_header(tmp_path):
    path = tmp_path / "eval" / "episodes.csv"  # the folder does not exist yet
    append_rows(str(path), FIELDS, [{"seed": 1, "success": 1, "return": 2.5}])
    append_rows(str(path), FIELDS, [{"seed": 2, "success": 0, "return": -1.0}, {"seed": 3, "success": 1, "return": 0.0}])
    append_rows(str(path), FIELDS, [])
    lines = path.read_text().splitlines()
    assert lines[0] == "seed,success,return" and len(lines) == 4
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["seed"], r["success"], float(r["return"])) for r in rows] == [("1", "1", 2.5), ("2", "0", -1.0),
                                                                           ("3", "1", 0.0)]


def test_a_row_with_a_column_the_file_does_not_have_is_refused(tmp_path):
    path = tmp_path / "curve.csv"
    with pytest.raises(ValueError, match="fields not in fieldnames"):
        append_rows(str(path), FIELDS, [{"seed": 1, "success": 1, "return": 0.0, "extra": 3}])
