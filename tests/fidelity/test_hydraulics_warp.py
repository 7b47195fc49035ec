"""The hydraulic core's circuit step as Warp kernels (fidelity/lowfi/hydraulics/core.py) against the C core
(hydraulics/_core/core.c through HydraulicCircuit): the six forwarder functions in several worlds with different
states, 2 s of a scripted valve sequence that saturates the flow sharing and reaches the relief setting, the
cavitation floor and the end stops, with reversals and positions that differ from the last step's prediction —
same inputs, the same pressures, forces, slopes and pump totals (Warp on the CPU)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fidelity.crane_drives import crane_model_circuit
from fidelity.lowfi.hydraulics.core import WarpCircuit
from fidelity.spec import CRANE_SUPPLY as FORWARDER_SUPPLY
from fidelity.spec import DEFAULT_SPEC
from hydraulics._core.binding import layout
from tests.hydraulics.test_core_reference import _floor, _script

WORLDS = 4
DT_S = 2e-3
STEPS = 1000  # 2 s
#: float32 kernels, one step from the C core's float64 state with the cylinders inside their strokes: the largest
#: relative difference of forces, pressures and slopes measured over the script is 3.2e-3 (a cavitating chamber's
#: pressure); along a trajectory the rounding grows by orders of magnitude at cavitation events, so the env runs
#: the kernels in float64 and float32 is bound per step only
FLOAT32_STEP_RTOL = 1e-2

def _worlds():
    """Per world: a C circuit in its own initial state, and the world's inputs (steps, 6): the reference script
    with a world-dependent phase, and positions jittered away from what the last step predicted."""
    rng = np.random.default_rng(7)
    circuits, inputs = [], []
    for w in range(WORLDS):
        circ = crane_model_circuit(DEFAULT_SPEC)
        for a, load in zip(circ.actuators, (300.0, 2.0e4, -4.0e3, 1.5e3, 20.0, 1.0e3)):
            a.reset(a.equilibrium_state(load * (1 + 0.3 * w), 0.0 if a.rotary else 0.25 + 0.02 * w))
        u, pos, vel = _script(STEPS + 40 * w, DT_S, seed=w)
        u, pos, vel = u[40 * w:], pos[40 * w:], vel[40 * w:]
        pos = pos + 2e-4 * rng.standard_normal(pos.shape)  # the host moved otherwise than predicted
        circuits.append(circ)
        inputs.append((u, pos, vel))
    return circuits, inputs


def _run(precision: str):
    """Step the C circuits and one WarpCircuit of all worlds side by side; yields per step the C outputs/totals
    (worlds, ...) and the Warp ones."""
    circuits, inputs = _worlds()
    wc = WarpCircuit.from_circuit(circuits[0], WORLDS, "cpu", precision)
    wc.state.assign(np.stack([np.stack(c.core.states) for c in circuits]))
    for k in range(STEPS):
        u = np.stack([inp[0][k] for inp in inputs])
        pos = np.stack([inp[1][k] for inp in inputs])
        vel = np.stack([inp[2][k] for inp in inputs])
        c_out, c_tot = [], []
        for w, c in enumerate(circuits):
            c.step(u[w], pos[w], vel[w], DT_S)
            c_out.append(c.core.out.copy())
            c_tot.append(c.core.totals.copy())
        wc.u.assign(u)
        wc.position.assign(pos)
        wc.velocity.assign(vel)
        wc.step(DT_S)
        yield k, np.array(c_out), np.array(c_tot), wc.out.numpy(), wc.totals.numpy(), wc, circuits


def _relative(core: np.ndarray, warp: np.ndarray, names) -> np.ndarray:
    floors = np.array([_floor(n) for n in names])
    return np.abs(warp - core) / np.maximum(np.abs(core), floors)


def test_warp_circuit_equals_the_c_core_in_float64():
    lay = layout()
    tot_floor = {"flow_scale": 1e-6, "pump_pressure_pa": 1e5, "pump_flow_m3_s": 1e-5, "pump_energy_j": 1e-2,
                 "pump_power_w": 1.0}
    worst = 0.0
    seen = dict(saturated=0, relief=0, floor=0, stop=0)
    p = {n: lay.output.index(n) for n in ("pressure_a_pa", "pressure_b_pa", "end_stop")}
    for k, c_out, c_tot, w_out, w_tot, wc, circuits in _run("float64"):
        err = _relative(c_out, w_out, lay.output)
        terr = np.abs(w_tot - c_tot) / np.maximum(np.abs(c_tot), [tot_floor[n] for n in lay.total])
        field = lay.output[np.unravel_index(err.argmax(), err.shape)[2]]
        assert err.max() <= 1e-5 and terr.max() <= 1e-5, (
            f"step {k}: largest difference {err.max():.2e} in {field}, totals {terr.max():.2e}")
        worst = max(worst, err.max(), terr.max())
        assert (wc.status.numpy() == 0).all()
        seen["saturated"] += int((c_tot[:, lay.total.index("flow_scale")] < 1.0).sum())
        pr = c_out[:, :, [p["pressure_a_pa"], p["pressure_b_pa"]]]
        seen["relief"] += int((pr >= FORWARDER_SUPPLY.relief_pressure_pa - 1.0).sum())
        seen["floor"] += int((pr <= 5.0e3 + 1.0).sum())
        seen["stop"] += int((c_out[:, :, p["end_stop"]] != 0.0).sum())
    # the state blocks agree too (pressures, spool, clock and the prediction the next step corrects against)
    states = np.stack([np.stack(c.core.states) for c in circuits])
    assert np.allclose(wc.state.numpy(), states, rtol=1e-9, atol=1e-9)
    assert seen["saturated"] > 100 and seen["relief"] > 20 and seen["floor"] > 20 and seen["stop"] > 20, seen
    print(f"worst relative difference float64: {worst:.1e}; cases {seen}")


def test_float32_kernels_stay_within_their_stated_tolerance_per_step():
    lay = layout()
    circuits, inputs = _worlds()
    params = dict(zip(lay.function, circuits[0].core.params.T))
    cylinder = params["rotary"] == 0.0
    lower, upper = params["stop_lower"][cylinder] + 5e-3, params["stop_upper"][cylinder] - 5e-3
    pick = [lay.output.index(n) for n in ("force", "pressure_a_pa", "pressure_b_pa", "force_position_slope",
                                          "force_velocity_slope")]
    wc = WarpCircuit.from_circuit(circuits[0], WORLDS, "cpu", "float32")
    worst = 0.0
    for k in range(STEPS):
        wc.state.assign(np.stack([np.stack(c.core.states) for c in circuits]))
        u, pos, vel = (np.stack([inp[i][k] for inp in inputs]) for i in range(3))
        pos[:, cylinder] = np.clip(pos[:, cylinder], lower, upper)
        c_out = []
        for w, c in enumerate(circuits):
            c.step(u[w], pos[w], vel[w], DT_S)
            c_out.append(c.core.out[:, pick].copy())
        wc.u.assign(u)
        wc.position.assign(pos)
        wc.velocity.assign(vel)
        wc.step(DT_S)
        err = _relative(np.array(c_out), wc.out.numpy()[:, :, pick], [lay.output[i] for i in pick])
        worst = max(worst, float(err.max()))
    print(f"worst relative difference of one float32 step: {worst:.2e}")
    assert worst <= FLOAT32_STEP_RTOL


def test_velocity_probe_is_the_c_step_at_the_probed_velocity():
    """The probe integration (the coupling's response to the held velocity) is the C step from the same state at
    v + probe, and it leaves the committed state alone."""
    circuits, inputs = _worlds()
    wc = WarpCircuit.from_circuit(circuits[0], WORLDS, "cpu", "float64")
    wc.state.assign(np.stack([np.stack(c.core.states) for c in circuits]))
    k, probe = 600, 1e-3
    u, pos, vel = (np.stack([inp[i][k] for inp in inputs]) for i in range(3))
    wc.u.assign(u)
    wc.position.assign(pos)
    wc.velocity.assign(vel)
    wc.probe_velocity.assign(vel + probe)
    wc.step(DT_S, velocity_probe=True)
    lay = layout()
    for w, c in enumerate(circuits):
        saved = c.get_state()
        c.step(u[w], pos[w], vel[w] + probe, DT_S)
        probe_out = wc.probe_out.numpy()[w]
        for j, name in enumerate(lay.output):  # the probe's pump share is not booked (no pump step on it)
            if name not in ("pump_energy_j", "throttling_loss_j"):
                assert _relative(c.core.out[:, j], probe_out[:, j], [name]).max() <= 1e-9, name
        c.set_state(saved)
        c.step(u[w], pos[w], vel[w], DT_S)
        np.testing.assert_allclose(wc.state.numpy()[w], np.stack(c.core.states), rtol=1e-12, atol=1e-12)


def test_a_world_with_a_non_finite_input_is_rejected_alone():
    circuits, inputs = _worlds()
    wc = WarpCircuit.from_circuit(circuits[0], WORLDS, "cpu", "float64")
    start = np.stack([np.stack(c.core.states) for c in circuits])
    wc.state.assign(start)
    u, pos, vel = (np.stack([inp[i][0] for inp in inputs]) for i in range(3))
    vel[2, 3] = math.nan
    wc.u.assign(u)
    wc.position.assign(pos)
    wc.velocity.assign(vel)
    wc.step(DT_S)
    assert wc.status.numpy().tolist() == [0, 0, -2, 0]  # the C step's HC_ERR_INPUT
    assert np.array_equal(wc.state.numpy()[2], start[2], equal_nan=True)  # as in C: the rejected world keeps its state
    assert not np.array_equal(wc.state.numpy()[0], start[0])


def test_bad_construction_is_refused():
    circ = crane_model_circuit(DEFAULT_SPEC)
    with pytest.raises(ValueError, match="core parameter rows"):
        WarpCircuit(circ.core.params[:, :5], None, 2)
    with pytest.raises(ValueError, match="num_worlds"):
        WarpCircuit.from_circuit(circ, 0)
    with pytest.raises(ValueError, match="precision"):
        WarpCircuit.from_circuit(circ, 2, precision="float16")


def test_per_world_rows_step_each_world_as_its_own_circuit():
    """With ``per_world`` every world reads its own parameter block and supply row: three worlds with different
    oil stiffness, valve bandwidth, friction, margin and pump flow step exactly (bit for bit) as three one-world
    circuits built from those rows, and a world keeps the nominal rows until it is given others."""
    lay = layout()
    circ = crane_model_circuit(DEFAULT_SPEC)
    base = WarpCircuit.from_circuit(circ, 3, "cpu", per_world=True)
    rows = np.repeat(base.nominal_params[None], 3, axis=0)
    col = {n: lay.function.index(n) for n in ("oil_bulk_modulus_pa", "spool_omega_rad_s", "friction_coulomb",
                                              "friction_static", "friction_viscous")}
    rows[1, :, col["oil_bulk_modulus_pa"]] *= 0.6
    rows[1, :, col["spool_omega_rad_s"]] *= 0.5
    for c in ("friction_coulomb", "friction_static", "friction_viscous"):
        rows[2, :, col[c]] *= 1.5
    sup = base.supply_rows.numpy().copy()
    sup[2, 2] *= 1.3  # margin
    sup[2, 3] *= 0.5  # flow limit
    assert np.array_equal(base.params.numpy().reshape(3, base.n, -1)[1], base.nominal_params)
    base.set_world_rows([1, 2], params=rows[1:], supply=sup[1:])
    singles = []
    for w in range(3):
        s = sup[w]
        one = WarpCircuit(rows[w], type(base.supply)(*s), 1, "cpu")
        singles.append(one)
    states = np.stack([np.stack(circ.core.states)] * 3)
    base.state.assign(states)
    for one, st in zip(singles, states):
        one.state.assign(st[None])
    u, pos, vel = _script(200, DT_S, seed=3)
    for k in range(200):
        for arr, val in ((base.u, u[k]), (base.position, pos[k]), (base.velocity, vel[k])):
            arr.assign(np.repeat(val[None], 3, axis=0))
        base.step(DT_S, velocity_probe=True)
        for one in singles:
            for arr, val in ((one.u, u[k]), (one.position, pos[k]), (one.velocity, vel[k])):
                arr.assign(val[None])
            one.step(DT_S, velocity_probe=True)
    for w, one in enumerate(singles):
        assert np.array_equal(base.out.numpy()[w], one.out.numpy()[0])
        assert np.array_equal(base.totals.numpy()[w], one.totals.numpy()[0])
        assert np.array_equal(base.probe_out.numpy()[w], one.probe_out.numpy()[0])
    st = base.state.numpy()
    assert not np.array_equal(st[0], st[1]) and not np.array_equal(st[0], st[2])  # the rows matter
    with pytest.raises(ValueError, match="per_world"):
        WarpCircuit.from_circuit(circ, 2, "cpu").set_world_rows([0], params=rows[:1])
    with pytest.raises(ValueError, match="supply must be"):
        base.set_world_rows([0], supply=sup[:1, :3])
