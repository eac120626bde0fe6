"""RISE (28) and PD tracking in simulation: under mass randomisation, and RISE against PD."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nav_gym.control.actuation import PDController, RiseController
from nav_gym.robots import ROBOTS, RobotDescription


# ---------------------------------------------------------------------------------- in simulation

PHYSICS_DT = 1e-3
# Worst-joint RMS bounds (rad) on the tasks below, about 2.5-3x what we measured with seed 0
# (the iiwa's hold figure is the tail of the first second's transient on joints 1 and 3):
# iiwa   RISE hold 1.39 mrad, sine 2.9 mrad;  PD hold 12.6 mrad, sine 13.8 mrad
# Panda  RISE hold 0.10 mrad, sine 1.4 mrad;  PD hold 11.0 mrad, sine 10.6 mrad
RISE_BOUNDS = {"kuka_iiwa": {"hold": 3.5e-3, "sine": 7e-3}, "panda": {"hold": 3e-4, "sine": 4e-3}}


@dataclasses.dataclass
class Tracking:
    """Worst-joint RMS of e1 after the first second, and the saturation fraction."""

    rms: float
    saturation_after_settling: float
    saturation: float
    finite: bool


def _track(robot: RobotDescription, controller: RiseController | PDController, task: str, seed: int) -> Tracking:
    """Returns the tracking figures of ``controller`` on ``task`` ('hold' 2 s, 'sine' 3 s)."""
    from nav_gym.sim.simulation import DynamicsParameters, Simulation

    n = robot.n_joints
    rng = np.random.default_rng(seed)
    params = DynamicsParameters(mass_scale=rng.uniform(0.8, 1.2, n), inertia_scale=rng.uniform(0.8, 1.2, n),
                                joint_damping=np.zeros(n), joint_friction=np.zeros(n), payload_mass=0.0)
    sim = Simulation(robot, PHYSICS_DT)
    try:
        sim.build([])
        sim.apply_dynamics(params)
        home = np.asarray(robot.home, dtype=np.float64)
        phase = 2.0 * np.pi * np.arange(n) / n
        omega = 2.0 * np.pi * 0.5
        amplitude = 0.3
        steps = 2000 if task == "hold" else 3000
        dq0 = amplitude * omega * np.cos(phase) if task == "sine" else np.zeros(n)
        sim.reset_joints(home, dq0)
        controller.reset(home, dq0, home, dq0)
        errors = np.empty((steps, n))
        clipped = np.zeros(steps, dtype=bool)
        for k in range(steps):
            if task == "sine":
                t = k * PHYSICS_DT
                q_d = home + amplitude * (np.sin(omega * t + phase) - np.sin(phase))
                dq_d = amplitude * omega * np.cos(omega * t + phase)
            else:
                q_d, dq_d = home, np.zeros(n)
            q, dq = sim.joint_state()
            errors[k] = q_d - q
            sim.step(controller.torque(q, dq, q_d, dq_d))
            clipped[k] = controller.saturated.any()
    finally:
        sim.close()
    tail = errors[1000:]
    return Tracking(float(np.sqrt(np.mean(tail ** 2, axis=0)).max()), float(clipped[1000:].mean()),
                    float(clipped.mean()), bool(np.isfinite(errors).all()))


@pytest.fixture(scope="module")
def tracking() -> dict[tuple[str, str, str], Tracking]:
    """Returns the tracking figures of RISE and PD, both robots, both tasks (seed 0)."""
    out = {}
    for name, robot in ROBOTS.items():
        limits = robot.torque_limit_array()
        for label, make in (("rise", lambda: RiseController(robot.rise_gains, PHYSICS_DT, limits)),
                            ("pd", lambda: PDController(robot.pd_gains, PHYSICS_DT, limits))):
            for task in ("hold", "sine"):
                out[name, label, task] = _track(robot, make(), task, seed=0)
    return out


@pytest.mark.parametrize("robot", sorted(ROBOTS))
@pytest.mark.parametrize("task", ["hold", "sine"])
def test_rise_tracks_under_mass_randomisation(tracking: dict, robot: str, task: str) -> None:
    rise = tracking[robot, "rise", task]
    print(f"{robot} {task}: RISE worst-joint RMS {1e3 * rise.rms:.2f} mrad, "
          f"saturated in {100 * rise.saturation:.1f} % of steps")
    assert rise.finite
    assert rise.rms < RISE_BOUNDS[robot][task]
    assert rise.saturation_after_settling == 0.0


@pytest.mark.parametrize("robot", sorted(ROBOTS))
@pytest.mark.parametrize("task", ["hold", "sine"])
def test_rise_beats_pd(tracking: dict, robot: str, task: str) -> None:
    rise, pd = tracking[robot, "rise", task], tracking[robot, "pd", task]
    print(f"{robot} {task}: RISE {1e3 * rise.rms:.2f} mrad vs PD {1e3 * pd.rms:.2f} mrad; "
          f"saturation RISE {rise.saturation:.3f}, PD {pd.saturation:.3f}")
    assert rise.finite and pd.finite
    assert rise.rms < 0.5 * pd.rms
