"""The hydraulic core (C, hydraulics/_core/core.c) against the pure-Python test oracle (reference_integrator.py):
same inputs → the same pressures, forces, flows and energies to round-off, over scripted valve sequences that
reach the relief setting, the cavitation floor, saturated flow sharing and the end stops."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fidelity.crane_drives import crane_model_actuators
from fidelity.spec import CRANE_SUPPLY as FORWARDER_SUPPLY
from fidelity.spec import DEFAULT_SPEC
from hydraulics import CylinderConfig, ModelCylinderActuator, ModelMotorActuator, MotorConfig, SupplyConfig, ValveConfig
from hydraulics._core import binding
from hydraulics._core.binding import layout
from hydraulics.circuit import HydraulicCircuit
from hydraulics.components import end_stop_force, end_stop_slopes, stribeck_friction, stribeck_friction_slope
from tests.hydraulics.reference_integrator import reference_circuit_step

#: the oracle integrates the cavitation compliance (∫dp/β) by adaptive quadrature to 1e-13, the core by fixed
#: Gauss-Legendre panels (1e-9 relative per sub-step): their differences accumulate over the long valve sequences
RTOL = 1e-6
#: absolute floors of the relative comparison (scale of each quantity where it passes through zero)
FLOORS = {"force": 1e3, "friction": 1e2, "end_stop": 1e3, "force_position_slope": 1e3, "force_velocity_slope": 1e2,
          "pressure_a_pa": 1e5, "pressure_b_pa": 1e5,
          "required_supply_pa": 1e5, "spool_position": 1e-3, "valve_opening": 1e-3}
FLOW_FLOOR_M3_S, ENERGY_FLOOR_J = 1e-5, 1e-2


def _floor(name: str) -> float:
    if name in FLOORS:
        return FLOORS[name]
    return FLOW_FLOOR_M3_S if name.endswith("_m3_s") else ENERGY_FLOOR_J


def _script(n: int, dt: float, seed: int):
    """Six-function valve sequence: single functions, all at full opening (flow saturation), reversals, closed
    valves while the actuator is pushed (pressure to relief / cavitation floor), positions beyond the stops."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    u = np.zeros((n, 6))
    u[:, 1] = np.clip(2.0 * np.sin(2 * np.pi * 0.7 * t), -1, 1)
    u[:, 3] = np.where(t > 0.3, -1.0, 0.6)
    u[(t > 0.5) & (t < 1.0)] = 1.0  # everything open: flow sharing saturates
    u[(t > 1.0) & (t < 1.2)] = -1.0
    u[:, 5] = np.where(t > 1.4, 0.0, u[:, 5])
    u[:, 0] += 0.3 * rng.standard_normal(n)
    u = np.clip(u, -1, 1)
    mid = np.array([0.0, 0.5, 0.5, 0.6, 0.0, 0.05])
    amp = np.array([0.5, 0.4, 0.4, 0.7, 1.0, 0.06])
    pos = mid + amp * np.sin(2 * np.pi * 0.5 * t)[:, None]
    vel = amp * 2 * np.pi * 0.5 * np.cos(2 * np.pi * 0.5 * t)[:, None]
    vel[t > 1.4, 5] = 0.3  # grapple pushed with a closed valve: pressure to relief, then beyond the stroke
    pos[:, 5] = np.cumsum(vel[:, 5]) * dt + 0.05
    return u, pos, vel


def _compare(core_row: dict, ref: dict, where: str) -> float:
    """Largest relative difference; fails beyond RTOL."""
    worst = 0.0
    for name, value in core_row.items():
        r = ref[name]
        err = abs(value - r) / max(abs(r), _floor(name))
        assert err <= RTOL, f"{where}: {name} core {value!r} vs reference {r!r} (rel. error {err:.2e})"
        worst = max(worst, err)
    return worst


