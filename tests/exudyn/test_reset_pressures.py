"""Chamber pressures reported right after a reset, before the first step: the static initialization's
closed-valve holding pressures (the state the first step starts from) in every Exudyn back-end and in the batched
Exudyn sim, zeros for the ideal servos, and the same holding pressures as the low-fi batched hydraulic sim
(mujoco-warp on the CPU) at the same state."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
import torch
from test_exudyn_model import LOG_AWAY, Q_HOLD

from fidelity.exudyn.actuation import ACTIVE_INDEX
from fidelity.exudyn.env import make_sim_config
from fidelity.exudyn.sim import ExudynVecSim, ExudynWorld
from fidelity.spec import DEFAULT_SPEC
from hydraulics.fmu.circuit import FmuCircuit
from hydraulics.fmu.mixed import MixedCircuit

REPO = pathlib.Path(__file__).resolve().parents[2]
FUNCTIONS = ("slew", "boom_lift", "jib_tilt", "telescope", "rotator", "grapple")
BACK_PA = 1.0e6  # the unloaded chamber's back pressure of the equilibrium (Pa, absolute)


def _world(backend: str, hot_path: str = "compiled", **act) -> ExudynWorld:
    cfg = make_sim_config(backend, contact=False, **act)
    return ExudynWorld(DEFAULT_SPEC, type(cfg)(model=cfg.model, actuation=cfg.actuation, hot_path=hot_path))


def _state_pressures(w: ExudynWorld) -> np.ndarray:
    """(2, 6) the model circuit's chamber pressures (its actuators' states)."""
    return np.array([[st.pressure_a_pa for st in w.act.circuit.get_state()],
                     [st.pressure_b_pa for st in w.act.circuit.get_state()]])


@pytest.mark.parametrize("hot_path", ["compiled", "reference"])
def test_hydraulic_reset_reports_the_holding_pressures(hot_path):
    """After reset: pressures() = the state row's = the circuit state the first step starts from; the cylinders'
    net forces p_A·A_A − p_B·A_B are the holding loads (lift and tilt carry the boom and jib: loaded chamber well
    above the back pressure); a first control period with closed valves starts from there: the loaded chambers
    stay within 1 %, every chamber within 1 % of the highest pressure."""
    w = _world("hydraulic", hot_path)
    # a previous episode leaves its last step's pressures behind: the reset must replace them
    w.reset(Q_HOLD, LOG_AWAY)
    w.set_goal(Q_HOLD[list(ACTIVE_INDEX)] + 0.05)
    assert w.step(), w.error
    w.reset(Q_HOLD, LOG_AWAY)
    p0 = w.pressures()
    assert p0.shape == (2, 6)
    assert np.array_equal(p0, w.state_row()["pressure"])
    np.testing.assert_array_equal(p0, _state_pressures(w))
    loads = w.act.holding_loads(Q_HOLD, w.model.gravity_torques(Q_HOLD))
    for k, name in enumerate(FUNCTIONS[1:4], start=1):
        c = w.act.configs[name]
        assert p0[0, k] * c.area_a_m2 - p0[1, k] * c.area_b_m2 == pytest.approx(loads[k], rel=1e-9, abs=1e-6), name
    assert p0[0, 1] > 5.0 * BACK_PA  # boom lift: piston side carries the boom
    assert p0[1, 2] > 5.0 * BACK_PA  # jib tilt: rod side carries the jib (the load pulls the cylinder out)
    assert np.all(p0 >= BACK_PA * (1 - 1e-12))
    w.act.valve_override = np.zeros(6)
    w.set_goal(Q_HOLD[list(ACTIVE_INDEX)])
    assert w.step(), w.error
    p1 = w.pressures()
    for chamber, k in ((0, 1), (1, 2), (1, 3)):  # the loaded chambers: boom lift A, jib tilt B, telescope B
        assert p1[chamber, k] == pytest.approx(p0[chamber, k], rel=0.01), (chamber, k)
    np.testing.assert_allclose(p1, p0, rtol=0, atol=0.01 * p0.max())
    w.close()


def test_ideal_reset_reports_zero_pressures():
    w = _world("ideal")
    w.reset(Q_HOLD, LOG_AWAY)
    assert np.array_equal(w.pressures(), np.zeros((2, 6)))
    assert np.array_equal(w.state_row()["pressure"], np.zeros((2, 6)))
    w.close()


@pytest.mark.parametrize("mapping", [None, "reference_machine.toml"])
def test_fmu_reset_reports_what_the_fmu_reports_after_its_initialization(mapping):
    """The circuit FMU (no mapping): its state outputs after the FMI initialization, equal to the hydraulic
    back-end's holding pressures bit for bit. A machine mapping (the reference cylinder FMU on the four cylinders,
    initialized through its [state] in the exact equilibrium): each FMU's mapped pressure outputs after its
    initialization, the model functions' states beside them; all equal to the hydraulic back-end's up to the
    mapping's bar round trip."""
    extra = {"fmu_mapping": str(REPO / "hydraulics" / "fmus" / mapping)} if mapping else {}
    w, model_world = _world("fmu", **extra), _world("hydraulic")
    w.reset(Q_HOLD, LOG_AWAY)
    model_world.reset(Q_HOLD, LOG_AWAY)
    p0, ref = w.pressures(), model_world.pressures()
    assert np.array_equal(p0, w.state_row()["pressure"])
    if mapping is None:
        assert isinstance(w.act.circuit, FmuCircuit)
        assert np.array_equal(p0, ref)
    else:
        assert isinstance(w.act.circuit, MixedCircuit) and sorted(w.act.fmus) == [1, 2, 3, 5]
        for k, fmu in w.act.fmus.items():
            assert (p0[0, k], p0[1, k]) == (fmu.outputs["pressure_a"], fmu.outputs["pressure_b"])
        np.testing.assert_allclose(p0, ref, rtol=1e-9)
    w.close()
    model_world.close()


