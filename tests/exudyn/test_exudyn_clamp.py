"""The same closing command on the same log gives the same clamp force in mujoco-warp and Exudyn (hydraulic crane).

Clamp force: the grapple cylinder's force F = p_A·A_A − p_B·A_B (N), which the jaw linkage shares between the log and
the cylinder's end stop. The grapple closes at its full speed onto a log lying in the bunk and holds the close command
at the closed end of the jaw range; the servo layer then keeps the valve open towards closing
(:func:`fidelity.servo.clamping_goals`) and the cylinder clamps at the pump's stall pressure in both simulators.
Before, the position feedback parked the valve in its deadband as the jaws reached their end stop, and the chambers
kept the pressures of the last milliseconds of valve motion: 39.0 kN in mujoco-warp against 44.4 kN in Exudyn here
(80.9 kN in both with clamping)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fidelity import servo
from fidelity.crane_drives import crane_actuator_configs
from fidelity.exudyn.env import make_sim_config
from fidelity.exudyn.sim import ExudynVecSim
from fidelity.lowfi.mjwarp import MjWarpSim
from fidelity.oracle import CraneIK
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD

GRAPPLE = 5  # the grapple's index among the hydraulic functions
STEPS = 50  # control steps of 0.09 s: 1.1 s closing, then holding
LOG_YAW_RAD = 0.5


def grapple_areas_m2(spec) -> tuple[float, float]:
    """Piston and annulus area (m²) of the grapple cylinder."""
    c = crane_actuator_configs(spec, 1e-4)["grapple"]
    a_a = math.pi * c.bore_m ** 2 / 4
    return a_a, a_a - math.pi * c.rod_m ** 2 / 4


def close_on_log(sim, spec) -> float:
    """Log on the bunk floor under the open grapple (aligned with it), the jaws' goal ramped to the closed end at the
    jaw speed and held; returns the mean clamp force (N) over the last second."""
    log = torch.tensor([[spec.bunk.stake_x_m[1], 0.0, spec.bunk.floor_top_z_m + spec.log.radius_m,
                         math.cos(LOG_YAW_RAD / 2), 0.0, 0.0, math.sin(LOG_YAW_RAD / 2)]])
    hook = log[:, :3].clone()
    hook[:, 2] += spec.geometry.hook_to_tcp_m + 0.03  # the oracle's descent target
    q_arm, _ = CraneIK(spec, torch.device("cpu")).solve(hook, torch.full((1,), 0.3))
    q = torch.zeros(1, 9)
    q[:, :4] = q_arm[:, :4]
    q[:, 4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[:, 1] + q[:, 2])
    q[:, 6] = torch.remainder(LOG_YAW_RAD - q[:, 0], math.pi)
    q[:, 7] = q[:, 8] = spec.joint("j8").lower + 0.05
    sim.reset(torch.ones(1, dtype=torch.bool), q, log)
    g = sim.state().q.clone()
    upper, speed = spec.joint("j8").upper, spec.servo("j8").speed
    a_a, a_b = grapple_areas_m2(spec)
    force = []
    for k in range(STEPS):
        g[:, 5:] = min(upper, float(q[0, 7]) + speed * 0.09 * (k + 1))
        sim.set_goals(g)
        sim.step()
        p = np.asarray(sim.pressures(), dtype=float)[0, :, GRAPPLE]
        force.append(p[0] * a_a - p[1] * a_b)
    assert bool(sim.state().jaw_contact[0].any()), "the jaws do not touch the log: the check would be vacuous"
    return float(np.mean(force[-11:]))


def both(spec) -> tuple[float, float]:
    mj = close_on_log(MjWarpSim(1, "cpu", spec=spec, actuators="hydraulic"), spec)
    ex = close_on_log(ExudynVecSim(1, spec, make_sim_config("hydraulic"), workers=0), spec)
    return mj, ex


@pytest.mark.parametrize("radius_scale", [1.0, 1.5])
def test_same_closing_command_gives_the_same_clamp_force(radius_scale):
    """Nominal log (Ø0.30 m: the closed cage takes it, the end stop shares the force) and a thick one (Ø0.45 m: the
    jaws stop on it): within 10 %, at the pump's stall pressure."""
    spec = DEFAULT_SPEC.with_log(radius_m=DEFAULT_SPEC.log.radius_m * radius_scale)
    mj, ex = both(spec)
    assert abs(mj - ex) <= 0.10 * ex, (mj, ex)
    a_a, a_b = grapple_areas_m2(spec)
    relief = spec.hydraulic_supply.relief_pressure_pa
    assert ex > 0.9 * (relief * a_a - spec.hydraulic_supply.tank_pressure_pa * a_b), ex


def test_without_clamping_the_parked_valve_traps_an_arbitrary_clamp_force(monkeypatch):
    """Without the servo layer's clamping (the jaw goal at the closed end tracked as a position) the valve parks in
    its deadband and the clamp force is what the chambers trapped — below the stall force in both simulators, and
    not the same (measured 39.0 kN in mujoco-warp, 44.4 kN in Exudyn)."""
    monkeypatch.setattr(servo, "GRAPPLE_CLAMP_OVERTRAVEL_RAD", 0.0)
    mj, ex = both(DEFAULT_SPEC)
    a_a, a_b = grapple_areas_m2(DEFAULT_SPEC)
    stall = DEFAULT_SPEC.hydraulic_supply.relief_pressure_pa * a_a
    assert max(mj, ex) < 0.7 * stall and abs(mj - ex) > 0.05 * ex, (mj, ex)
