"""Reference FMU: build, validation, agreement with the model actuator, error handling."""

from __future__ import annotations

import math
import pathlib
import zipfile

import numpy as np
import pytest

from hydraulics import CylinderConfig, ModelCylinderActuator, SupplyConfig, ValveConfig
from hydraulics.fmu import FmuActuator, FmuError, VariableMap, load_mapping, reference_cylinder_parameters, validate_fmu

MAPPING = pathlib.Path(__file__).resolve().parents[2] / "hydraulics" / "fmus" / "hydraulic_cylinder.toml"
CFG = CylinderConfig(bore_m=0.08, rod_m=0.05, stroke_m=0.6, valve=ValveConfig(rated_flow_m3_s=50 / 60000))
SUPPLY = SupplyConfig()


@pytest.fixture
def fmu_act(reference_fmu):
    act = FmuActuator(MAPPING, fmu_path=reference_fmu, parameters=reference_cylinder_parameters(CFG, SUPPLY))
    yield act
    act.close()


def _rewrite(src: pathlib.Path, dst: pathlib.Path, edit=None, drop=()):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if any(item.filename.startswith(d) for d in drop):
                continue
            data = zin.read(item.filename)
            if edit and item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return dst


def _mapping(tmp_path, text_edit):
    p = tmp_path / "m.toml"
    p.write_text(text_edit(MAPPING.read_text()))
    return p


def test_fmu_builds_and_validates(reference_fmu, tmp_path):
    md = validate_fmu(reference_fmu, load_mapping(MAPPING))
    assert md.fmiVersion == "2.0" and md.coSimulation is not None
    with zipfile.ZipFile(reference_fmu) as z:
        assert "binaries/linux64/hydraulic_cylinder.so" in z.namelist()
    from hydraulics.fmus.build import build_fmu
    mtime = reference_fmu.stat().st_mtime_ns
    assert build_fmu(reference_fmu.parent) == reference_fmu  # idempotent: no rebuild
    assert reference_fmu.stat().st_mtime_ns == mtime


def _run(act, dt=1e-3, duration=1.5):
    """Standard valve test: closed, step to 0.6, then a 2 Hz sine; 500 kg mass + 20 kN load."""
    def u(t):
        return 0.0 if t < 0.05 else 0.6 if t < 0.6 else 0.5 * math.sin(2 * math.pi * 2.0 * t)
    s, v, m, load = 0.2, 0.0, 500.0, 20e3
    act.reset(act.equilibrium_state(load, s))
    rows = []
    for k in range(int(round(duration / dt))):
        out = act.step(u(k * dt), s, v, dt)
        v += (out.force - load) / m * dt
        s += v * dt
        rows.append((out.force, out.pressure_a_pa, out.pressure_b_pa, out.pump_power_w, s))
    return np.array(rows)


def test_model_and_fmu_agree_to_round_off(fmu_act):
    """The FMU compiles the same hydraulic core as the model actuator (a circuit of one on its own pump): force,
    pressures, pump power and the driven mass agree to round-off (measured 2e-14 of each column's peak)."""
    model = _run(ModelCylinderActuator(CFG, SUPPLY))
    fmu = _run(fmu_act)
    for col in range(5):
        scale = np.max(np.abs(model[:, col]))
        assert np.max(np.abs(model[:, col] - fmu[:, col])) <= 1e-12 * scale, col
    assert model[:, 3].max() > 1e3  # the pump works in this test (W)


def test_fmu_reset_and_state_restore(fmu_act):
    a = _run(fmu_act, duration=0.3)
    b = _run(fmu_act, duration=0.3)  # reset() inside: identical episode
    assert np.array_equal(a, b)
    st = fmu_act.get_state()
    f1 = [fmu_act.step(0.3, 0.25, 0.02, 1e-3).force for _ in range(10)]
    fmu_act.set_state(st)
    f2 = [fmu_act.step(0.3, 0.25, 0.02, 1e-3).force for _ in range(10)]
    assert f1 == pytest.approx(f2, rel=1e-12)


def test_fmu_restart_point_repeats_a_step(fmu_act):
    """save → step → restore → step again: the same force and outputs (time and last outputs restored too)."""
    assert fmu_act.can_restart
    _run(fmu_act, duration=0.1)
    fmu_act.save()
    a = fmu_act.step(0.3, 0.25, 0.02, 1e-3)
    fmu_act.restore()
    fmu_act.step(-0.5, 0.25, -0.05, 1e-3)
    fmu_act.restore()
    b = fmu_act.step(0.3, 0.25, 0.02, 1e-3)
    assert ((a.force, a.pressure_a_pa, a.pressure_b_pa, a.time_s)
            == (b.force, b.pressure_a_pa, b.pressure_b_pa, b.time_s))


def test_missing_and_not_zip(tmp_path):
    with pytest.raises(FmuError, match="not found"):
        FmuActuator(MAPPING, fmu_path=tmp_path / "nope.fmu")
    bad = tmp_path / "bad.fmu"
    bad.write_text("not a zip")
    with pytest.raises(FmuError, match="not a zip"):
        FmuActuator(MAPPING, fmu_path=bad)


