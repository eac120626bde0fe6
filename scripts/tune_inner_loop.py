"""Measures the inner loop (Section V): RISE (28) vs PD tracking under randomised link masses.

For each robot and a few seeds (link masses and inertias x U(0.8, 1.2), gravity on, physics
dt 1 ms or ``--physics-frequency``, an armature of ``--armature`` kg m^2 on every joint with the
robot's default gains for it (``RobotDescription.default_gains``); no joint damping, friction or
payload unless ``--env-ranges``) it runs these tasks and prints, per joint, the RMS of
e1 = q_d - q after the first (settling) second and the fraction of physics steps in which the
joint's torque was clipped:

* ``hold``: q_d = home, 2 s. tau(t0) = 0, so the first second is the integrals taking up gravity.
* ``upright``: the same hold with joints 2, 4 and 6 at 0 (0.1 rad inside the joint limits):
  joints 1, 3, 5, 7 are (nearly) coaxial and their difference modes move only the light links
  between them. Too large a velocity gain oscillates there (see ``margin`` below).
* ``worst``: the same hold at the configuration where ``margin`` found the smallest margin.
* ``sine``: q_d = home + A (sin(w t + phi_j) - sin(phi_j)), A = 0.3 rad, 0.5 Hz, phase offsets
  phi_j = 2 pi j / n, 3 s, started at home with dq = dq_d(0).
* ``gen``: the trajectory generator (24) (eps 1e-3, wf 20 rad/s) driven at the 25 Hz control
  rate (``block``) by a square-wave velocity command of ``GEN_FRACTION`` of the velocity limits
  (sign flips every second, per-joint phase), 3 s.

Stability margin. PyBullet integrates velocities semi-implicitly with the torque computed from
the previous step's dq, so a diagonal velocity gain D (RISE: S (K_c + I), PD: kd) is stable in
discrete time only while dt * lambda_max(M(q)^-1 D) < 2 for every configuration q. The script
samples configurations (half of them with joints 2, 4, 6 near 0) with all masses and inertias
at 0.8 x nominal and prints the worst value; the default gains keep it near 1. This check
reads the mass matrix (``calculateMassMatrix``): it is a design tool, not part of the
controllers, which never see the model.

It also prints the peak inverse-dynamics torque along the ``gen`` trajectory (is it feasible
within the torque limits at all?) and times ``RiseController.torque`` and
``TrajectoryGenerator.block``. ``--sweep`` adds four variants of the RISE gains (S x 0.5,
S x 1.5, Lambda x 0.5, Lambda x 2). Run::

    python scripts/tune_inner_loop.py                                  # v0: 1 kHz
    python scripts/tune_inner_loop.py --physics-frequency 500 --armature 0.1  # v1
"""

from __future__ import annotations

import dataclasses
import timeit
from typing import Literal

import numpy as np
import scipy.linalg
import tyro

from nav_gym.control.actuation import PDController, RiseController, TrajectoryGenerator
from nav_gym.robots import ROBOTS, PDGains, RiseGains, RobotDescription
from nav_gym.sim.simulation import DynamicsParameters, Simulation

PHYSICS_DT = 1e-3  # set by --physics-frequency
ARMATURE = 0.0  # kg m^2 per joint, set by --armature (see nav_gym.sim.simulation.Simulation)
CONTROL_DT = 0.04
AMPLITUDE = 0.3
FREQUENCY = 0.5
GEN_FRACTION = 0.25
GEN_EPS = 1e-3
GEN_BANDWIDTH = 20.0
SETTLE = 1.0
TASKS = ("hold", "upright", "worst", "sine", "gen")


@dataclasses.dataclass
class Result:
    """Tracking figures of one run."""

    rms: np.ndarray  # per-joint RMS of e1 after the settling second (rad)
    saturation: np.ndarray  # per-joint fraction of clipped physics steps
    finite: bool


