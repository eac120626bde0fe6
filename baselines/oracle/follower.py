"""The oracle's path follower: the planned joint-space path, timed, tracked through the velocity actions.

The path's waypoints q_0 .. q_k are joined by straight segments in joint space. Each segment is
run with a cubic time scaling s(tau) = 3 tau^2 - 2 tau^3 (zero speed at both ends, Lynch and
Park, Modern Robotics, 9.2), so the reference comes to rest at every waypoint and never cuts a
corner of the path (the generator (24) and the inner loop lag behind it along the segment, which
stays on the segment). The whole path is timed as slowly as fits in ``time_budget`` s (the slower,
the closer the arm stays to it), with every joint's peak speed (1.5 times a segment's mean) between
``slowest_fraction`` and ``speed_fraction`` of its velocity limit: segment i lasts
k * 1.5 max_j |q_i+1,j - q_i,j| / (speed_fraction * v_j), k in [1, speed_fraction / slowest_fraction]
the largest that keeps the sum within the budget. At time t the reference is q_r(t) and dq_r(t)
(zero after the last waypoint), and the action is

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
        speed_fraction: the largest fraction of v a joint's peak speed may reach.
        feedback_gain: the gain on the position error (1/s).
        slowest_fraction: the smallest fraction of v the timing slows a path's fastest joint to.
        time_budget: the time (s) a path may take, at the most, when it can be slowed to fit.
    """

    def __init__(self, path: np.ndarray, velocity_limits: np.ndarray, speed_fraction: float,
                 feedback_gain: float, slowest_fraction: float | None = None, time_budget: float = 0.0) -> None:
        self.path = np.asarray(path, dtype=np.float64)
        self.velocity_limits = np.asarray(velocity_limits, dtype=np.float64)
        self.steps = np.diff(self.path, axis=0)
        durations = 1.5 * (np.abs(self.steps) / (speed_fraction * self.velocity_limits)).max(axis=1, initial=0.0)
        slowest = speed_fraction if slowest_fraction is None else slowest_fraction
        fastest = float(durations.sum())
        stretch = min(speed_fraction / slowest, time_budget / fastest) if fastest > 0.0 else 1.0
        self.durations = np.maximum(durations * max(1.0, stretch), 1e-9)
        self.times = np.concatenate([[0.0], np.cumsum(self.durations)])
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
        tau = (t - self.times[i]) / self.durations[i]
        scale, rate = 3.0 * tau**2 - 2.0 * tau**3, (6.0 * tau - 6.0 * tau**2) / self.durations[i]
        return self.path[i] + scale * self.steps[i], rate * self.steps[i]

    def action(self, t: float, q: np.ndarray) -> np.ndarray:
        """Returns the action in [-1, 1]^n at time t for the measured joint angles q."""
        q_r, dq_r = self.reference(t)
        return np.clip((dq_r + self.feedback_gain * (q_r - q)) / self.velocity_limits, -1.0, 1.0)
