"""FMU-backed actuator: any FMI 2.0 / 3.0 co-simulation FMU behind the
:class:`~hydraulics.actuator.HydraulicActuator` interface, through fmpy.

Security note: an FMU contains native code that runs inside this process.
Only run FMUs you trust.  This module validates the archive, the model
description, the platform binary and every mapped variable *before* the
binary is loaded, so a wrong or foreign FMU fails with :class:`FmuError`
instead of crashing the host.

Mapping file (TOML, see ``hydraulics/fmus/hydraulic_cylinder.toml``)::

    [fmu]
    path = "build/hydraulic_cylinder.fmu"   # optional, relative to the mapping file
    kind = "cylinder"                       # or "motor" (force is then N·m)

    [inputs]                                # FMU value = (SI − offset)/scale
    valve_command = { name = "u", scale = 0.1 }           # FMU takes ±10 V
    position      = { name = "s", unit = "mm" }
    velocity      = { name = "v", unit = "mm/s" }
    # supply_pressure = { name = "pS", unit = "bar" }     (optional)

    [outputs]                               # SI = FMU value·scale + offset
    force = { name = "F" }                  # required
    pressure_a = { name = "pA", unit = "bar" }            # optional: pressure_b, flow_a,
                                                          # flow_b, pump_pressure, pump_flow,
                                                          # pump_power, spool_position, spool_velocity
    [parameters]                            # SI value, or { value = …, unit/scale/offset }
    A_piston = 5.0e-3

    [state]                                 # optional: parameters that set the initial state
    pressure_a = "p_A0"                     # (needed for reset(state)/set_state/equilibrium)
    pressure_b = "p_B0"

    [geometry]                              # optional: for equilibrium_state()
    area_a_m2 = 5.0265e-3                   # or bore_m/rod_m; motors: displacement_m3_rad, gear_ratio
    area_b_m2 = 3.0631e-3
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import shutil
import tempfile
import tomllib
import zipfile
from dataclasses import dataclass, field
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from .actuator import DEFAULT_BACK_PRESSURE_PA, ActuatorOutput, ActuatorState, HydraulicActuator, _check_inputs

__all__ = ["FmuError", "VariableMap", "FmuMapping", "load_mapping", "validate_fmu", "FmuActuator", "UNITS",
           "reference_cylinder_parameters"]


class FmuError(RuntimeError):
    """Any problem with an FMU or its mapping (message names the problem)."""


#: FMU-side unit → SI factor (SI = value·factor).
UNITS: dict[str, float] = {
    "1": 1.0, "-": 1.0, "%": 0.01, "Pa": 1.0, "kPa": 1e3, "bar": 1e5, "MPa": 1e6, "psi": 6894.757293168,
    "m": 1.0, "cm": 1e-2, "mm": 1e-3, "m/s": 1.0, "mm/s": 1e-3, "cm/s": 1e-2, "N": 1.0, "kN": 1e3,
    "N.m": 1.0, "N·m": 1.0, "Nm": 1.0, "kN.m": 1e3, "kNm": 1e3, "m3/s": 1.0, "l/min": 1.0 / 60000.0,
    "L/min": 1.0 / 60000.0, "cm3/s": 1e-6, "W": 1.0, "kW": 1e3, "rad": 1.0, "deg": math.pi / 180.0,
    "rad/s": 1.0, "deg/s": math.pi / 180.0, "rpm": 2.0 * math.pi / 60.0, "1/s": 1.0, "s": 1.0,
    "m2": 1.0, "m3": 1.0,
}

INPUT_KEYS = ("valve_command", "position", "velocity", "supply_pressure")
REQUIRED_INPUTS = ("valve_command", "position", "velocity")
OUTPUT_KEYS = ("force", "pressure_a", "pressure_b", "flow_a", "flow_b", "pump_pressure", "pump_flow", "pump_power",
               "spool_position", "spool_velocity")
STATE_KEYS = ("pressure_a", "pressure_b", "spool_position", "spool_velocity")


@dataclass(frozen=True)
class VariableMap:
    """One mapped FMU variable: SI = fmu·scale + offset."""

    name: str
    scale: float = 1.0
    offset: float = 0.0

    def to_si(self, fmu_value: float) -> float:
        return fmu_value * self.scale + self.offset

    def to_fmu(self, si_value: float) -> float:
        return (si_value - self.offset) / self.scale


@dataclass
class FmuMapping:
    """Parsed mapping file."""

    source: str
    fmu_path: pathlib.Path | None
    kind: str
    inputs: dict[str, VariableMap]
    outputs: dict[str, VariableMap]
    parameters: dict[str, tuple[VariableMap, float]]
    state: dict[str, str] = field(default_factory=dict)
    geometry: dict[str, float] = field(default_factory=dict)


def _varmap(where: str, entry: Any) -> VariableMap:
    if isinstance(entry, str):
        return VariableMap(entry)
    if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
        raise FmuError(f"mapping {where}: expected a table with a string 'name', got {entry!r}")
    unknown = set(entry) - {"name", "scale", "offset", "unit", "value"}
    if unknown:
        raise FmuError(f"mapping {where}: unknown keys {sorted(unknown)}")
    scale = entry.get("scale", 1.0)
    if "unit" in entry:
        if entry["unit"] not in UNITS:
            raise FmuError(f"mapping {where}: unknown unit {entry['unit']!r} (known: {sorted(UNITS)})")
        if "scale" in entry:
            raise FmuError(f"mapping {where}: give either 'unit' or 'scale', not both")
        scale = UNITS[entry["unit"]]
    offset = entry.get("offset", 0.0)
    for k, v in (("scale", scale), ("offset", offset)):
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise FmuError(f"mapping {where}: {k} must be a finite number, got {v!r}")
    if scale == 0:
        raise FmuError(f"mapping {where}: scale must be non-zero")
    return VariableMap(entry["name"], float(scale), float(offset))


def load_mapping(path: str | os.PathLike) -> FmuMapping:
    """Read and structurally validate a TOML (or JSON) mapping file."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FmuError(f"mapping file not found: {path}")
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(path.read_text())
        else:
            data = tomllib.loads(path.read_text())
    except Exception as exc:  # noqa: BLE001 - report any parse error uniformly
        raise FmuError(f"cannot parse mapping file {path}: {exc}") from exc
    unknown = set(data) - {"fmu", "inputs", "outputs", "parameters", "state", "geometry"}
    if unknown:
        raise FmuError(f"mapping {path}: unknown sections {sorted(unknown)}")
    fmu_sec = data.get("fmu", {})
    fmu_path = None
    if "path" in fmu_sec:
        fmu_path = pathlib.Path(fmu_sec["path"])
        if not fmu_path.is_absolute():
            fmu_path = path.parent / fmu_path
    kind = fmu_sec.get("kind", "cylinder")
    if kind not in ("cylinder", "motor"):
        raise FmuError(f"mapping {path}: [fmu] kind must be 'cylinder' or 'motor', got {kind!r}")
    inputs = {}
    for key, entry in data.get("inputs", {}).items():
        if key not in INPUT_KEYS:
            raise FmuError(f"mapping {path}: unknown input {key!r} (known: {INPUT_KEYS})")
        inputs[key] = _varmap(f"[inputs].{key}", entry)
    for key in REQUIRED_INPUTS:
        if key not in inputs:
            raise FmuError(f"mapping {path}: required input {key!r} is not mapped")
    outputs = {}
    for key, entry in data.get("outputs", {}).items():
        if key not in OUTPUT_KEYS:
            raise FmuError(f"mapping {path}: unknown output {key!r} (known: {OUTPUT_KEYS})")
        outputs[key] = _varmap(f"[outputs].{key}", entry)
    if "force" not in outputs:
        raise FmuError(f"mapping {path}: required output 'force' is not mapped")
    params = {}
    for name, entry in data.get("parameters", {}).items():
        if isinstance(entry, dict):
            if "value" not in entry:
                raise FmuError(f"mapping {path}: parameter {name!r} table needs a 'value'")
            vm = _varmap(f"[parameters].{name}", {"name": name, **{k: v for k, v in entry.items() if k != "value"}})
            value = entry["value"]
        else:
            vm, value = VariableMap(name), entry
        if isinstance(value, bool):
            value = float(value)
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise FmuError(f"mapping {path}: parameter {name!r} must be a finite number, got {value!r}")
        params[name] = (vm, float(value))
    state = dict(data.get("state", {}))
    for key, name in state.items():
        if key not in STATE_KEYS or not isinstance(name, str):
            raise FmuError(f"mapping {path}: [state] entries must be {STATE_KEYS} = 'parameter name', got {key}")
    geometry = {k: float(v) for k, v in data.get("geometry", {}).items()}
    return FmuMapping(str(path), fmu_path, kind, inputs, outputs, params, state, geometry)


