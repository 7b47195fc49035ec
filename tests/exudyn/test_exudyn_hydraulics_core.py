"""The crane's six hydraulic functions (HydraulicActuation's circuit, stepped by the hydraulic core) against the
pure-Python test oracle (tests/hydraulics/reference_integrator.py), with the crane's own parameter set: the Exudyn
coupling sub-step, the spec's gear ratios and joint limits, the end stops softened for the 2 ms coupling step."""

from __future__ import annotations

import pytest

from fidelity.exudyn.actuation import FUNCTIONS, ActuationConfig, HydraulicActuation
from fidelity.exudyn.model import joint_frames
from fidelity.spec import DEFAULT_SPEC
from hydraulics._core.binding import layout
from tests.hydraulics.reference_integrator import reference_circuit_step
from tests.hydraulics.test_core_reference import RTOL, _compare, _script


@pytest.mark.parametrize("seed", [0, 1])
def test_crane_circuit_matches_reference_over_valve_sequence(seed):
    act = HydraulicActuation(DEFAULT_SPEC, joint_frames(DEFAULT_SPEC), ActuationConfig(), compiled=False)
    cfgs = [act.configs[n] for n in FUNCTIONS]
    for a in act.actuators:
        a.reset(a.equilibrium_state(10.0 if a.rotary else 1.0e4, 0.0 if a.rotary else 0.3))
    ref_states = [[s.pressure_a_pa, s.pressure_b_pa, s.spool_position, s.spool_velocity_1_s]
                  for s in act.get_state()]
    dt = 2e-3
    u, pos, vel = _script(900, dt, seed)
    lay = layout()
    saturated = relief = stop = 0
    for k in range(len(u)):
        out = act.circuit.step(u[k], pos[k], vel[k], dt)
        ref, ref_totals = reference_circuit_step(cfgs, act.supply, ref_states, u[k], pos[k], vel[k], dt)
        for j in range(6):
            _compare(dict(zip(lay.output, act.circuit.core.out[j].tolist())), {n: v[j] for n, v in ref.items()},
                     f"step {k} {FUNCTIONS[j]}")
        _compare(dict(zip(lay.total, act.circuit.core.totals.tolist())), ref_totals, f"step {k} totals")
        saturated += out.flow_scale[0] < 1.0
        relief += max(out.pressure_a_pa.max(), out.pressure_b_pa.max()) >= act.supply.relief_pressure_pa - 1.0
        stop += any(o.end_stop != 0.0 for o in out.outputs)
    assert saturated > 50 and relief > 5 and stop > 5, (saturated, relief, stop)
    # the state lives in the actuators' core state blocks: HydraulicActuation.get_state reads them
    for s, r in zip(act.get_state(), ref_states):
        assert s.pressure_a_pa == pytest.approx(r[0], rel=RTOL) and s.spool_velocity_1_s == pytest.approx(r[3],
                                                                                                       rel=RTOL,
                                                                                                       abs=1e-9)
        assert s.time_s == pytest.approx(900 * dt)
