"""The output folder of an evaluation: checked before the first episode, written as episodes finish, resumable.

Layout of ``--out``::

    config.json      the settings of the evaluation, "complete" (false while episodes are missing),
                     "episodes_done"
    episodes.csv     one row per finished episode (columns :data:`nav_gym.evaluation.episode.RECORD_KEYS`, then
                     the optional ones the evaluation has: :func:`nav_gym.evaluation.episode.record_keys`),
                     appended and flushed as each episode ends; sorted (scenario, episode) when complete
    summary.csv, summary.json    the summary rows of the episodes so far (a partial run has them too)
    plots/, videos/  written once every episode is done

:meth:`EvaluationOutput.open` checks the folder up front (not a file, writable) and decides
what its content means: nothing (a new evaluation), an evaluation with the same settings
(resume: its finished episodes are kept and skipped), or anything else of ours (refused
unless ``overwrite``, which removes only the files listed above). Every file but the
appended CSV is written atomically (temporary file, then ``os.replace``).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from nav_gym.evaluation.episode import OPTIONAL_RECORD_KEYS, RECORD_KEYS
from nav_gym.reporting.result_files import jsonable, write_csv, write_json

__all__ = ["OutputError", "EvaluationOutput", "OUTPUT_FILES", "read_records"]

OUTPUT_FILES = ("config.json", "episodes.csv", "summary.csv", "summary.json", "plots", "videos")
"""What an evaluation writes into its folder (and all that ``overwrite`` removes)."""

_STATUS_KEYS = ("complete", "episodes_done")
_BOOL_KEYS = ("success", "collision", "boundary_violation", "joint_limit_violation", "sim_unstable",
              "collision_obstacle", "collision_floor", "collision_self")
_OPTIONAL_BOOL_KEYS = ("solvable",)  # "" where no certificate covers the episode
_INT_KEYS = ("episode", "seed", "steps")
_OPTIONAL_FLOAT_KEYS = ("time_to_goal", "rms_tracking_error")
_FLOAT_KEYS = ("path_length", "min_clearance", "control_effort", "return", "final_distance")


class OutputError(ValueError):
    """An output folder that cannot be used; the message is one line."""


def _cell(value: Any) -> str:
    """Returns the CSV text of a record value: "" for None, repr-exact floats (inf, nan included)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "True" if value else "False"
    if hasattr(value, "item"):  # numpy scalars
        value = value.item()
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _parse(key: str, text: str) -> Any:
    if key in _BOOL_KEYS:
        if text not in ("True", "False"):
            raise ValueError(f"{key} must be True or False, got {text!r}")
        return text == "True"
    if key in _OPTIONAL_BOOL_KEYS:
        if text not in ("True", "False", ""):
            raise ValueError(f"{key} must be True, False or empty, got {text!r}")
        return None if text == "" else text == "True"
    if key in _INT_KEYS:
        return int(text)
    if key in _OPTIONAL_FLOAT_KEYS:
        return None if text == "" else float(text)
    if key in _FLOAT_KEYS:
        return float(text)
    return text


def read_records(path: Path) -> list[dict[str, Any]]:
    """Returns the typed records of an episodes.csv written here (the inverse of the appended rows).

    A last line cut short by a hard stop (SIGKILL mid-write) is dropped; any other malformed row
    raises OutputError naming the line.
    """
    records = []
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    if not rows:
        return []
    columns = tuple(rows[0])
    extra = columns[len(RECORD_KEYS):]
    if columns[:len(RECORD_KEYS)] != RECORD_KEYS or extra != tuple(k for k in OPTIONAL_RECORD_KEYS if k in extra):
        raise OutputError(f"{path} has the columns {rows[0]}, not those of an evaluation")
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(columns):
            if number == len(rows):
                break  # an interrupted last write
            raise OutputError(f"{path} line {number} has {len(row)} cells, expected {len(columns)}")
        try:
            records.append({key: _parse(key, text) for key, text in zip(columns, row)})
        except ValueError as error:
            raise OutputError(f"{path} line {number}: {error}") from None
    return records


def _columns_of(record: Mapping[str, Any]) -> tuple[str, ...]:
    """Returns RECORD_KEYS and the optional keys ``record`` has, in their column order."""
    return RECORD_KEYS + tuple(key for key in OPTIONAL_RECORD_KEYS if key in record)


