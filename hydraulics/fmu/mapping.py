"""Mapping files (TOML or JSON, parsed as data): which FMU variables the host exchanges, in which units.

Two formats (the full description is in :mod:`hydraulics.fmu`):

* a single-FMU mapping (``[fmu]``, ``[inputs]``, ``[outputs]``, ``[parameters]``, ``[state]``, ``[geometry]``,
  e.g. ``hydraulics/fmus/hydraulic_cylinder.toml``), read by :func:`load_mapping`;
* a machine mapping (``[functions.<name>]`` tables, e.g. ``hydraulics/fmus/reference_machine.toml``): per crane
  function its own FMU and mapping, read by :func:`load_machine_mapping`, which also takes a single-FMU file
  (that FMU on every function of its kind).

Units are read here (an unknown unit is refused); whether they match the units the FMU declares is checked
against the FMU in :mod:`hydraulics.fmu.validate`. Every number is finite; the ``[geometry]`` entries and the
``[parameters]`` the host knows by name (bores, rods, strokes, areas, displacements, volumes, pressures, ...) lie in
their physical range (:data:`VALUE_RANGES`; a rod thinner than its bore), checked here, before any FMU is opened.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import tomllib
from dataclasses import dataclass, field, replace
from typing import Any

from ..crane_functions import FUNCTION_KINDS, FUNCTIONS
from ..units import DIMENSIONLESS, Dimension, UnitError, parse_unit
from .errors import FmuError

__all__ = ["INPUT_KEYS", "REQUIRED_INPUTS", "OUTPUT_KEYS", "STATE_KEYS", "GEOMETRY_KEYS", "FUNCTIONS",
           "FUNCTION_KINDS", "SIZINGS", "ValueRange", "VALUE_RANGES", "VariableMap", "FmuMapping", "MachineMapping",
           "expected_dimension", "load_mapping", "load_machine_mapping"]

INPUT_KEYS = ("valve_command", "position", "velocity", "supply_pressure")
REQUIRED_INPUTS = ("valve_command", "position", "velocity")
OUTPUT_KEYS = ("force", "pressure_a", "pressure_b", "flow_a", "flow_b", "pump_pressure", "pump_flow", "pump_power",
               "spool_position", "spool_velocity", "supply_flow", "supply_pressure", "predicted_position")
#: ``predicted_position``: the actuator coordinate the FMU's last step assumed at its end (NaN: none), for FMUs that
#: correct their chambers by the difference to the next start position (the reference cylinder FMU); as an output it
#: is read by ``get_state``, as a state entry it is set by ``reset(state)``
STATE_KEYS = ("pressure_a", "pressure_b", "spool_position", "spool_velocity", "predicted_position")
GEOMETRY_KEYS = ("area_a_m2", "area_b_m2", "bore_m", "rod_m", "displacement_m3_rad", "gear_ratio")


@dataclass(frozen=True)
class ValueRange:
    """The allowed range of a ``[geometry]`` or ``[parameters]`` value (SI): ``low`` < / <= value < / <= ``high``."""

    what: str
    low: float = 0.0
    high: float = math.inf
    low_open: bool = True
    high_open: bool = True

    def __contains__(self, value: float) -> bool:
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return math.isfinite(value) and above and below

    def __str__(self) -> str:
        if self.high == math.inf:
            return f"a finite number {'>' if self.low_open else '>='} {self.low:g}"
        return f"in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}{')' if self.high_open else ']'}"


_POSITIVE_M = ValueRange("a length, m")
_POSITIVE_M3 = ValueRange("a volume, m³")
_POSITIVE_PA = ValueRange("a pressure, Pa")
_MODULUS = ValueRange("a bulk modulus, Pa")
_SWITCH = ValueRange("a switch, 0 or 1", 0.0, 1.0, low_open=False, high_open=False)
#: The physical range of every ``[geometry]`` key and of the ``[parameters]`` the host knows by name (the reference
#: cylinder FMU's names, :func:`hydraulics.fmu.reference_cylinder_parameters`, and the common motor/valve ones);
#: other parameter names need only be finite. ``rod_m`` must also be below ``bore_m`` and ``area_b_m2`` at most
#: ``area_a_m2`` where both are given in the same table; ``relief_pressure_pa`` at least ``system_pressure_pa``
#: and ``cavitation_transition_pa`` above ``cavitation_floor_pa`` in ``[parameters]``.
VALUE_RANGES: dict[str, ValueRange] = {
    "bore_m": ValueRange("the bore, m"),
    "rod_m": ValueRange("the rod diameter, m", low_open=False),
    "stroke_m": ValueRange("the stroke, m"),
    "area_a_m2": ValueRange("the piston area, m²"),
    "area_b_m2": ValueRange("the rod-side area, m²"),
    "displacement_m3_rad": ValueRange("the displacement, m³/rad"),
    "gear_ratio": ValueRange("the gear ratio"),
    "hose_volume_a_m3": _POSITIVE_M3, "hose_volume_b_m3": _POSITIVE_M3, "dead_volume_m3": _POSITIVE_M3,
    "motor_volume_m3": _POSITIVE_M3,
    "internal_leakage_m3_s_pa": ValueRange("a leakage coefficient, m³/(s·Pa)", low_open=False),
    "load_holding_a": _SWITCH, "load_holding_b": _SWITCH,
    "oil_bulk_modulus_pa": _MODULUS, "cylinder_bulk_modulus_pa": _MODULUS, "hose_bulk_modulus_pa": _MODULUS,
    "cavitation_floor_pa": _POSITIVE_PA, "cavitation_transition_pa": _POSITIVE_PA,
    "min_modulus_fraction": ValueRange("a fraction", 0.0, 1.0, high_open=False),
    "rated_flow_m3_s": ValueRange("a flow, m³/s"), "rated_pressure_drop_pa": _POSITIVE_PA,
    "meter_out_factor": ValueRange("a flow ratio"), "deadband": ValueRange("a valve opening", 0.0, 1.0, low_open=False),
    "spool_bandwidth_hz": ValueRange("a frequency, Hz"), "spool_damping": ValueRange("a damping ratio"),
    "spool_time_constant_s": ValueRange("a time constant, s"), "laminar_transition_pa": _POSITIVE_PA,
    "spool_leakage_m3_s_pa": ValueRange("a leakage coefficient, m³/(s·Pa)", low_open=False),
    "friction_coulomb_n": ValueRange("a friction force, N", low_open=False),
    "friction_static_n": ValueRange("a friction force, N", low_open=False),
    "friction_stribeck_velocity_m_s": ValueRange("a velocity, m/s"),
    "friction_tanh_velocity_m_s": ValueRange("a velocity, m/s"),
    "friction_viscous_n_s_m": ValueRange("a damping coefficient, N·s/m", low_open=False),
    "end_stop_stiffness_n_m": ValueRange("a stiffness, N/m"),
    "end_stop_damping_n_s_m": ValueRange("a damping coefficient, N·s/m", low_open=False),
    "end_stop_cushion_m": _POSITIVE_M,
    "system_pressure_pa": _POSITIVE_PA, "relief_pressure_pa": _POSITIVE_PA, "margin_pressure_pa": _POSITIVE_PA,
    "tank_pressure_pa": _POSITIVE_PA, "supply_pressure_pa": _POSITIVE_PA,
    "pump_max_flow_m3_s": ValueRange("a flow, m³/s"),
    "max_substep_s": ValueRange("a time step, s"),
    "newton_iterations": ValueRange("an iteration count", 1.0, 20.0, low_open=False, high_open=False),
}
#: (smaller, larger, strict): in one table, ``smaller`` must lie below (``strict``) or at most at ``larger``
_ORDERED = (("rod_m", "bore_m", True), ("area_b_m2", "area_a_m2", False),
            ("system_pressure_pa", "relief_pressure_pa", False),
            ("cavitation_floor_pa", "cavitation_transition_pa", True))

#: "mapping": the FMU's parameters are the mapping's; "host": the host also sets the function's sizing under the
#: reference FMU's parameter names (:func:`hydraulics.fmu.reference_cylinder_parameters`).
SIZINGS = ("mapping", "host")

_SINGLE_SECTIONS = ("fmu", "inputs", "outputs", "parameters", "state", "geometry")
_FUNCTION_KEYS = ("fmu", "kind", "sizing", "mapping", "inputs", "outputs", "parameters", "state", "geometry")
_ENTRY_KEYS = ("name", "unit", "scale", "offset")

# SI dimensions the host exchanges (kg m s A K mol cd rad)
_PA, _FLOW, _W = (1, -1, -2, 0, 0, 0, 0, 0), (0, 3, -1, 0, 0, 0, 0, 0), (1, 2, -3, 0, 0, 0, 0, 0)
_RATE = (0, 0, -1, 0, 0, 0, 0, 0)
_LINEAR = {"position": (0, 1, 0, 0, 0, 0, 0, 0), "predicted_position": (0, 1, 0, 0, 0, 0, 0, 0),
           "velocity": (0, 1, -1, 0, 0, 0, 0, 0), "force": (1, 1, -2, 0, 0, 0, 0, 0)}
_ROTARY = {"position": (0, 0, 0, 0, 0, 0, 0, 1), "predicted_position": (0, 0, 0, 0, 0, 0, 0, 1),
           "velocity": (0, 0, -1, 0, 0, 0, 0, 1), "force": (1, 2, -2, 0, 0, 0, 0, 0)}
_COMMON = {"valve_command": DIMENSIONLESS, "supply_pressure": _PA, "pressure_a": _PA, "pressure_b": _PA,
           "pump_pressure": _PA, "flow_a": _FLOW, "flow_b": _FLOW, "pump_flow": _FLOW, "supply_flow": _FLOW,
           "pump_power": _W, "spool_position": DIMENSIONLESS, "spool_velocity": _RATE}


def expected_dimension(key: str, kind: str) -> Dimension:
    """SI dimension of an input/output/state entry: position (and predicted_position) m | rad, velocity m/s | rad/s,
    force N | N·m, ..."""
    if key in _LINEAR:
        return (_ROTARY if kind == "motor" else _LINEAR)[key]
    return _COMMON[key]


@dataclass(frozen=True)
class VariableMap:
    """One mapped FMU variable: SI = FMU value·scale + offset.

    ``unit`` is the mapping's unit word (None: SI, or the explicit ``scale``/``offset`` when ``scale_given``)."""

    name: str
    scale: float = 1.0
    offset: float = 0.0
    unit: str | None = None
    scale_given: bool = False

    def to_si(self, fmu_value: float) -> float:
        return fmu_value * self.scale + self.offset

    def to_fmu(self, si_value: float) -> float:
        return (si_value - self.offset) / self.scale


