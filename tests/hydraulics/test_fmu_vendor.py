"""Third-party-style FMUs (vendor_fmus/: other names and units, FMI 2.0 and 3.0, no state parameters, a motor)
through machine mappings and FmuActuator: SI numbers against hand calculations, settling, energy, the refusals
with their messages, and ``python -m fidelity.crane_fmu check``."""

from __future__ import annotations

import math
import pathlib
import re
import shutil
import warnings

import numpy as np
import pytest
from vendor_fmus import vendor

from fidelity.crane_drives import crane_sizing
from fidelity.crane_fmu import main
from fidelity.spec import CRANE_SUPPLY, DEFAULT_SPEC
from hydraulics import ActuatorState
from hydraulics.fmu import (
    FmuActuator,
    FmuError,
    FmuUnitWarning,
    load_machine_mapping,
    load_mapping,
    validate_machine_mapping,
)
from hydraulics.fmu.check import check_function
from hydraulics.fmu.mapping import FUNCTIONS

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parents[1]
P_SUPPLY, P_TANK, DT = 24.0e6, 1.0e5, 1e-3


@pytest.fixture(scope="session")
def vendor_dir(tmp_path_factory):
    """The four vendor FMUs built with the C compiler, beside copies of the mapping files."""
    out = tmp_path_factory.mktemp("vendor_fmus")
    try:
        for variant in vendor.VARIANTS:
            vendor.build(variant, out)
    except vendor.CompilerMissing as exc:
        pytest.skip(str(exc))
    for toml in (HERE / "vendor_fmus").glob("*.toml"):
        shutil.copy(toml, out)
    return out


def _start(table, name: str) -> float:
    return next(s for n, _, s, _, _ in table if n == name)


def _cyl_sizes(bore_m=0.08, rod_m=0.05):
    aa = math.pi / 4 * bore_m ** 2
    return aa, aa - math.pi / 4 * rod_m ** 2


def _valve_k(table, q_nom_m3_s: float | None = None) -> float:
    """Flow coefficient K = Q_nom/sqrt(dp_nom) of the vendor valve (m³/(s·√Pa))."""
    q = q_nom_m3_s if q_nom_m3_s is not None else _start(table, "valve.nominal_flow_l_min") / 60000
    return q / math.sqrt(_start(table, "valve.nominal_dp_bar") * 1e5)


def _dp(flow_over_kx: float) -> float:
    """Pressure drop dp with q(dp) = dp/(dp² + dp_l²)^(1/4) = Q/(K·x): the vendor's orifice law (laminar below
    dp_l = 0.5 bar; ≈ (Q/(K·x))² well above it)."""
    dl, dp = 0.5e5, flow_over_kx ** 2
    for _ in range(50):
        dp = flow_over_kx ** 2 * math.sqrt(1.0 + (dl / dp) ** 2) if dp > 0 else 0.0
    return dp


def _free_speed(load_n, kx, aa, ab, c, sign=1.0):
    """Steady speed against a constant load with the valve at opening kx (bisection on the force balance)."""
    def residual(speed):
        if sign > 0:
            pa, pb = P_SUPPLY - _dp(aa * speed / kx), P_TANK + _dp(ab * speed / kx)
            return pa * aa - pb * ab - c * speed - load_n
        pb, pa = P_SUPPLY - _dp(ab * speed / kx), P_TANK + _dp(aa * speed / kx)
        return load_n - (pa * aa - pb * ab + c * speed)  # retracting: the load helps, friction opposes
    lo, hi = 0.0, 5.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if residual(mid) > 0 else (lo, mid)
    return sign * 0.5 * (lo + hi)


