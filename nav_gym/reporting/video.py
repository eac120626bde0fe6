"""An episode's video: the env's ``rgb_array`` frames written as an H.264 MP4 by imageio-ffmpeg."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = ["write_video"]


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: float) -> Path:
    """Returns `path` after writing `frames` to it as an H.264 MP4 (yuv420p) at `fps` frames per second.

    The frames are those of ``env.render()`` in ``rgb_array`` mode: H x W x 3 uint8 of one even
    size (nav_gym.sim.rendering's camera is 320 x 240), which yuv420p needs. Parent folders are created.

    Raises ValueError if `path` does not end in .mp4 or `frames` is empty.
    """
    out = Path(path)
    if out.suffix.lower() != ".mp4":
        raise ValueError(f"path must end in .mp4, got {str(path)!r}")
    if len(frames) == 0:
        raise ValueError("frames must hold at least one frame, got none")
    import imageio.v2 as imageio  # on first use: importing nav_gym.reporting must not cost what writing a video does

    out.parent.mkdir(parents=True, exist_ok=True)
    with imageio.get_writer(out, format="FFMPEG", mode="I", fps=float(fps), codec="libx264",
                            pixelformat="yuv420p", macro_block_size=2) as writer:
        for frame in frames:
            writer.append_data(frame)
    return out
