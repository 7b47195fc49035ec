"""The vectorized circuit step (fidelity.exudyn.hydraulics_fast) against hydraulics.HydraulicCircuit."""

from __future__ import annotations

import numpy as np
import pytest

from fidelity.exudyn.actuation import ActuationConfig, HydraulicActuation
from fidelity.exudyn.hydraulics_fast import FastCircuit
from fidelity.exudyn.model import joint_frames
from fidelity.spec import DEFAULT_SPEC


def _pair():
    frames = joint_frames(DEFAULT_SPEC)
    ref = HydraulicActuation(DEFAULT_SPEC, frames, ActuationConfig(), compiled=False)  # its library circuit
    new = HydraulicActuation(DEFAULT_SPEC, frames, ActuationConfig(), compiled=False)  # its vectorized step
    assert isinstance(new.fast, FastCircuit)
    return ref, new


def _script(n: int, dt: float, rng):
    """Multi-function valve sequence: single functions, all at full opening (flow saturation), reversals, closed
    valves while the actuator is pushed (pressure to relief / cavitation floor), positions beyond the end stops."""
    t = np.arange(n) * dt
    u = np.zeros((n, 6))
    u[:, 1] = np.clip(2.0 * np.sin(2 * np.pi * 0.7 * t), -1, 1)
    u[:, 3] = np.where(t > 0.3, -1.0, 0.6)
    u[(t > 0.5) & (t < 1.0)] = 1.0  # everything open: flow sharing saturates
    u[(t > 1.0) & (t < 1.2)] = -1.0
    u[:, 5] = np.where(t > 1.4, 0.0, u[:, 5])
    u[:, 0] += 0.3 * rng.standard_normal(n)
    u = np.clip(u, -1, 1)
    stroke_mid = np.array([0.0, 0.5, 0.5, 0.6, 0.0, 0.05])
    amp = np.array([0.5, 0.4, 0.4, 0.7, 1.0, 0.06])
    pos = stroke_mid + amp * np.sin(2 * np.pi * 0.5 * t)[:, None]
    vel = amp * 2 * np.pi * 0.5 * np.cos(2 * np.pi * 0.5 * t)[:, None]
    vel[(t > 1.4), 5] = 0.3  # grapple pushed with a closed valve: pressure to relief, then beyond the stroke
    return u, pos, vel


@pytest.mark.parametrize("seed", [0, 1])
def test_fast_circuit_matches_library_over_valve_sequence(seed):
    ref, new = _pair()
    rng = np.random.default_rng(seed)
    dt = 2e-3
    u, pos, vel = _script(900, dt, rng)
    pos[:, 5] = np.cumsum(vel[:, 5]) * dt + 0.05
    for a, b in zip(ref.actuators, new.actuators):
        st = a.equilibrium_state(1.0e4 if not a.rotary else 10.0, 0.3 if not a.rotary else 0.0)
        a.reset(st)
        b.reset(st)
    saturated = relief = stop = 0
    for k in range(len(u)):
        out = ref.circuit.step(u[k], pos[k], vel[k], dt)
        f, pa, pb, power = new.fast.step(u[k], pos[k], vel[k], dt)
        scale_f = np.maximum(np.abs(out.force), 1e3)
        assert np.all(np.abs(f - out.force) <= 1e-9 * scale_f), (k, f, out.force)  # measured 4e-13
        np.testing.assert_allclose(pa, out.pressure_a_pa, rtol=1e-9, atol=1e-3)  # measured 1.3e-13
        np.testing.assert_allclose(pb, out.pressure_b_pa, rtol=1e-9, atol=1e-3)  # measured 1.3e-13
        assert power == pytest.approx(out.pump_power_w, rel=1e-6, abs=1e-3)
        saturated += out.flow_scale[0] < 1.0
        relief += max(out.pressure_a_pa.max(), out.pressure_b_pa.max()) >= ref.supply.relief_pressure_pa - 1.0
        stop += any(o.end_stop != 0.0 for o in out.outputs)
    assert saturated > 50 and relief > 5 and stop > 5, (saturated, relief, stop)
    # the state lives in the library's actuators: identical snapshots
    for a, b in zip(ref.actuators, new.actuators):
        sa, sb = a.get_state(), b.get_state()
        assert sb.pressure_a_pa == pytest.approx(sa.pressure_a_pa, rel=1e-6)
        assert sb.spool_position == pytest.approx(sa.spool_position, abs=1e-12)
        assert sb.time_s == pytest.approx(sa.time_s)