@dataclass
class FmuMapping:
    """One FMU's mapping (a single-FMU file, or one function of a machine mapping).

    ``parameters``: host name → (FMU variable, SI value); ``state``: ActuatorState field → the FMU parameter or
    start value that sets it at initialisation; ``where``: the entries' prefix in messages (``functions.boom_lift.``
    for a machine mapping's function)."""

    source: str
    fmu_path: pathlib.Path | None
    kind: str
    inputs: dict[str, VariableMap]
    outputs: dict[str, VariableMap]
    parameters: dict[str, tuple[VariableMap, float]]
    state: dict[str, VariableMap] = field(default_factory=dict)
    geometry: dict[str, float] = field(default_factory=dict)
    function: str | None = None
    sizing: str = "mapping"
    where: str = ""

    @property
    def label(self) -> str:
        """How messages name this FMU: ``boom_lift FMU 'lift.fmu'`` (or ``FMU 'lift.fmu'``)."""
        file = self.fmu_path.name if self.fmu_path is not None else "?"
        return f"{self.function} FMU {file!r}" if self.function else f"FMU {file!r}"


@dataclass
class MachineMapping:
    """A machine's FMU use: the mapping of each crane function an FMU drives (functions not named stay on the model).

    ``single_file``: read from a single-FMU mapping (that FMU on every function of its kind, host sizing)."""

    source: str
    functions: dict[str, FmuMapping]
    single_file: bool = False

    def __iter__(self):
        return iter(self.functions.items())