def random_dynamics(robot: RobotDescription, rng: np.random.Generator, env_ranges: bool = False) -> DynamicsParameters:
    """Returns masses and inertias x U(0.8, 1.2) per link; no damping, friction or payload, or, with
    ``env_ranges``, joint damping, friction and payload drawn from the ``EnvConfig`` defaults."""
    n = robot.n_joints
    mass, inertia = rng.uniform(0.8, 1.2, n), rng.uniform(0.8, 1.2, n)
    if not env_ranges:
        return DynamicsParameters(mass_scale=mass, inertia_scale=inertia, joint_damping=np.zeros(n),
                                  joint_friction=np.zeros(n), payload_mass=0.0)
    from nav_gym.envs.config import EnvConfig

    cfg = EnvConfig()
    return DynamicsParameters(mass_scale=mass, inertia_scale=inertia,
                              joint_damping=rng.uniform(*cfg.joint_damping_range, size=n),
                              joint_friction=rng.uniform(*cfg.joint_friction_range, size=n),
                              payload_mass=float(rng.uniform(*cfg.payload_mass_range)))


def joint_limits(sim: Simulation, robot: RobotDescription) -> tuple[np.ndarray, np.ndarray]:
    """Returns the URDF lower and upper position limits of the arm joints (rad)."""
    info = [sim.client.getJointInfo(sim.robot_id, j) for j in robot.arm_joints]
    return np.array([i[8] for i in info]), np.array([i[9] for i in info])


def upright(sim: Simulation, robot: RobotDescription) -> np.ndarray:
    """Returns home with joints 2, 4, 6 at 0, clipped 0.1 rad inside the joint limits."""
    q = np.array(robot.home)
    q[1::2] = 0.0
    lower, upper = joint_limits(sim, robot)
    return np.clip(q, lower + 0.1, upper - 0.1)


def velocity_gain(gains: RiseGains | PDGains) -> np.ndarray:
    """Returns the per-joint gain on dq: S (K_c + 1) for RISE (28), kd for PD."""
    if isinstance(gains, PDGains):
        return np.asarray(gains.kd, dtype=np.float64)
    return np.asarray(gains.torque_scale) * (np.asarray(gains.k_c) + 1.0)


def _all_dofs(robot: RobotDescription, q: np.ndarray) -> list[float]:
    """Returns q extended by the held joints' positions, as PyBullet's dynamics calls expect."""
    return [float(v) for v in q] + [float(pos) for _, pos in sorted(robot.held_joints)]


def margin(sim: Simulation, robot: RobotDescription, gain: np.ndarray, n_samples: int,
           rng: np.random.Generator) -> tuple[float, np.ndarray]:
    """Returns the largest dt * lambda_max(M(q)^-1 D) over sampled q (stable below 2) and its q."""
    n = robot.n_joints
    light = DynamicsParameters(np.full(n, 0.8), np.full(n, 0.8), np.zeros(n), np.zeros(n), 0.0)
    sim.build([])
    sim.apply_dynamics(light)
    lower, upper = joint_limits(sim, robot)
    worst, worst_q = 0.0, np.array(robot.home)
    d = np.diag(gain)
    for k in range(n_samples):
        q = rng.uniform(lower + 0.05, upper - 0.05)
        if k % 2:
            q[1::2] = np.clip(rng.normal(0.0, 0.05, len(q[1::2])), lower[1::2] + 0.05, upper[1::2] - 0.05)
        mass = np.array(sim.client.calculateMassMatrix(sim.robot_id, _all_dofs(robot, q)))[:n, :n]
        value = PHYSICS_DT * scipy.linalg.eigh(d, mass, eigvals_only=True)[-1]
        if value > worst:
            worst, worst_q = float(value), q
    return worst, worst_q


def desired(task: str, k: int, home: np.ndarray, phase: np.ndarray, generator: TrajectoryGenerator | None,
            vmax: np.ndarray, cache: list) -> tuple[np.ndarray, np.ndarray]:
    """Returns (q_d, dq_d) of ``task`` at physics step k."""
    t = k * PHYSICS_DT
    if task == "sine":
        omega = 2.0 * np.pi * FREQUENCY
        return (home + AMPLITUDE * (np.sin(omega * t + phase) - np.sin(phase)),
                AMPLITUDE * omega * np.cos(omega * t + phase))
    if task == "gen":
        j = k % generator.block_size
        if j == 0:
            w = GEN_FRACTION * vmax * np.sign(np.sin(np.pi * (t + CONTROL_DT) + phase))
            cache[:] = generator.block(w)
        return cache[0][j], cache[1][j]
    return home, np.zeros_like(home)


