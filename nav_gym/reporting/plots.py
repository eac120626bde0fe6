"""One episode's plots: the 3-D end-effector path among the obstacles, and distance to goal, phi / y_a
and min clearance against time.

The trace is the one :func:`nav_gym.evaluation.episode.run_episode` records (its keys are listed in
:mod:`nav_gym.reporting`); it is drawn as given.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_episode"]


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
    out = np.array(values, dtype=np.float64)
    out[~np.isfinite(out)] = np.nan
    return out


def _draw_scene(ax3d: Any, x_ee: np.ndarray, goal: np.ndarray, obstacles: list[Mapping[str, Any]]) -> None:
    """Draws the path, start, goal and obstacles (spheres as wireframes, boxes as translucent cuboids) with equal axis scales."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    points = [x_ee[np.all(np.isfinite(x_ee), axis=1)], goal[None, :]]
    for obstacle in obstacles:
        center = np.asarray(obstacle["center"], dtype=np.float64)
        if obstacle["kind"] == "sphere":
            radius = float(obstacle["radius"])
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
            half = np.asarray(obstacle["half_extents"], dtype=np.float64)
            corners = _box_corners(center, half, float(obstacle.get("yaw", 0.0)))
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


def _draw_signals(ax_phi: Any, time: np.ndarray, trace: Mapping[str, Any]) -> None:
    """Draws phi and y_a (y_a on its own right-hand axis), or a note if the policy has neither."""
    available = {
        key: np.asarray(trace[key], dtype=np.float64)
        for key in ("phi", "y_a")
        if trace.get(key) is not None and np.any(np.isfinite(trace[key]))
    }
    axes: list[Any] = []
    if "phi" in available:
        ax_phi.plot(time, _finite_or_nan(available["phi"]), color="tab:purple", label="phi")
        ax_phi.set_ylabel("phi")
        axes.append(ax_phi)
    if "y_a" in available:
        ax_y_a = ax_phi.twinx() if axes else ax_phi
        ax_y_a.plot(time, _finite_or_nan(available["y_a"]), color="tab:orange", label="y_a")
        ax_y_a.set_ylabel("y_a")
        axes.append(ax_y_a)
    if not axes:
        ax_phi.text(0.5, 0.5, "phi, y_a not available for this policy", ha="center", va="center",
                    transform=ax_phi.transAxes)
        ax_phi.set_yticks([])
        return
    handles: list[Any] = []
    labels: list[str] = []
    for axis in dict.fromkeys(axes):
        axis_handles, axis_labels = axis.get_legend_handles_labels()
        handles += axis_handles
        labels += axis_labels
    ax_phi.legend(handles, labels, loc="upper right", fontsize="small")


def plot_episode(trace: Mapping[str, Any], path: str | Path, title: str | None = None, dpi: int = 120) -> Path:
    """Returns the path of the PNG written with one episode's plots.

    Panels: the 3-D end-effector path with start, goal and obstacles (boxes turned by their yaw);
    distance to goal vs time; phi and y_a vs time (a note replaces a missing or all-NaN signal);
    min clearance vs time with the contact line at 0. Drawn on a Figure with the Agg canvas, so
    no display or pyplot state is touched (matplotlib is imported here, on first use: importing this
    package must not cost what plotting does).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    time = np.asarray(trace["time"], dtype=np.float64)
    fig = Figure(figsize=(13.0, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, 2, width_ratios=(1.15, 1.0))
    if title is not None:
        fig.suptitle(str(title))
    _draw_scene(
        fig.add_subplot(grid[:, 0], projection="3d"),
        np.asarray(trace["x_ee"], dtype=np.float64),
        np.asarray(trace["goal"], dtype=np.float64),
        list(trace.get("obstacles", [])),
    )

    ax_distance = fig.add_subplot(grid[0, 1])
    ax_distance.plot(time, _finite_or_nan(trace["distance_to_goal"]), color="tab:blue")
    ax_distance.set_ylabel("distance to goal [m]")
    ax_distance.set_ylim(bottom=0.0)
    ax_phi = fig.add_subplot(grid[1, 1], sharex=ax_distance)
    _draw_signals(ax_phi, time, trace)

    ax_clearance = fig.add_subplot(grid[2, 1], sharex=ax_distance)
    clearance = _finite_or_nan(trace["min_clearance"])
    if np.any(np.isfinite(clearance)):
        ax_clearance.plot(time, clearance, color="tab:red")
        ax_clearance.axhline(0.0, color="black", linewidth=0.8, linestyle="--", label="contact")
        ax_clearance.legend(loc="upper right", fontsize="small")
    else:
        ax_clearance.text(0.5, 0.5, "no finite clearance (no obstacles)", ha="center", va="center",
                          transform=ax_clearance.transAxes)
        ax_clearance.set_yticks([])
    ax_clearance.set_ylabel("min clearance [m]")
    ax_clearance.set_xlabel("time [s]")
    for axis in (ax_distance, ax_phi):
        axis.tick_params(labelbottom=False)

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", dpi=int(dpi))
    return out