def _platform_dir(fmi_version: str) -> str:
    return "linux64" if fmi_version.startswith("2") else "x86_64-linux"


def validate_fmu(fmu_path: str | os.PathLike, mapping: FmuMapping | None = None):
    """Validate the FMU file (and the mapping against it) without loading the binary.

    Returns the fmpy ModelDescription.  Raises :class:`FmuError` for: missing file,
    not a zip, invalid modelDescription, no co-simulation interface, unsupported
    FMI version, missing Linux x86_64 binary, mapped variables missing or with
    wrong causality/type."""
    fmu_path = pathlib.Path(fmu_path)
    if not fmu_path.is_file():
        raise FmuError(f"FMU file not found: {fmu_path}")
    if not zipfile.is_zipfile(fmu_path):
        raise FmuError(f"{fmu_path} is not an FMU (not a zip archive)")
    try:
        md = read_model_description(str(fmu_path), validate=True)
    except Exception as exc:  # noqa: BLE001 - fmpy raises several types
        raise FmuError(f"{fmu_path}: invalid modelDescription.xml: {exc}") from exc
    if not (md.fmiVersion.startswith("2.") or md.fmiVersion.startswith("3.")):
        raise FmuError(f"{fmu_path}: FMI version {md.fmiVersion} is not supported (need 2.0 or 3.0)")
    if md.coSimulation is None:
        raise FmuError(f"{fmu_path}: the FMU has no co-simulation interface (model exchange only?)")
    mi = md.coSimulation.modelIdentifier
    plat = _platform_dir(md.fmiVersion)
    binary = f"binaries/{plat}/{mi}.so"
    with zipfile.ZipFile(fmu_path) as z:
        names = z.namelist()
    if binary not in names:
        present = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        raise FmuError(f"{fmu_path}: no binary for this platform ({binary}); the FMU has binaries for "
                       f"{present or 'no platform'}")
    if mapping is not None:
        _validate_mapping(md, mapping, fmu_path)
    return md