def run(sim: Simulation, robot: RobotDescription, controller: RiseController | PDController, task: str,
        start: np.ndarray, duration: float) -> Result:
    """Returns the RMS error and saturation of ``controller`` on ``task`` started at ``start``."""
    n = robot.n_joints
    phase = 2.0 * np.pi * np.arange(n) / n
    steps = int(round(duration / PHYSICS_DT))
    dq0 = AMPLITUDE * 2.0 * np.pi * FREQUENCY * np.cos(phase) if task == "sine" else np.zeros(n)
    sim.reset_joints(start, dq0)
    controller.reset(start, dq0, start, dq0)
    generator = None
    if task == "gen":
        generator = TrajectoryGenerator(n, PHYSICS_DT, GEN_EPS, GEN_BANDWIDTH, int(round(CONTROL_DT / PHYSICS_DT)))
        generator.reset(start)
    vmax = robot.velocity_limit_array()
    cache: list = []
    errors = np.empty((steps, n))
    clipped = np.zeros(n)
    for k in range(steps):
        q_d, dq_d = desired(task, k, start, phase, generator, vmax, cache)
        q, dq = sim.joint_state()
        errors[k] = q_d - q
        sim.step(controller.torque(q, dq, q_d, dq_d))
        clipped += controller.saturated
    tail = errors[int(round(SETTLE / PHYSICS_DT)):]
    return Result(np.sqrt(np.mean(tail ** 2, axis=0)), clipped / steps, bool(np.isfinite(errors).all()))


def gen_feasibility(sim: Simulation, robot: RobotDescription) -> np.ndarray:
    """Returns the peak |inverse-dynamics torque| per joint along the ``gen`` q_d (nominal masses)."""
    sim.build([])
    n = robot.n_joints
    home = np.asarray(robot.home)
    generator = TrajectoryGenerator(n, PHYSICS_DT, GEN_EPS, GEN_BANDWIDTH, 1)
    generator.reset(home)
    phase = 2.0 * np.pi * np.arange(n) / n
    vmax = robot.velocity_limit_array()
    zeros = [0.0] * len(robot.held_joints)
    peak = np.zeros(n)
    for k in range(int(3.0 / PHYSICS_DT)):
        t = k * PHYSICS_DT
        if k % int(round(CONTROL_DT / PHYSICS_DT)) == 0:
            w = GEN_FRACTION * vmax * np.sign(np.sin(np.pi * (t + CONTROL_DT) + phase))
        generator.step(w)
        tau = sim.client.calculateInverseDynamics(sim.robot_id, _all_dofs(robot, generator.q_d),
                                                  generator.dq_d.tolist() + zeros, generator.ddq_d.tolist() + zeros)
        peak = np.maximum(peak, np.abs(tau[:n]))
    return peak


def timing(robot: RobotDescription, number: int = 5000, repeat: int = 5) -> tuple[float, float]:
    """Returns the microseconds per RiseController.torque() and per TrajectoryGenerator.block() call
    (best of ``repeat`` runs of ``number`` calls)."""
    n = robot.n_joints
    rise = RiseController(robot.default_gains(ARMATURE)[0], PHYSICS_DT, robot.torque_limit_array())
    q = np.asarray(robot.home, dtype=np.float64)
    dq = np.zeros(n)
    q_d = q + 0.01
    rise.reset(q, dq, q_d, dq)
    t_torque = min(timeit.repeat(lambda: rise.torque(q, dq, q_d, dq), number=number, repeat=repeat))
    gen = TrajectoryGenerator(n, PHYSICS_DT, GEN_EPS, GEN_BANDWIDTH, int(round(CONTROL_DT / PHYSICS_DT)))
    gen.reset(q)
    w = 0.1 * robot.velocity_limit_array()
    t_block = min(timeit.repeat(lambda: gen.block(w), number=number, repeat=repeat))
    return t_torque / number * 1e6, t_block / number * 1e6


def fmt(values: np.ndarray, scale: float = 1.0, digits: int = 2) -> str:
    """Returns the values as a compact space-separated string."""
    return " ".join(f"{scale * v:.{digits}f}" for v in values)


def variants(robot: RobotDescription, sweep: bool) -> list[tuple[str, RiseGains | PDGains]]:
    """Returns the labelled gain sets to run: the defaults, and the sweep variants if asked."""
    rise, pd = robot.default_gains(ARMATURE)
    out: list[tuple[str, RiseGains | PDGains]] = [("rise", rise), ("pd", pd)]
    if sweep:
        g = rise
        for factor in (0.5, 1.5):
            out.append((f"rise S x{factor}", dataclasses.replace(
                g, torque_scale=tuple(factor * s for s in g.torque_scale))))
        for factor in (0.5, 2.0):
            out.append((f"rise Lambda x{factor}", dataclasses.replace(
                g, lambda_=tuple(factor * v for v in g.lambda_))))
    return out