def test_no_cosimulation_interface(reference_fmu, tmp_path):
    def edit(xml):
        start = xml.index("<CoSimulation")
        end = xml.index("/>", start) + 2
        return xml[:start] + '<ModelExchange modelIdentifier="hydraulic_cylinder"/>' + xml[end:]
    dst = _rewrite(reference_fmu, tmp_path / "me.fmu", edit)
    with pytest.raises(FmuError, match="co-simulation"):
        FmuActuator(MAPPING, fmu_path=dst)


def test_wrong_platform_binary(reference_fmu, tmp_path):
    dst = _rewrite(reference_fmu, tmp_path / "win.fmu", drop=("binaries/linux64",))
    with zipfile.ZipFile(dst, "a") as z:
        z.writestr("binaries/win64/hydraulic_cylinder.dll", b"MZ")
    with pytest.raises(FmuError, match="no binary for this platform.*win64"):
        FmuActuator(MAPPING, fmu_path=dst)


def test_mapped_variable_missing_or_wrong_causality(reference_fmu, tmp_path):
    m = _mapping(tmp_path, lambda t: t.replace('name = "force_n"', 'name = "force_typo"'))
    with pytest.raises(FmuError, match="force_typo.*does not exist"):
        FmuActuator(m, fmu_path=reference_fmu)
    m = _mapping(tmp_path, lambda t: t.replace('name = "position_m"', 'name = "pressure_a_pa"'))
    with pytest.raises(FmuError, match="causality 'output', expected input"):
        FmuActuator(m, fmu_path=reference_fmu)
    m = _mapping(tmp_path, lambda t: t.replace("bore_m = 0.08\nrod_m", "force_n = 1.0\nrod_m", 1))
    with pytest.raises(FmuError, match="force_n.*expected parameter"):
        FmuActuator(m, fmu_path=reference_fmu)
    m = _mapping(tmp_path, lambda t: t.replace('unit = "m/s"', 'unit = "furlong"'))
    with pytest.raises(FmuError, match="unknown unit"):
        FmuActuator(m, fmu_path=reference_fmu)


def test_wrong_type_detected(reference_fmu, tmp_path):
    def edit(xml):
        i = xml.index('name="velocity_m_s"')
        j = xml.index("<Real", i)
        return xml[:j] + '<Integer start="0"/>' + xml[xml.index("/>", j) + 2:]
    dst = _rewrite(reference_fmu, tmp_path / "int.fmu", edit)
    with pytest.raises(FmuError, match="velocity_m_s.*type|invalid modelDescription"):
        FmuActuator(MAPPING, fmu_path=dst)


@pytest.mark.parametrize("name,value", [("bore_m", -0.08), ("stroke_m", 0.0), ("oil_bulk_modulus_pa", 0.0)])
def test_out_of_range_parameters_rejected_by_fmu(reference_fmu, name, value):
    with pytest.raises(FmuError, match="exitInitializationMode"):
        FmuActuator(MAPPING, fmu_path=reference_fmu, parameters={name: value})


def test_dostep_error_reported_with_time(reference_fmu, tmp_path):
    """A mis-scaled command sends |u| > 1 to the FMU: its fmi2DoStep returns fmi2Error -> FmuError. The FMU declares
    its units, so such a mapping is refused before the binary is loaded; the test puts the scale in afterwards."""
    m = _mapping(tmp_path, lambda t: t.replace('{ name = "valve_command" }', '{ name = "valve_command", scale = 0.5 }'))
    with pytest.raises(FmuError, match=r"inputs.valve_command: mapping says scale = 0.5 but the FMU declares '1'"):
        FmuActuator(m, fmu_path=reference_fmu)
    with FmuActuator(MAPPING, fmu_path=reference_fmu) as act:
        act._in_maps[act._in_keys.index("valve_command")] = VariableMap("valve_command", scale=0.5)
        act.step(0.4, 0.3, 0.0, 1e-3)  # FMU sees 0.8: fine
        with pytest.raises(FmuError, match=r"doStep failed at t = 0\.001 s: \[error\] invalid input .*u=1\.6"):
            act.step(0.8, 0.3, 0.0, 1e-3)  # FMU sees 1.6: fmi2Error
        act.reset()
        assert act.step(0.0, 0.3, 0.0, 1e-3).time_s == pytest.approx(1e-3)


def test_nan_output_detected_with_time_and_variable(fmu_act, monkeypatch):
    fmu_act.step(0.0, 0.3, 0.0, 1e-3)
    real_get = fmu_act._fmu.getReal

    def corrupt(vrs):
        vals = real_get(vrs)
        vals[1] = float("nan")
        return vals

    monkeypatch.setattr(fmu_act._fmu, "getReal", corrupt)
    with pytest.raises(FmuError, match=r"output 'pressure_a' \(pressure_a_pa\) is nan at t = 0\.002 s"):
        fmu_act.step(0.0, 0.3, 0.0, 1e-3)
