"""Learning curves of a study: success rate against env steps from step 0, one figure per setting.

Per learned method: the mean over its finished seeds, and the range over seeds shaded (min to
max). The built-in methods are horizontal lines at their held-out success rate, the reference's
with its 95 % interval shaded, the oracle's (privileged) as the ceiling. The curves' points come from each run's own evaluation env
(the validation seeds 50000 + i, ``curve_episodes`` episodes a point), the lines from the held-out episodes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from agents.study.config import METHODS, StudyConfig

__all__ = ["mean_curve", "plot_learning_curves"]


def mean_curve(out: Path, setting: str, method: str, seeds: Sequence[int]) -> tuple[np.ndarray, np.ndarray] | None:
    """Returns (steps, success per seed: seeds x steps) of the finished seeds, on the steps all of them share."""
    curves = []
    for seed in seeds:
        path = out / "runs" / setting / method / f"seed{seed}" / "curve.csv"
        if (path.parent / "result.json").is_file() and path.is_file():
            frame = pd.read_csv(path).dropna(subset=["success_rate"])
            curves.append(frame.set_index("timesteps")["success_rate"])
    if not curves:
        return None
    joined = pd.concat(curves, axis=1, join="inner").sort_index()
    return joined.index.to_numpy(dtype=np.int64), joined.to_numpy(dtype=np.float64).T


def plot_learning_curves(out: Path, config: StudyConfig, setting: str, by: dict[tuple[str, str], Any]) -> Path:
    """Writes learning_curves_<setting>.png into `out`; `by` maps (setting, method) to its pooled row."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colors = iter(["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"])
    plotted = False
    for method in config.learned:
        curve = mean_curve(out, setting, method, config.seeds)
        if curve is None:
            continue
        steps, success = curve
        color = next(colors, "tab:gray")
        ax.plot(steps, 100 * success.mean(axis=0), color=color, marker="o", markersize=3,
                label=f"{method} (mean of {len(success)} seed{'s' if len(success) != 1 else ''}; band: min-max)")
        if len(success) > 1:
            ax.fill_between(steps, 100 * success.min(axis=0), 100 * success.max(axis=0), color=color, alpha=0.2,
                            linewidth=0)
        plotted = True
    styles = iter(["--", ":", "-."])
    for method in config.methods:
        row = by.get((setting, method))
        if METHODS[method].learned or row is None:
            continue
        style = "-" if method == "reference" else next(styles, "--")
        ax.axhline(100 * row["success_rate"], color="black", linestyle=style, linewidth=1.2 if style == "-" else 0.8,
                   label=f"{METHODS[method].label} (held out, {row['n']} episodes" + ("; band: 95 % CI)" if style == "-" else ")"))
        if method == "reference":
            ax.axhspan(100 * row["success_rate_low"], 100 * row["success_rate_high"], color="black", alpha=0.08,
                       linewidth=0)
    if not plotted:
        ax.text(0.5, 0.5, "no finished learned run yet", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlim(left=0)
    ax.set_ylim(-3, 103)
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"success rate [%] ({config.curve_episodes} episodes a point)")
    ax.set_title(f"{setting} ({config.robot}), {config.timesteps} env steps per run")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize="small", loc="best")
    ax.grid(alpha=0.3)
    path = out / f"learning_curves_{setting}.png"
    tmp = out / f".learning_curves_{setting}.tmp.png"
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)
    return path
