"""Tests for nav_gym.reporting: summary rows, tables, CSV/JSON files, plots and videos."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console

from nav_gym.reporting import plots as episode_plot
from nav_gym.evaluation.output import read_records
from nav_gym.reporting import (
    MEAN_KEYS,
    RATE_KEYS,
    aggregate,
    plot_episode,
    print_table,
    write_csv,
    write_json,
    write_video,
)
from nav_gym.reporting.statistics import bootstrap_mean_interval, wilson_interval

REPO = Path(__file__).resolve().parents[1]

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


def test_aggregate_row_is_the_intervals_of_its_group(records: list[dict[str, Any]]) -> None:
    group = [r for r in records if r["policy"] == "reference"]
    row = aggregate(records, confidence=0.9, n_resamples=300, rng=4)[0]
    assert row["confidence"] == 0.9
    for key in RATE_KEYS:
        k = sum(r[key] for r in group)
        assert [row[f"{key}_rate"], row[f"{key}_rate_low"], row[f"{key}_rate_high"]] == [
            k / 4, *wilson_interval(k, 4, 0.9)]
    for key in MEAN_KEYS:
        values = [r[key] for r in group if r[key] is not None and (key != "time_to_goal" or r["success"])]
        assert [row[f"{key}_mean"], row[f"{key}_mean_low"], row[f"{key}_mean_high"], row[f"{key}_n"]] == [
            *bootstrap_mean_interval(values, 0.9, 300, 4), len(values)]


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


def test_aggregate_rejects_records_without_the_keys_or_with_non_boolean_rates(records: list[dict[str, Any]]) -> None:
    broken = [dict(record) for record in records]
    del broken[2]["collision"]
    with pytest.raises(ValueError, match=r"keys \['collision'\]"):
        aggregate([{k: v for k, v in r.items() if k != "collision"} for r in records])
    with pytest.raises(ValueError, match=r"'collision' must be True or False"):
        aggregate(broken)  # one record without it: a missing value, not a boolean
    with pytest.raises(ValueError, match=r"'success' must be True or False"):
        aggregate([make_record("p", 0, True), make_record("q", 0, "yes")])  # type: ignore[arg-type]


def test_aggregate_reproduces_the_committed_summary_of_an_evaluation(tmp_path: Path) -> None:
    """The committed reference-suite summary.csv (hand-written intervals), recomputed from its episodes.csv
    with SciPy's: the same file up to the last digits of the interval ends (SciPy sums in another order)."""
    folder = REPO / "results" / "reference_suite" / "v1" / "panda" / "reference"
    written = write_csv(aggregate(read_records(folder / "episodes.csv")), tmp_path / "summary.csv")
    with (folder / "summary.csv").open(newline="") as handle:
        committed = list(csv.reader(handle))
    with written.open(newline="") as handle:
        now = list(csv.reader(handle))
    assert now[0] == committed[0] and len(now) == len(committed) == 5  # header and the four scenarios
    assert written.read_bytes().count(b"\r\n") == (folder / "summary.csv").read_bytes().count(b"\r\n") == 5
    for row_now, row_then in zip(now[1:], committed[1:]):
        for column, a, b in zip(now[0], row_now, row_then):
            if column.endswith(("_low", "_high")) and a != b:
                assert float(a) == pytest.approx(float(b), rel=1e-12), column
            else:
                assert a == b, column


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


# ----------------------------------------------------------------------------- CSV / JSON


def test_csv_roundtrip(tmp_path: Path, records: list[dict[str, Any]]) -> None:
    rows = aggregate(records)
    path = write_csv(rows, tmp_path / "nested" / "summary.csv")
    with path.open(newline="") as handle:
        read = list(csv.DictReader(handle))
    assert list(read[0]) == list(rows[0])
    assert read[0]["policy"] == "reference" and int(read[1]["n"]) == 3 and read[0]["confidence"] == "0.95"
    assert float(read[0]["success_rate_low"]) == rows[0]["success_rate_low"]  # exact round-trip
    assert read[1]["time_to_goal_mean"] == "4.5"


