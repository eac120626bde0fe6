"""Rows appended to a CSV file as they come: the header once, each call flushed and fsynced.

A training run's learning curve (``eval/curve.csv``), its validation episodes (``eval/episodes.csv``)
and the model selection's episodes (``selection/model_<N>_steps.csv``) grow this way, so a run stopped
at any moment keeps every row it finished.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

__all__ = ["append_rows"]


def append_rows(path: str, fields: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> None:
    """Appends ``rows`` (mappings with exactly the keys ``fields``) to the CSV file ``path``.

    The folder and the header (``fields``) are written when the file does not exist yet; the rows are on
    disk (flushed and fsynced) when the call returns.
    """
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    new = not os.path.isfile(path)
    with open(path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(fields))
        if new:
            writer.writeheader()
        writer.writerows(rows)
        f.flush()
        os.fsync(f.fileno())