@pytest.mark.parametrize("seed", [0, 1])
def test_forwarder_circuit_matches_reference_over_valve_sequence(seed):
    acts = list(crane_model_actuators(DEFAULT_SPEC).values())
    circ = HydraulicCircuit(acts, FORWARDER_SUPPLY)
    cfgs = [a.config for a in acts]
    for a in acts:
        a.reset(a.equilibrium_state(10.0 if a.rotary else 1.0e4, 0.0 if a.rotary else 0.3))
    ref_states = [[s.pressure_a_pa, s.pressure_b_pa, s.spool_position, s.spool_velocity_1_s]
                  for s in circ.get_state()]
    dt = 2e-3
    u, pos, vel = _script(900, dt, seed)
    lay = layout()
    seen = dict(saturated=0, relief=0, floor=0, stop=0)
    worst = 0.0
    for k in range(len(u)):
        out = circ.step(u[k], pos[k], vel[k], dt)
        ref, ref_totals = reference_circuit_step(cfgs, FORWARDER_SUPPLY, ref_states, u[k], pos[k], vel[k], dt)
        for j in range(6):
            row = dict(zip(lay.output, circ.core.out[j].tolist()))
            worst = max(worst, _compare(row, {n: v[j] for n, v in ref.items()}, f"step {k} function {j}"))
        totals = dict(zip(lay.total, circ.core.totals.tolist()))
        worst = max(worst, _compare(totals, ref_totals, f"step {k} totals"))
        seen["saturated"] += out.flow_scale[0] < 1.0
        p = np.r_[out.pressure_a_pa, out.pressure_b_pa]
        seen["relief"] += p.max() >= FORWARDER_SUPPLY.relief_pressure_pa - 1.0
        seen["floor"] += p.min() <= acts[0].config.fluid.cavitation_floor_pa + 1.0
        seen["stop"] += any(o.end_stop != 0.0 for o in out.outputs)
    assert seen["saturated"] > 50 and seen["relief"] > 5 and seen["stop"] > 5, seen
    for a, st in zip(acts, ref_states):  # the state blocks hold the same state as the reference
        s = a.get_state()
        assert s.pressure_a_pa == pytest.approx(st[0], rel=RTOL) and s.spool_position == pytest.approx(st[2],
                                                                                                      abs=1e-12)
        assert s.time_s == pytest.approx(900 * dt)
    print(f"worst relative difference {worst:.1e}, cases {seen}")


def test_friction_and_end_stop_slopes_are_the_derivatives_of_the_laws():
    """The slopes the implicit coupling uses (core outputs force_position_slope / force_velocity_slope) are the
    derivatives of the core's own friction and end-stop laws: central differences, in stick, Stribeck and sliding
    range, inside the cushion and beyond it, both stops."""
    cfg = crane_model_actuators(DEFAULT_SPEC)["boom_lift"].config
    fr, stop = cfg.friction, cfg.end_stop
    for v in (-0.3, -2e-3, -1e-4, 0.0, 3e-4, 4e-3, 0.05, 0.4):
        h = 1e-7 * max(abs(v), 1e-3)
        fd = (stribeck_friction(v + h, fr) - stribeck_friction(v - h, fr)) / (2 * h)
        assert stribeck_friction_slope(v, fr) == pytest.approx(fd, rel=1e-5), v
    lo, hi = 0.0, cfg.stroke_m
    engaged = 0
    for pos in (-0.5 * stop.cushion_length, -2.0 * stop.cushion_length, 0.3, hi + 0.5 * stop.cushion_length,
                hi + 3.0 * stop.cushion_length):
        for v in (-0.05, 0.0, 0.05):
            kp, kv = end_stop_slopes(pos, v, lo, hi, stop)
            dh, vh = 1e-9, 1e-6
            fdp = (end_stop_force(pos + dh, v, lo, hi, stop) - end_stop_force(pos - dh, v, lo, hi, stop)) / (2 * dh)
            fdv = (end_stop_force(pos, v + vh, lo, hi, stop) - end_stop_force(pos, v - vh, lo, hi, stop)) / (2 * vh)
            if end_stop_force(pos, v, lo, hi, stop) != 0.0:
                engaged += 1
                assert kp == pytest.approx(fdp, rel=1e-5) and kv == pytest.approx(fdv, rel=1e-5, abs=1e-6)
                assert kp < 0.0  # a stop resists penetration
            else:
                assert kp == kv == 0.0
    assert engaged >= 8


