"""The oracle's planner: OMPL's RRT-Connect in joint space, with the true scene as its validity checker.

Privileged: it reads the obstacles of the scene (through :class:`nav_gym.sim.collision.CollisionChecker`,
its own PyBullet client), which no policy acting from observations may. OMPL is an optional extra
(``pip install ".[oracle]"``); :func:`require_ompl` names the install command when it is missing.

One plan (:meth:`OraclePlanner.plan`):

1. the goal region: valid IK solutions for x* (:meth:`OraclePlanner.goal_configurations`), as an
   OMPL ``GoalStates``; none -> status ``"no_goal_configuration"``;
2. RRT-Connect (``ompl.geometric.RRTConnect``) in the box of the joint limits less the margin,
   states valid per :meth:`OraclePlanner.valid`, motions checked every ``motion_resolution`` rad
   (OMPL's discrete motion validator, resolution as a fraction of the space's extent), restarted
   with the next seed every ``restart_checks`` validity checks (a tree that has not connected by
   then rarely does: sampling planners' run times are heavy-tailed), until the plan's checks reach
   ``check_budget`` (or the wall clock ``planning_time``); no exact solution -> ``"timeout"``;
3. OMPL's path simplifier to convergence (``simplifyMax``: deterministic, unlike a timed run);
4. a dense re-check every ``motion_resolution / 5`` rad; a failure plans again (from 2) with 2 mm
   more clearance, at most twice, then counts as ``"timeout"``.

``Plan.attempts`` counts the RRT-Connect runs.

OMPL's random numbers come from one process-wide seed, set before every plan (``ompl.util.RNG``;
OMPL logs that seeding after the first draw will not make *its earlier* draws deterministic,
which is why its log is silenced around it): every plan then draws the same numbers for the
same seed, whatever ran before.
"""

from __future__ import annotations

import dataclasses
import time
import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from baselines.oracle.settings import OracleSettings
from nav_gym.sim.collision import CollisionChecker
from nav_gym.kinematics.model import KinematicModel
from nav_gym.sim.obstacles import Obstacle

__all__ = ["INSTALL_HINT", "OracleUnavailable", "Plan", "OraclePlanner", "require_ompl", "have_ompl",
           "episode_key"]

INSTALL_HINT = 'the oracle plans with OMPL, an optional extra: pip install ".[oracle]" (or: pip install ompl)'
RETRY_CLEARANCE = 0.002  # m added to every clearance when a found path fails the dense re-check
MAX_RETRIES = 2
DENSE_FACTOR = 5  # the re-check's step is motion_resolution / DENSE_FACTOR


class OracleUnavailable(ImportError):
    """OMPL is not installed; the message says how to install it."""


def require_ompl() -> tuple[Any, Any, Any]:
    """Returns OMPL's (base, geometric, util) modules; raises OracleUnavailable naming the install command."""
    try:
        from ompl import base, geometric, util
    except ImportError:
        raise OracleUnavailable(INSTALL_HINT) from None
    return base, geometric, util


def have_ompl() -> bool:
    """Returns True if OMPL can be imported."""
    try:
        require_ompl()
    except OracleUnavailable:
        return False
    return True


def episode_key(q_start: np.ndarray, goal: np.ndarray, obstacles: Sequence[Obstacle]) -> int:
    """Returns a 31-bit number that identifies an episode's scene (start, goal, obstacles)."""
    data = np.asarray(q_start, dtype=np.float64).tobytes() + np.asarray(goal, dtype=np.float64).tobytes()
    data += repr([ob.as_dict() for ob in obstacles]).encode()
    return zlib.crc32(data) & 0x7FFFFFFF


