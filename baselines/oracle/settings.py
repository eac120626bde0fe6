"""The oracle's settings: typed, with their defaults and their ranges, validated once at construction."""

from __future__ import annotations

import dataclasses

from nav_gym.validation import fraction, integer, non_negative, number

__all__ = ["OracleSettings", "PLANNERS"]

PLANNERS = ("rrt_connect",)
"""The OMPL planners the oracle can run (``ompl.geometric.RRTConnect``)."""


@dataclasses.dataclass(frozen=True)
class OracleSettings:
    """How the oracle plans (OMPL, in joint space) and follows its plan (``baselines.oracle``).

    Validity (a configuration the planner may use): every link at least ``obstacle_clearance`` m
    from the true obstacles and ``floor_clearance`` m above the floor, two links outside the
    allowed-collision matrix at least ``self_clearance`` m apart (the floor and self rules apply
    where the environment makes them solid: v2), every joint at least ``joint_margin`` rad inside
    its limits. Motions are checked every ``motion_resolution`` rad (joint-space distance), the
    path found is shortened by OMPL's path simplifier (run to convergence) and re-checked every
    ``motion_resolution / 5`` rad; a path that fails the re-check is planned again with 2 mm more
    clearance, at most twice.

    Goal region: up to ``goal_configurations`` valid inverse-kinematics solutions for x*, the
    clearest first, each at least ``goal_separation`` rad from the others and within
    ``ik_tolerance`` m of x*, chosen among the first ``ik_candidates`` valid ones that
    ``nav_gym.kinematics.model.KinematicModel.inverse_kinematics`` finds from at most ``ik_restarts``
    seeds (the start, the start turned towards x*, then draws near it and in the joint band).

    Following (``baselines.oracle.follower``): each segment of the path runs with a cubic time
    scaling (at rest at every waypoint), the whole path as slowly as fits in ``time_share`` of the
    episode's time limit, with every joint's peak speed between ``slowest_fraction`` and
    ``speed_fraction`` of its velocity limit; the action is that reference's velocity plus
    ``feedback_gain`` (1/s) times its position error, over the velocity limits.

    RRT-Connect restarts with the next seed every ``restart_checks`` validity checks (0: never).
    Budget: at most ``check_budget`` validity checks per plan (IK, planning and re-checks: a
    number, so that whether a plan is found does not depend on the machine's speed or load), and
    at most ``planning_time`` s of wall clock as a backstop. ``seed`` and the episode's scene fix
    OMPL's random numbers and the IK draws: the same episode gives the same plan (unless the wall
    clock, not the check budget, ends the search).
    """

    planner: str = "rrt_connect"
    check_budget: int = 2_000_000
    restart_checks: int = 50_000
    planning_time: float = 1800.0
    obstacle_clearance: float = 0.01
    floor_clearance: float = 0.01
    self_clearance: float = 0.01
    joint_margin: float = 0.02
    motion_resolution: float = 0.01
    extension_range: float = 0.0
    goal_configurations: int = 10
    ik_restarts: int = 150
    ik_candidates: int = 30
    goal_separation: float = 0.2
    ik_tolerance: float = 1e-3
    speed_fraction: float = 0.7
    slowest_fraction: float = 0.25
    time_share: float = 0.6
    feedback_gain: float = 2.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise ValueError(f"planner must be one of {list(PLANNERS)}, got {self.planner!r}")
        integer("check_budget", self.check_budget, at_least=1)
        integer("restart_checks", self.restart_checks, at_least=0)
        number("planning_time", self.planning_time, above=0, at_most=86_400)
        for name in ("obstacle_clearance", "floor_clearance", "self_clearance"):
            number(name, getattr(self, name), at_least=0, at_most=0.2)
        number("joint_margin", self.joint_margin, at_least=0, at_most=0.5)
        number("motion_resolution", self.motion_resolution, above=0, at_most=0.1)
        non_negative("extension_range", self.extension_range)
        integer("goal_configurations", self.goal_configurations, at_least=1)
        integer("ik_restarts", self.ik_restarts, at_least=self.goal_configurations)
        integer("ik_candidates", self.ik_candidates, at_least=self.goal_configurations)
        non_negative("goal_separation", self.goal_separation)
        number("ik_tolerance", self.ik_tolerance, above=0, at_most=0.01)
        fraction("speed_fraction", self.speed_fraction)
        number("slowest_fraction", self.slowest_fraction, above=0, at_most=self.speed_fraction)
        fraction("time_share", self.time_share)
        non_negative("feedback_gain", self.feedback_gain)
        integer("seed", self.seed, at_least=0, at_most=2**31 - 1)

    def as_dict(self) -> dict:
        """Returns the settings as a plain dict (for certificates and logs)."""
        return dataclasses.asdict(self)
