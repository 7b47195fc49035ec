"""The hydraulic rotator holds still once the log is in the bunk: no swinging into the relief valve.

Before the oracle's post-grasp rotator goal took the j7 solution nearest the current one, the carry yaw over the bunk
(j1 ≈ 0, where j7 = 0 and j7 = π are both solutions, at the rotator's end stops) flipped between the two as j1 changed
sign: while the jaws opened around the caged log the rotator pushed into it at the 26 MPa relief, and afterwards it
swung with its chambers alternating between about 0 and relief (mujoco-warp and Exudyn alike)."""

from __future__ import annotations

import math

import torch

from fidelity import oracle
from fidelity.lowfi.env import make_env

ROTATOR = 4  # the rotator's index among the hydraulic functions (FUNCTIONS order) and the active joints
#: bound on the rotator's chamber pressures with the log at rest in the bunk (Pa): half the 24 MPa system pressure
#: (holding the grapple takes 1–6 MPa; a stall against the log or a swing reaches the 26 MPa relief)
HOLD_PRESSURE_BOUND_PA = 12.0e6
#: bound on the rotator's travel while the jaws open around the log in the bunk (rad)
OPEN_TRAVEL_BOUND_RAD = 0.05


def rotator_hold_record(env, steps: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Run the stateful oracle for ``steps`` control steps (within one episode): phases (T, N), rotator angle
    (T, N, rad) and its peak chamber pressure (T, N, Pa) after each step."""
    n = env.num_envs
    o = oracle.Oracle(n, env.device, env.spec, env.cfg.control_dt_s)
    env.reset()
    o.reset(torch.ones(n, dtype=torch.bool))
    phases, j7, p_max = [], [], []
    for _ in range(steps):
        env.step(o.act(env.sim.state()))
        phases.append(o.phase.clone())
        j7.append(env.sim.state().q[:, ROTATOR].clone())
        p_max.append(torch.as_tensor(env.sim.pressures())[:, :, ROTATOR].amax(dim=1).float())
    return torch.stack(phases), torch.stack(j7), torch.stack(p_max)


def assert_rotator_holds(phases: torch.Tensor, j7: torch.Tensor, p_max: torch.Tensor) -> None:
    """Every world reaches OPEN; from then on (OPEN, RETRACT: the log rests in the bunk) the rotator's chambers stay
    below :data:`HOLD_PRESSURE_BOUND_PA`, and while the jaws open it turns by less than
    :data:`OPEN_TRAVEL_BOUND_RAD`."""
    released = phases >= oracle.OPEN
    assert released.any(dim=0).all(), "a world never released its log: the check would be vacuous"
    for w in range(phases.shape[1]):
        rel = released[:, w]
        first = int(rel.nonzero()[0])
        assert rel[first:].all(), f"world {w} went back from OPEN"
        peak = float(p_max[first:, w].max())
        assert peak < HOLD_PRESSURE_BOUND_PA, f"world {w}: rotator at {peak / 1e6:.1f} MPa with the log in the bunk"
        opening = phases[:, w] == oracle.OPEN
        travel = float(j7[opening, w].max() - j7[opening, w].min())
        assert travel < OPEN_TRAVEL_BOUND_RAD, f"world {w}: rotator turned {travel:.3f} rad while the jaws opened"


def test_rotator_goal_after_the_grasp_stays_at_the_end_stop_it_is_at():
    """Carry yaw 0 over the bunk: with j1 = ±1 mrad the goal stays at the end stop j7 is near (0 or π)."""
    env = make_env(4, device="cpu", seed=0)
    env.reset()
    o = oracle.Oracle(4, env.device, env.spec, env.cfg.control_dt_s)
    s = env.sim.state()
    q = s.q.clone()
    q[:, 0] = torch.tensor([1e-3, -1e-3, 1e-3, -1e-3])
    q[:, 4] = torch.tensor([0.02, 0.02, math.pi - 0.02, math.pi - 0.02])
    goal = o._rotator_goal_near(s._replace(q=q), torch.zeros(4))
    lo, hi = o.rot_lo + 0.01, o.rot_hi - 0.01
    torch.testing.assert_close(goal, torch.tensor([lo, lo, hi, hi]), atol=2e-3, rtol=0.0)
    # away from the end stops it is the log-alignment goal (the nearer solution is the only one in range)
    q[:, 0] = 0.4
    q[:, 4] = 1.0
    torch.testing.assert_close(o._rotator_goal_near(s._replace(q=q), torch.zeros(4)),
                               o._rotator_goal(s._replace(q=q), torch.zeros(4)))


def test_hydraulic_rotator_does_not_cycle_to_relief_with_the_log_in_the_bunk():
    """mujoco-warp, hydraulic crane, 4 worlds (CPU): the oracle loads, releases and retracts within one episode of
    26.6 s; with the log in the bunk the rotator stays below half the system pressure (before: 26 MPa relief)."""
    env = make_env(4, device="cpu", seed=0, actuators="hydraulic")
    assert_rotator_holds(*rotator_hold_record(env, env.max_episode_length - 5))
