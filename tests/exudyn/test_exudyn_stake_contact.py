"""The grapple and jaws collide with the bunk stakes in Exudyn as they do in mujoco-warp: the same slew command
pushes the hanging grapple into a stake, and in both simulators the stake stops it (the slew stalls, the grapple
swings up on the stake's inner face) instead of the grapple passing through it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import torch

from fidelity.exudyn.env import make_sim_config
from fidelity.exudyn.sim import ExudynVecSim
from fidelity.lowfi.mjwarp import MjWarpSim
from fidelity.oracle import CraneIK
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD

SPEC = DEFAULT_SPEC
STAKE_INNER_Y_M = SPEC.bunk.inner_half_width_m  # inner face of the left stakes (y > 0), m
SLEW_PUSH_RAD = 0.3  # slew goal beyond the start: the grapple's line crosses stake 1l (x = 3.1 m) at ≈ +0.24 rad
STEPS = 40  # control steps of 0.09 s (3.6 s)


def start_pose() -> torch.Tensor:
    """(1, 9): hook 0.5 m left of the bunk's middle stake line (x 3.1 m, y 0.5 m, z 2.75 m: the jaws hang 0.2–0.8 m
    above the bunk floor, below the stake tops), hanging straight, grapple x along the machine, jaws half open."""
    hook = torch.tensor([[SPEC.bunk.stake_x_m[1], 0.5, 2.75]])
    q_arm, _ = CraneIK(SPEC, torch.device("cpu")).solve(hook, torch.full((1,), 0.3))
    q = torch.zeros(1, 9)
    q[:, :4] = q_arm[:, :4]
    q[:, 4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[:, 1] + q[:, 2])
    q[:, 6] = torch.remainder(-q[:, 0], math.pi)
    q[:, 7] = q[:, 8] = -0.3
    return q


def push_into_stake(sim) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Ramp the slew goal by :data:`SLEW_PUSH_RAD` at the slew speed; return the largest y (m) the grapple's TCP and
    jaw tip sites reached, the final TCP (3, m), the final slew angle and its goal (rad)."""
    log_far = torch.tensor([[3.0, -4.0, SPEC.log.radius_m, 1.0, 0.0, 0.0, 0.0]])
    sim.reset(torch.ones(1, dtype=torch.bool), start_pose(), log_far)
    g = sim.state().q.clone()
    j1_start, speed = float(g[0, 0]), SPEC.servo("j1").speed
    y_max = np.full(3, -np.inf)
    for k in range(STEPS):
        g[0, 0] = j1_start + min(SLEW_PUSH_RAD, speed * 0.09 * (k + 1))
        sim.set_goals(g)
        sim.step()
        s = sim.state()
        y_max = np.maximum(y_max, [float(s.p_gb[0, 1]), float(s.p_gl[0, 1]), float(s.p_gr[0, 1])])
    s = sim.state()
    return y_max, s.p_gb[0].numpy().copy(), float(s.q[0, 0]), float(g[0, 0])


def exudyn_sim(crane_scene: bool = True) -> ExudynVecSim:
    cfg = make_sim_config("ideal")  # the spec's servos, as mujoco-warp's
    cfg = replace(cfg, model=replace(cfg.model, contact=replace(cfg.model.contact, crane_scene=crane_scene)))
    return ExudynVecSim(1, SPEC, cfg, workers=0)


def test_a_stake_stops_the_grapple_in_both_simulators():
    mj = push_into_stake(MjWarpSim(1, "cpu"))
    ex_sim = exudyn_sim()
    ex = push_into_stake(ex_sim)
    for name, (y_max, tcp, j1, goal) in (("mujoco-warp", mj), ("exudyn", ex)):
        assert y_max.max() < STAKE_INNER_Y_M, f"{name}: grapple passed the stake's inner face (y {y_max} m)"
        assert j1 < goal - 0.01, f"{name}: the slew reached its goal {goal:.3f} rad ({j1:.3f}): nothing stopped it"
        assert tcp[2] > 2.0, f"{name}: the grapple did not swing up on the stake (TCP z {tcp[2]:.2f} m)"
    assert abs(mj[2] - ex[2]) < 0.01, (mj[2], ex[2])  # the slew stalls at the same angle (rad)
    assert np.linalg.norm(mj[1] - ex[1]) < 0.15, (mj[1], ex[1])  # the grapple hangs at the same place (m)
    model = ex_sim.local[0].model
    res = model.last_obstacle_contact
    assert sum(r.n_active for r in res) > 0 and max(r.max_penetration_m for r in res) < 0.015, res


def test_without_the_stake_contact_the_grapple_passes_through_the_stake():
    """The check above fails without the grapple–stake contact (as before Exudyn had it)."""
    sim = exudyn_sim(crane_scene=False)
    y_max, tcp, j1, goal = push_into_stake(sim)
    assert y_max.max() > STAKE_INNER_Y_M + 0.2 and abs(j1 - goal) < 0.01