@dataclasses.dataclass(frozen=True)
class Plan:
    """One planning result.

    Attributes:
        status: "solved", "timeout" (no valid path within the budget), "no_goal_configuration" (no
            valid IK solution for x*) or "invalid_start" (q(0) breaks the validity rules).
        path: (k, n) joint-space waypoints from q(0) to a goal configuration, (0, n) unless solved.
        goals: (m, n) the goal configurations the planner aimed at.
        plan_time: wall seconds spent (IK, planning, simplification and re-checks).
        seed: the OMPL seed used.
        attempts: RRT-Connect runs (restarts and re-plans after a failed dense re-check included).
        checks: validity checks made.
        ended_by: what ended an unsolved search: "checks" (the check budget), "time" (the wall clock) or "".
    """

    status: str
    path: np.ndarray
    goals: np.ndarray
    plan_time: float
    seed: int
    attempts: int
    checks: int
    ended_by: str

    @property
    def solved(self) -> bool:
        """Returns True if a path was found and passed the dense re-check."""
        return self.status == "solved"


class OraclePlanner:
    """Plans collision-free joint-space paths for one robot (privileged: it is given the true obstacles).

    Args:
        kinematics: the robot's kinematic model (joint limits, IK).
        checker: a :class:`CollisionChecker` with its own client (its floor and self rules are the
            environment's).
        settings: the planner's settings.
    """

    def __init__(self, kinematics: KinematicModel, checker: CollisionChecker, settings: OracleSettings) -> None:
        self.kinematics = kinematics
        self.checker = checker
        self.settings = settings
        self.lower = kinematics.joint_lower + settings.joint_margin
        self.upper = kinematics.joint_upper - settings.joint_margin
        self.n = kinematics.n_joints
        self._extra = 0.0  # clearance added by a re-plan
        self.checks = 0  # validity checks of the current plan

    # ----------------------------------------------------------------- validity
    def valid(self, q: np.ndarray) -> bool:
        """Returns True if q is inside the joint band and keeps every clearance of the settings."""
        s, extra = self.settings, self._extra
        self.checks += 1
        if (q < self.lower).any() or (q > self.upper).any():
            return False
        return self.checker.is_clear(q, s.obstacle_clearance + extra, s.floor_clearance + extra,
                                     s.self_clearance + extra)

    def dense_clear(self, path: np.ndarray) -> bool:
        """Returns True if every configuration along ``path``, every ``motion_resolution / 5`` rad, is valid."""
        step = self.settings.motion_resolution / DENSE_FACTOR
        for a, b in zip(path[:-1], path[1:]):
            count = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
            for t in np.arange(count + 1) / count:
                if not self.valid(a + t * (b - a)):
                    return False
        return True

    # ----------------------------------------------------------------- goal region
    def goal_configurations(self, goal: np.ndarray, q_start: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Returns (m, n) valid IK solutions for x* = ``goal``, m <= goal_configurations, pairwise at least
        goal_separation rad apart, the clearest first (the smallest of their obstacle, floor and self
        clearances, up to 0.1 m: a goal deep in a narrow space is the hardest to connect).

        IK runs up to ``ik_restarts`` times, until ``ik_candidates`` valid solutions are found: from q(0),
        from q(0) turned about the base towards x*
        (``facing``), then alternately from ``facing`` plus uniform noise of +-1 rad and from uniform
        draws in the joint band."""
        s = self.settings
        facing = q_start.copy()
        shoulder = self.kinematics.shoulder()
        facing[0] = np.clip(np.arctan2(goal[1] - shoulder[1], goal[0] - shoulder[0]), self.lower[0], self.upper[0])
        solutions: list[tuple[float, int, np.ndarray]] = []
        for k in range(s.ik_restarts):
            if k < 2:
                seed = (q_start, facing)[k]
            elif k % 2 == 0:
                seed = np.clip(facing + rng.uniform(-1.0, 1.0, self.n), self.lower, self.upper)
            else:
                seed = rng.uniform(self.lower, self.upper)
            q, residual = self.kinematics.inverse_kinematics(goal, seed, iterations=200, tolerance=s.ik_tolerance / 2)
            if residual <= s.ik_tolerance and self.valid(q):
                self.checks += 1
                solutions.append((-self.checker.clearances(q, 0.1).minimum(), k, q))
                if len(solutions) == s.ik_candidates:
                    break
        found: list[np.ndarray] = []
        for _, _, q in sorted(solutions, key=lambda item: item[:2]):
            if all(np.linalg.norm(q - other) >= s.goal_separation for other in found):
                found.append(q)
                if len(found) == s.goal_configurations:
                    break
        return np.array(found).reshape(-1, self.n)

    # ----------------------------------------------------------------- planning
    def plan(self, q_start: np.ndarray, goal: np.ndarray, obstacles: Sequence[Obstacle]) -> Plan:
        """Returns a plan from ``q_start`` to a configuration that puts x_e on ``goal`` among ``obstacles``."""
        base, geometric, util = require_ompl()
        s = self.settings
        started = time.perf_counter()
        q_start = np.asarray(q_start, dtype=np.float64)
        key = episode_key(q_start, goal, obstacles)
        seed = (s.seed * 1_000_003 + key) % (2**31 - 1) + 1
        rng = np.random.default_rng([s.seed, key])
        self.checker.set_obstacles(obstacles)
        self._extra = 0.0
        self.checks = 0
        deadline = started + s.planning_time
        empty = np.zeros((0, self.n))

        def result(status: str, path: np.ndarray = empty, goals: np.ndarray = empty, attempts: int = 0) -> Plan:
            ended = "" if status != "timeout" else ("checks" if self.checks >= s.check_budget else "time")
            return Plan(status, path, goals, time.perf_counter() - started, seed, attempts, self.checks, ended)

        if not self.valid(q_start):
            return result("invalid_start")
        goals = self.goal_configurations(np.asarray(goal, dtype=np.float64), q_start, rng)
        if not len(goals):
            return result("no_goal_configuration")
        runs = retries = 0
        while self.checks < s.check_budget and time.perf_counter() < deadline:
            limit = min(s.check_budget, self.checks + (s.restart_checks or s.check_budget))
            path = self._rrt_connect(base, geometric, util, q_start, goals, seed + runs, deadline, limit)
            runs += 1
            if path is None:
                continue
            if self.dense_clear(path):
                return result("solved", path, goals, runs)
            retries += 1
            self._extra += RETRY_CLEARANCE
            goals = np.array([g for g in goals if self.valid(g)]).reshape(-1, self.n)
            if retries > MAX_RETRIES or not self.valid(q_start) or not len(goals):
                break
        return result("timeout", goals=goals, attempts=runs)

    def _rrt_connect(self, base: Any, geometric: Any, util: Any, q_start: np.ndarray, goals: np.ndarray, seed: int,
                     deadline: float, limit: int) -> np.ndarray | None:
        """Returns the simplified (k, n) path RRT-Connect finds before the plan's checks reach ``limit`` or the
        ``deadline`` (``time.perf_counter``) passes, or None. Every OMPL object lives inside this call (nanobind frees
        them when it returns)."""
        n, s = self.n, self.settings
        level = util.getLogLevel()
        util.setLogLevel(util.LOG_NONE)
        util.RNG.setSeed(seed)
        try:
            space = base.RealVectorStateSpace(n)
            bounds = base.RealVectorBounds(n)
            for i in range(n):
                bounds.setLow(i, float(self.lower[i]))
                bounds.setHigh(i, float(self.upper[i]))
            space.setBounds(bounds)
            setup = geometric.SimpleSetup(space)
            setup.setStateValidityChecker(lambda state: self.valid(np.array([state[i] for i in range(n)])))
            info = setup.getSpaceInformation()
            info.setStateValidityCheckingResolution(s.motion_resolution / space.getMaximumExtent())
            start = space.allocState()
            for i in range(n):
                start[i] = float(q_start[i])
            setup.setStartState(start)
            region = base.GoalStates(info)
            for g in goals:
                state = space.allocState()
                for i in range(n):
                    state[i] = float(g[i])
                region.addState(state)
            setup.setGoal(region)
            planner = geometric.RRTConnect(info)
            if s.extension_range > 0.0:
                planner.setRange(s.extension_range)
            setup.setPlanner(planner)
            setup.solve(base.PlannerTerminationCondition(
                lambda: self.checks >= limit or time.perf_counter() >= deadline))
            if not setup.haveExactSolutionPath():
                return None
            path = setup.getSolutionPath()
            geometric.PathSimplifier(info).simplifyMax(path)
            return np.array([[path.getState(k)[i] for i in range(n)] for k in range(path.getStateCount())])
        finally:
            util.setLogLevel(level)