def _validate_mapping(md, mapping: FmuMapping, fmu_path) -> None:
    by_name = {v.name: v for v in md.modelVariables}
    real_types = ("Real", "Float64")

    def check(name: str, want: tuple[str, ...], role: str) -> None:
        var = by_name.get(name)
        if var is None:
            raise FmuError(f"{fmu_path}: mapped {role} variable {name!r} does not exist in the FMU")
        if var.causality not in want:
            raise FmuError(f"{fmu_path}: mapped {role} variable {name!r} has causality {var.causality!r}, "
                           f"expected {' or '.join(want)}")
        if var.type not in real_types:
            raise FmuError(f"{fmu_path}: mapped {role} variable {name!r} has type {var.type}, expected Real/Float64")

    for key, vm in mapping.inputs.items():
        check(vm.name, ("input",), f"input '{key}'")
    for key, vm in mapping.outputs.items():
        check(vm.name, ("output",), f"output '{key}'")
    for name in mapping.parameters:
        check(name, ("parameter",), "parameter")
    for key, name in mapping.state.items():
        check(name, ("parameter",), f"state '{key}'")


def reference_cylinder_parameters(cfg, supply) -> dict[str, float]:
    """FMU parameter values (SI) of the reference FMU equal to a model CylinderConfig + SupplyConfig."""
    v, fl, fr, es = cfg.valve, cfg.fluid, cfg.friction, cfg.end_stop
    return {
        "bore_m": cfg.bore_m, "rod_m": cfg.rod_m, "stroke_m": cfg.stroke_m,
        "hose_volume_a_m3": cfg.hose_volume_a_m3, "hose_volume_b_m3": cfg.hose_volume_b_m3,
        "internal_leakage_m3_s_pa": cfg.internal_leakage_m3_s_pa, "load_holding_a": float(cfg.load_holding_a),
        "load_holding_b": float(cfg.load_holding_b), "oil_bulk_modulus_pa": fl.oil_bulk_modulus_pa,
        "cylinder_bulk_modulus_pa": fl.cylinder_bulk_modulus_pa, "hose_bulk_modulus_pa": fl.hose_bulk_modulus_pa,
        "cavitation_floor_pa": fl.cavitation_floor_pa, "cavitation_transition_pa": fl.cavitation_transition_pa,
        "min_modulus_fraction": fl.min_modulus_fraction, "rated_flow_m3_s": v.rated_flow_m3_s,
        "rated_pressure_drop_pa": v.rated_pressure_drop_pa, "meter_out_factor": v.meter_out_factor,
        "deadband": v.deadband, "spool_bandwidth_hz": v.spool_bandwidth_hz, "spool_damping": v.spool_damping,
        "laminar_transition_pa": v.laminar_transition_pa, "spool_leakage_m3_s_pa": v.spool_leakage_m3_s_pa,
        "friction_coulomb_n": fr.coulomb, "friction_static_n": fr.static,
        "friction_stribeck_velocity_m_s": fr.stribeck_velocity, "friction_tanh_velocity_m_s": fr.tanh_velocity,
        "friction_viscous_n_s_m": fr.viscous, "end_stop_stiffness_n_m": es.stiffness,
        "end_stop_damping_n_s_m": es.damping, "end_stop_cushion_m": es.cushion_length,
        "system_pressure_pa": supply.system_pressure_pa, "relief_pressure_pa": supply.relief_pressure_pa,
        "margin_pressure_pa": supply.margin_pressure_pa, "pump_max_flow_m3_s": supply.max_flow_m3_s,
        "tank_pressure_pa": supply.tank_pressure_pa, "max_substep_s": cfg.max_substep_s,
        "newton_iterations": float(cfg.newton_iterations),
    }