def test_csv_union_of_columns_and_undefined_cells(tmp_path: Path) -> None:
    path = write_csv([{"a": 1, "b": True}, {"a": 2, "c": float("nan")}, {"a": 3, "c": math.inf}], tmp_path / "x.csv")
    assert path.read_text().splitlines() == ["a,b,c", "1,True,nan", "2,nan,nan", "3,nan,inf"]
    assert write_csv([], tmp_path / "empty.csv").read_text() == ""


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
    with pytest.raises(TypeError, match="object"):
        write_json({"bad": object()}, tmp_path / "bad.json")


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
    corners = episode_plot._box_corners(center, half, math.pi / 2)
    # A quarter turn swaps the x and y extents; z is unchanged.
    np.testing.assert_allclose(corners.min(axis=0), center - [0.1, 0.3, 0.2], atol=1e-12)
    np.testing.assert_allclose(corners.max(axis=0), center + [0.1, 0.3, 0.2], atol=1e-12)
    yaw = 0.7
    loop = []
    for sx, sy, sz in [(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1), (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)]:
        bx, by, bz = sx * half[0], sy * half[1], sz * half[2]
        loop.append(center + [math.cos(yaw) * bx - math.sin(yaw) * by, math.sin(yaw) * bx + math.cos(yaw) * by, bz])
    np.testing.assert_allclose(episode_plot._box_corners(center, half, yaw), np.array(loop), atol=1e-12)
    faces = episode_plot._box_faces(corners)
    assert faces.shape == (6, 4, 3)
    # Every face is planar and lies on the box surface: each corner is used by exactly three faces.
    used = np.array([[np.any(np.all(np.isclose(face, corner), axis=1)) for face in faces] for corner in corners])
    assert np.all(used.sum(axis=1) == 3)


# ----------------------------------------------------------------------------- video


def random_frames(count: int, height: int = 240, width: int = 320) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8) for _ in range(count)]


def test_write_video_mp4_holds_every_frame(tmp_path: Path) -> None:
    import imageio_ffmpeg

    path = write_video(random_frames(8, 34, 48), tmp_path / "videos" / "clip.mp4", fps=25)
    assert path == tmp_path / "videos" / "clip.mp4"
    assert imageio_ffmpeg.count_frames_and_secs(str(path)) == (8, pytest.approx(8 / 25, abs=0.05))
    decoded = subprocess.run(
        [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
        capture_output=True,
        check=True,
    ).stdout
    assert len(decoded) == 8 * 34 * 48 * 3  # the frames' own size, not rescaled


def test_write_video_of_rendered_frames(tmp_path: Path) -> None:
    import gymnasium as gym

    import nav_gym

    env = gym.make(nav_gym.ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    frames = [env.render()]
    env.close()
    assert frames[0].shape == (240, 320, 3) and frames[0].dtype == np.uint8
    assert write_video(frames, tmp_path / "one.mp4", fps=25).stat().st_size > 0


@pytest.mark.parametrize("frames, path, name", [([], "a.mp4", "frames"), (random_frames(1), "a.gif", "path")])
def test_write_video_rejects_bad_input(tmp_path: Path, frames: Any, path: str, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        write_video(frames, tmp_path / path, 10)


def test_plot_episode_accepts_environment_obstacle_dicts(tmp_path: Path) -> None:
    obstacles = pytest.importorskip("nav_gym.sim.obstacles")
    trace = make_trace()
    trace["obstacles"] = [
        obstacles.sphere((0.45, 0.05, 0.6), 0.05).as_dict(),
        obstacles.box((0.3, -0.1, 0.7), (0.05, 0.02, 0.04), yaw=0.5).as_dict(),
    ]
    assert_png(plot_episode(trace, tmp_path / "env_obstacles.png"))
