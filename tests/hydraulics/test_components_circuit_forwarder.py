"""Component formulas, input validation, shared-pump circuit and forwarder sizing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fidelity.crane_drives import (
    crane_model_actuators,
    crane_model_circuit,
    crane_sizing,
    crane_sizing_table,
    drive_requirements,
)
from fidelity.spec import CRANE_SUPPLY, DEFAULT_SPEC
from hydraulics import (
    CylinderConfig,
    FluidConfig,
    FrictionConfig,
    ModelCylinderActuator,
    SupplyConfig,
    ValveConfig,
    effective_bulk_modulus,
    orifice_flow,
    stribeck_friction,
    valve_opening,
)
from hydraulics.circuit import HydraulicCircuit
from hydraulics.components import orifice_flow_derivative, valve_flow_coefficient
from hydraulics.crane_functions import FUNCTION_KINDS
from hydraulics.sizing import ISO3320_BORES_M


def test_orifice_turbulent_and_laminar_limits():
    cv, tr = 1e-8, 5e4
    for dp in (2e6, 1e7):
        assert orifice_flow(cv, 0.5, dp, tr) == pytest.approx(cv * 0.5 * math.sqrt(dp), rel=1e-3)
        assert orifice_flow(cv, 0.5, -dp, tr) == pytest.approx(-cv * 0.5 * math.sqrt(dp), rel=1e-3)
    # laminar: Q ≈ C_v·x·Δp/sqrt(Δp_tr) near zero, smooth through zero
    assert orifice_flow(cv, 1.0, 10.0, tr) == pytest.approx(cv * 10.0 / math.sqrt(tr), rel=1e-6)
    assert orifice_flow(cv, 1.0, 0.0, tr) == 0.0
    for dp in (-3e5, 0.0, 1e3, 4e6):
        h = 1e-3 * max(abs(dp), 1e3)
        fd = (orifice_flow(cv, 0.7, dp + h, tr) - orifice_flow(cv, 0.7, dp - h, tr)) / (2 * h)
        assert orifice_flow_derivative(cv, 0.7, dp, tr) == pytest.approx(fd, rel=1e-5)


def test_lut_flow_coefficient_convention():
    # LUT lift valve: (24/60000)/(9.9·sqrt(35e5)) = 2.16e-8 (Get_parameters_Patu / RigidSystem.py)
    assert valve_flow_coefficient(24 / 60000, 35e5, 9.9) == pytest.approx(2.16e-8, rel=2e-3)


def test_effective_bulk_modulus_closed_form():
    fl = FluidConfig()
    v, vh = 4e-4, 2e-4
    expected = 1.0 / (1 / 1.65e9 + 0.5 / 2.1e11 + 0.5 / 7e8)
    assert effective_bulk_modulus(v, vh, fl) == pytest.approx(expected, rel=1e-12)
    assert effective_bulk_modulus(v, vh, fl, pressure_pa=10e6) == pytest.approx(expected, rel=1e-12)
    assert effective_bulk_modulus(v, vh, fl, pressure_pa=1e4) < 0.1 * expected  # air release at low pressure


def test_deadband_and_friction():
    assert valve_opening(0.04, 0.05) == 0.0
    assert valve_opening(0.525, 0.05) == pytest.approx(0.5)
    assert valve_opening(-1.3, 0.05) == pytest.approx(-1.0)
    fr = FrictionConfig(coulomb=200, static=300, stribeck_velocity=5e-3, tanh_velocity=1e-3, viscous=330)
    assert stribeck_friction(0.0, fr) == 0.0
    assert stribeck_friction(0.5, fr) == pytest.approx(200 + 330 * 0.5, rel=1e-6)
    assert stribeck_friction(-0.5, fr) == pytest.approx(-(200 + 330 * 0.5), rel=1e-6)
    assert stribeck_friction(3e-3, fr) > 200 + 330 * 3e-3  # Stribeck peak above Coulomb


@pytest.mark.parametrize("kw,match", [
    (dict(bore_m=-0.08), "bore_m"),
    (dict(stroke_m=0.0), "stroke_m"),
    (dict(rod_m=0.09), "rod_m"),
    (dict(hose_volume_a_m3=0.0), "hose_volume_a_m3"),
    (dict(fluid=None), "bulk modulus"),
])
def test_bad_parameters_raise(kw, match):
    base = dict(bore_m=0.08, rod_m=0.05, stroke_m=0.6, valve=ValveConfig(rated_flow_m3_s=1e-3))
    if "fluid" in kw:
        with pytest.raises(ValueError, match=match):
            FluidConfig(oil_bulk_modulus_pa=0.0)
        return
    base.update(kw)
    with pytest.raises(ValueError, match=match):
        CylinderConfig(**base)


def test_bad_step_inputs_raise():
    act = ModelCylinderActuator(CylinderConfig(bore_m=0.08, rod_m=0.05, stroke_m=0.6,
                                                valve=ValveConfig(rated_flow_m3_s=1e-3)))
    for args, match in [((1.5, 0.3, 0.0, 1e-3), "valve command"), ((float("nan"), 0.3, 0.0, 1e-3), "valve command"),
                        ((0.0, float("inf"), 0.0, 1e-3), "position"), ((0.0, 0.3, float("nan"), 1e-3), "velocity"),
                        ((0.0, 0.3, 0.0, 0.0), "time step")]:
        with pytest.raises(ValueError, match=match):
            act.step(*args)
    with pytest.raises(ValueError, match="supply|relief"):
        SupplyConfig(relief_pressure_pa=20e6)


def test_shared_pump_proportional_share():
    """Two functions demanding more than the pump: each gets Q_max·D_i/ΣD (flow sharing)."""
    supply = SupplyConfig(max_flow_m3_s=60 / 60000.0)
    cfg1 = CylinderConfig(bore_m=0.08, rod_m=0.05, stroke_m=0.6, valve=ValveConfig(rated_flow_m3_s=50 / 60000))
    cfg2 = CylinderConfig(bore_m=0.063, rod_m=0.04, stroke_m=0.5, valve=ValveConfig(rated_flow_m3_s=30 / 60000))
    a1, a2 = ModelCylinderActuator(cfg1, supply), ModelCylinderActuator(cfg2, supply)
    circ = HydraulicCircuit([a1, a2], supply)
    loads = np.array([30e3, 5e3])
    circ.reset(circ.equilibrium_states(loads, [0.1, 0.1]))
    s, v, m = np.array([0.1, 0.1]), np.zeros(2), np.array([500.0, 300.0])
    u = np.array([1.0, 0.8])
    dt = 1e-3
    for _ in range(800):
        out = circ.step(u, s, v, dt)
        v = v + (out.force - loads) / m * dt
        s = s + v * dt
    demand = np.array([50 / 60000, 30 / 60000 * (0.8 - 0.05) / 0.95])
    share = supply.max_flow_m3_s * demand / demand.sum()
    assert out.flow_scale[0] == pytest.approx(supply.max_flow_m3_s / demand.sum(), rel=1e-3)
    assert out.meter_in_flow_m3_s == pytest.approx(share, rel=0.02)
    assert v * np.array([cfg1.area_a_m2, cfg2.area_a_m2]) == pytest.approx(share, rel=0.02)
    assert out.pump_flow_m3_s == pytest.approx(supply.max_flow_m3_s, rel=0.02)
    # pump pressure follows the highest load (the sag below p_LS + margin is the saturation signal)
    p_load = out.pressure_a_pa.max()
    assert p_load < out.pump_pressure_pa < p_load + supply.margin_pressure_pa


def test_unsaturated_pump_pressure_is_load_plus_margin():
    supply = SupplyConfig()
    cfg = CylinderConfig(bore_m=0.08, rod_m=0.05, stroke_m=0.6, valve=ValveConfig(rated_flow_m3_s=50 / 60000))
    a1, a2 = ModelCylinderActuator(cfg, supply), ModelCylinderActuator(cfg, supply)
    circ = HydraulicCircuit([a1, a2], supply)
    loads = np.array([40e3, 10e3])
    circ.reset(circ.equilibrium_states(loads, [0.2, 0.2]))
    s, v, m = np.array([0.2, 0.2]), np.zeros(2), np.array([500.0, 500.0])
    for _ in range(600):
        out = circ.step([0.5, 0.5], s, v, 1e-3)
        v = v + (out.force - loads) / m * 1e-3
        s = s + v * 1e-3
    assert out.flow_scale[0] == 1.0
    assert out.pump_pressure_pa == pytest.approx(out.pressure_a_pa.max() + supply.margin_pressure_pa, rel=0.01)
    q = 50 / 60000 * (0.5 - 0.05) / 0.95
    assert v == pytest.approx([q / cfg.area_a_m2] * 2, rel=0.02)  # the light load is throttled by its compensator
    assert out.throttling_loss_j[1] > out.throttling_loss_j[0]


def test_forwarder_sizing_table():
    rows = [s.row for s in crane_sizing(DEFAULT_SPEC).values()]
    reqs = drive_requirements(DEFAULT_SPEC)
    assert [r.name for r in rows] == [r.name for r in reqs] == list(FUNCTION_KINDS)
    p_sys = CRANE_SUPPLY.system_pressure_pa
    for req, row in zip(reqs, rows):
        assert row.static_pressure_pa <= 0.8 * p_sys
        if row.kind == "cylinder":
            assert any(abs(row.bore_m - b) < 1e-9 for b in ISO3320_BORES_M)
            aa = math.pi / 4 * row.bore_m**2
            ab = math.pi / 4 * (row.bore_m**2 - row.rod_m**2)
            force = req.load / req.lever_m if req.lever_m else req.load
            assert row.static_pressure_pa == pytest.approx((force + 1e5 * ab) / aa)
            assert row.rated_flow_m3_s == pytest.approx(aa * row.actuator_speed)
    table = crane_sizing_table(DEFAULT_SPEC)
    for row in rows:
        assert row.name in table


def test_forwarder_no_load_speed_matches_requirement(mass_load):
    """Full command, no load: each joint reaches its required speed (2 %), slowed only by seal friction."""
    acts = crane_model_actuators(DEFAULT_SPEC)
    for req, (name, act) in zip(drive_requirements(DEFAULT_SPEC), acts.items()):
        if act.rotary:
            lo = act.config.angle_min_rad
            sim = mass_load(act, 5.0 if name == "rotator" else 2e3, position=lo + 0.05).run(1.0, 1.2, 1e-3)
            speed = np.mean([r[2] for r in sim.log[-400:]])  # average over several hydraulic periods
        else:
            sim = mass_load(act, 200.0, position=0.05 * act.config.stroke_m).run(1.0, 0.5, 1e-3)
            k = (req.lever_m * req.stroke_rate_factor) if req.lever_m else 1.0
            speed = np.mean([r[2] for r in sim.log[-100:]]) / k
        assert speed == pytest.approx(req.speed, rel=0.02), name


def test_forwarder_circuit_closed_valves_hold_grapple(mass_load):
    """Grapple clamping at equilibrium with valves closed drifts < 5 mm in 5 s (leakage only)."""
    act = crane_model_actuators(DEFAULT_SPEC)["grapple"]
    clamp = 30e3
    act.reset(act.equilibrium_state(clamp, 0.15))
    sim = mass_load(act, 300.0, load=clamp, position=0.15).run(0.0, 5.0, 5e-3)
    assert abs(sim.s - 0.15) < 5e-3
    circ = crane_model_circuit(DEFAULT_SPEC)
    assert circ.n == 6


def test_docs_show_current_sizing_table():
    import pathlib
    readme = (pathlib.Path(__file__).resolve().parents[2] / "docs" / "hydraulics.md").read_text()
    start = readme.index("<!-- sizing-table:start -->") + len("<!-- sizing-table:start -->")
    end = readme.index("<!-- sizing-table:end -->")
    assert readme[start:end].strip() == crane_sizing_table(DEFAULT_SPEC).strip()