class EvaluationOutput:
    """One evaluation's output folder. Build it with :meth:`open`; then ``append`` each finished
    record and ``finish`` (or ``write_partial`` after an interruption)."""

    def __init__(self, folder: Path, settings: dict[str, Any], done: list[dict[str, Any]],
                 columns: Sequence[str] | None = None) -> None:
        self.folder = folder
        if columns is None:  # the keys of the records kept, else of the first one appended
            columns = _columns_of(done[0]) if done else None
        self.columns = None if columns is None else tuple(columns)
        self.settings = settings
        self.done = done
        self.written: set[Path] = set()
        self._csv = self.folder / "episodes.csv"

    @classmethod
    def open(cls, folder: str | Path, settings: Mapping[str, Any], overwrite: bool = False,
             columns: Sequence[str] | None = None) -> "EvaluationOutput":
        """Returns the output of an evaluation with ``settings`` (JSON-able) in ``folder``, checked and ready;
        its records have the keys ``columns`` (:func:`nav_gym.evaluation.episode.record_keys`; None: RECORD_KEYS and the
        optional keys the first record has).

        Raises OutputError (one line) if ``folder`` is a file or not writable, or holds an earlier
        evaluation with other settings and ``overwrite`` is False.
        """
        folder = Path(folder)
        settings = jsonable(dict(settings))
        if folder.exists() and not folder.is_dir():
            raise OutputError(f"--out {str(folder)!r} is a file, not a folder")
        try:
            folder.mkdir(parents=True, exist_ok=True)
            probe = folder / f".write-test-{os.getpid()}"
            probe.write_text("")
            probe.unlink()
        except OSError as error:
            raise OutputError(f"cannot write to --out {str(folder)!r}: {error.strerror or error}") from None
        ours = [name for name in OUTPUT_FILES if (folder / name).exists()]
        done: list[dict[str, Any]] = []
        if ours and overwrite:
            for name in ours:
                path = folder / name
                shutil.rmtree(path) if path.is_dir() else path.unlink()
        elif ours:
            earlier = cls._earlier_settings(folder)
            if earlier != settings:
                differ = sorted(k for k in set(earlier or {}) | set(settings)
                                if (earlier or {}).get(k) != settings.get(k))
                what = f"other settings ({', '.join(differ)})" if earlier else f"files of another run ({', '.join(ours)})"
                raise OutputError(f"--out {str(folder)!r} holds an earlier evaluation with {what}: choose another "
                                  "--out, or pass --overwrite to replace it")
            if (folder / "episodes.csv").exists():
                done = read_records(folder / "episodes.csv")
        output = cls(folder, settings, done, columns)
        output._start()
        return output

    @staticmethod
    def _earlier_settings(folder: Path) -> dict[str, Any] | None:
        try:
            data = json.loads((folder / "config.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict):
            return None
        return {key: value for key, value in data.items() if key not in _STATUS_KEYS}

    def _start(self) -> None:
        """Writes config.json (incomplete) and episodes.csv with the records kept from an earlier run."""
        self.write_config(complete=False)
        self._rewrite_csv(self.done)

    def finished(self) -> set[tuple[str, int]]:
        """Returns the (scenario, episode index) of the records already done."""
        return {(r["scenario"], r["episode"]) for r in self.done}

    def append(self, record: Mapping[str, Any]) -> None:
        """Appends one finished episode to episodes.csv and flushes it to disk.

        The record is kept in memory first: an interrupt (Ctrl-C) that lands during the write still
        finds it when the partial output is rewritten from memory (:meth:`sort_records`).
        """
        if self.columns is None:
            self.columns = _columns_of(record)
            self._rewrite_csv(self.done)
        self.done.append({key: record[key] for key in self.columns})
        with self._csv.open("a", newline="", encoding="utf-8") as handle:
            csv.writer(handle).writerow([_cell(record[key]) for key in self.columns])
            handle.flush()
            os.fsync(handle.fileno())

    def _rewrite_csv(self, records: Sequence[Mapping[str, Any]]) -> None:
        tmp = self._csv.with_name(f".episodes.csv.tmp-{os.getpid()}")
        with tmp.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle)
            writer.writerow(self.columns or RECORD_KEYS)
            for record in records:
                writer.writerow([_cell(record[key]) for key in self.columns])
        os.replace(tmp, self._csv)
        self.written.add(self._csv)

    def write_config(self, complete: bool) -> None:
        """Writes config.json: the settings, whether every episode is done and how many are."""
        data = {**self.settings, "complete": bool(complete), "episodes_done": len(self.done)}
        self.written.add(write_json(data, self.folder / "config.json"))

    def write_summary(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Writes summary.csv and summary.json of ``rows`` (from :func:`nav_gym.reporting.summary.aggregate`)."""
        self.written.add(write_csv(rows, self.folder / "summary.csv"))
        self.written.add(write_json(list(rows), self.folder / "summary.json"))

    def sort_records(self, order: Sequence[tuple[str, int]]) -> list[dict[str, Any]]:
        """Returns the records in ``order`` of (scenario, index) and rewrites episodes.csv in that order."""
        by_key = {(r["scenario"], r["episode"]): r for r in self.done}
        records = [by_key[key] for key in order if key in by_key]
        self._rewrite_csv(records)
        return records

    def note(self, path: Path) -> Path:
        """Records that this run wrote ``path`` (for the listing) and returns it."""
        self.written.add(Path(path))
        return Path(path)