def _fail(src: str, message: str) -> FmuError:
    return FmuError(f"mapping {src}: {message}")


def _read(path: pathlib.Path) -> dict:
    if not path.is_file():
        raise FmuError(f"mapping file not found: {path}")
    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (OSError, ValueError) as exc:  # tomllib.TOMLDecodeError and json.JSONDecodeError are ValueErrors
        raise FmuError(f"cannot parse mapping file {path}: {' '.join(str(exc).split())}") from exc
    if not isinstance(data, dict):
        raise FmuError(f"mapping {path}: expected a table at the top level")
    return data


def _table(src: str, where: str, value: Any) -> dict:
    if not isinstance(value, dict):
        raise _fail(src, f"{where} must be a table, got {value!r}")
    return value


def _number(src: str, where: str, value: Any) -> float:
    if isinstance(value, bool):
        value = float(value)
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(src, f"{where} must be a finite number, got {value!r}")
    return float(value)


def _value(src: str, where: str, key: str, value: Any) -> float:
    """A ``[geometry]`` or ``[parameters]`` value (SI): finite, and in :data:`VALUE_RANGES` where ``key`` is there."""
    allowed = VALUE_RANGES.get(key)
    if allowed is None:
        return _number(src, where, value)
    number = float(value) if isinstance(value, (bool, int, float)) else None
    if number is None or number not in allowed:
        raise _fail(src, f"{where} ({allowed.what}) must be {allowed}, got {value!r}")
    return number


