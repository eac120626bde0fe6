"""Tests for nav_gym.reporting: aggregation, tables, CSV/JSON files, plots and videos."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np
import pytest
from rich.console import Console

import nav_gym.reporting as reporting
from nav_gym.reporting import (
    MEAN_KEYS,
    RATE_KEYS,
    aggregate,
    plot_episode,
    print_table,
    write_csv,
    write_json,
    write_results,
    write_video,
)
from nav_gym.statistics import bootstrap_mean_interval, summarise, wilson_interval

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def make_record(policy: str, seed: int, success: bool, collision: bool = False, **overrides: Any) -> dict[str, Any]:
    """Returns an episode record with every key the evaluator writes."""
    record: dict[str, Any] = {
        "policy": policy,
        "scenario": "shelf",
        "robot": "panda",
        "seed": seed,
        "success": success,
        "collision": collision,
        "boundary_violation": False,
        "joint_limit_violation": seed == 1,
        "sim_unstable": False,
        "time_to_goal": 2.0 + seed if success else None,
        "path_length": 0.5 + 0.1 * seed,
        "min_clearance": 0.05 - 0.01 * seed,
        "control_effort": 10.0 + seed,
        "rms_tracking_error": 0.001 * (seed + 1),
        "steps": 100 + seed,
        "return": -1.5 * seed,
    }
    record.update(overrides)
    return record


@pytest.fixture
def records() -> list[dict[str, Any]]:
    return [
        make_record("reference", 0, True),
        make_record("reference", 1, True),
        make_record("reference", 2, False, collision=True),
        make_record("reference", 3, True),
        make_record("learned", 0, False),
        make_record("learned", 1, True, time_to_goal=np.float64(4.5)),
        make_record("learned", 2, False, collision=True, time_to_goal=9.9),  # not a success: excluded
    ]


# ----------------------------------------------------------------------------- aggregate


def test_aggregate_rates_and_counts_exact(records: list[dict[str, Any]]) -> None:
    rows = aggregate(records)
    assert [(row["policy"], row["scenario"], row["robot"]) for row in rows] == [
        ("reference", "shelf", "panda"),
        ("learned", "shelf", "panda"),
    ]
    reference, learned = rows
    assert reference["n"] == 4 and learned["n"] == 3
    assert reference["success_rate"] == 0.75 and learned["success_rate"] == pytest.approx(1 / 3)
    assert reference["collision_rate"] == 0.25 and learned["collision_rate"] == pytest.approx(1 / 3)
    assert reference["joint_limit_violation_rate"] == 0.25
    assert reference["boundary_violation_rate"] == 0.0 and reference["sim_unstable_rate"] == 0.0
    assert (reference["success_rate_low"], reference["success_rate_high"]) == wilson_interval(3, 4)
    assert (learned["collision_rate_low"], learned["collision_rate_high"]) == wilson_interval(1, 3)
    assert (reference["boundary_violation_rate_low"], reference["boundary_violation_rate_high"]) == wilson_interval(0, 4)


def test_aggregate_means_equal_statistics_functions(records: list[dict[str, Any]]) -> None:
    reference, learned = aggregate(records, n_resamples=400, rng=9)
    # Time to goal only over successes: seeds 0, 1, 3 -> 2, 3, 5 s.
    assert reference["time_to_goal_n"] == 3
    mean, low, high = bootstrap_mean_interval([2.0, 3.0, 5.0], n_resamples=400, rng=9)
    assert (reference["time_to_goal_mean"], reference["time_to_goal_mean_low"], reference["time_to_goal_mean_high"]) == (
        mean,
        low,
        high,
    )
    assert learned["time_to_goal_n"] == 1 and learned["time_to_goal_mean"] == 4.5
    assert learned["time_to_goal_mean_low"] == learned["time_to_goal_mean_high"] == 4.5
    lengths = [r["path_length"] for r in records if r["policy"] == "reference"]
    mean, low, high = bootstrap_mean_interval(lengths, n_resamples=400, rng=9)
    assert (reference["path_length_mean"], reference["path_length_mean_low"], reference["path_length_mean_high"]) == (
        mean,
        low,
        high,
    )
    assert reference["path_length_n"] == 4


def test_aggregate_row_is_summarise_of_group(records: list[dict[str, Any]]) -> None:
    group = [r for r in records if r["policy"] == "reference"]
    episodes = [{**r, "time_to_goal": r["time_to_goal"] if r["success"] else None} for r in group]
    expected = summarise(episodes, RATE_KEYS, MEAN_KEYS, 0.9, 300, 4)
    row = aggregate(records, confidence=0.9, n_resamples=300, rng=4)[0]
    assert row["confidence"] == 0.9
    for key in RATE_KEYS:
        assert [row[f"{key}_rate"], row[f"{key}_rate_low"], row[f"{key}_rate_high"]] == [
            expected[key]["value"],
            expected[key]["low"],
            expected[key]["high"],
        ]
    for key in MEAN_KEYS:
        assert [row[f"{key}_mean"], row[f"{key}_mean_low"], row[f"{key}_mean_high"], row[f"{key}_n"]] == [
            expected[key]["value"],
            expected[key]["low"],
            expected[key]["high"],
            expected[key]["n"],
        ]


def test_aggregate_undefined_means() -> None:
    records = [
        make_record("p", 0, False, min_clearance=math.inf, rms_tracking_error=None),
        make_record("p", 1, False, min_clearance=0.2, rms_tracking_error=float("nan")),
    ]
    (row,) = aggregate(records)
    assert row["time_to_goal_n"] == 0 and math.isnan(row["time_to_goal_mean"])
    assert row["min_clearance_n"] == 1 and row["min_clearance_mean"] == 0.2
    assert row["rms_tracking_error_n"] == 0
    assert aggregate([]) == []


def test_aggregate_rejects_bad_records(records: list[dict[str, Any]]) -> None:
    broken = [dict(record) for record in records]
    del broken[2]["collision"]
    with pytest.raises(ValueError, match=r"records\[2\] is missing the key 'collision'"):
        aggregate(broken)
    with pytest.raises(ValueError, match=r"records\[0\]\['policy'\] must be a string"):
        aggregate([make_record(3, 0, True)])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"records\[1\]\['success'\] must be a boolean"):
        aggregate([make_record("p", 0, True), make_record("q", 0, "yes")])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"records\[0\]\['path_length'\] must be a real number"):
        aggregate([make_record("p", 0, True, path_length="far")])
    with pytest.raises(ValueError, match=r"records\[0\]\['control_effort'\] must be finite"):
        aggregate([make_record("p", 0, True, control_effort=-math.inf)])
    with pytest.raises(ValueError, match="records must be a sequence"):
        aggregate(records[0])  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- table


def test_print_table_shows_groups_percentages_and_intervals(records: list[dict[str, Any]]) -> None:
    rows = aggregate(records)
    console = Console(file=io.StringIO(), width=200, record=True, color_system=None)
    tables = print_table(rows, console=console)
    text = console.export_text()
    assert len(tables) == 2 and all(table.row_count == 2 for table in tables)
    assert "reference" in text and "learned" in text
    low, high = wilson_interval(3, 4)
    assert "75.0" in text and f"[{100 * low:.1f}, {100 * high:.1f}]" in text
    assert "value [low, high]" in text and "To goal [s]" in text  # brackets are not swallowed as rich markup


def test_print_table_shows_undefined_means_as_dash() -> None:
    rows = aggregate([make_record("never", 0, False), make_record("never", 1, False)])
    console = Console(file=io.StringIO(), width=200, record=True, color_system=None)
    print_table(rows, console=console)
    text = console.export_text()
    assert "nan" not in text.lower()
    assert any(line.split("│")[3].strip() == "-" for line in text.splitlines() if line.startswith("│never"))


def test_print_table_rejects_rows_that_are_not_summary_rows(records: list[dict[str, Any]]) -> None:
    with pytest.raises(ValueError, match=r"rows\[0\] is missing the key 'n'"):
        print_table(records, console=Console(file=io.StringIO()))


# ----------------------------------------------------------------------------- CSV / JSON


def test_csv_roundtrip(tmp_path: Path, records: list[dict[str, Any]]) -> None:
    rows = aggregate(records)
    path = write_csv(records, tmp_path / "nested" / "episodes.csv")
    with path.open(newline="") as handle:
        read = list(csv.DictReader(handle))
    assert len(read) == len(records)
    assert list(read[0]) == list(records[0])
    assert read[2]["policy"] == "reference" and read[2]["collision"] == "True" and read[0]["time_to_goal"] == "2.0"
    assert read[2]["time_to_goal"] == ""  # None
    assert float(read[5]["time_to_goal"]) == 4.5  # numpy float written as a plain number
    assert float(read[3]["path_length"]) == records[3]["path_length"]  # exact round-trip
    summary_path = write_csv(rows, tmp_path / "summary.csv")
    with summary_path.open(newline="") as handle:
        summary = list(csv.DictReader(handle))
    assert float(summary[0]["success_rate_low"]) == rows[0]["success_rate_low"]
    assert int(summary[1]["n"]) == 3


def test_csv_union_of_columns_and_json_cells(tmp_path: Path) -> None:
    path = write_csv([{"a": 1, "b": np.array([1.0, 2.0])}, {"a": 2, "c": float("nan")}], tmp_path / "x.csv")
    with path.open(newline="") as handle:
        read = list(csv.DictReader(handle))
    assert list(read[0]) == ["a", "b", "c"]
    assert json.loads(read[0]["b"]) == [1.0, 2.0] and read[0]["c"] == "" and read[1]["c"] == "nan"


def test_json_roundtrip_converts_numpy(tmp_path: Path) -> None:
    obj = {
        "rows": [{"n": np.int64(3), "rate": np.float32(0.5), "ok": np.bool_(True), "undefined": float("nan")}],
        "array": np.arange(3),
        "pair": (1, 2.5),
        "path": tmp_path,
    }
    path = write_json(obj, tmp_path / "out.json")
    loaded = json.loads(path.read_text())
    assert loaded == {
        "rows": [{"n": 3, "rate": 0.5, "ok": True, "undefined": None}],
        "array": [0, 1, 2],
        "pair": [1, 2.5],
        "path": str(tmp_path),
    }
    with pytest.raises(ValueError, match=r"obj\['bad'\]"):
        write_json({"bad": object()}, tmp_path / "bad.json")


def test_write_results_writes_three_files(tmp_path: Path, records: list[dict[str, Any]]) -> None:
    rows = aggregate(records)
    paths = write_results(tmp_path / "run", records, rows)
    assert {path.name for path in paths.values()} == {"episodes.csv", "summary.csv", "summary.json"}
    loaded = json.loads(paths["summary_json"].read_text())
    assert len(loaded) == 2 and loaded[0]["success_rate"] == 0.75
    assert loaded[1]["time_to_goal_mean"] == 4.5
    with paths["episodes"].open(newline="") as handle:
        assert len(list(csv.DictReader(handle))) == len(records)


# ----------------------------------------------------------------------------- plots


def make_trace(steps: int = 60, with_signals: bool = True) -> dict[str, Any]:
    """Returns a synthetic episode trace with a sphere and a box."""
    time = np.linspace(0.0, 2.4, steps)
    x_ee = np.stack([0.4 + 0.1 * np.cos(time), 0.1 * np.sin(time), 0.5 + 0.1 * time], axis=1)
    goal = np.array([0.5, 0.0, 0.8])
    trace: dict[str, Any] = {
        "time": time,
        "x_ee": x_ee,
        "goal": goal,
        "distance_to_goal": np.linalg.norm(x_ee - goal, axis=1),
        "min_clearance": 0.1 - 0.02 * time,
        "obstacles": [
            {"kind": "sphere", "center": (0.45, 0.05, 0.6), "radius": 0.05},
            {"kind": "box", "center": np.array([0.3, -0.1, 0.7]), "half_extents": (0.05, 0.02, 0.04)},
            {"kind": "box", "center": [0.5, 0.1, 0.4], "half_extents": [0.03, 0.06, 0.02], "yaw": 0.6},
        ],
    }
    if with_signals:
        trace["phi"] = np.exp(-time)
        trace["y_a"] = 0.1 * np.sin(time) ** 2
    return trace


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert len(data) > 1000 and data[:8] == PNG_SIGNATURE


def test_plot_episode_writes_png(tmp_path: Path) -> None:
    path = plot_episode(make_trace(), tmp_path / "plots" / "episode.png", title="reference / shelf / seed 0")
    assert path == tmp_path / "plots" / "episode.png"
    assert_png(path)


def test_plot_episode_without_reference_signals_or_obstacles(tmp_path: Path) -> None:
    trace = make_trace(with_signals=False)
    trace["obstacles"] = []
    trace["min_clearance"] = np.full(60, np.inf)
    assert_png(plot_episode(trace, tmp_path / "a.png"))
    trace["phi"] = np.full(60, np.nan)
    trace["y_a"] = None
    assert_png(plot_episode(trace, tmp_path / "b.png"))
    del trace["obstacles"]
    trace["y_a"] = np.ones(60)  # y_a alone
    assert_png(plot_episode(trace, tmp_path / "c.png"))
    single = make_trace(steps=1)
    assert_png(plot_episode(single, tmp_path / "d.png"))


def test_box_corners_turn_with_yaw_about_world_z() -> None:
    center = np.array([1.0, 2.0, 3.0])
    half = np.array([0.3, 0.1, 0.2])
    corners = reporting._box_corners(center, half, math.pi / 2)
    # A quarter turn swaps the x and y extents; z is unchanged.
    np.testing.assert_allclose(corners.min(axis=0), center - [0.1, 0.3, 0.2], atol=1e-12)
    np.testing.assert_allclose(corners.max(axis=0), center + [0.1, 0.3, 0.2], atol=1e-12)
    yaw = 0.7
    loop = []
    for sx, sy, sz in [(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1), (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)]:
        bx, by, bz = sx * half[0], sy * half[1], sz * half[2]
        loop.append(center + [math.cos(yaw) * bx - math.sin(yaw) * by, math.sin(yaw) * bx + math.cos(yaw) * by, bz])
    np.testing.assert_allclose(reporting._box_corners(center, half, yaw), np.array(loop), atol=1e-12)
    faces = reporting._box_faces(corners)
    assert faces.shape == (6, 4, 3)
    # Every face is planar and lies on the box surface: each corner is used by exactly three faces.
    used = np.array([[np.any(np.all(np.isclose(face, corner), axis=1)) for face in faces] for corner in corners])
    assert np.all(used.sum(axis=1) == 3)


@pytest.mark.parametrize(
    "change, name",
    [
        (lambda t: t.pop("x_ee"), r"trace is missing the key 'x_ee'"),
        (lambda t: t.update(x_ee=np.zeros((5, 3))), r"trace\['x_ee'\] must have shape \(60, 3\)"),
        (lambda t: t.update(goal=np.zeros(2)), r"trace\['goal'\] must have shape \(3\)"),
        (lambda t: t.update(phi=np.zeros(4)), r"trace\['phi'\]"),
        (lambda t: t.update(time=np.zeros(0)), r"trace\['time'\]"),
        (lambda t: t.update(obstacles=[{"kind": "cone", "center": (0, 0, 0)}]), r"trace\['obstacles'\]\[0\]\['kind'\]"),
        (lambda t: t.update(obstacles=[{"kind": "sphere", "center": (0, 0, 0), "radius": -1}]), "radius"),
        (
            lambda t: t.update(obstacles=[{"kind": "box", "center": (0, 0, 0), "half_extents": (1, 0, 1)}]),
            "half_extents",
        ),
        (lambda t: t.update(obstacles=[{"kind": "box", "center": (0, 0), "half_extents": (1, 1, 1)}]), "center"),
        (
            lambda t: t.update(obstacles=[{"kind": "box", "center": (0, 0, 0), "half_extents": (1, 1, 1), "yaw": "x"}]),
            "yaw",
        ),
    ],
)
def test_plot_episode_rejects_bad_trace(tmp_path: Path, change: Any, name: str) -> None:
    trace = make_trace()
    change(trace)
    with pytest.raises(ValueError, match=name):
        plot_episode(trace, tmp_path / "x.png")


# ----------------------------------------------------------------------------- video


def random_frames(count: int, height: int = 33, width: int = 47) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8) for _ in range(count)]


def test_write_video_gif_frame_count(tmp_path: Path) -> None:
    path = write_video(random_frames(6), tmp_path / "clip.gif", fps=10)
    assert path == tmp_path / "clip.gif"
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == 6 and frames.shape[1:3] == (33, 47)


def test_write_video_mp4_or_gif_fallback(tmp_path: Path) -> None:
    path = write_video(random_frames(8), tmp_path / "clip.mp4", fps=25)
    assert path.exists() and path.stat().st_size > 0
    if path.suffix == ".mp4":
        import imageio_ffmpeg

        assert imageio_ffmpeg.count_frames_and_secs(str(path))[0] == 8
        decoded = subprocess.run(
            [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
            capture_output=True,
            check=True,
        ).stdout
        assert len(decoded) == 8 * 34 * 48 * 3  # 8 frames, odd 33 x 47 padded to even 34 x 48
    else:
        assert iio.imread(path, index=None).shape[0] == 8


def test_write_video_falls_back_to_gif_without_ffmpeg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(reporting, "_ffmpeg_available", lambda: False)
    path = write_video(random_frames(5), tmp_path / "clip.mp4", fps=5)
    assert path == tmp_path / "clip.gif"
    assert iio.imread(path, index=None).shape[0] == 5


@pytest.mark.parametrize(
    "frames, path, fps, name",
    [
        ([], "a.gif", 10, "frames must contain"),
        ([np.zeros((4, 4, 3), dtype=np.float32)], "a.gif", 10, r"frames\[0\]"),
        ([np.zeros((4, 4), dtype=np.uint8)], "a.gif", 10, r"frames\[0\]"),
        ([np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5, 3), np.uint8)], "a.gif", 10, r"frames\[1\]"),
        ([np.zeros((4, 4, 3), np.uint8)], "a.gif", 0, "fps"),
        ([np.zeros((4, 4, 3), np.uint8)], "a.gif", float("inf"), "fps"),
        ([np.zeros((4, 4, 3), np.uint8)], "a.avi", 10, "path"),
    ],
)
def test_write_video_rejects_bad_input(tmp_path: Path, frames: Any, path: str, fps: float, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        write_video(frames, tmp_path / path, fps)


def test_plot_episode_accepts_environment_obstacle_dicts(tmp_path: Path) -> None:
    obstacles = pytest.importorskip("nav_gym.obstacles")
    trace = make_trace()
    trace["obstacles"] = [
        obstacles.sphere((0.45, 0.05, 0.6), 0.05).as_dict(),
        obstacles.box((0.3, -0.1, 0.7), (0.05, 0.02, 0.04), yaw=0.5).as_dict(),
    ]
    assert_png(plot_episode(trace, tmp_path / "env_obstacles.png"))
