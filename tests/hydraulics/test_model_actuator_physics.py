"""Validation of the model cylinder/motor against closed-form physics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

from hydraulics import (
    ActuatorState,
    CylinderConfig,
    FrictionConfig,
    ModelCylinderActuator,
    ModelMotorActuator,
    MotorConfig,
    SupplyConfig,
    ValveConfig,
)
from hydraulics.components import cavitation_excess, cavitation_factor
from tests.hydraulics.reference_integrator import _strain, params_for, pressure_rates

SUPPLY = SupplyConfig()  # 24 MPa, relief 26 MPa, margin 2 MPa, 180 l/min, tank 0.1 MPa
B_OIL, B_CYL, B_HOSE = 1.65e9, 2.1e11, 7.0e8


def cylinder(**kw) -> CylinderConfig:
    base = dict(bore_m=0.08, rod_m=0.05, stroke_m=0.6, valve=ValveConfig(rated_flow_m3_s=50 / 60000.0))
    base.update(kw)
    return CylinderConfig(**base)


def beta_closed_form(v_total: float, v_hose: float) -> float:
    """1/β_e = 1/β_oil + (V − V_h)/(V·β_cyl) + V_h/(V·β_hose)."""
    return 1.0 / (1.0 / B_OIL + (v_total - v_hose) / (v_total * B_CYL) + v_hose / (v_total * B_HOSE))


@pytest.mark.parametrize("u", [0.3, 0.7, -0.5])
def test_steady_velocity_equals_q_over_a(mass_load, u):
    """Constant opening: steady rod velocity = Q/A, Q = C_v·x·sqrt(Δp_margin) (compensated LS valve)."""
    cfg = cylinder()
    act = ModelCylinderActuator(cfg, SUPPLY)
    load = math.copysign(15e3, u)  # N, always resisting the motion (no overrunning load)
    act.reset(act.equilibrium_state(load, 0.3))
    sim = mass_load(act, 400.0, load=load, position=0.3).run(u, 1.0, 1e-3)
    v_end = np.mean([r[2] for r in sim.log[-200:]])
    x = (abs(u) - 0.05) / 0.95  # deadband 5 %
    q = 50 / 60000.0 / math.sqrt(2e6) * x * math.sqrt(2e6)
    area = math.pi / 4 * 0.08**2 if u > 0 else math.pi / 4 * (0.08**2 - 0.05**2)
    expected = math.copysign(q / area, u)
    assert v_end == pytest.approx(expected, rel=0.02)


def test_hydraulic_natural_frequency(mass_load):
    """Closed valve, step in load force: oscillation at ω_h = sqrt(β_e(A_A²/V_A + A_B²/V_B)/m)."""
    cfg = cylinder(friction=FrictionConfig(coulomb=0.0, static=0.0, viscous=0.0), internal_leakage_m3_s_pa=0.0,
                   valve=ValveConfig(rated_flow_m3_s=50 / 60000.0, spool_leakage_m3_s_pa=0.0))
    act = ModelCylinderActuator(cfg, SUPPLY)
    s0, load0, mass = 0.2, 30e3, 800.0
    act.reset(act.equilibrium_state(load0, s0, back_pressure_pa=3e6))
    sim = mass_load(act, mass, load=load0 + 3e3, position=s0).run(0.0, 0.1, 2e-5)
    t = np.array([r[0] for r in sim.log])
    v = np.array([r[2] for r in sim.log])
    crossings = t[1:][(v[:-1] > 0) & (v[1:] <= 0)]
    period = np.mean(np.diff(crossings))
    s_mean = np.mean([r[1] for r in sim.log])
    aa, ab = math.pi / 4 * 0.08**2, math.pi / 4 * (0.08**2 - 0.05**2)
    va, vb = 2e-4 + aa * s_mean, 2e-4 + ab * (0.6 - s_mean)
    k_h = beta_closed_form(va, 2e-4) * aa**2 / va + beta_closed_form(vb, 2e-4) * ab**2 / vb
    omega_h = math.sqrt(k_h / mass)
    assert 2 * math.pi / period == pytest.approx(omega_h, rel=0.05)


def test_energy_balance_over_cycle(mass_load):
    """Pump energy = hydraulic work + throttling + leakage + stored compression (closed form C·p²/2), 2 %."""
    cfg = cylinder()
    act = ModelCylinderActuator(cfg, SUPPLY)
    load, s0 = 5e3, 0.2
    act.reset(act.equilibrium_state(load, s0))
    st0 = act.get_state()

    def u(t):
        return 0.0 if t < 0.1 else 0.7 if t < 0.6 else 0.0 if t < 0.9 else -0.7 if t < 1.4 else 0.0

    dt = 1e-3
    sim = mass_load(act, 300.0, load=load, position=s0).run(u, 2.0, dt)
    aa, ab, pt = cfg.area_a_m2, cfg.area_b_m2, SUPPLY.tank_pressure_pa
    e_pump = sum(r[3].pump_energy_j for r in sim.log)
    e_thr = sum(r[3].throttling_loss_j for r in sim.log)
    e_leak = sum(r[3].leakage_loss_j for r in sim.log)
    # hydraulic work from reported pressures (trapezoid over each step, step velocity), gauge to tank
    f_prev = (st0.pressure_a_pa - pt) * aa - (st0.pressure_b_pa - pt) * ab
    w = 0.0
    for _, _, v, out in sim.log:
        f = (out.pressure_a_pa - pt) * aa - (out.pressure_b_pa - pt) * ab
        w += 0.5 * (f_prev + f) * v * dt
        f_prev = f
    s_end = s0 + sum(r[2] for r in sim.log) * dt
    end = sim.log[-1][3]

    def stored(pa, pb, s):
        va, vb = 2e-4 + aa * s, 2e-4 + ab * (0.6 - s)
        return (va / beta_closed_form(va, 2e-4) * (pa - pt) ** 2 / 2
                + vb / beta_closed_form(vb, 2e-4) * (pb - pt) ** 2 / 2)

    d_stored = stored(end.pressure_a_pa, end.pressure_b_pa, s_end) - stored(st0.pressure_a_pa, st0.pressure_b_pa, s0)
    assert e_pump > 1e3
    assert w + e_thr + e_leak + d_stored == pytest.approx(e_pump, rel=0.02)
    assert e_thr > 0.1 * e_pump  # throttling dominates a valve-controlled cycle


@pytest.mark.parametrize("u,limit", [(1.0, 0.6), (-1.0, 0.0)])
def test_end_stop_finite_and_stops(mass_load, u, limit):
    cfg = cylinder()
    act = ModelCylinderActuator(cfg, SUPPLY)
    s0 = 0.5 if u > 0 else 0.1
    sim = mass_load(act, 500.0, load=0.0, position=s0).run(u, 1.5, 1e-3)
    s = np.array([r[1] for r in sim.log])
    outs = [r[3] for r in sim.log]
    assert all(math.isfinite(o.force) and math.isfinite(o.pressure_a_pa) for o in outs)
    # static penetration: the stop spring carries the stalled pressure force δ = |F_hyd|/k
    end = outs[-1]
    f_hyd = end.pressure_a_pa * cfg.area_a_m2 - end.pressure_b_pa * cfg.area_b_m2
    delta = abs(f_hyd) / cfg.end_stop.stiffness
    assert s[-1] == pytest.approx(limit + math.copysign(delta, u), abs=2e-4)
    assert np.all(s <= 0.6 + 1.5 * delta + 1e-3) and np.all(s >= -1.5 * delta - 1e-3)
    assert abs(sim.log[-1][2]) < 1e-3
    assert max(max(o.pressure_a_pa, o.pressure_b_pa, o.pump_pressure_pa) for o in outs) <= SUPPLY.relief_pressure_pa
    # stalled at the stop: pressure builds to (nearly) relief, meter-in flow stops
    p_load = outs[-1].pressure_a_pa if u > 0 else outs[-1].pressure_b_pa
    assert p_load > 0.95 * SUPPLY.relief_pressure_pa
    assert outs[-1].pump_flow_m3_s < 0.02 * cfg.valve.rated_flow_m3_s


def test_against_scipy_radau():
    """The core's backward-Euler substeps at dt = 5 ms track scipy Radau on the model ODE (spool + pressures;
    right-hand side from the Python test oracle)."""
    cfg = cylinder()
    act = ModelCylinderActuator(cfg, SUPPLY)
    prm = params_for(cfg, SUPPLY)
    st = act.equilibrium_state(10e3, 0.3)
    act.reset(st)
    w, z = 2 * math.pi * 15.0, 0.8
    dt, n = 5e-3, 80
    y = np.array([st.pressure_a_pa, st.pressure_b_pa, 0.0, 0.0])
    s = 0.3
    errs = []
    for k in range(n):
        t = k * dt
        uu = 0.8 * math.sin(2 * math.pi * 2.0 * t)
        vel = 0.1 * math.sin(2 * math.pi * 1.5 * t)
        out = act.step(uu, s, vel, dt)

        def rhs(tt, yy, s_start=s, t0=t, vel=vel, uu=uu):
            x = max(-1.0, min(1.0, yy[2]))
            x = 0.0 if abs(x) <= 0.05 else math.copysign((abs(x) - 0.05) / 0.95, x)
            dpa, dpb = pressure_rates(prm, yy[0], yy[1], x, s_start + vel * (tt - t0), vel)
            return [dpa, dpb, yy[3], w * w * (uu - yy[2]) - 2 * z * w * yy[3]]

        sol = solve_ivp(rhs, (t, t + dt), y, method="Radau", rtol=1e-8, atol=[1.0, 1.0, 1e-9, 1e-7])
        y = sol.y[:, -1]
        s += vel * dt
        errs.append((abs(out.pressure_a_pa - y[0]), abs(out.pressure_b_pa - y[1])))
    errs = np.array(errs)
    assert np.max(errs) < 0.02 * 10e6  # < 2 % of 10 MPa
    assert np.all(np.isfinite(errs))


def test_large_step_stable_and_consistent(mass_load):
    """dt = 5 ms (coarsest Exudyn step) stays stable and close to dt = 1 ms."""
    res = {}
    for dt in (1e-3, 5e-3):
        act = ModelCylinderActuator(cylinder(), SUPPLY)
        act.reset(act.equilibrium_state(20e3, 0.2))
        sim = mass_load(act, 2000.0, load=20e3, position=0.2).run(lambda t: 0.8 * math.sin(2 * math.pi * t), 2.0, dt)
        res[dt] = sim.s
        assert all(math.isfinite(r[3].force) for r in sim.log)
    assert res[5e-3] == pytest.approx(res[1e-3], abs=5e-3)


def test_cavitation_floor_no_negative_pressure():
    cfg = cylinder()
    act = ModelCylinderActuator(cfg, SUPPLY)
    act.reset(act.equilibrium_state(0.0, 0.3))
    s = 0.3
    for _ in range(500):  # pull the rod out fast with the valve closed
        out = act.step(0.0, s, 0.5, 1e-3)
        s += 0.5e-3
        assert out.pressure_a_pa >= cfg.fluid.cavitation_floor_pa
        assert out.pressure_b_pa >= cfg.fluid.cavitation_floor_pa
        assert math.isfinite(out.force)
    assert out.pressure_a_pa < 1e5  # the expanding chamber has cavitated


def test_equilibrium_state_balances_load(mass_load):
    cfg = cylinder(load_holding_a=True)
    act = ModelCylinderActuator(cfg, SUPPLY)
    for load in (40e3, 0.0, -10e3):
        st = act.equilibrium_state(load, 0.3)
        assert st.pressure_a_pa * cfg.area_a_m2 - st.pressure_b_pa * cfg.area_b_m2 == pytest.approx(load, abs=1e-6)
        assert min(st.pressure_a_pa, st.pressure_b_pa) == pytest.approx(1e6)
    act.reset(act.equilibrium_state(40e3, 0.3))
    sim = mass_load(act, 1000.0, load=40e3, position=0.3).run(0.0, 1.0, 1e-3)
    assert abs(sim.log[20][1] - 0.3) < 1e-6  # no sag/jump at t=0
    assert abs(sim.s - 0.3) < 1e-4  # slow leakage drift only
    with pytest.raises(ValueError, match="relief"):
        act.equilibrium_state(200e3, 0.3)


def test_state_save_restore_is_exact():
    act = ModelCylinderActuator(cylinder(), SUPPLY)
    for k in range(50):
        act.step(0.5, 0.3 + k * 1e-4, 0.1, 1e-3)
    st = act.get_state()
    a = [act.step(-0.3, 0.31, -0.05, 1e-3).force for _ in range(20)]
    act.set_state(st)
    b = [act.step(-0.3, 0.31, -0.05, 1e-3).force for _ in range(20)]
    assert a == b
    act.reset()
    out = act.step(0.0, 0.3, 0.0, 1e-3)
    assert out.force == pytest.approx(0.0, abs=1.0)


def test_motor_steady_speed_and_stall_torque(mass_load):
    """Motor: joint speed = Q/(D·N) (minus leakage k_L·Δp/(D·N)); held torque = N·D·Δp."""
    d = 250e-6 / (2 * math.pi)
    cfg = MotorConfig(displacement_m3_rad=d, gear_ratio=20.0, valve=ValveConfig(rated_flow_m3_s=20 / 60000.0),
                      rated_speed_rad_s=8.7, angle_min_rad=-1.2, angle_max_rad=1.2)
    act = ModelMotorActuator(cfg, SUPPLY)
    inertia, load = 2.0e4, 5e3  # kg·m², N·m at the joint
    act.reset(act.equilibrium_state(load, -1.0))
    sim = mass_load(act, inertia, load=load, position=-1.0).run(1.0, 1.5, 1e-3)
    out = sim.log[-1][3]
    w_end = np.mean([r[2] for r in sim.log[-100:]])
    q = 20 / 60000.0 * (1 - 0.05) / 0.95  # full command, opening 1
    dp = out.pressure_a_pa - out.pressure_b_pa
    expected = (q - cfg.leakage_m3_s_pa * dp) / (d * 20.0)
    assert w_end == pytest.approx(expected, rel=0.02)
    st = act.equilibrium_state(5e3, 0.0)
    assert 20.0 * d * (st.pressure_a_pa - st.pressure_b_pa) == pytest.approx(5e3)


def test_cavitation_excess_matches_adaptive_quadrature():
    fluid = cylinder().fluid
    phi = lambda p: cavitation_factor(p, fluid)[0]  # noqa: E731
    fl, tr = fluid.cavitation_floor_pa, fluid.cavitation_transition_pa
    pressures = (0.5 * fl, fl, 6e3, 2e4, 1e5, 3e5, tr, 2e6)
    for p0 in pressures:
        for p in pressures:
            lo, hi = min(p0, p), max(p0, p)
            want = 0.0
            for x0, x1 in ((lo, min(hi, fl)), (max(lo, fl), min(hi, tr))):
                if x1 > x0:
                    want += quad(lambda x: 1.0 / phi(x) - 1.0, x0, x1, epsabs=1e-10, epsrel=1e-13, limit=200)[0]
            want = want if p >= p0 else -want
            assert cavitation_excess(p0, p, fluid) == pytest.approx(want, rel=1e-8, abs=1e-6), (p0, p)


@pytest.mark.parametrize("max_substep_s", [1e-3, 1e-4])
def test_closed_chamber_through_cavitation_transition_follows_volume_law(max_substep_s):
    """Valve closed, no leakage: the rod pulled out by 0.2 mm drives chamber A from 0.4 MPa deep into the
    cavitation transition (β down to a few % of the oil's). The core integrates the oil volume balance in ∫dp/β,
    so chamber A follows the volume law ∫_{p0}^{p} dp/β = −ln(V/V0) whatever the sub-step (a backward-Euler
    β(p_end)·dV/V drifts from it by a sub-step-dependent amount in the transition), and pushed back it returns to
    its start pressure (no hysteresis: no energy gained or lost by a chamber ringing through the transition)."""
    cfg = cylinder(internal_leakage_m3_s_pa=0.0, max_substep_s=max_substep_s, newton_iterations=6,
                   valve=ValveConfig(rated_flow_m3_s=50 / 60000.0, spool_leakage_m3_s_pa=0.0))
    act = ModelCylinderActuator(cfg, SUPPLY)
    p0 = (0.4e6, 1.0e6)
    act.reset(ActuatorState(p0[0], p0[1]))
    s, v, dt, n = 0.3, 0.01, 2e-3, 10
    for k in range(n):
        out = act.step(0.0, s + k * v * dt, v, dt)
    p_far = out.pressure_a_pa
    assert cfg.fluid.cavitation_floor_pa < p_far < 0.2 * cfg.fluid.cavitation_transition_pa
    prm = params_for(cfg, SUPPLY)
    body = lambda x: prm.body_a0 + prm.body_a_slope * x  # noqa: E731
    s_far = s + n * v * dt
    v0, v1 = prm.vh_a + body(s), prm.vh_a + body(s_far)
    p_law = brentq(lambda p: _strain(p0[0], p, v1, body(s_far), prm.vh_a, prm) + math.log(v1 / v0), 1e3, p0[0])
    assert abs(p_far - p_law) < 1e-3 * (p0[0] - p_law)
    for k in range(n):
        out = act.step(0.0, s + (n - k) * v * dt, -v, dt)
    assert out.pressure_a_pa == pytest.approx(p0[0], rel=1e-4)  # O(dV^2) of the end-of-sub-step volume only
    assert out.pressure_b_pa == pytest.approx(p0[1], rel=1e-4)