def _ordered(src: str, where: dict[str, str], values: dict[str, float]) -> None:
    """Refuse a rod not thinner than its bore, a rod-side area above the piston area, a relief pressure below the
    system pressure, a cavitation transition not above its floor (:data:`_ORDERED`), where both are in one table."""
    for smaller, larger, strict in _ORDERED:
        if smaller in values and larger in values:
            low, high = values[smaller], values[larger]
            if low > high or (strict and low == high):
                allowed = VALUE_RANGES[smaller]
                bound = ValueRange(allowed.what, allowed.low, high, allowed.low_open, strict)
                relation = "below" if strict else "at most"
                raise _fail(src, f"{where[smaller]} ({allowed.what}) must be {bound} ({relation} {where[larger]} = "
                                 f"{high!r}), got {low!r}")


def _varmap(src: str, where: str, entry: Any, name: str | None = None) -> VariableMap:
    """``"fmu_name"`` or ``{ name = …, unit = … | scale = …, offset = … }`` (``name`` given: parameters)."""
    if isinstance(entry, str) and name is None:
        return VariableMap(entry)
    if not isinstance(entry, dict):
        raise _fail(src, f"{where}: expected a string or a table with 'name', got {entry!r}")
    unknown = sorted(set(entry) - set(_ENTRY_KEYS))
    if unknown:
        raise _fail(src, f"{where}: unknown keys {unknown} (known: {', '.join(_ENTRY_KEYS)})")
    name = entry.get("name", name)
    if not isinstance(name, str) or not name:
        raise _fail(src, f"{where}: expected a string 'name', got {entry.get('name')!r}")
    if "unit" in entry:
        if "scale" in entry or "offset" in entry:
            raise _fail(src, f"{where}: give either 'unit' or 'scale'/'offset', not both")
        try:
            unit = parse_unit(entry["unit"])
        except UnitError as exc:
            raise _fail(src, f"{where}: {exc}") from None
        return VariableMap(name, unit.factor, unit.offset, unit=entry["unit"])
    if "scale" not in entry and "offset" not in entry:
        return VariableMap(name)
    scale = _number(src, f"{where}.scale", entry.get("scale", 1.0))
    offset = _number(src, f"{where}.offset", entry.get("offset", 0.0))
    if scale == 0.0:
        raise _fail(src, f"{where}: scale must be non-zero")
    return VariableMap(name, scale, offset, scale_given=True)


