"""Result files: CSV tables of flat rows (through pandas) and strict JSON of nested results.

Both are written atomically (a temporary file beside the target, then ``os.replace``), so a
reader never sees half a file and a stopped run leaves the previous version in place.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["jsonable", "write_csv", "write_json", "write_text_atomic"]


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Returns `path` after replacing it atomically with `text` (UTF-8); parent folders are created."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, out)
    return out


def jsonable(value: Any) -> Any:
    """Returns `value` in JSON types: numpy scalars and arrays as numbers and lists, tuples as lists,
    Paths as strings, and NaN or inf as None (strict JSON has no NaN)."""
    if isinstance(value, Mapping):
        return {(k.item() if isinstance(k, np.generic) else k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_csv(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """Returns the path of the CSV written from flat rows (summary rows, curve points).

    The columns are the union of the rows' keys in order of first appearance; floats are written
    exactly (shortest round-trip repr; NaN as "nan", inf as "inf"), booleans as True / False. An
    empty list writes an empty file.
    """
    frame = pd.DataFrame(list(rows))
    text = frame.to_csv(index=False, na_rep="nan", lineterminator="\r\n") if len(frame.columns) else ""
    return write_text_atomic(path, text)


def write_json(obj: Any, path: str | Path, indent: int = 2) -> Path:
    """Returns the path of the strict JSON file written from `obj` (converted by :func:`jsonable`).

    Raises TypeError naming the type if `obj` holds a value JSON cannot represent.
    """
    return write_text_atomic(path, json.dumps(jsonable(obj), indent=indent, allow_nan=False) + "\n")
