"""The oracle's path follower: the planned joint-space path, timed, tracked through the velocity actions.

The path's waypoints q_0 .. q_k are joined by straight segments in joint space, each timed so that
no joint moves faster than ``speed_fraction`` of its velocity limit: segment i lasts
max_j |q_i+1,j - q_i,j| / (speed_fraction * v_j). At time t the reference is q_r(t) on that
polyline and dq_r(t) its segment's velocity (zero after the last waypoint), and the action is

    a = clip((dq_r(t) + feedback_gain * (q_r(t) - q)) / v, -1, 1),

the same velocity action space every policy uses (the environment's Sat (25), generator (24) and
inner loop then track it). The feedback on q corrects the lag of the generator and the inner loop.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PathFollower"]


class PathFollower:
    """A timed joint-space path and the velocity action that follows it.

    Args:
        path: (k, n) waypoints (k >= 1).
        velocity_limits: v (rad/s), shape (n,).
        speed_fraction: the fraction of v a segment may use.
        feedback_gain: the gain on the position error (1/s).
    """

    def __init__(self, path: np.ndarray, velocity_limits: np.ndarray, speed_fraction: float,
                 feedback_gain: float) -> None:
        self.path = np.asarray(path, dtype=np.float64)
        self.velocity_limits = np.asarray(velocity_limits, dtype=np.float64)
        steps = np.diff(self.path, axis=0)
        durations = (np.abs(steps) / (speed_fraction * self.velocity_limits)).max(axis=1, initial=0.0)
        durations = np.maximum(durations, 1e-9)
        self.times = np.concatenate([[0.0], np.cumsum(durations)])
        self.velocities = steps / durations[:, None]
        self.feedback_gain = float(feedback_gain)

    @property
    def duration(self) -> float:
        """Returns the time (s) the timed path takes."""
        return float(self.times[-1])

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Returns (q_r(t), dq_r(t))."""
        if t >= self.times[-1] or len(self.path) == 1:
            return self.path[-1].copy(), np.zeros(self.path.shape[1])
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        return self.path[i] + (t - self.times[i]) * self.velocities[i], self.velocities[i].copy()

    def action(self, t: float, q: np.ndarray) -> np.ndarray:
        """Returns the action in [-1, 1]^n at time t for the measured joint angles q."""
        q_r, dq_r = self.reference(t)
        return np.clip((dq_r + self.feedback_gain * (q_r - q)) / self.velocity_limits, -1.0, 1.0)