def _sections(src: str, where: str, data: dict, kind: str):
    """inputs, outputs, parameters, state, geometry of one FMU."""
    inputs, outputs, params, state, geometry = {}, {}, {}, {}, {}
    for key, entry in _table(src, f"{where}inputs", data.get("inputs", {})).items():
        if key not in INPUT_KEYS:
            raise _fail(src, f"unknown input {where}inputs.{key} (known: {', '.join(INPUT_KEYS)})")
        inputs[key] = _varmap(src, f"{where}inputs.{key}", entry)
    missing = [k for k in REQUIRED_INPUTS if k not in inputs]
    if missing:
        raise _fail(src, f"{where}inputs: required {', '.join(missing)} not mapped (required: "
                         f"{', '.join(REQUIRED_INPUTS)})")
    for key, entry in _table(src, f"{where}outputs", data.get("outputs", {})).items():
        if key not in OUTPUT_KEYS:
            raise _fail(src, f"unknown output {where}outputs.{key} (known: {', '.join(OUTPUT_KEYS)})")
        outputs[key] = _varmap(src, f"{where}outputs.{key}", entry)
    if "force" not in outputs:
        raise _fail(src, f"{where}outputs: required output 'force' is not mapped")
    param_at: dict[str, str] = {}
    for key, entry in _table(src, f"{where}parameters", data.get("parameters", {})).items():
        at = f"{where}parameters.{key}"
        if isinstance(entry, dict):
            if "value" not in entry:
                raise _fail(src, f"{at}: a parameter table needs a 'value' (SI)")
            vm = _varmap(src, at, {k: v for k, v in entry.items() if k != "value"}, name=key)
            at, raw = f"{at}.value", entry["value"]
        else:
            vm, raw = VariableMap(key), entry
        params[key] = (vm, _value(src, at, key, raw))
        param_at[key] = at
    _ordered(src, param_at, {k: v for k, (_, v) in params.items()})
    for key, entry in _table(src, f"{where}state", data.get("state", {})).items():
        if key not in STATE_KEYS:
            raise _fail(src, f"unknown state entry {where}state.{key} (known: {', '.join(STATE_KEYS)})")
        state[key] = _varmap(src, f"{where}state.{key}", entry)
    if state and not {"pressure_a", "pressure_b"} <= set(state):
        raise _fail(src, f"{where}state: needs both pressure_a and pressure_b")
    for key, value in _table(src, f"{where}geometry", data.get("geometry", {})).items():
        if key not in GEOMETRY_KEYS:
            raise _fail(src, f"unknown geometry entry {where}geometry.{key} (known: {', '.join(GEOMETRY_KEYS)})")
        geometry[key] = _value(src, f"{where}geometry.{key}", key, value)
    _ordered(src, {k: f"{where}geometry.{k}" for k in geometry}, geometry)
    return inputs, outputs, params, state, geometry


def _kind(src: str, where: str, kind: Any) -> str:
    if kind not in ("cylinder", "motor"):
        raise _fail(src, f"{where}kind must be 'cylinder' or 'motor', got {kind!r}")
    return kind


def _resolve(base: pathlib.Path, value: Any, src: str, where: str) -> pathlib.Path:
    if not isinstance(value, str) or not value:
        raise _fail(src, f"{where} must be a file path (string), got {value!r}")
    p = pathlib.Path(value)
    return p if p.is_absolute() else base.parent / p


def _single(path: pathlib.Path, data: dict) -> FmuMapping:
    src = str(path)
    unknown = sorted(set(data) - set(_SINGLE_SECTIONS))
    if unknown:
        raise _fail(src, f"unknown sections {unknown} (known: {', '.join(_SINGLE_SECTIONS)}; a machine mapping "
                         "has [functions.<name>] tables)")
    fmu_sec = _table(src, "[fmu]", data.get("fmu", {}))
    bad = sorted(set(fmu_sec) - {"path", "kind"})
    if bad:
        raise _fail(src, f"unknown keys {bad} in [fmu] (known: path, kind)")
    fmu_path = _resolve(path, fmu_sec["path"], src, "[fmu] path") if "path" in fmu_sec else None
    kind = _kind(src, "[fmu] ", fmu_sec.get("kind", "cylinder"))
    return FmuMapping(src, fmu_path, kind, *_sections(src, "", data, kind))


def load_mapping(path: str | os.PathLike) -> FmuMapping:
    """Read and structurally check a single-FMU mapping file (TOML, or JSON by suffix)."""
    path = pathlib.Path(path)
    return _single(path, _read(path))


