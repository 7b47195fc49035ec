"""The reference circuit FMU (FMI 2.0 and 3.0) against the model circuit: build, variables and units, equality on a
scripted valve sequence, exact state restore and replay, equilibrium initialization, refusal of bad FMUs."""

from __future__ import annotations

import dataclasses
import pathlib
import zipfile

import numpy as np
import pytest

from fidelity.crane_drives import crane_model_circuit
from fidelity.spec import CRANE_SUPPLY as FORWARDER_SUPPLY
from fidelity.spec import DEFAULT_SPEC
from hydraulics._core.binding import layout
from hydraulics.fmu import FmuError
from hydraulics.fmu.circuit import FmuCircuit, circuit_variable_names
from hydraulics.fmus.build import build_circuit_fmu, circuit_fmu_filename, circuit_fmu_table, circuit_guid

DT_S = 2.0e-3  # the Exudyn coupling step


@pytest.fixture(scope="session")
def circuit_fmus(tmp_path_factory) -> dict[int, pathlib.Path]:
    """Both circuit FMUs, built once per test run (gcc)."""
    out = tmp_path_factory.mktemp("circuit_fmu")
    return {v: build_circuit_fmu(out, crane_model_circuit(DEFAULT_SPEC), fmi_version=v) for v in (2, 3)}


def _rewrite(src: pathlib.Path, dst: pathlib.Path, edit=None, rename=None) -> pathlib.Path:
    """Copy an FMU, editing its modelDescription.xml text and/or renaming archive members (prefix → prefix)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            name = item.filename
            if edit and name == "modelDescription.xml":
                data = edit(data.decode()).encode()
            if rename and name.startswith(rename[0]):
                name = rename[1] + name[len(rename[0]):]
            zout.writestr(name, data)
    return dst


def _scripted_inputs(circuit, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Valve commands (sines of different frequencies, saturating at ±1) and moving positions (sines within each
    function's range), velocities their derivatives."""
    p = circuit.core.params
    lay = layout()
    lo, hi = p[:, lay.function.index("stop_lower")], p[:, lay.function.index("stop_upper")]
    k = np.arange(circuit.n)
    u = np.clip(1.3 * np.sin(2 * np.pi * (0.5 + 0.3 * k) * t_s + k), -1.0, 1.0)
    w = 2 * np.pi * 0.4
    pos = 0.5 * (lo + hi) + 0.2 * (hi - lo) * np.sin(w * t_s + k)
    vel = 0.2 * (hi - lo) * w * np.cos(w * t_s + k)
    return u, pos, vel


def _same_states(a, b) -> bool:
    """Equal state lists, NaN equal to NaN (a predicted position before the first step is NaN)."""
    return np.array_equal(np.array([dataclasses.astuple(s) for s in a]), np.array([dataclasses.astuple(s) for s in b]),
                          equal_nan=True)


def _equal_outputs(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y), f.name
        else:
            assert x == y, f.name


def test_circuit_fmu_variables_follow_the_core_layout(circuit_fmus, tmp_path):
    from fmpy import read_model_description

    model = crane_model_circuit(DEFAULT_SPEC)
    lay = layout()
    expected = circuit_variable_names(model.names)
    for version, path in circuit_fmus.items():
        assert path.name == circuit_fmu_filename(version)
        md = read_model_description(str(path), validate=True)
        assert md.fmiVersion == f"{version}.0" and md.coSimulation.canGetAndSetFMUstate
        by_name = {v.name: v for v in md.modelVariables}
        for causality, names in expected.items():
            assert all(by_name[n].causality == causality for n in names), causality
        # every output field of the core per function, including the friction/end-stop slopes
        assert {"boom_lift.force_position_slope", "boom_lift.force_velocity_slope", "circuit.pump_power_w"} <= set(
            by_name)
        # start values: the forwarder circuit's parameter rows, reset state and supply, exactly
        for k, f in enumerate(model.names):
            row = [by_name[f"{f}.{x}"].start for x in lay.function]
            assert np.array_equal(np.array(row, dtype=float), model.core.params[k]), f
            st = [by_name[f"{f}.initial_{x}"].start for x in lay.state]
            assert np.array_equal(np.array(st, dtype=float), model.core.states[k], equal_nan=True), f
        assert float(by_name["circuit.max_flow_m3_s"].start) == FORWARDER_SUPPLY.max_flow_m3_s
        # SI units, by actuator kind
        units = {n: by_name[n].unit for n in by_name if n != "time"}
        assert all(units.values()), [n for n, u in units.items() if not u]
        assert (units["slew.area_a"], units["boom_lift.area_a"]) == ("m3/rad", "m2")
        assert (units["slew.force"], units["boom_lift.force"], units["telescope.position"]) == ("N.m", "N", "m")
        assert (units["rotator.force_velocity_slope"], units["grapple.force_position_slope"]) == ("N.m.s/rad", "N/m")
        assert units["jib_tilt.pressure_a_pa"] == units["circuit.pump_pressure_pa"] == "Pa"
        assert units["grapple.spool_leakage_a_m3_s_pa"] == "m3/(s.Pa)"
        pa = next(u for u in md.unitDefinitions if u.name == "Pa")
        assert (pa.baseUnit.kg, pa.baseUnit.m, pa.baseUnit.s) == (1, -1, -2)
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
        plat = "linux64" if version == 2 else "x86_64-linux"
        assert f"binaries/{plat}/hydraulic_circuit.so" in names
        assert {"sources/core.c", "sources/core.h", "sources/circuit_instance.h",
                "sources/circuit_variables.h"} <= names
        # idempotent: the same sources and table build nothing
        mtime = path.stat().st_mtime_ns
        assert build_circuit_fmu(path.parent, crane_model_circuit(DEFAULT_SPEC), fmi_version=version) == path
        assert path.stat().st_mtime_ns == mtime
    # the GUID follows the variable table (a changed start value is a new FMU)
    table = circuit_fmu_table(crane_model_circuit(DEFAULT_SPEC))
    changed = dataclasses.replace(table, variables=(dataclasses.replace(table.variables[0], start=2.0),)
                                  + table.variables[1:])
    assert circuit_guid(table, 2) != circuit_guid(changed, 2) and circuit_guid(table, 2) != circuit_guid(table, 3)