@pytest.mark.parametrize("workers", [0, 1])
def test_batched_exudyn_sim_reports_the_holding_pressures_after_reset(workers):
    """ExudynVecSim.pressures() right after reset (in this process and through a worker process) = a single
    world's holding pressures at the same state."""
    n = 2
    q = np.stack([Q_HOLD, Q_HOLD + np.array([0.2, -0.1, 0.1, -0.3, 0.0, 0.0, 0.0, 0.0, 0.0])])
    q[1, 4] = Q_HOLD[4] - (q[1, 1] - Q_HOLD[1]) - (q[1, 2] - Q_HOLD[2])  # hook hanging
    pose = np.stack([LOG_AWAY, LOG_AWAY])
    sim = ExudynVecSim(n, DEFAULT_SPEC, make_sim_config("hydraulic", contact=False), workers=workers)
    try:
        sim.reset(torch.ones(n, dtype=torch.bool), torch.tensor(q), torch.tensor(pose))
        p = sim.pressures()
    finally:
        sim.close()
    w = _world("hydraulic")
    for i in range(n):
        w.reset(q[i], pose[i])
        np.testing.assert_array_equal(p[i], w.pressures())
        assert p[i][0, 1] > 5.0 * BACK_PA
    w.close()


def test_lowfi_batched_hydraulic_sim_reports_the_same_holding_pressures_after_reset():
    """The mujoco-warp hydraulic sim (CPU) already reports its static initialization after reset; at the same
    states both back-ends' holding pressures agree within 1e-5 relative (the MJCF's body frames and inertias have
    6 significant digits, the Exudyn model the spec's numbers exactly; MuJoCo's gravity load is its RNE bias force,
    Exudyn's the spec kinematics')."""
    from fidelity.lowfi.mjwarp import MjWarpSim  # warp: imported only by this test

    rng = np.random.default_rng(5)
    n = 4
    lo = np.array([j.lower for j in DEFAULT_SPEC.joints])
    hi = np.array([j.upper for j in DEFAULT_SPEC.joints])
    q = lo + (hi - lo) * rng.uniform(0.15, 0.85, (n, 9))
    q[0] = Q_HOLD
    q[:, 4:6] = Q_HOLD[4:6]
    q[:, 4] -= (q[:, 1] - Q_HOLD[1]) + (q[:, 2] - Q_HOLD[2])  # hook hanging
    pose = np.stack([LOG_AWAY] * n)
    sim = MjWarpSim(n, "cpu", actuators="hydraulic")
    sim.reset(torch.ones(n, dtype=torch.bool), torch.tensor(q, dtype=torch.float32),
              torch.tensor(pose, dtype=torch.float32))
    q_used = sim.qpos().cpu().double().numpy()[:, sim.index.crane_qpos]  # the float32 joint values it reset to
    p_lowfi = sim.pressures().cpu().double().numpy()
    w = _world("hydraulic")
    for i in range(n):
        w.reset(q_used[i], LOG_AWAY)
        p = w.pressures()
        assert p[0, 1] > 5.0 * BACK_PA
        np.testing.assert_allclose(p_lowfi[i], p, rtol=1e-5, err_msg=f"world {i}")
    w.close()