def _function(path: pathlib.Path, name: str, table: dict) -> FmuMapping:
    src, where = str(path), f"functions.{name}."
    unknown = sorted(set(table) - set(_FUNCTION_KEYS))
    if unknown:
        raise _fail(src, f"unknown keys {[where + k for k in unknown]} (known: {', '.join(_FUNCTION_KEYS)})")
    merged: dict[str, Any] = {}
    fmu_path = kind = None
    if "mapping" in table:  # a single-FMU mapping file as the base, the table's entries on top
        base = load_mapping(_resolve(path, table["mapping"], src, f"{where}mapping"))
        fmu_path, kind = base.fmu_path, base.kind
        base_data = _read(pathlib.Path(base.source))
        merged = {k: dict(base_data.get(k, {})) for k in ("inputs", "outputs", "parameters", "state", "geometry")}
    for section in ("inputs", "outputs", "parameters", "state", "geometry"):
        merged.setdefault(section, {}).update(_table(src, where + section, table.get(section, {})))
    if "fmu" in table:
        fmu_path = _resolve(path, table["fmu"], src, f"{where}fmu")
    if fmu_path is None:
        raise _fail(src, f"{where}fmu: no FMU for {name} (give fmu = \"path/to/model.fmu\", relative to this file)")
    crane_kind = FUNCTION_KINDS[name]
    kind = _kind(src, where, table.get("kind", kind or crane_kind))
    if kind != crane_kind:
        raise _fail(src, f"{where}kind is {kind!r}, but {name} is a {crane_kind} function on this crane")
    sizing = table.get("sizing", "mapping")
    if sizing not in SIZINGS:
        raise _fail(src, f"{where}sizing must be one of {', '.join(SIZINGS)}, got {sizing!r}")
    if sizing == "host" and kind != "cylinder":
        raise _fail(src, f"{where}sizing = \"host\" sets the reference cylinder FMU's parameters; a motor FMU takes "
                         "its parameters from the mapping")
    return FmuMapping(src, fmu_path, kind, *_sections(src, where, merged, kind), function=name, sizing=sizing,
                      where=where)


def load_machine_mapping(path: str | os.PathLike) -> MachineMapping:
    """Read a machine mapping (``[functions.<name>]`` tables) or a single-FMU mapping file.

    A single-FMU file means that FMU on every function of its kind (cylinder: boom_lift, jib_tilt, telescope,
    grapple; motor: slew, rotator), with the host's sizing (as the crane has always used it). Unknown function names
    and keys are refused with one line listing the known ones."""
    path = pathlib.Path(path)
    data = _read(path)
    src = str(path)
    if "functions" not in data:
        if not set(data) & {"fmu", "inputs", "outputs"}:
            raise _fail(src, f"neither [functions.<name>] tables (functions: {', '.join(FUNCTIONS)}) nor the "
                             "[fmu]/[inputs]/[outputs] of a single-FMU mapping")
        one = _single(path, data)
        names = [n for n, k in FUNCTION_KINDS.items() if k == one.kind]
        return MachineMapping(src, {n: replace(one, function=n, sizing="host" if one.kind == "cylinder" else
                                               "mapping", where="") for n in names}, single_file=True)
    unknown = sorted(set(data) - {"functions", "machine"})
    if unknown:
        raise _fail(src, f"unknown sections {unknown} (known: functions, machine)")
    bad_keys = sorted(set(_table(src, "[machine]", data.get("machine", {}))) - {"name", "description"})
    if bad_keys:
        raise _fail(src, f"unknown keys {bad_keys} in [machine] (known: name, description)")
    functions = _table(src, "[functions]", data["functions"])
    bad = [n for n in functions if n not in FUNCTION_KINDS]
    if bad:
        raise _fail(src, f"unknown function {bad[0]!r} (known: {', '.join(FUNCTIONS)})")
    if not functions:
        raise _fail(src, f"[functions] names no function (known: {', '.join(FUNCTIONS)})")
    mapped = {n: _function(path, n, _table(src, f"functions.{n}", functions[n])) for n in FUNCTIONS if n in functions}
    return MachineMapping(src, mapped)