@pytest.mark.parametrize("version", [2, 3])
def test_circuit_fmu_equals_the_model_circuit(circuit_fmus, version):
    """Same core, same parameters, same steps: the FMU's outputs and state are bit-identical to the model circuit's
    over a 2 s valve sequence with moving positions (flow sharing, relief and cavitation floor all reached)."""
    model = crane_model_circuit(DEFAULT_SPEC)
    with FmuCircuit.from_circuit(model, circuit_fmus[version]) as fmu:
        assert fmu.names == model.names and _same_states(fmu.get_state(), model.get_state())
        scales, peak, energy_j = [], 0.0, 0.0
        for k in range(1000):
            u, pos, vel = _scripted_inputs(model, k * DT_S)
            a, b = model.step(u, pos, vel, DT_S), fmu.step(u, pos, vel, DT_S)
            _equal_outputs(a, b)
            scales.append(b.flow_scale[0])
            peak = max(peak, float(b.pressure_a_pa.max()), float(b.pressure_b_pa.max()))
            energy_j += b.pump_energy_j
        assert _same_states(fmu.get_state(), model.get_state())
        assert min(scales) < 0.9  # the pump saturated: the shared-pump flow sharing was exercised
        assert peak == FORWARDER_SUPPLY.relief_pressure_pa
        # the pump energy is the sum of the functions' shares (compensator throttling included)
        shares = b.core_outputs[:, layout().output.index("pump_energy_j")].sum()
        assert energy_j > 0.0 and b.pump_energy_j == pytest.approx(shares, rel=1e-12)
        assert b.time_s == pytest.approx(np.full(model.n, 2.0))


@pytest.mark.parametrize("version", [2, 3])
def test_state_restore_replays_bit_for_bit(circuit_fmus, version):
    model = crane_model_circuit(DEFAULT_SPEC)
    with FmuCircuit.from_circuit(model, circuit_fmus[version]) as fmu:
        for k in range(250):
            fmu.step(*_scripted_inputs(model, k * DT_S), DT_S)
        snap = fmu.get_state()
        first = [fmu.step(*_scripted_inputs(model, (250 + k) * DT_S), DT_S) for k in range(100)]
        fmu.set_state(snap)
        assert _same_states(fmu.get_state(), snap)
        for k, a in enumerate(first):
            _equal_outputs(a, fmu.step(*_scripted_inputs(model, (250 + k) * DT_S), DT_S))
        # the model circuit restored to the same snapshot plays the same steps
        model.set_state(snap)
        for k, a in enumerate(first):
            _equal_outputs(a, model.step(*_scripted_inputs(model, (250 + k) * DT_S), DT_S))


@pytest.mark.parametrize("version", [2, 3])
def test_restart_point_repeats_a_step_bit_for_bit(circuit_fmus, version):
    """The coupling's corrector: save at a communication point (FMI state, saved in place at every step), step,
    restore, step again with other inputs, restore, and the first inputs give the first step's outputs exactly;
    the model circuit from the same state agrees. An FMU without canGetAndSetFMUstate says so."""
    model = crane_model_circuit(DEFAULT_SPEC)
    with FmuCircuit.from_circuit(model, circuit_fmus[version]) as fmu:
        assert fmu.can_restart
        for k in range(200):
            fmu.save()  # every step, as the world does
            fmu.step(*_scripted_inputs(model, k * DT_S), DT_S)
        snap = fmu.get_state()
        fmu.save()
        first = fmu.step(*_scripted_inputs(model, 200 * DT_S), DT_S)
        fmu.restore()
        u, pos, vel = _scripted_inputs(model, 200 * DT_S)
        fmu.step(-u, pos, 2.0 * vel, DT_S)  # a different step from the same point
        fmu.restore()
        _equal_outputs(first, fmu.step(u, pos, vel, DT_S))
        model.set_state(snap)
        _equal_outputs(first, model.step(u, pos, vel, DT_S))