class FmuActuator(HydraulicActuator):
    """Actuator implemented by a co-simulation FMU (FMI 2.0 via FMU2Slave, FMI 3.0 via FMU3Slave).

    Args:
        mapping: path of the TOML/JSON mapping file.
        fmu_path: the FMU (default: ``[fmu] path`` of the mapping).
        parameters: extra parameter values in SI (name → value), applied after the
            mapping's ``[parameters]``; a name must be a mapped parameter or an FMU parameter.
        initial_state: state at the first initialization (needs a ``[state]`` table).
    """

    def __init__(self, mapping: str | os.PathLike | FmuMapping, fmu_path: str | os.PathLike | None = None,
                 parameters: dict[str, float] | None = None, initial_state: ActuatorState | None = None,
                 instance_name: str = "hydraulic_actuator") -> None:
        self.mapping = mapping if isinstance(mapping, FmuMapping) else load_mapping(mapping)
        path = fmu_path if fmu_path is not None else self.mapping.fmu_path
        if path is None:
            raise FmuError("no FMU path: give fmu_path or set [fmu] path in the mapping")
        self.fmu_path = pathlib.Path(path)
        self.rotary = self.mapping.kind == "motor"
        self.model_description = md = validate_fmu(self.fmu_path, self.mapping)
        self._vr = {v.name: v.valueReference for v in md.modelVariables}
        self._params = dict(self.mapping.parameters)
        for name, value in (parameters or {}).items():
            if name in self._params:
                self._params[name] = (self._params[name][0], float(value))
            else:
                var = next((v for v in md.modelVariables if v.name == name), None)
                if var is None or var.causality != "parameter":
                    raise FmuError(f"parameter {name!r} is not a parameter of {self.fmu_path.name}")
                self._params[name] = (VariableMap(name), float(value))
            if not math.isfinite(self._params[name][1]):
                raise FmuError(f"parameter {name!r} must be finite")
        self._fmi3 = md.fmiVersion.startswith("3")
        self._unzip = tempfile.mkdtemp(prefix="hyd_fmu_")
        self._fmu = None
        try:
            extract(str(self.fmu_path), self._unzip)
            self._instantiate(instance_name)
        except FmuError:
            self.close()
            raise
        except Exception as exc:  # noqa: BLE001
            self.close()
            raise FmuError(f"{self.fmu_path.name}: cannot load/instantiate the FMU binary: {exc}") from exc
        mi = self.mapping.inputs
        self._in_keys = [k for k in INPUT_KEYS if k in mi]
        self._in_vr = [self._vr[mi[k].name] for k in self._in_keys]
        self._in_maps = [mi[k] for k in self._in_keys]
        mo = self.mapping.outputs
        self._out_keys = [k for k in OUTPUT_KEYS if k in mo]
        self._out_vr = [self._vr[mo[k].name] for k in self._out_keys]
        self._out_maps = [mo[k] for k in self._out_keys]
        self.supply_pressure_pa: float | None = None
        self._t = 0.0
        self._last: dict[str, float] = {}
        self._initialized = False
        self.reset(initial_state)

    # -- FMI plumbing ---------------------------------------------------------
    def _instantiate(self, instance_name: str) -> None:
        md = self.model_description
        mi = md.coSimulation.modelIdentifier
        if self._fmi3:
            token = getattr(md, "instantiationToken", None) or md.guid
            self._fmu = FMU3Slave(guid=token, unzipDirectory=self._unzip, modelIdentifier=mi,
                                  instanceName=instance_name)
            self._fmu.instantiate()
        else:
            self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzip, modelIdentifier=mi,
                                  instanceName=instance_name)
            self._fmu.instantiate()

    def _set(self, vrs: list[int], values: list[float]) -> None:
        if self._fmi3:
            self._fmu.setFloat64(vrs, values)
        else:
            self._fmu.setReal(vrs, values)

    def _get(self, vrs: list[int]) -> list[float]:
        return self._fmu.getFloat64(vrs) if self._fmi3 else self._fmu.getReal(vrs)

    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except Exception as exc:  # noqa: BLE001 - fmpy FMICallException and ctypes errors
            raise FmuError(f"{self.fmu_path.name}: {what} failed at t={self._t:.6g} s: {exc}") from exc

    def _initialize(self, state: ActuatorState | None) -> None:
        fmu = self._fmu
        if self._initialized:
            self._call("reset", fmu.reset)
        start = state.time_s if state is not None else 0.0
        if not self._fmi3:
            self._call("setupExperiment", fmu.setupExperiment, None, start)
        vrs, vals = [], []
        for name, (vm, value) in self._params.items():
            vrs.append(self._vr[name])
            vals.append(vm.to_fmu(value))
        if state is not None:
            if not {"pressure_a", "pressure_b"} <= set(self.mapping.state):
                raise FmuError("restoring a state needs [state] pressure_a/pressure_b parameters in the mapping")
            st_vals = {"pressure_a": state.pressure_a_pa, "pressure_b": state.pressure_b_pa,
                       "spool_position": state.spool_position, "spool_velocity": state.spool_velocity_1_s}
            for key, name in self.mapping.state.items():
                vrs.append(self._vr[name])
                vals.append(st_vals[key])
        if vrs:
            self._call("setting parameters", self._set, vrs, vals)
        if self._fmi3:
            self._call("enterInitializationMode", fmu.enterInitializationMode, None, start)
        else:
            self._call("enterInitializationMode", fmu.enterInitializationMode)
        self._call("exitInitializationMode (parameter check)", fmu.exitInitializationMode)
        self._initialized = True
        self._t = start
        self._last = self._read_outputs()

    def _read_outputs(self) -> dict[str, float]:
        raw = self._call("getReal", self._get, self._out_vr)
        out = {}
        for key, vm, val in zip(self._out_keys, self._out_maps, raw):
            si = vm.to_si(val)
            if not math.isfinite(si):
                raise FmuError(f"{self.fmu_path.name}: output '{key}' ({vm.name}) is {val!r} at t={self._t:.6g} s")
            out[key] = si
        return out

    # -- HydraulicActuator ----------------------------------------------------
    def step(self, u: float, position: float, velocity: float, dt: float) -> ActuatorOutput:
        _check_inputs(u, position, velocity, dt)
        si = {"valve_command": float(u), "position": float(position), "velocity": float(velocity),
              "supply_pressure": self.supply_pressure_pa}
        vals = []
        for key, vm in zip(self._in_keys, self._in_maps):
            if si[key] is None:
                raise FmuError("input 'supply_pressure' is mapped: set FmuActuator.supply_pressure_pa first")
            vals.append(vm.to_fmu(si[key]))
        self._call("setReal", self._set, self._in_vr, vals)
        if self._fmi3:
            res = self._call("doStep", self._fmu.doStep, self._t, dt)
            if res[1]:
                raise FmuError(f"{self.fmu_path.name}: doStep requested termination at t={self._t:.6g} s")
            if res[2]:  # instantiated with earlyReturnAllowed=False, so a partial step is an FMU error
                raise FmuError(f"{self.fmu_path.name}: doStep returned early at t={res[3]:.6g} s "
                               f"(requested t={self._t + dt:.6g} s)")
        else:
            self._call("doStep", self._fmu.doStep, self._t, dt)
        self._t += dt
        o = self._last = self._read_outputs()
        g = o.get
        return ActuatorOutput(
            force=o["force"], pressure_a_pa=g("pressure_a", math.nan), pressure_b_pa=g("pressure_b", math.nan),
            flow_a_m3_s=g("flow_a", math.nan), flow_b_m3_s=g("flow_b", math.nan),
            pump_pressure_pa=g("pump_pressure", math.nan), pump_flow_m3_s=g("pump_flow", math.nan),
            pump_power_w=g("pump_power", math.nan), friction=math.nan, end_stop=math.nan,
            spool_position=g("spool_position", math.nan), valve_opening=math.nan, flow_scale=math.nan,
            pump_energy_j=g("pump_power", math.nan) * dt, throttling_loss_j=math.nan, leakage_loss_j=math.nan,
            hydraulic_work_j=math.nan, compression_energy_j=math.nan, time_s=self._t,
            required_supply_pa=math.nan, rotary=self.rotary,
        )

    def reset(self, state: ActuatorState | None = None) -> None:
        """FMI reset + re-initialization with the mapping parameters (and ``state`` if given)."""
        if state is not None and not isinstance(state, ActuatorState):
            raise TypeError(f"state must be an ActuatorState, got {type(state).__name__}")
        self._initialize(state)

    def get_state(self) -> ActuatorState:
        o = self._last
        if "pressure_a" not in o or "pressure_b" not in o:
            raise FmuError("get_state needs outputs pressure_a and pressure_b in the mapping")
        return ActuatorState(o["pressure_a"], o["pressure_b"], o.get("spool_position", 0.0),
                             o.get("spool_velocity", 0.0), self._t)

    def set_state(self, state: ActuatorState) -> None:
        """Restore by reset + initialization from ``state`` (exact when the FMU's state
        parameters cover all its states, as for the reference FMU)."""
        self.reset(state)

    def equilibrium_state(self, load: float, position: float,
                          back_pressure_pa: float = DEFAULT_BACK_PRESSURE_PA) -> ActuatorState:
        """Same closed-valve equilibrium as the model actuators, from ``[geometry]``."""
        g = self.mapping.geometry
        if not math.isfinite(load):
            raise ValueError(f"load must be finite, got {load!r}")
        if self.rotary:
            if not {"displacement_m3_rad", "gear_ratio"} <= set(g):
                raise FmuError("equilibrium_state needs [geometry] displacement_m3_rad and gear_ratio")
            dp = load / (g["gear_ratio"] * g["displacement_m3_rad"])
            return ActuatorState(back_pressure_pa + max(dp, 0.0), back_pressure_pa + max(-dp, 0.0))
        if {"area_a_m2", "area_b_m2"} <= set(g):
            aa, ab = g["area_a_m2"], g["area_b_m2"]
        elif {"bore_m", "rod_m"} <= set(g):
            aa = math.pi / 4 * g["bore_m"] ** 2
            ab = math.pi / 4 * (g["bore_m"] ** 2 - g["rod_m"] ** 2)
        else:
            raise FmuError("equilibrium_state needs [geometry] area_a_m2/area_b_m2 or bore_m/rod_m")
        pa, pb = (load + back_pressure_pa * ab) / aa, back_pressure_pa
        if pa < back_pressure_pa:
            pa, pb = back_pressure_pa, (back_pressure_pa * aa - load) / ab
        return ActuatorState(pa, pb)

    def close(self) -> None:
        """Terminate and free the FMU instance and delete the extracted files."""
        fmu, self._fmu = getattr(self, "_fmu", None), None
        if fmu is not None:
            try:
                fmu.terminate()
            except Exception:  # noqa: BLE001
                pass
            try:
                fmu.freeInstance()
            except Exception:  # noqa: BLE001
                pass
        unzip = getattr(self, "_unzip", None)
        if unzip:
            shutil.rmtree(unzip, ignore_errors=True)
            self._unzip = None

    def __enter__(self) -> "FmuActuator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass
