"""Reference FMU as FMI 3.0: build, validation, the FMI 3 path of FmuActuator, agreement, errors."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
from test_fmu import CFG, MAPPING, SUPPLY, _mapping, _rewrite, _run  # same valve test and helpers as FMI 2.0

from hydraulics import ModelCylinderActuator
from hydraulics.fmu import FmuActuator, FmuError, VariableMap, load_mapping, reference_cylinder_parameters, validate_fmu


@pytest.fixture(scope="session")
def reference_fmu3(tmp_path_factory):
    """Build the FMI 3.0 reference FMU once per test run (gcc)."""
    from hydraulics.fmus.build import build_fmu

    return build_fmu(tmp_path_factory.mktemp("fmu3"), fmi_version=3)


@pytest.fixture
def fmu3_act(reference_fmu3):
    act = FmuActuator(MAPPING, fmu_path=reference_fmu3, parameters=reference_cylinder_parameters(CFG, SUPPLY))
    yield act
    act.close()


def test_fmu3_builds_and_validates(reference_fmu3):
    from fmpy import read_model_description

    from hydraulics.fmus.build import build_fmu, fmu_filename

    assert reference_fmu3.name == fmu_filename(3) == "hydraulic_cylinder_fmi3.fmu" != fmu_filename(2)
    md = read_model_description(str(reference_fmu3), validate=True)
    assert md.fmiVersion == "3.0" and md.coSimulation is not None and md.modelExchange is None
    assert md.instantiationToken and md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.coSimulation.canGetAndSetFMUstate
    assert validate_fmu(reference_fmu3, load_mapping(MAPPING)).fmiVersion == "3.0"
    with zipfile.ZipFile(reference_fmu3) as z:
        names = z.namelist()
        xml = z.read("modelDescription.xml").decode()
    assert "binaries/x86_64-linux/hydraulic_cylinder.so" in names
    assert not any(n.startswith("binaries/linux64") for n in names)
    # the FMU carries the hydraulic core it was compiled from (the package's one implementation of the model)
    assert {"sources/core.c", "sources/core.h", "sources/cylinder_instance.h"} <= set(names)
    assert 'causality="independent"' in xml
    mtime = reference_fmu3.stat().st_mtime_ns
    assert build_fmu(reference_fmu3.parent, fmi_version=3) == reference_fmu3  # idempotent: no rebuild
    assert reference_fmu3.stat().st_mtime_ns == mtime
    with pytest.raises(ValueError, match="fmi_version"):
        build_fmu(reference_fmu3.parent, fmi_version=1)


def test_fmu3_loaded_through_fmi3_path(fmu3_act):
    from fmpy.fmi3 import FMU3Slave

    assert fmu3_act._fmi3 and isinstance(fmu3_act._fmu, FMU3Slave)
    assert fmu3_act.model_description.fmiVersion == "3.0"
    assert fmu3_act._fmu.getVersion() == "3.0"
    out = fmu3_act.step(0.2, 0.3, 0.0, 1e-3)
    assert out.time_s == pytest.approx(1e-3) and np.isfinite(out.force)
    t_vr = next(v.valueReference for v in fmu3_act.model_description.modelVariables if v.name == "time")
    assert fmu3_act._fmu.getFloat64([t_vr]) == pytest.approx([1e-3])


def test_model_and_fmu3_agree_to_round_off(fmu3_act, reference_fmu):
    """Same hydraulic core as the model actuator: agreement to round-off (measured 2e-14 of each column's peak)."""
    model = _run(ModelCylinderActuator(CFG, SUPPLY))
    fmu = _run(fmu3_act)
    for col in range(5):
        scale = np.max(np.abs(model[:, col]))
        assert np.max(np.abs(model[:, col] - fmu[:, col])) <= 1e-12 * scale, col
    # same core and instance logic: the FMI 2.0 FMU gives the identical trajectory
    with FmuActuator(MAPPING, fmu_path=reference_fmu, parameters=reference_cylinder_parameters(CFG, SUPPLY)) as a2:
        assert np.array_equal(_run(a2), fmu)


def test_fmu3_reset_and_state_restore(fmu3_act):
    a = _run(fmu3_act, duration=0.3)
    b = _run(fmu3_act, duration=0.3)  # reset() inside: identical episode
    assert np.array_equal(a, b)
    st = fmu3_act.get_state()
    f1 = [fmu3_act.step(0.3, 0.25, 0.02, 1e-3).force for _ in range(10)]
    fmu3_act.set_state(st)
    f2 = [fmu3_act.step(0.3, 0.25, 0.02, 1e-3).force for _ in range(10)]
    assert f1 == pytest.approx(f2, rel=1e-12)


def test_fmu3_fmu_state_get_set_serialize(fmu3_act):
    fmu = fmu3_act._fmu
    for _ in range(20):
        fmu3_act.step(0.5, 0.3, 0.01, 1e-3)
    saved_t = fmu3_act._t
    state = fmu.getFMUState()
    blob = fmu.serializeFMUState(state)
    f1 = [fmu3_act.step(0.5, 0.3, 0.01, 1e-3).force for _ in range(5)]
    fmu.setFMUState(state)
    fmu3_act._t = saved_t
    f2 = [fmu3_act.step(0.5, 0.3, 0.01, 1e-3).force for _ in range(5)]
    state2 = fmu.deserializeFMUState(blob)
    fmu.setFMUState(state2)
    fmu3_act._t = saved_t
    f3 = [fmu3_act.step(0.5, 0.3, 0.01, 1e-3).force for _ in range(5)]
    assert f1 == f2 == f3
    fmu.freeFMUState(state)
    fmu.freeFMUState(state2)


def test_fmu3_unsupported_functions_return_error(fmu3_act):
    from fmpy.fmi3 import fmi3Error

    fmu = fmu3_act._fmu
    with pytest.raises(Exception, match="fmi3EnterEventMode"):
        fmu.enterEventMode()
    with pytest.raises(Exception, match="fmi3GetInt32"):
        fmu.getInt32([0])
    assert fmu.getInt32([]) == []
    # the raw status of a Model Exchange function
    assert fmu._functions["fmi3EnterContinuousTimeMode"](fmu.component) == fmi3Error
    assert fmu3_act.step(0.0, 0.3, 0.0, 1e-3).time_s > 0  # still usable


def test_fmu3_bad_mapping_variable(reference_fmu3, tmp_path):
    m = _mapping(tmp_path, lambda t: t.replace('name = "force_n"', 'name = "force_typo"'))
    with pytest.raises(FmuError, match="force_typo.*does not exist"):
        FmuActuator(m, fmu_path=reference_fmu3)
    m = _mapping(tmp_path, lambda t: t.replace('name = "position_m"', 'name = "pressure_a_pa"'))
    with pytest.raises(FmuError, match="causality 'output', expected input"):
        FmuActuator(m, fmu_path=reference_fmu3)
    m = _mapping(tmp_path, lambda t: t.replace('name = "velocity_m_s"', 'name = "time"'))
    with pytest.raises(FmuError, match="'time' has causality 'independent', expected input"):
        FmuActuator(m, fmu_path=reference_fmu3)
    with pytest.raises(FmuError, match="not a parameter"):
        FmuActuator(MAPPING, fmu_path=reference_fmu3, parameters={"time": 1.0})


def test_fmu3_wrong_platform_binary_and_token(reference_fmu3, tmp_path):
    dst = _rewrite(reference_fmu3, tmp_path / "fmi2dir.fmu", drop=("binaries/x86_64-linux",))
    with zipfile.ZipFile(dst, "a") as z:
        z.writestr("binaries/linux64/hydraulic_cylinder.so", b"\x7fELF")
    with pytest.raises(FmuError, match=r"no binary for this platform \(binaries/x86_64-linux/.*linux64"):
        FmuActuator(MAPPING, fmu_path=dst)
    dst = _rewrite(reference_fmu3, tmp_path / "token.fmu",
                   lambda xml: xml.replace('instantiationToken="{', 'instantiationToken="{0'))
    with pytest.raises(FmuError, match="instantiate"):
        FmuActuator(MAPPING, fmu_path=dst)


@pytest.mark.parametrize("name,value", [("bore_m", -0.08), ("rod_m", 0.09)])
def test_fmu3_out_of_range_parameters_rejected(reference_fmu3, name, value):
    with pytest.raises(FmuError, match="exitInitializationMode"):
        FmuActuator(MAPPING, fmu_path=reference_fmu3, parameters={name: value})


def test_fmu3_dostep_error_reported_with_time(reference_fmu3):
    """As for FMI 2.0: |u| > 1 reaches the FMU through a scale put in after validation (which refuses it)."""
    with FmuActuator(MAPPING, fmu_path=reference_fmu3) as act:
        act._in_maps[act._in_keys.index("valve_command")] = VariableMap("valve_command", scale=0.5)
        act.step(0.4, 0.3, 0.0, 1e-3)  # FMU sees 0.8: fine
        with pytest.raises(FmuError, match=r"doStep failed at t = 0\.001 s: \[error\] invalid input .*u=1\.6"):
            act.step(0.8, 0.3, 0.0, 1e-3)  # FMU sees 1.6: fmi3Error
        act.reset()
        assert act.step(0.0, 0.3, 0.0, 1e-3).time_s == pytest.approx(1e-3)
        raw = act._fmu.doStep(act._t, 1e-3)  # the FMI 3 doStep outputs
        assert raw[:3] == (False, False, False) and raw[3] == pytest.approx(2e-3)