def _cylinder() -> CylinderConfig:
    return CylinderConfig(bore_m=0.08, rod_m=0.05, stroke_m=0.6, valve=ValveConfig(rated_flow_m3_s=50 / 60000.0))


@pytest.mark.parametrize("kind", ["cylinder", "motor"])
def test_single_actuator_is_a_circuit_of_one_on_its_own_pump(kind):
    """A model actuator stepped alone = the reference circuit of that one function on its own pump, incl. a pump
    smaller than the valve (own flow saturation), closed valve pushed to relief and pulled to the floor."""
    supply = SupplyConfig(max_flow_m3_s=30 / 60000.0)  # below the valve's 50 l/min: the own pump saturates
    if kind == "cylinder":
        cfg = _cylinder()
        act = ModelCylinderActuator(cfg, supply)
        act.reset(act.equilibrium_state(20e3, 0.3))
    else:
        cfg = MotorConfig(displacement_m3_rad=250e-6 / (2 * math.pi), gear_ratio=12.0,
                          valve=ValveConfig(rated_flow_m3_s=50 / 60000.0), angle_min_rad=-1.0, angle_max_rad=1.0)
        act = ModelMotorActuator(cfg, supply)
        act.reset(act.equilibrium_state(3e3, 0.0))
    st = act.get_state()
    ref_state = [[st.pressure_a_pa, st.pressure_b_pa, st.spool_position, st.spool_velocity_1_s]]
    lay = layout()
    dt, s = 1e-3, (0.3 if kind == "cylinder" else 0.0)
    push = 1.2 if kind == "cylinder" else 4.0  # m/s | rad/s: beyond the stroke / angle limit and back
    seen = dict(saturated=0, relief=0, floor=0, stop=0)
    for k in range(1500):
        t = k * dt
        u = 1.0 if t < 0.3 else (0.0 if t < 0.9 else -0.8 * math.sin(2 * math.pi * 3 * t))
        v = 0.0 if t < 0.3 else (push if t < 0.6 else (-push if t < 0.9 else 0.1 * math.cos(2 * math.pi * t)))
        out = act.step(u, s, v, dt)
        ref, ref_totals = reference_circuit_step([cfg], supply, ref_state, [u], [s], [v], dt)
        row = dict(zip(lay.output, act._core.out[0].tolist()))
        _compare(row, {n: x[0] for n, x in ref.items()}, f"step {k}")
        _compare(dict(zip(lay.total, act._core.totals.tolist())), ref_totals, f"step {k} totals")
        assert out.force == row["force"] and out.pump_pressure_pa == act._core.totals[1]
        seen["saturated"] += out.flow_scale < 1.0
        seen["relief"] += max(out.pressure_a_pa, out.pressure_b_pa) >= supply.relief_pressure_pa - 1.0
        seen["floor"] += min(out.pressure_a_pa, out.pressure_b_pa) <= cfg.fluid.cavitation_floor_pa + 1.0
        seen["stop"] += out.end_stop != 0.0
        s += v * dt
    assert seen["saturated"] > 50 and seen["relief"] > 10 and seen["floor"] > 10 and seen["stop"] > 10, seen


def test_without_a_compiler_the_model_refuses_in_one_line_naming_the_fix(monkeypatch, tmp_path):
    """No C compiler and no prebuilt core: building a model actuator fails before any work, in one line."""
    monkeypatch.setattr(binding, "_LIB", None)
    monkeypatch.setattr(binding, "_LAYOUT", None)
    monkeypatch.setattr(binding, "find_compiler", lambda: None)
    monkeypatch.setenv("FORWARDER_COMPILED_CACHE", str(tmp_path))
    monkeypatch.delenv("FORWARDER_COMPILED_PREBUILT", raising=False)
    with pytest.raises(binding.CoreUnavailableError) as exc:
        ModelCylinderActuator(_cylinder())
    assert "install gcc" in str(exc.value) and "FORWARDER_COMPILED_PREBUILT" in str(exc.value)
    assert "\n" not in str(exc.value)
    assert not list(tmp_path.iterdir())