def test_equilibrium_initialization_as_the_model_circuit(circuit_fmus):
    model = crane_model_circuit(DEFAULT_SPEC)
    loads = np.array([4.0e3, 60.0e3, -20.0e3, 3.0e3, -150.0, 4.0e3])  # N·m | N at each function
    lay = layout()
    p = model.core.params
    positions = 0.5 * (p[:, lay.function.index("stop_lower")] + p[:, lay.function.index("stop_upper")])
    with FmuCircuit(circuit_fmus[2]) as fmu:  # the FMU's own start values: the forwarder circuit
        assert fmu.names == model.names and np.array_equal(fmu.parameters, model.core.params)
        states = fmu.equilibrium_states(loads, positions)
        assert _same_states(states, model.equilibrium_states(loads, positions))
        fmu.reset(states)
        model.reset(states)
        a = model.step(np.zeros(6), positions, np.zeros(6), DT_S)
        b = fmu.step(np.zeros(6), positions, np.zeros(6), DT_S)
        _equal_outputs(a, b)
        # closed valves at rest: the chambers hold the load (spool and motor leakage over one step let the slew
        # motor's torque drop by 0.9 %, the cylinders' forces by < 0.03 %)
        assert np.allclose(b.force, loads, rtol=1e-2) and np.allclose(b.force[1:4], loads[1:4], rtol=3e-4)
        fmu.reset()
        model.reset()
        assert _same_states(fmu.get_state(), model.get_state())
        with pytest.raises(ValueError, match="above the relief"):
            fmu.equilibrium_states(loads * 100.0, positions)


def test_bad_inputs_and_parameters_are_refused(circuit_fmus, capfd):
    model = crane_model_circuit(DEFAULT_SPEC)
    with FmuCircuit.from_circuit(model, circuit_fmus[3]) as fmu:
        with pytest.raises(ValueError, match=r"valve commands must be in \[-1, 1\]"):
            fmu.step(np.full(6, 2.0), np.zeros(6), np.zeros(6), DT_S)
        with pytest.raises(ValueError, match="shape"):
            fmu.step(np.zeros(5), np.zeros(6), np.zeros(6), DT_S)
    params = model.core.params.copy()
    params[1, layout().function.index("area_a")] = 0.0
    with pytest.raises(FmuError, match="exitInitializationMode"):
        FmuCircuit(circuit_fmus[2], names=model.names, parameters=params, supply=model.supply,
                   initial_states=model.get_state())
    assert "boom_lift.area_a must be > 0" in capfd.readouterr().out  # the FMU's own log line


def test_bad_fmus_are_refused_with_one_line(circuit_fmus, tmp_path):
    src = circuit_fmus[2]
    missing = _rewrite(src, tmp_path / "missing.fmu", edit=lambda x: x.replace('name="grapple.force"',
                                                                              'name="grapple.force_kn"'))
    wrong_platform = _rewrite(src, tmp_path / "win.fmu", rename=("binaries/linux64/", "binaries/win64/"))
    vr = circuit_fmu_table(crane_model_circuit(DEFAULT_SPEC)).variables
    i = next(k for k, v in enumerate(vr) if v.name == "grapple.velocity")
    causality = _rewrite(src, tmp_path / "causality.fmu", edit=lambda x: x.replace(
        f'name="grapple.velocity" valueReference="{i}" description="{vr[i].description}" causality="input" '
        'variability="continuous"', f'name="grapple.velocity" valueReference="{i}" description="{vr[i].description}" '
        'causality="parameter" variability="fixed" initial="exact"'))
    for path, text in ((missing, "'grapple.force' is missing"), (wrong_platform, "no binary for this platform"),
                       (causality, "'grapple.velocity' has causality 'parameter'")):
        with pytest.raises(FmuError, match=text) as exc:
            FmuCircuit(path)
        assert "\n" not in str(exc.value)
    with pytest.raises(FmuError, match="the FMU's functions are"):
        FmuCircuit(src, names=["slew", "boom_lift"])
    cylinder_like = _rewrite(src, tmp_path / "nocircuit.fmu", edit=lambda x: x.replace(".valve_command", ".u"))
    with pytest.raises(FmuError, match="not a circuit FMU"):
        FmuCircuit(cylinder_like)