def _drive(act, u, load, mass, s0, duration_s=0.8):
    """Mass + constant load, explicit coupling; mean speed over the second half."""
    s, v, speeds = s0, 0.0, []
    for _ in range(int(round(duration_s / DT))):
        out = act.step(u, s, v, DT)
        v += (out.force - load) / mass * DT
        s += v * DT
        speeds.append(v)
    return float(np.mean(speeds[len(speeds) // 2:]))


def _boom_lift(vendor_dir) -> FmuActuator:
    act = FmuActuator(load_machine_mapping(vendor_dir / "machine_boom_lift.toml").functions["boom_lift"])
    act.supply_pressure_pa = P_SUPPLY
    return act


def test_vendor_cylinder_prescribed_motion_matches_hand_calculation(vendor_dir):
    """u = 0.5, rod pulled out at 50 mm/s: the steady chamber pressures follow from flow continuity through the
    valve edges, pA = pS − dp(A_A·v/(K·x)), pB = pT + dp(A_B·v/(K·x)) (dp ≈ (Q/(K·x))², :func:`_dp`), and
    F = pA·A_A − pB·A_B − c·v; every host value crosses a unit conversion (%, mm, mm/s, bar, kN, l/min), so a
    wrong one would be off by ≥ 10×."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", FmuUnitWarning)  # every variable this mapping uses declares its unit
        act = _boom_lift(vendor_dir)
    table = vendor.CYLINDER
    aa, ab = _cyl_sizes()
    with act:
        act.reset(act.equilibrium_state(45e3, 0.2))
        hold = act.step(0.0, 0.2, 0.0, DT)
        assert hold.force_n == pytest.approx(45e3, rel=1e-9)  # pressures set in bar, force read in kN
        assert hold.pressure_b_pa == pytest.approx(1.0e6, rel=1e-12)
        s, v, u = 0.2, 0.05, 0.5
        for _ in range(1000):
            out = act.step(u, s, v, DT)
            s += v * DT
        kx = _valve_k(table, 6.6667e-4) * u
        pa = P_SUPPLY - _dp(aa * v / kx)
        pb = P_TANK + _dp(ab * v / kx)
        force = pa * aa - pb * ab - 1e3 * _start(table, "friction.viscous_kNs_m") * v
        assert out.pressure_a_pa == pytest.approx(pa, rel=1e-3)
        assert out.pressure_b_pa == pytest.approx(pb, rel=1e-3)
        assert out.force_n == pytest.approx(force, rel=1e-3)
        assert out.supply_flow_m3_s == pytest.approx(aa * v, rel=1e-3)
        # energy from the supply flow and the supply pressure the host gives: (p_S − p_T)·Q
        assert out.pump_power_w == pytest.approx((P_SUPPLY - P_TANK) * aa * v, rel=1e-3)
        assert out.pump_energy_j == pytest.approx(out.pump_power_w * DT, rel=1e-12) and out.energy_available
        assert 20e6 < out.pressure_a_pa < P_SUPPLY and 1e5 < out.pressure_b_pa < 2e6  # SI, absolute


def test_vendor_cylinder_direction_and_free_speed(vendor_dir):
    """Positive command extends against the load, negative retracts; the steady speed of a 5 t mass against
    45 kN equals the hand-calculated force balance through the valve edges."""
    table = vendor.CYLINDER
    aa, ab = _cyl_sizes()
    kx = _valve_k(table, 6.6667e-4) * 0.4
    c = 1e3 * _start(table, "friction.viscous_kNs_m")
    with _boom_lift(vendor_dir) as act:
        act.reset(act.equilibrium_state(45e3, 0.34))
        up = _drive(act, 0.4, 45e3, 5000.0, 0.34)
        act.reset(act.equilibrium_state(45e3, 0.34))
        down = _drive(act, -0.4, 45e3, 5000.0, 0.34)
    assert up > 0 > down
    assert up == pytest.approx(_free_speed(45e3, kx, aa, ab, c, +1), rel=0.005)
    assert down == pytest.approx(_free_speed(45e3, kx, aa, ab, c, -1), rel=0.005)


def test_vendor_cylinder_fmi3_equals_fmi2(vendor_dir):
    """The same vendor model as FMI 3.0 (units through a Float64Type declaredType): the identical trajectory."""
    mapping = load_mapping(vendor_dir / "vendor_cylinder.toml")
    runs = []
    for fmu in ("vendor_cylinder.fmu", "vendor_cylinder3.fmu"):
        with pytest.warns(FmuUnitWarning, match=r"outputs\.flow_a"):
            act = FmuActuator(mapping, fmu_path=vendor_dir / fmu)
        with act:
            act.supply_pressure_pa = P_SUPPLY
            act.reset(act.equilibrium_state(30e3, 0.3))
            rows = [act.step(0.3 * math.sin(20 * k * DT), 0.3, 0.0, DT) for k in range(300)]
            runs.append(np.array([[o.force, o.pressure_a_pa, o.pressure_b_pa, o.supply_flow_m3_s] for o in rows]))
            assert act._fmi3 == fmu.endswith("3.fmu")
    assert np.array_equal(runs[0], runs[1])
    assert np.ptp(runs[0][:, 0]) > 1e3  # the valve moved the force (N)


def test_vendor_cylinder_without_state_settles_against_its_load(vendor_dir):
    """No start-pressure parameters and no unit declarations: reset(state) is refused, settle() brings the FMU to
    rest at the position against the load (force balance from its own pressures), then it drives like the others."""
    machine = load_machine_mapping(vendor_dir / "machine_vendor.toml")
    with pytest.warns(FmuUnitWarning, match=r"telescope\.inputs\.valve_command"):
        validate_machine_mapping(machine)
    tele = machine.functions["telescope"]
    with pytest.warns(FmuUnitWarning):
        act = FmuActuator(tele)
    aa, ab = _cyl_sizes(0.05, 0.032)
    with act:
        act.supply_pressure_pa = P_SUPPLY
        assert not act.can_set_state
        with pytest.raises(FmuError, match=r"telescope FMU 'vendor_cylinder_basic.fmu': setting a state needs a "
                                           r"\[state\] table .* use settle\(load, position, duration_s\)"):
            act.reset(ActuatorState(2e6, 1e6))
        result = act.initialize_at_rest(3e3, 0.75)
        assert result is not None and result.converged
        assert abs(result.residual) <= result.tolerance == pytest.approx(20.0)
        assert result.pressure_a_pa * aa - result.pressure_b_pa * ab == pytest.approx(3e3, abs=result.tolerance)
        assert 0 < result.settle_time_s <= 2.0 and result.time_s == pytest.approx(result.settle_time_s)
        out = act.step(0.0, 0.75, 0.0, DT)
        assert out.pump_power_w is None and out.pump_energy_j is None and not out.energy_available
        assert out.supply_flow_m3_s is None
        speed = _drive(act, 0.4, 3e3, 1000.0, 0.75)
    kx = 7.5e-4 / math.sqrt(_start(vendor.CYLINDER, "valve.nominal_dp_bar") * 1e5) * 0.4
    assert speed == pytest.approx(_free_speed(3e3, kx, aa, ab, 1e3 * _start(vendor.CYLINDER,
                                                                            "friction.viscous_kNs_m")), rel=0.03)


def test_vendor_motor_prescribed_speed_matches_hand_calculation(vendor_dir):
    """Motor (mA, rad, rpm, N·m, cm³/rev, kW): joint speed 0.2 rad/s at 10 mA: Q = D·N·ω through the valve edges,
    T = N·D·(pA − pB) − c·ω; the mapped pump power (kW) equals (pS − pT)·Q; a positive command turns towards
    +angle."""
    machine = load_machine_mapping(vendor_dir / "machine_vendor.toml")
    table = vendor.MOTOR
    d = 6.3662e-5
    n = _start(table, "motor.gear_ratio")
    with FmuActuator(machine.functions["slew"]) as act:
        assert act.rotary
        act.reset(act.equilibrium_state(6e3, 0.0))
        assert act.step(0.0, 0.0, 0.0, DT).torque_n_m == pytest.approx(6e3, rel=1e-4)  # D in cm³/rev, p in bar
        w, u, angle = 0.2, 0.5, 0.0
        for _ in range(1500):
            out = act.step(u, angle, w, DT)
            angle += w * DT
        q = d * n * w
        kx = _valve_k(table) * u
        pa, pb = P_SUPPLY - _dp(q / kx), P_TANK + _dp(q / kx)
        assert out.pressure_a_pa == pytest.approx(pa, rel=1e-3)
        assert out.pressure_b_pa == pytest.approx(pb, rel=1e-3)
        assert out.torque_n_m == pytest.approx(n * d * (pa - pb) - _start(table, "motor.viscous_Nm_s_rad") * w,
                                               rel=1e-3)
        assert out.supply_flow_m3_s == pytest.approx(q, rel=1e-3)
        assert out.pump_power_w == pytest.approx((P_SUPPLY - P_TANK) * q, rel=1e-3)
        act.reset(act.equilibrium_state(0.0, 0.0))
        assert _drive(act, 0.4, 0.0, 2000.0, 0.0, duration_s=0.5) > 0


def _machine_text(vendor_dir, edit) -> pathlib.Path:
    p = vendor_dir / "edited.toml"
    p.write_text(edit((vendor_dir / "machine_boom_lift.toml").read_text()))
    return p


@pytest.mark.parametrize("old,new,message", [
    ('unit = "kN"', 'unit = "N"',
     "functions.boom_lift.outputs.force (rod.force_kN): mapping says 'N' but the FMU declares 'kN' (factor 1000): "
     'write unit = "kN"'),
    ('force = { name = "rod.force_kN", unit = "kN" }', 'force = { name = "rod.force_kN" }',
     "functions.boom_lift.outputs.force (rod.force_kN): mapping gives no unit (SI: 'N') but the FMU declares 'kN' "
     '(factor 1000): write unit = "kN"'),
    ('force = { name = "rod.force_kN", unit = "kN" }', 'force = { name = "chamber_A.pressure_bar", unit = "bar" }',
     "functions.boom_lift.outputs.force (chamber_A.pressure_bar): mapping says 'bar', a pressure (Pa), but the host "
     "exchanges a force (N) here"),
    ('unit = "mm/s"', 'unit = "m/s"',
     "functions.boom_lift.inputs.velocity (rod.velocity_mm_s): mapping says 'm/s' but the FMU declares 'mm/s' "
     '(factor 0.001): write unit = "mm/s"'),
    ('valve_command = { name = "cmd.valve_percent", unit = "%" }', 'valve_command = { name = "cmd.valve_percent" }',
     "functions.boom_lift.inputs.valve_command (cmd.valve_percent): mapping gives no unit (SI: '1') but the FMU "
     "declares '%' (factor 0.01): write unit = \"%\""),
    ('value = 0.08, unit = "mm"', 'value = 0.08',
     "functions.boom_lift.parameters.bore_m (geometry.bore_mm): mapping gives no unit (SI: 'm') but the FMU declares "
     "'mm' (factor 0.001): write unit = \"mm\""),
    ('name = "rod.force_kN"', 'name = "rod.force_kn"',
     "boom_lift FMU 'vendor_cylinder.fmu': functions.boom_lift.outputs.force: variable 'rod.force_kn' does not exist "
     "in the FMU (similar: rod.force_kN"),
    ('name = "rod.position_mm"', 'name = "rod.force_kN"',
     "functions.boom_lift.inputs.position: variable 'rod.force_kN' has causality 'output', expected input"),
])
def test_bad_mapping_refused_before_any_instance(vendor_dir, old, new, message):
    machine = load_machine_mapping(_machine_text(vendor_dir, lambda t: t.replace(old, new, 1)))
    with pytest.raises(FmuError) as err:
        validate_machine_mapping(machine)
    assert message in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(FmuError, match="^" + re.escape(str(err.value)) + "$"):
        FmuActuator(machine.functions["boom_lift"])


_GEOMETRY_BORE, _PARAMETER_BORE = "\nbore_m = 0.08\nrod_m = 0.05", 'value = 0.08, unit = "mm"'


@pytest.mark.parametrize("old,new,message", [
    (_GEOMETRY_BORE, "\nbore_m = -0.08\nrod_m = 0.05",
     "functions.boom_lift.geometry.bore_m (the bore, m) must be a finite number > 0, got -0.08"),
    (_GEOMETRY_BORE, "\nbore_m = 0\nrod_m = 0.05",
     "functions.boom_lift.geometry.bore_m (the bore, m) must be a finite number > 0, got 0"),
    (_GEOMETRY_BORE, "\nbore_m = nan\nrod_m = 0.05",
     "functions.boom_lift.geometry.bore_m (the bore, m) must be a finite number > 0, got nan"),
    (_GEOMETRY_BORE, "\nbore_m = 0.08\nrod_m = inf",
     "functions.boom_lift.geometry.rod_m (the rod diameter, m) must be a finite number >= 0, got inf"),
    (_GEOMETRY_BORE, "\nbore_m = 0.08\nrod_m = 0.08",
     "functions.boom_lift.geometry.rod_m (the rod diameter, m) must be in [0, 0.08) (below "
     "functions.boom_lift.geometry.bore_m = 0.08), got 0.08"),
    (_GEOMETRY_BORE, "\narea_a_m2 = 5.0e-3\narea_b_m2 = 6.0e-3",
     "functions.boom_lift.geometry.area_b_m2 (the rod-side area, m²) must be in (0, 0.005] (at most "
     "functions.boom_lift.geometry.area_a_m2 = 0.005), got 0.006"),
    (_PARAMETER_BORE, 'value = -0.08, unit = "mm"',
     "functions.boom_lift.parameters.bore_m.value (the bore, m) must be a finite number > 0, got -0.08"),
    (_PARAMETER_BORE, 'value = -inf, unit = "mm"',
     "functions.boom_lift.parameters.bore_m.value (the bore, m) must be a finite number > 0, got -inf"),
    (_PARAMETER_BORE, 'value = 0.04, unit = "mm"',
     "functions.boom_lift.parameters.rod_m.value (the rod diameter, m) must be in [0, 0.04) (below "
     "functions.boom_lift.parameters.bore_m.value = 0.04), got 0.05"),
    ('value = 0.68, unit = "mm"', 'value = 0.0, unit = "mm"',
     "functions.boom_lift.parameters.stroke_m.value (the stroke, m) must be a finite number > 0, got 0.0"),
    ('value = 6.6667e-4, unit = "l/min"', 'value = -6.6667e-4, unit = "l/min"',
     "functions.boom_lift.parameters.rated_flow_m3_s.value (a flow, m³/s) must be a finite number > 0, "
     "got -0.00066667"),
], ids=["geometry-bore-negative", "geometry-bore-zero", "geometry-bore-nan", "geometry-rod-inf", "geometry-rod-is-bore",
        "geometry-area-b-above-a", "parameter-bore-negative", "parameter-bore-minus-inf", "parameter-rod-above-bore",
        "parameter-stroke-zero", "parameter-flow-negative"])
def test_bad_geometry_and_parameter_values_refused_when_parsed(vendor_dir, old, new, message):
    """Geometry and the parameters the host knows by name lie in their physical range (SI), or the mapping is
    refused as it is read, naming the entry, the allowed range and the value."""
    path = _machine_text(vendor_dir, lambda t: t.replace(old, new, 1))
    with pytest.raises(FmuError) as err:
        load_machine_mapping(path)
    assert str(err.value) == f"mapping {path}: {message}"


def test_bad_values_of_a_single_fmu_file_and_a_motor_refused(vendor_dir):
    single = vendor_dir / "bad_single.toml"
    single.write_text((vendor_dir / "vendor_cylinder.toml").read_text().replace(
        'value = 2.0e-4, unit = "l"', 'value = -2.0e-4, unit = "l"'))
    with pytest.raises(FmuError, match=re.escape("parameters.dead_volume_m3.value (a volume, m³) must be a finite "
                                                 "number > 0, got -0.0002")):
        load_machine_mapping(single)
    motor = vendor_dir / "bad_motor.toml"
    motor.write_text((vendor_dir / "machine_vendor.toml").read_text().replace("gear_ratio = 12.0", "gear_ratio = 0.0"))
    with pytest.raises(FmuError, match=re.escape("functions.slew.geometry.gear_ratio (the gear ratio) must be a "
                                                 "finite number > 0, got 0.0")):
        load_machine_mapping(motor)
    # a base mapping's rod against a smaller bore set on top of it
    override = vendor_dir / "bad_override.toml"
    override.write_text((vendor_dir / "machine_vendor.toml").read_text().replace(
        'bore_m = { name = "geometry.bore_mm", value = 0.063, unit = "mm" }\nrod_m = { name = "geometry.rod_mm", '
        'value = 0.04, unit = "mm" }', 'bore_m = { name = "geometry.bore_mm", value = 0.045, unit = "mm" }'))
    with pytest.raises(FmuError, match=re.escape("functions.jib_tilt.parameters.rod_m.value (the rod diameter, m) must "
                                                 "be in [0, 0.045) (below functions.jib_tilt.parameters.bore_m.value "
                                                 "= 0.045), got 0.05")):
        load_machine_mapping(override)


@pytest.mark.parametrize("old,new,message", [
    (_GEOMETRY_BORE, "\nbore_m = -0.08\nrod_m = 0.05",
     "functions.boom_lift.geometry.bore_m (the bore, m) must be a finite number > 0, got -0.08"),
    (_GEOMETRY_BORE, "\nbore_m = 0\nrod_m = 0.05",
     "functions.boom_lift.geometry.bore_m (the bore, m) must be a finite number > 0, got 0"),
    (_PARAMETER_BORE, 'value = -0.08, unit = "mm"',
     "functions.boom_lift.parameters.bore_m.value (the bore, m) must be a finite number > 0, got -0.08"),
], ids=["geometry-bore-negative", "geometry-bore-zero", "parameter-bore-negative"])
def test_check_command_refuses_bad_geometry_one_line(vendor_dir, capsys, old, new, message):
    path = _machine_text(vendor_dir, lambda t: t.replace(old, new, 1))
    assert main(["check", str(path)]) == 2
    out = capsys.readouterr()
    assert out.err == f"error: mapping {path}: {message}\n" and out.out == ""


def test_unknown_function_kind_and_keys(vendor_dir):
    cases = [
        (lambda t: t.replace("[functions.boom_lift]", "[functions.boom]", 1),
         f"unknown function 'boom' (known: {', '.join(FUNCTIONS)})"),
        (lambda t: t.replace('kind = "cylinder"', 'kind = "cylinder"\nfmu_file = "x.fmu"', 1),
         "unknown keys ['functions.boom_lift.fmu_file'] (known: fmu, kind, sizing, mapping, inputs, outputs, "
         "parameters, state, geometry)"),
        (lambda t: t.replace('kind = "cylinder"', 'kind = "motor"', 1),
         "functions.boom_lift.kind is 'motor', but boom_lift is a cylinder function on this crane"),
        (lambda t: t.replace("pressure_a = {", "pressure_c = {", 1),
         "unknown output functions.boom_lift.outputs.pressure_c (known: force, pressure_a,"),
        (lambda t: t.replace('unit = "mm/s"', 'unit = "furlong/s"', 1),
         "functions.boom_lift.inputs.velocity: unknown unit 'furlong' in 'furlong/s' (known: %"),
    ]
    for edit, message in cases:
        with pytest.raises(FmuError) as err:
            load_machine_mapping(_machine_text(vendor_dir, edit))
        assert message in str(err.value), str(err.value)


def test_single_fmu_file_is_that_fmu_on_every_cylinder_function(vendor_dir):
    for path in (vendor_dir / "vendor_cylinder.toml", REPO / "hydraulics" / "fmus" / "hydraulic_cylinder.toml"):
        machine = load_machine_mapping(path)
        assert machine.single_file
        assert tuple(machine.functions) == ("boom_lift", "jib_tilt", "telescope", "grapple")
        assert {m.sizing for m in machine.functions.values()} == {"host"}
    ref = load_machine_mapping(REPO / "hydraulics" / "fmus" / "reference_machine.toml")
    assert not ref.single_file and tuple(ref.functions) == ("boom_lift", "jib_tilt", "telescope", "grapple")
    assert all(m.fmu_path.name == "hydraulic_cylinder.fmu" and m.sizing == "host" for m in ref.functions.values())


def test_every_fmu_validated_before_any_instance(vendor_dir):
    """A machine whose second FMU is missing fails in validation, before anything is instantiated."""
    text = (vendor_dir / "machine_vendor.toml").read_text().replace('fmu = "vendor_cylinder3.fmu"',
                                                                      'fmu = "missing.fmu"')
    (vendor_dir / "missing.toml").write_text(text)
    with pytest.raises(FmuError, match=r"FMU file not found: .*missing\.fmu"):
        validate_machine_mapping(load_machine_mapping(vendor_dir / "missing.toml"), warn=False)


@pytest.mark.parametrize("fmu", ["vendor_cylinder.fmu", "vendor_cylinder3.fmu"])
def test_dostep_error_carries_the_fmus_message_and_time(vendor_dir, fmu):
    mapping = load_mapping(vendor_dir / "vendor_cylinder.toml")
    with pytest.warns(FmuUnitWarning):
        act = FmuActuator(mapping, fmu_path=vendor_dir / fmu, parameters={"test.fail_at_s": 0.0105})
    with act:
        act.supply_pressure_pa = P_SUPPLY
        for _ in range(10):
            act.step(0.1, 0.3, 0.0, DT)
        with pytest.raises(FmuError) as err:
            act.step(0.1, 0.3, 0.0, DT)
    text = str(err.value)
    assert text.startswith(f"FMU '{fmu}' doStep failed at t = 0.01 s: [error/logStatusError] solver failure in "
                           "chamber A at t = 0.01 s (test.fail_at_s = 0.0105): pressure diverged [fmi")
    assert "status 3 (error)" in text


def test_extra_parameters_are_si_in_the_fmus_unit(vendor_dir):
    """FmuActuator(parameters=...) takes SI values: an FMU parameter declared in ms gets 1000× the seconds."""
    machine = load_machine_mapping(vendor_dir / "machine_boom_lift.toml")
    with FmuActuator(machine.functions["boom_lift"], parameters={"valve.time_constant_ms": 0.05}) as act:
        vr = act._vr["valve.time_constant_ms"]
        assert act._fmu.getReal([vr]) == [pytest.approx(50.0)]


def test_nan_output_carries_variable_and_time(vendor_dir):
    machine = load_machine_mapping(vendor_dir / "machine_boom_lift.toml")
    with FmuActuator(machine.functions["boom_lift"], parameters={"test.nan_at_s": 0.0105}) as act:
        act.supply_pressure_pa = P_SUPPLY
        for _ in range(10):
            act.step(0.0, 0.3, 0.0, DT)
        with pytest.raises(FmuError, match=r"^boom_lift FMU 'vendor_cylinder.fmu' output 'force' \(rod.force_kN\) is "
                                           r"nan at t = 0\.011 s: the FMU logged no message$"):
            act.step(0.0, 0.3, 0.0, DT)


def test_log_messages_stay_with_their_instance(vendor_dir):
    """Two FMI 2.0 instances: the failing one's error carries its own message only."""
    machine = load_machine_mapping(vendor_dir / "machine_boom_lift.toml")
    good = FmuActuator(machine.functions["boom_lift"])
    bad = FmuActuator(machine.functions["boom_lift"], parameters={"test.fail_at_s": 0.0})
    with good, bad:
        good.supply_pressure_pa = bad.supply_pressure_pa = P_SUPPLY
        with pytest.raises(FmuError, match="solver failure"):
            bad.step(0.0, 0.3, 0.0, DT)
        assert good.step(0.0, 0.3, 0.0, DT).time_s == pytest.approx(DT)
        assert list(good.log.messages) == [] and len(bad.log.messages) == 1


def test_check_command_passes_the_vendor_machine(vendor_dir, capsys):
    rc = main(["check", str(vendor_dir / "machine_vendor.toml")])
    out = capsys.readouterr()
    assert rc == 0, out.out + out.err
    assert "all functions pass" in out.out and out.out.count("  ok") == 4
    assert "telescope FMU 'vendor_cylinder_basic.fmu'" in out.out and "settled in" in out.out
    assert out.err.startswith("warning: machine_vendor.toml: the FMU declares no unit for 13 mapped variable(s)")


def test_check_command_flags_reversed_sign_and_scale(vendor_dir, capsys):
    rev = vendor_dir / "reversed.toml"
    rev.write_text((vendor_dir / "machine_boom_lift.toml").read_text().replace(
        'valve_command = { name = "cmd.valve_percent", unit = "%" }',
        'valve_command = { name = "cmd.valve_percent", scale = -0.01 }'))
    assert main(["check", str(rev)]) == 1
    out = capsys.readouterr().out
    assert "FLAG reversed sign: command +0.4 moves the FMU at -" in out and "flags in boom_lift" in out
    # the FMU without unit declarations cannot refuse a wrong force unit: the check's scale flag catches it
    wrong = vendor_dir / "wrong_scale.toml"
    wrong.write_text((vendor_dir / "machine_vendor.toml").read_text().replace(
        '[functions.telescope.outputs]\nforce = { name = "rod.force_kN", unit = "kN" }',
        '[functions.telescope.outputs]\nforce = { name = "rod.force_kN", unit = "N" }'))
    assert main(["check", str(wrong)]) == 1
    out = capsys.readouterr().out
    tele = out[out.index("telescope:"):]
    assert "FLAG no rest against the load" in tele and "FLAG implausible scale: holding force" in tele
    assert "flags in telescope" in out


@pytest.mark.parametrize("argv,message", [
    (["check", "nope.toml"], "error: mapping file not found: nope.toml"),
    (["check", "MAP", "--valve-step", "2"], "error: argument --valve-step: must lie in (0, 1], got '2' "
                                          "(see python -m fidelity.crane_fmu check --help)"),
    (["check"], "error: the following arguments are required: mapping "
                "(see python -m fidelity.crane_fmu check --help)"),
])
def test_check_command_bad_input_one_line(argv, message, capsys, vendor_dir):
    argv = [str(vendor_dir / "machine_boom_lift.toml") if a == "MAP" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err == message + "\n"


def test_check_command_refuses_unit_mismatch(vendor_dir, capsys):
    bad = _machine_text(vendor_dir, lambda t: t.replace('unit = "kN"', 'unit = "N"', 1))
    assert main(["check", str(bad)]) == 2
    assert capsys.readouterr().err == ("error: functions.boom_lift.outputs.force (rod.force_kN): mapping says 'N' but "
                                       "the FMU declares 'kN' (factor 1000): write unit = \"kN\"\n")


def test_reference_machine_check_equals_the_model(reference_fmu, tmp_path):
    """The reference machine mapping (the reference FMU, host-sized) beside the model actuator: the same core, so
    the valve step agrees to round-off; every mapped unit is checked against the FMU's declared SI units."""
    (tmp_path / "hydraulic_cylinder.toml").write_text(
        (REPO / "hydraulics" / "fmus" / "hydraulic_cylinder.toml").read_text().replace(
            'path = "build/hydraulic_cylinder.fmu"', f'path = "{reference_fmu}"'))
    shutil.copy(REPO / "hydraulics" / "fmus" / "reference_machine.toml", tmp_path)
    machine = load_machine_mapping(tmp_path / "reference_machine.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("error", FmuUnitWarning)  # the reference FMU declares SI units: all checked
        validation = validate_machine_mapping(machine)
    assert validation.undeclared_units == {}
    mds = validation.model_descriptions
    check = check_function("boom_lift", machine.functions["boom_lift"], mds["boom_lift"], crane_sizing(DEFAULT_SPEC),
                           CRANE_SUPPLY)
    assert check.flags == []
    assert check.fmu.speed == pytest.approx(check.model.speed, rel=1e-9) and check.model.speed > 0.05
    assert check.fmu.loaded_pressure_pa == pytest.approx(check.model.loaded_pressure_pa, rel=1e-9)
    assert check.fmu.holding_force == pytest.approx(check.model.holding_force, rel=1e-9)
    assert check.fmu.holding_force == pytest.approx(check.load, rel=1e-4)  # one closed-valve step: leakage only
