"""Evaluation reports: summary rows, terminal tables, CSV / JSON files, plots and videos.

Everything here is policy-agnostic: it reads the episode records and traces the
evaluator produces and never touches the environment or a policy.

Episode record (one flat dict per episode), keys read here:

==========================  ============================================  ======
key                         meaning                                       unit
==========================  ============================================  ======
policy, scenario, robot     group labels                                  str
success, collision,         episode outcome flags (rates)                 bool
boundary_violation,
joint_limit_violation,
sim_unstable
time_to_goal                time until the goal was reached, or None      s
path_length                 end-effector path length                      m
min_clearance               smallest obstacle clearance (+inf: none)      m
control_effort              control effort                                --
rms_tracking_error          RMS joint tracking error                      rad
==========================  ============================================  ======

Other keys (seed, steps, return, ...) are carried into ``episodes.csv`` as they are.

Episode trace (for :func:`plot_episode`), numpy arrays over T control steps:
``time`` (T,), ``x_ee`` (T, 3), ``goal`` (3,), ``distance_to_goal`` (T,),
``min_clearance`` (T,), optional ``phi`` (T,) and ``y_a`` (T,) (absent or
all-NaN for policies other than the reference), and optional ``obstacles``:
a list of ``{"kind": "sphere", "center": (3,), "radius": r}`` or
``{"kind": "box", "center": (3,), "half_extents": (3,), "yaw": psi}``, the box's
half extents in its own frame, turned by the optional ``yaw`` (rad, default 0)
about the world z axis, as :meth:`nav_gym.obstacles.Obstacle.as_dict` writes them.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import numbers
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from rich.console import Console
from rich.table import Table
from rich.text import Text

from nav_gym.statistics import summarise

__all__ = [
    "GROUP_KEYS",
    "RATE_KEYS",
    "MEAN_KEYS",
    "aggregate",
    "print_table",
    "write_csv",
    "write_json",
    "write_results",
    "plot_episode",
    "write_video",
]

PathLike = str | Path
Record = Mapping[str, Any]

GROUP_KEYS: tuple[str, ...] = ("policy", "scenario", "robot")
"""Record keys that define one summary row."""

RATE_KEYS: tuple[str, ...] = (
    "success",
    "collision",
    "boundary_violation",
    "joint_limit_violation",
    "sim_unstable",
)
"""Boolean record keys summarised as rates with Wilson intervals."""

MEAN_KEYS: tuple[str, ...] = (
    "time_to_goal",
    "path_length",
    "min_clearance",
    "control_effort",
    "rms_tracking_error",
)
"""Real-valued record keys summarised as means with percentile-bootstrap intervals."""

_TABLE_RATE_HEADERS: dict[str, str] = {
    "success": "Success",
    "collision": "Collision",
    "boundary_violation": "Boundary",
    "joint_limit_violation": "Joint limit",
    "sim_unstable": "Unstable",
}
_TABLE_MEAN_HEADERS: dict[str, str] = {
    "time_to_goal": "To goal [s]",
    "path_length": "Path [m]",
    "min_clearance": "Clearance [m]",
    "control_effort": "Effort",
    "rms_tracking_error": "Tracking [rad]",
}


# --------------------------------------------------------------------------- aggregation


def aggregate(
    records: Sequence[Record],
    confidence: float = 0.95,
    n_resamples: int = 2000,
    rng: np.random.Generator | int = 0,
) -> list[dict[str, Any]]:
    """Returns one summary row per (policy, scenario, robot), in order of first appearance in `records`.

    Each row holds the group labels, ``n`` (episodes in the group) and
    ``confidence``, then for every rate key k in RATE_KEYS ``k_rate``,
    ``k_rate_low``, ``k_rate_high`` (Wilson interval), and for every mean key m
    in MEAN_KEYS ``m_mean``, ``m_mean_low``, ``m_mean_high`` (percentile
    bootstrap) and ``m_n`` (episodes the mean is over). Interval endpoints are
    exactly those of :func:`nav_gym.statistics.summarise` on the group's
    episodes with the same `confidence`, `n_resamples` and `rng`.

    Time to goal is averaged over successful episodes only; min clearance skips
    episodes where it is +inf (no obstacle in the scene); other mean keys skip
    None / NaN. A mean with no defined value is NaN with ``m_n`` = 0.

    Raises ValueError naming the record index and key if a record is not a
    mapping, lacks a key, has a non-string group label, a non-boolean rate, or
    a mean that is not a real number, NaN or None (or is infinite, except
    +inf min clearance).
    """
    if isinstance(records, Mapping) or not isinstance(records, Sequence):
        raise ValueError(f"records must be a sequence of episode dicts, got {type(records).__name__}")
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for index, record in enumerate(records):
        if not isinstance(record, Mapping):
            raise ValueError(f"records[{index}] must be a mapping, got {type(record).__name__}")
        for key in GROUP_KEYS + RATE_KEYS + MEAN_KEYS:
            if key not in record:
                raise ValueError(f"records[{index}] is missing the key {key!r}")
        for key in GROUP_KEYS:
            if not isinstance(record[key], str):
                raise ValueError(f"records[{index}][{key!r}] must be a string, got {record[key]!r}")
        for key in RATE_KEYS:
            if not isinstance(record[key], (bool, np.bool_)):
                raise ValueError(f"records[{index}][{key!r}] must be a boolean, got {record[key]!r}")
        episode = {key: record[key] for key in RATE_KEYS + MEAN_KEYS}
        for key in MEAN_KEYS:
            value = episode[key]
            if value is None:
                continue
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
                raise ValueError(f"records[{index}][{key!r}] must be a real number or None, got {value!r}")
            if key == "min_clearance" and value == math.inf:
                episode[key] = None
            elif math.isinf(value):
                raise ValueError(f"records[{index}][{key!r}] must be finite, NaN or None, got {value!r}")
        if not episode["success"]:
            episode["time_to_goal"] = None
        label = (record["policy"], record["scenario"], record["robot"])
        groups.setdefault(label, []).append(episode)

    rows: list[dict[str, Any]] = []
    for (policy, scenario, robot), episodes in groups.items():
        try:
            stats = summarise(episodes, RATE_KEYS, MEAN_KEYS, confidence, n_resamples, rng)
        except ValueError as error:
            raise ValueError(
                f"records of group (policy={policy!r}, scenario={scenario!r}, robot={robot!r}): {error}"
            ) from error
        row: dict[str, Any] = {
            "policy": policy,
            "scenario": scenario,
            "robot": robot,
            "n": len(episodes),
            "confidence": float(confidence),
        }
        for key in RATE_KEYS:
            row[f"{key}_rate"] = stats[key]["value"]
            row[f"{key}_rate_low"] = stats[key]["low"]
            row[f"{key}_rate_high"] = stats[key]["high"]
        for key in MEAN_KEYS:
            row[f"{key}_mean"] = stats[key]["value"]
            row[f"{key}_mean_low"] = stats[key]["low"]
            row[f"{key}_mean_high"] = stats[key]["high"]
            row[f"{key}_n"] = stats[key]["n"]
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- terminal table


def _decimals(values: Sequence[float], significant: int) -> int:
    """Returns the number of decimals that shows the largest finite magnitude in `values` with `significant` digits."""
    magnitudes = [abs(value) for value in values if math.isfinite(value) and value != 0.0]
    if not magnitudes:
        return significant - 1
    return max(0, significant - 1 - math.floor(math.log10(max(magnitudes))))


def _interval_cell(value: float, low: float, high: float, scale: float, decimals: int | None) -> Text:
    """Returns a two-line cell "value" / "[low, high]" (times `scale`), or "-" if the value is undefined.

    With `decimals` None the three numbers share a number of decimals that shows them with three significant digits.
    """
    if value is None or not math.isfinite(value):
        return Text("-", style="dim")
    numbers_scaled = [value * scale, low * scale, high * scale]
    places = _decimals(numbers_scaled, 3) if decimals is None else decimals
    shown_value, shown_low, shown_high = (f"{number:.{places}f}" for number in numbers_scaled)
    cell = Text(shown_value)
    cell.append(f"\n[{shown_low}, {shown_high}]", style="dim")
    return cell


def print_table(rows: Sequence[Mapping[str, Any]], console: Console | None = None) -> list[Table]:
    """Returns the two rich Tables (outcome rates, performance means) of `rows` after printing them to `console`.

    `rows` come from :func:`aggregate`. Each cell is "value" over "[low, high]":
    rates in percent with one decimal, means with three significant digits;
    an undefined mean is shown as "-". `console` defaults to a new rich Console
    on standard output.

    Raises ValueError naming the row index if a row lacks a key of :func:`aggregate`'s rows.
    """
    if isinstance(rows, Mapping) or not isinstance(rows, Sequence):
        raise ValueError(f"rows must be a sequence of summary rows, got {type(rows).__name__}")
    if console is not None and not isinstance(console, Console):
        raise ValueError(f"console must be a rich.console.Console or None, got {type(console).__name__}")
    needed = list(GROUP_KEYS) + ["n"]
    needed += [f"{key}_rate{suffix}" for key in RATE_KEYS for suffix in ("", "_low", "_high")]
    needed += [f"{key}_mean{suffix}" for key in MEAN_KEYS for suffix in ("", "_low", "_high")]
    for index, row in enumerate(rows):
        if not isinstance(row, Mapping):
            raise ValueError(f"rows[{index}] must be a mapping, got {type(row).__name__}")
        for key in needed:
            if key not in row:
                raise ValueError(f"rows[{index}] is missing the key {key!r} (expected a row from aggregate)")

    levels = {row.get("confidence") for row in rows}
    level = f"{100 * levels.pop():g}%" if len(levels) == 1 and None not in levels else "mixed-level"

    def new_table(title: str, caption: str) -> Table:
        """Returns an empty table with the group-label and n columns."""
        table = Table(title=Text(title), caption=Text(caption), header_style="bold", pad_edge=False)
        table.add_column(Text("Policy\nscenario\nrobot"), overflow="fold")
        table.add_column(Text("n"), justify="right")
        return table

    outcomes = new_table(
        "Episode outcomes [% of episodes]", f"value [low, high]: {level} Wilson score intervals"
    )
    for key in RATE_KEYS:
        outcomes.add_column(Text(_TABLE_RATE_HEADERS[key]), justify="right")
    performance = new_table(
        "Performance [means]",
        f"value [low, high]: {level} percentile-bootstrap intervals; time to goal over successful episodes",
    )
    for key in MEAN_KEYS:
        performance.add_column(Text(_TABLE_MEAN_HEADERS[key]), justify="right")
    for row in rows:
        group = Text(str(row["policy"]), style="bold")
        group.append(f"\n{row['scenario']}\n{row['robot']}", style="dim")
        labels = [group, Text(str(row["n"]))]
        outcomes.add_row(
            *labels,
            *(
                _interval_cell(row[f"{key}_rate"], row[f"{key}_rate_low"], row[f"{key}_rate_high"], 100.0, 1)
                for key in RATE_KEYS
            ),
        )
        performance.add_row(
            *labels,
            *(
                _interval_cell(row[f"{key}_mean"], row[f"{key}_mean_low"], row[f"{key}_mean_high"], 1.0, None)
                for key in MEAN_KEYS
            ),
        )
    target = console if console is not None else Console()
    target.print(outcomes)
    target.print(performance)
    return [outcomes, performance]


# --------------------------------------------------------------------------- CSV / JSON


def _to_jsonable(obj: Any, where: str) -> Any:
    """Returns `obj` converted to JSON types (numpy scalars and arrays, tuples, Paths, dataclasses; NaN/inf -> None)."""
    if obj is None or isinstance(obj, (bool, np.bool_)):
        return None if obj is None else bool(obj)
    if isinstance(obj, str):
        return obj
    if isinstance(obj, numbers.Integral):
        return int(obj)
    if isinstance(obj, numbers.Real):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.ndarray):
        return _to_jsonable(obj.tolist(), where)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = {field.name: getattr(obj, field.name) for field in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        converted: dict[str | int | float | bool | None, Any] = {}
        for key, value in obj.items():
            if isinstance(key, np.generic):
                key = key.item()
            if not isinstance(key, (str, int, float, bool)) and key is not None:
                raise ValueError(f"{where} has a key of type {type(key).__name__}; JSON keys must be str or numbers")
            converted[key] = _to_jsonable(value, f"{where}[{key!r}]")
        return converted
    if isinstance(obj, (list, tuple)):
        return [_to_jsonable(item, f"{where}[{i}]") for i, item in enumerate(obj)]
    raise ValueError(f"{where} has a value of type {type(obj).__name__} that cannot be written as JSON")


def _csv_cell(value: Any, where: str) -> str:
    """Returns the CSV text of one cell: "" for None, repr-exact floats, JSON for lists, arrays and dicts."""
    if value is None:
        return ""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    return json.dumps(_to_jsonable(value, where), allow_nan=False)


def write_csv(records_or_rows: Sequence[Mapping[str, Any]], path: PathLike) -> Path:
    """Returns the path of the CSV file written from a list of flat dicts (episode records or summary rows).

    The columns are the union of the dicts' keys in order of first appearance;
    a missing key or None gives an empty cell, floats are written with `repr`
    (exact round-trip, "nan"/"inf" included), booleans as True/False, and
    list, array or dict values as JSON. Parent directories are created. An
    empty list writes an empty file.

    Raises ValueError if `records_or_rows` is not a sequence of mappings with string keys.
    """
    if isinstance(records_or_rows, Mapping) or not isinstance(records_or_rows, Sequence):
        raise ValueError(
            f"records_or_rows must be a sequence of dicts, got {type(records_or_rows).__name__}"
        )
    columns: dict[str, None] = {}
    for index, item in enumerate(records_or_rows):
        if not isinstance(item, Mapping):
            raise ValueError(f"records_or_rows[{index}] must be a mapping, got {type(item).__name__}")
        for key in item:
            if not isinstance(key, str):
                raise ValueError(f"records_or_rows[{index}] has a non-string key {key!r}")
            columns.setdefault(key, None)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="", encoding="utf-8") as handle:
        if not columns:
            return out
        writer = csv.writer(handle)
        writer.writerow(list(columns))
        for index, item in enumerate(records_or_rows):
            writer.writerow(
                [_csv_cell(item.get(key), f"records_or_rows[{index}][{key!r}]") for key in columns]
            )
    return out


def write_json(obj: Any, path: PathLike, indent: int = 2) -> Path:
    """Returns the path of the strict JSON file written from `obj`.

    numpy scalars and arrays become numbers and lists, tuples become lists,
    Paths strings, dataclass instances objects of their fields, and NaN or inf
    become null (strict JSON has no NaN). Parent directories are created.

    Raises ValueError naming the offending entry if `obj` holds a value JSON cannot represent.
    """
    data = _to_jsonable(obj, "obj")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", encoding="utf-8") as handle:
        json.dump(data, handle, indent=indent, allow_nan=False)
        handle.write("\n")
    return out


def write_results(
    out_dir: PathLike, records: Sequence[Record], rows: Sequence[Mapping[str, Any]]
) -> dict[str, Path]:
    """Returns {"episodes", "summary_csv", "summary_json"}: the paths of episodes.csv, summary.csv and summary.json in `out_dir`.

    `out_dir` is created if needed; summary.json holds the list of `rows`.
    """
    directory = Path(out_dir)
    if directory.exists() and not directory.is_dir():
        raise ValueError(f"out_dir must be a directory, got the file {str(directory)!r}")
    directory.mkdir(parents=True, exist_ok=True)
    return {
        "episodes": write_csv(records, directory / "episodes.csv"),
        "summary_csv": write_csv(rows, directory / "summary.csv"),
        "summary_json": write_json(list(rows), directory / "summary.json"),
    }


# --------------------------------------------------------------------------- plots


def _trace_array(trace: Mapping[str, Any], key: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """Returns trace[key] as a float array after checking its shape (None in `shape` matches any length)."""
    if key not in trace:
        raise ValueError(f"trace is missing the key {key!r}")
    try:
        array = np.asarray(trace[key], dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"trace[{key!r}] must be numeric: {error}") from error
    if array.ndim != len(shape) or any(want is not None and have != want for have, want in zip(array.shape, shape)):
        expected = "(" + ", ".join("T" if want is None else str(want) for want in shape) + ")"
        raise ValueError(f"trace[{key!r}] must have shape {expected}, got {array.shape}")
    return array


def _check_obstacles(obstacles: Any) -> list[dict[str, Any]]:
    """Returns the obstacles as dicts of float arrays after checking kind, center and size."""
    if isinstance(obstacles, Mapping) or not isinstance(obstacles, Sequence):
        raise ValueError(f"trace['obstacles'] must be a list of dicts, got {type(obstacles).__name__}")
    checked: list[dict[str, Any]] = []
    for index, obstacle in enumerate(obstacles):
        where = f"trace['obstacles'][{index}]"
        if not isinstance(obstacle, Mapping):
            raise ValueError(f"{where} must be a dict, got {type(obstacle).__name__}")
        kind = obstacle.get("kind")
        center = np.asarray(obstacle.get("center", ()), dtype=np.float64)
        if center.shape != (3,) or not np.all(np.isfinite(center)):
            raise ValueError(f"{where}['center'] must be 3 finite numbers, got {obstacle.get('center')!r}")
        if kind == "sphere":
            radius = obstacle.get("radius")
            if not isinstance(radius, numbers.Real) or not 0.0 < float(radius) < math.inf:
                raise ValueError(f"{where}['radius'] must be a finite number > 0, got {radius!r}")
            checked.append({"kind": kind, "center": center, "radius": float(radius)})
        elif kind == "box":
            half = np.asarray(obstacle.get("half_extents", ()), dtype=np.float64)
            if half.shape != (3,) or not np.all((half > 0.0) & np.isfinite(half)):
                raise ValueError(
                    f"{where}['half_extents'] must be 3 finite numbers > 0, got {obstacle.get('half_extents')!r}"
                )
            yaw = obstacle.get("yaw", 0.0)
            if isinstance(yaw, bool) or not isinstance(yaw, numbers.Real) or not math.isfinite(float(yaw)):
                raise ValueError(f"{where}['yaw'] must be a finite angle in rad, got {yaw!r}")
            checked.append({"kind": kind, "center": center, "half_extents": half, "yaw": float(yaw)})
        else:
            raise ValueError(f"{where}['kind'] must be 'sphere' or 'box', got {kind!r}")
    return checked


def _box_corners(center: np.ndarray, half_extents: np.ndarray, yaw: float) -> np.ndarray:
    """Returns the 8 world-frame corners (8, 3) of a box turned by `yaw` rad about the world z axis."""
    signs = np.array(
        [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
        dtype=np.float64,
    )
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    R_world_box = np.array([[cos_yaw, -sin_yaw, 0.0], [sin_yaw, cos_yaw, 0.0], [0.0, 0.0, 1.0]])
    return center + (signs * half_extents) @ R_world_box.T


def _box_faces(corners: np.ndarray) -> np.ndarray:
    """Returns the 6 faces (6, 4, 3) of a box from its corners as ordered by :func:`_box_corners`."""
    faces = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 3, 7, 4]]
    return corners[np.array(faces)]


def _finite_or_nan(values: np.ndarray) -> np.ndarray:
    """Returns a copy of `values` with inf replaced by NaN, so lines break instead of breaking the axis limits."""
    out = values.copy()
    out[~np.isfinite(out)] = np.nan
    return out


def plot_episode(trace: Mapping[str, Any], path: PathLike, title: str | None = None, dpi: int = 120) -> Path:
    """Returns the path of the PNG written with one episode's plots.

    Panels: the 3-D end-effector path with start, goal and obstacles (spheres
    as wireframes, boxes as translucent cuboids turned by their yaw, equal axis
    scales); distance to
    goal vs time; phi and y_a vs time (y_a on its own right-hand axis; a note
    replaces a missing or all-NaN signal); min clearance vs time with the
    contact line at 0. Drawn on a Figure with the Agg canvas, so no display or
    pyplot state is touched.

    Raises ValueError naming the trace key if an array is missing, non-numeric
    or of the wrong shape, or if an obstacle is malformed; `dpi` must be >= 1.
    """
    if not isinstance(trace, Mapping):
        raise ValueError(f"trace must be a mapping of arrays, got {type(trace).__name__}")
    if isinstance(dpi, bool) or not isinstance(dpi, numbers.Integral) or dpi < 1:
        raise ValueError(f"dpi must be an integer >= 1, got {dpi!r}")
    time = _trace_array(trace, "time", (None,))
    steps = time.shape[0]
    if steps == 0:
        raise ValueError("trace['time'] must hold at least one sample, got T = 0")
    x_ee = _trace_array(trace, "x_ee", (steps, 3))
    goal = _trace_array(trace, "goal", (3,))
    distance = _trace_array(trace, "distance_to_goal", (steps,))
    clearance = _trace_array(trace, "min_clearance", (steps,))
    signals = {key: _trace_array(trace, key, (steps,)) for key in ("phi", "y_a") if trace.get(key) is not None}
    obstacles = _check_obstacles(trace.get("obstacles", []))

    fig = Figure(figsize=(13.0, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, 2, width_ratios=(1.15, 1.0))
    if title is not None:
        fig.suptitle(str(title))

    ax3d = fig.add_subplot(grid[:, 0], projection="3d")
    points = [x_ee[np.all(np.isfinite(x_ee), axis=1)], goal[None, :]]
    for obstacle in obstacles:
        center = obstacle["center"]
        if obstacle["kind"] == "sphere":
            radius = obstacle["radius"]
            u, v = np.meshgrid(np.linspace(0.0, 2.0 * np.pi, 25), np.linspace(0.0, np.pi, 13))
            ax3d.plot_wireframe(
                center[0] + radius * np.cos(u) * np.sin(v),
                center[1] + radius * np.sin(u) * np.sin(v),
                center[2] + radius * np.cos(v),
                color="tab:red",
                linewidth=0.5,
                alpha=0.6,
            )
            points.append(np.stack([center - radius, center + radius]))
        else:
            corners = _box_corners(center, obstacle["half_extents"], obstacle["yaw"])
            ax3d.add_collection3d(
                Poly3DCollection(
                    list(_box_faces(corners)), facecolor="tab:red", edgecolor="darkred", linewidth=0.5, alpha=0.2
                )
            )
            points.append(corners)
    ax3d.plot(x_ee[:, 0], x_ee[:, 1], x_ee[:, 2], color="tab:blue", linewidth=1.5, label="end effector")
    ax3d.scatter(*x_ee[0], color="tab:blue", marker="o", s=30, label="start")
    ax3d.scatter(*goal, color="tab:green", marker="*", s=150, label="goal")
    extent = np.concatenate(points, axis=0)
    low, high = extent.min(axis=0), extent.max(axis=0)
    middle, half_span = 0.5 * (low + high), 0.5 * max(float(np.max(high - low)), 1e-3) * 1.05
    ax3d.set_xlim(middle[0] - half_span, middle[0] + half_span)
    ax3d.set_ylim(middle[1] - half_span, middle[1] + half_span)
    ax3d.set_zlim(middle[2] - half_span, middle[2] + half_span)
    ax3d.set_box_aspect((1.0, 1.0, 1.0))
    ax3d.set_xlabel("x [m]")
    ax3d.set_ylabel("y [m]")
    ax3d.set_zlabel("z [m]")
    ax3d.set_title("End-effector path (world frame)")
    ax3d.legend(loc="upper left")

    ax_distance = fig.add_subplot(grid[0, 1])
    ax_distance.plot(time, _finite_or_nan(distance), color="tab:blue")
    ax_distance.set_ylabel("distance to goal [m]")
    ax_distance.set_ylim(bottom=0.0)

    ax_phi = fig.add_subplot(grid[1, 1], sharex=ax_distance)
    available = {key: values for key, values in signals.items() if np.any(np.isfinite(values))}
    signal_axes: list[Any] = []
    if "phi" in available:
        ax_phi.plot(time, _finite_or_nan(available["phi"]), color="tab:purple", label="phi")
        ax_phi.set_ylabel("phi")
        signal_axes.append(ax_phi)
    if "y_a" in available:
        ax_y_a = ax_phi.twinx() if signal_axes else ax_phi
        ax_y_a.plot(time, _finite_or_nan(available["y_a"]), color="tab:orange", label="y_a")
        ax_y_a.set_ylabel("y_a")
        signal_axes.append(ax_y_a)
    if signal_axes:
        handles: list[Any] = []
        labels: list[str] = []
        for axis in dict.fromkeys(signal_axes):
            axis_handles, axis_labels = axis.get_legend_handles_labels()
            handles += axis_handles
            labels += axis_labels
        ax_phi.legend(handles, labels, loc="upper right", fontsize="small")
    else:
        ax_phi.text(
            0.5, 0.5, "phi, y_a not available for this policy", ha="center", va="center", transform=ax_phi.transAxes
        )
        ax_phi.set_yticks([])

    ax_clearance = fig.add_subplot(grid[2, 1], sharex=ax_distance)
    clearance_plot = _finite_or_nan(clearance)
    if np.any(np.isfinite(clearance_plot)):
        ax_clearance.plot(time, clearance_plot, color="tab:red")
        ax_clearance.axhline(0.0, color="black", linewidth=0.8, linestyle="--", label="contact")
        ax_clearance.legend(loc="upper right", fontsize="small")
    else:
        ax_clearance.text(
            0.5, 0.5, "no finite clearance (no obstacles)", ha="center", va="center", transform=ax_clearance.transAxes
        )
        ax_clearance.set_yticks([])
    ax_clearance.set_ylabel("min clearance [m]")
    ax_clearance.set_xlabel("time [s]")
    for axis in (ax_distance, ax_phi):
        axis.tick_params(labelbottom=False)

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", dpi=int(dpi))
    return out


# --------------------------------------------------------------------------- video


def _ffmpeg_available() -> bool:
    """Returns True if imageio-ffmpeg is installed and can locate an ffmpeg executable."""
    try:
        import imageio_ffmpeg
    except ImportError:
        return False
    try:
        imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        return False
    return True


def write_video(frames: Sequence[np.ndarray], path: PathLike, fps: float) -> Path:
    """Returns the path written: an H.264 MP4 at `path` if it ends in .mp4 and ffmpeg is available, else a GIF.

    Frames must all be H x W x 3 uint8 arrays of one shape. For MP4, odd
    heights or widths are padded by one edge-replicated row or column (yuv420p
    needs even sizes) rather than rescaled. Without imageio-ffmpeg a .mp4
    `path` is written as a GIF with the same stem and a .gif suffix; a .gif
    `path` is always written as a GIF (looping, frame time 1 / fps, which GIF
    rounds to 10 ms). Parent directories are created.

    Raises ValueError if `frames` is empty or malformed, if `fps` is not a
    finite number > 0, or if `path` does not end in .mp4 or .gif.
    """
    if isinstance(frames, np.ndarray) and frames.ndim == 4:
        frames = list(frames)
    if isinstance(frames, (str, bytes, Mapping)) or not isinstance(frames, Sequence):
        raise ValueError(f"frames must be a list of H x W x 3 uint8 arrays, got {type(frames).__name__}")
    if len(frames) == 0:
        raise ValueError("frames must contain at least one frame, got an empty list")
    first_shape: tuple[int, ...] | None = None
    for index, frame in enumerate(frames):
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            described = (
                f"{frame.dtype} array of shape {frame.shape}" if isinstance(frame, np.ndarray) else type(frame).__name__
            )
            raise ValueError(f"frames[{index}] must be an H x W x 3 uint8 array, got {described}")
        if first_shape is None:
            first_shape = frame.shape
        elif frame.shape != first_shape:
            raise ValueError(f"frames[{index}] has shape {frame.shape}, but frames[0] has shape {first_shape}")
    if isinstance(fps, bool) or not isinstance(fps, numbers.Real) or not 0.0 < float(fps) < math.inf:
        raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
    out = Path(path)
    suffix = out.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"path must end in .mp4 or .gif, got {str(path)!r}")
    out.parent.mkdir(parents=True, exist_ok=True)

    if suffix == ".mp4" and _ffmpeg_available():
        import imageio.v2 as imageio_v2

        height, width = first_shape[0], first_shape[1]
        pad = ((0, height % 2), (0, width % 2), (0, 0))
        writer = imageio_v2.get_writer(
            str(out),
            format="FFMPEG",
            mode="I",
            fps=float(fps),
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=2,
        )
        try:
            for frame in frames:
                writer.append_data(np.pad(frame, pad, mode="edge") if any(p[1] for p in pad) else frame)
        finally:
            writer.close()
        return out

    import imageio.v3 as iio

    gif = out.with_suffix(".gif")
    iio.imwrite(gif, np.stack(frames), extension=".gif", duration=1000.0 / float(fps), loop=0)
    return gif