@dataclasses.dataclass(frozen=True)
class Args:
    robots: tuple[str, ...] = tuple(sorted(ROBOTS))
    """Robots (nav_gym.robots.ROBOTS)."""
    seeds: int = 2
    """Random dynamics per (robot, gains, task)."""
    tasks: tuple[Literal["hold", "upright", "worst", "sine", "gen"], ...] = TASKS
    """Tracking tasks."""
    margin_samples: int = 2000
    """Configurations sampled for the stability margin."""
    sweep: bool = False
    """Also run four variants of the RISE gains."""
    env_ranges: bool = False
    """Also randomise joint damping, friction and payload over the EnvConfig default ranges."""
    physics_frequency: float = 1000.0
    """Physics rate (Hz)."""
    armature: float = 0.0
    """Reflected rotor inertia added on every joint axis (kg m^2)."""


def main() -> None:
    """Runs the measurements and prints one line per (robot, gains, task, seed) and summaries."""
    args = tyro.cli(Args, description=__doc__.splitlines()[0])
    global PHYSICS_DT, ARMATURE
    PHYSICS_DT, ARMATURE = 1.0 / args.physics_frequency, args.armature

    extra = " and the EnvConfig damping, friction, payload ranges" if args.env_ranges else ""
    print(f"physics dt {PHYSICS_DT} s; armature {ARMATURE} kg m^2; masses and inertias x U(0.8, 1.2){extra}; RMS of e1 after {SETTLE} s "
          f"(mrad); sat = fraction of steps clipped")
    for name in args.robots:
        robot = ROBOTS[name]
        limits = robot.torque_limit_array()
        t_torque, t_block = timing(robot)
        print(f"\n== {name}: RiseController.torque {t_torque:.1f} us/call, "
              f"TrajectoryGenerator.block ({int(round(CONTROL_DT / PHYSICS_DT))} steps) {t_block:.1f} us/call")
        sim = Simulation(robot, PHYSICS_DT, armature=ARMATURE)
        try:
            print(f"gen task: peak inverse-dynamics torque [{fmt(gen_feasibility(sim, robot), 1.0, 1)}] "
                  f"N m vs limits [{fmt(limits, 1.0, 0)}]")
            starts = {"hold": np.asarray(robot.home, dtype=np.float64), "sine": np.asarray(robot.home),
                      "gen": np.asarray(robot.home)}
            sim.build([])
            starts["upright"] = upright(sim, robot)
            for label, gains in variants(robot, args.sweep):
                gain = velocity_gain(gains)
                value, worst_q = margin(sim, robot, gain, args.margin_samples, np.random.default_rng(0))
                starts["worst"] = worst_q
                print(f"{label}: velocity gain [{fmt(gain)}], margin dt*lambda_max(M^-1 D) = {value:.2f} "
                      f"(< 2 stable) at q = [{fmt(worst_q)}]")
                for task in args.tasks:
                    worst, overall, saturation = [], [], []
                    for seed in range(args.seeds):
                        sim.build([])
                        sim.apply_dynamics(random_dynamics(robot, np.random.default_rng(seed), args.env_ranges))
                        cls = PDController if isinstance(gains, PDGains) else RiseController
                        duration = 3.0 if task in ("sine", "gen") else 2.0
                        result = run(sim, robot, cls(gains, PHYSICS_DT, limits), task, starts[task], duration)
                        worst.append(result.rms.max() if result.finite else np.inf)
                        overall.append(np.sqrt(np.mean(result.rms ** 2)))
                        saturation.append(result.saturation.max())
                        print(f"  {label:16s} {task:7s} seed {seed}: rms [{fmt(result.rms, 1e3)}] "
                              f"sat [{fmt(result.saturation, 1.0, 3)}]{'' if result.finite else ' NaN!'}")
                    print(f"  {label:16s} {task:7s} SUMMARY: worst joint {1e3 * max(worst):.2f} mrad, "
                          f"all joints {1e3 * max(overall):.2f} mrad, max saturation {max(saturation):.3f}")
        finally:
            sim.close()


if __name__ == "__main__":
    main()
