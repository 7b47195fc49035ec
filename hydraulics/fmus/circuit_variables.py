"""Variable table of the reference circuit FMU, generated from the hydraulic core's layout.

One job: turn the core's table layouts (``hc_layout()`` through :func:`hydraulics._core.binding.layout`) and a
circuit's parameter rows into the FMU's variables, their units, the ``modelDescription.xml`` (FMI 2.0 / 3.0) and
the C header ``circuit_variables.h`` that ``hydraulic_circuit/circuit_instance.h`` compiles against. No field name
of the core is listed here: a field added to ``core.h`` becomes an FMU variable at the next build.

Value references (= positions in the table), per function ``k`` (block of ``BLOCK`` variables, in this order):

* ``<f>.<field>`` for every ``HC_FUNCTION_FIELDS`` field (parameters, start = the circuit's parameter row),
* ``<f>.initial_<field>`` for every ``HC_STATE_FIELDS`` field (parameters: the state set at initialization; NaN
  where the core's state means "none", as for ``predicted_position``),
* ``<f>.valve_command``, ``<f>.position``, ``<f>.velocity`` (inputs, the arguments of ``hc_circuit_step``),
* ``<f>.<field>`` for every ``HC_OUTPUT_FIELDS`` field (outputs of the last step),
* ``<f>.state_<field>`` for every ``HC_STATE_FIELDS`` field (outputs: the state after the last step),

then the circuit: ``circuit.<field>`` for the ``HcCircuit`` scalars (tank, relief, margin pressure, pump maximum
flow; parameters) and ``circuit.<field>`` for every ``HC_TOTAL_FIELDS`` field (outputs). FMI 3.0 adds the
independent variable ``time`` after the table.

Units (SI, declared in ``UnitDefinitions``): from the field name's unit suffix (``_pa``, ``_m3_s``, ``_j``, …) or,
for the fields whose unit depends on the actuator (N or N·m, m or rad, …), from :data:`UNSUFFIXED_QUANTITIES` and
whether the function is rotary. A field with neither gets no unit, and the build warns naming it
(:class:`MissingUnitWarning`: give it a suffix or an entry).
"""

from __future__ import annotations

import html
import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._core.binding import HcCircuit, Layout

__all__ = ["INPUTS", "UNSUFFIXED_QUANTITIES", "UNITS", "CircuitVariable", "MissingUnitWarning", "CircuitTable",
           "field_unit", "circuit_table", "model_description_xml", "variables_header"]

#: the inputs of one function, in the order of ``hc_circuit_step``'s arguments
INPUTS = ("valve_command", "position", "velocity")
#: the circuit's scalar parameters: the fields of the core's ``HcCircuit`` besides the function count and table
CIRCUIT_FIELDS = tuple(name for name, _ in HcCircuit._fields_ if name not in ("n", "functions"))
CIRCUIT_PREFIX = "circuit"

#: unit suffixes of field names (longest first) → unit
_SUFFIX_UNITS = (("_m3_s_pa", "m3/(s.Pa)"), ("_m3_s", "m3/s"), ("_rad_s", "rad/s"), ("_1_s", "1/s"), ("_m3", "m3"),
                 ("_pa", "Pa"), ("_s", "s"), ("_j", "J"), ("_w", "W"))
#: quantity → (unit for a cylinder function, unit for a rotary function); the actuator coordinate is the stroke (m)
#: or the joint angle (rad), forces are N or N·m at the joint
_QUANTITY_UNITS = {
    "dimensionless": ("1", "1"), "force": ("N", "N.m"), "coordinate": ("m", "rad"), "speed": ("m/s", "rad/s"),
    "stiffness": ("N/m", "N.m/rad"), "damping": ("N.s/m", "N.m.s/rad"), "displacement": ("m2", "m3/rad"),
    "orifice": ("m3/(s.Pa0.5)", "m3/(s.Pa0.5)"),
}
#: the quantity of every core field and input whose name carries no unit suffix
UNSUFFIXED_QUANTITIES = {
    "rotary": "dimensionless", "gear_ratio": "dimensionless", "min_modulus_fraction": "dimensionless",
    "deadband": "dimensionless", "spool_damping": "dimensionless", "motor_loss_fraction": "dimensionless",
    "newton_iterations": "dimensionless", "spool_position": "dimensionless", "valve_opening": "dimensionless",
    "flow_scale": "dimensionless", "valve_command": "dimensionless",
    "area_a": "displacement", "area_b": "displacement", "body_volume_a_slope": "displacement",
    "body_volume_b_slope": "displacement",
    "meter_in_coefficient": "orifice", "meter_out_coefficient": "orifice",
    "force": "force", "friction": "force", "end_stop": "force", "friction_coulomb": "force",
    "friction_static": "force",
    "position": "coordinate", "stop_lower": "coordinate", "stop_upper": "coordinate",
    "stop_cushion_length": "coordinate", "predicted_position": "coordinate",
    "velocity": "speed", "friction_stribeck_velocity": "speed", "friction_tanh_velocity": "speed",
    "stop_stiffness": "stiffness", "force_position_slope": "stiffness",
    "friction_viscous": "damping", "stop_damping": "damping", "force_velocity_slope": "damping",
}
#: unit → SI base-unit exponents (kg, m, s, rad); None: not a product of integer powers (no BaseUnit element)
UNITS: dict[str, dict[str, int] | None] = {
    "1": {}, "Pa": {"kg": 1, "m": -1, "s": -2}, "m": {"m": 1}, "m2": {"m": 2}, "m3": {"m": 3}, "s": {"s": 1},
    "1/s": {"s": -1}, "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "m/s": {"m": 1, "s": -1},
    "m3/s": {"m": 3, "s": -1}, "m3/(s.Pa)": {"kg": -1, "m": 4, "s": 1}, "m3/rad": {"m": 3, "rad": -1},
    "N": {"kg": 1, "m": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2}, "N/m": {"kg": 1, "s": -2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1}, "N.s/m": {"kg": 1, "s": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1}, "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3}, "m3/(s.Pa0.5)": None,
}

_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


class MissingUnitWarning(UserWarning):
    """Core fields whose unit cannot be derived (no unit suffix and not in :data:`UNSUFFIXED_QUANTITIES`)."""


def field_unit(field: str, rotary: bool) -> str | None:
    """SI unit of a core field or input of a cylinder (``rotary=False``) or rotary function; None: not derivable."""
    quantity = UNSUFFIXED_QUANTITIES.get(field)
    if quantity is not None:
        return _QUANTITY_UNITS[quantity][int(rotary)]
    for suffix, unit in _SUFFIX_UNITS:
        if field.endswith(suffix):
            return unit
    return None


@dataclass(frozen=True)
class CircuitVariable:
    """One FMU variable; its value reference is its position in :attr:`CircuitTable.variables`."""

    name: str
    causality: str  # "parameter" | "input" | "output"
    start: float | None  # None for outputs
    unit: str | None  # None: not derivable from the field name (declared without a unit)
    description: str


@dataclass(frozen=True)
class CircuitTable:
    """The FMU's variables and the block layout the C header describes."""

    names: tuple[str, ...]  # function names
    layout: Layout
    variables: tuple[CircuitVariable, ...]

    @property
    def block(self) -> int:
        """Variables per function."""
        lay = self.layout
        return len(lay.function) + 2 * len(lay.state) + len(INPUTS) + len(lay.output)

    @property
    def circuit_base(self) -> int:
        """Value reference of the first circuit variable."""
        return len(self.names) * self.block


def _value(x: float, name: str, nan_ok: bool = False) -> float:
    x = float(x)
    if math.isnan(x) and not nan_ok:
        raise ValueError(f"start value of {name} is NaN")
    return x


def circuit_table(layout: Layout, names: Sequence[str], parameters: np.ndarray, states: np.ndarray,
                  circuit: dict[str, float]) -> CircuitTable:
    """The variable table of a circuit of ``names`` (function names, lower-case identifiers) with start values:
    ``parameters`` (n, len(layout.function)) core parameter rows, ``states`` (n, len(layout.state)) initial state
    blocks, ``circuit`` the :data:`CIRCUIT_FIELDS` values (SI)."""
    names = tuple(names)
    n = len(names)
    if n < 1 or len(set(names)) != n or any(not _NAME.match(f) or f == CIRCUIT_PREFIX for f in names):
        raise ValueError(f"function names must be distinct lower-case identifiers other than {CIRCUIT_PREFIX!r}, "
                         f"got {names}")
    parameters, states = np.asarray(parameters, dtype=float), np.asarray(states, dtype=float)
    if parameters.shape != (n, len(layout.function)) or states.shape != (n, len(layout.state)):
        raise ValueError(f"need ({n}, {len(layout.function)}) parameters and ({n}, {len(layout.state)}) states, got "
                         f"{parameters.shape} and {states.shape}")
    if set(circuit) != set(CIRCUIT_FIELDS):
        raise ValueError(f"circuit values must be exactly {CIRCUIT_FIELDS}, got {sorted(circuit)}")
    i_rotary = layout.function.index("rotary")
    rows: list[CircuitVariable] = []
    for k, f in enumerate(names):
        rot = bool(parameters[k, i_rotary])
        kind = "motor" if rot else "cylinder"
        for j, field in enumerate(layout.function):
            rows.append(CircuitVariable(f"{f}.{field}", "parameter", _value(parameters[k, j], f"{f}.{field}"),
                                        field_unit(field, rot), f"{f} ({kind}): core parameter {field}"))
        for j, field in enumerate(layout.state):
            rows.append(CircuitVariable(f"{f}.initial_{field}", "parameter", _value(states[k, j], field, True),
                                        field_unit(field, rot), f"{f}: state {field} set at initialization"))
        for field, desc in zip(INPUTS, ("valve command u in [-1, 1]; > 0 opens P->A",
                                        "joint coordinate at the start of the step (cylinder stroke | joint angle)",
                                        "joint coordinate rate, held over the step")):
            rows.append(CircuitVariable(f"{f}.{field}", "input", 0.0, field_unit(field, rot), f"{f}: {desc}"))
        for field in layout.output:
            rows.append(CircuitVariable(f"{f}.{field}", "output", None, field_unit(field, rot),
                                        f"{f}: output {field} of the last step"))
        for field in layout.state:
            rows.append(CircuitVariable(f"{f}.state_{field}", "output", None, field_unit(field, rot),
                                        f"{f}: state {field} after the last step"))
    for field in CIRCUIT_FIELDS:
        rows.append(CircuitVariable(f"{CIRCUIT_PREFIX}.{field}", "parameter", _value(circuit[field], field),
                                    field_unit(field, False), f"circuit parameter {field}"))
    for field in layout.total:
        rows.append(CircuitVariable(f"{CIRCUIT_PREFIX}.{field}", "output", None, field_unit(field, False),
                                    f"circuit total {field} of the last step"))
    unknown = sorted({v.name.split(".", 1)[1] for v in rows if v.unit is None})
    if unknown:
        warnings.warn(f"hydraulic core fields without a derivable unit (declared without one): {unknown}; give each "
                      "a unit suffix (_pa, _m3_s, ...) or an entry in hydraulics.fmus.circuit_variables."
                      "UNSUFFIXED_QUANTITIES", MissingUnitWarning, stacklevel=2)
    return CircuitTable(names, layout, tuple(rows))


# ---------------------------------------------------------------------------------------------------- output text

def _xml_float(x: float) -> str:
    return "NaN" if math.isnan(x) else "INF" if x == math.inf else "-INF" if x == -math.inf else repr(float(x))


def _c_float(x: float) -> str:
    return "NAN" if math.isnan(x) else "INFINITY" if x == math.inf else "-INFINITY" if x == -math.inf else repr(
        float(x))


def _unit_definitions(table: CircuitTable) -> str:
    used = sorted({v.unit for v in table.variables if v.unit is not None})
    out = []
    for unit in used:
        exps = UNITS[unit]
        if exps is None:
            out.append(f'    <Unit name="{unit}"/>')
        else:
            attrs = " ".join(f'{k}="{e}"' for k, e in exps.items())
            out.append(f'    <Unit name="{unit}">\n      <BaseUnit {attrs}/>\n    </Unit>')
    return "\n".join(out)


_DESCRIPTION = ("{n} hydraulic functions ({names}) on one load-sensing pump: one call of the hydraulic core's "
                "hc_circuit_step per step (hydraulics library reference circuit FMU{v})")


def _attributes(v: CircuitVariable, fmi_version: int) -> tuple[str, str]:
    """(causality/variability/initial attributes, type attributes: unit and start) of one variable."""
    typ = f' unit="{v.unit}"' if v.unit is not None else ""
    if v.causality != "output":
        typ += f' start="{_xml_float(v.start)}"'
    if v.causality == "output":
        return 'causality="output" variability="continuous" initial="calculated"', typ
    if v.causality == "input":
        return 'causality="input" variability="continuous"', typ
    return 'causality="parameter" variability="fixed" initial="exact"', typ


def model_description_xml(table: CircuitTable, guid: str, model_identifier: str, fmi_version: int) -> str:
    """modelDescription.xml (FMI 2.0 or 3.0) of the circuit FMU."""
    desc = html.escape(_DESCRIPTION.format(n=len(table.names), names=", ".join(table.names),
                                           v=", FMI 3.0" if fmi_version == 3 else ""))
    units = _unit_definitions(table)
    rows, outputs = [], []
    for vr, v in enumerate(table.variables):
        attrs, typ = _attributes(v, fmi_version)
        head = f'name="{v.name}" valueReference="{vr}" description="{html.escape(v.description)}"'
        if fmi_version == 2:
            rows.append(f"    <ScalarVariable {head} {attrs}>\n      <Real{typ}/>\n    </ScalarVariable>")
        else:
            rows.append(f"    <Float64 {head}{typ} {attrs}/>")
        if v.causality == "output":
            outputs.append(vr + 1 if fmi_version == 2 else vr)
    if fmi_version == 2:
        outs = "\n".join(f'      <Unknown index="{k}"/>' for k in outputs)
        return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{model_identifier}" guid="{guid}"
  description="{desc}"
  generationTool="hydraulics.fmus.build" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{model_identifier}" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true"
    needsExecutionTool="false"/>
  <UnitDefinitions>
{units}
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.002"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{outs}
    </Outputs>
    <InitialUnknowns>
{outs}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""
    rows.append(f'    <Float64 name="time" valueReference="{len(table.variables)}" description="simulation time" '
                f'unit="s" causality="independent" variability="continuous"/>')
    outs = "\n".join(f'    <Output valueReference="{k}"/>' for k in outputs)
    inits = "\n".join(f'    <InitialUnknown valueReference="{k}"/>' for k in outputs)
    if "s" not in {v.unit for v in table.variables}:
        units += '\n    <Unit name="s">\n      <BaseUnit s="1"/>\n    </Unit>'
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="{model_identifier}" instantiationToken="{guid}"
  description="{desc}"
  generationTool="hydraulics.fmus.build" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="{model_identifier}" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true" canSerializeFMUState="true" needsExecutionTool="false"
    hasEventMode="false" providesIntermediateUpdate="false" canReturnEarlyAfterIntermediateUpdate="false"/>
  <UnitDefinitions>
{units}
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.002"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
{outs}
{inits}
  </ModelStructure>
</fmiModelDescription>
"""


def variables_header(table: CircuitTable, guid: str) -> str:
    """``circuit_variables.h``: the block layout, the circuit's value references, start values, causalities and
    names (for messages); ``circuit_instance.h`` checks the counts against ``core.h`` at compile time."""
    lay, nv = table.layout, len(table.variables)
    np_, ns, ni, no = len(lay.function), len(lay.state), len(INPUTS), len(lay.output)
    lines = [
        "/* generated by hydraulics/fmus/build.py from the hydraulic core's layout -- do not edit */",
        "#ifndef CIRCUIT_VARIABLES_H", "#define CIRCUIT_VARIABLES_H", "#include <math.h>",
        f'#define HC_GUID "{guid}"', f"#define HC_NVARS {nv}",
        f"#define CV_NF {len(table.names)}", f"#define CV_NPARAM {np_}", f"#define CV_NSTATE {ns}",
        f"#define CV_NINPUT {ni}", f"#define CV_NOUT {no}", f"#define CV_NTOTAL {len(lay.total)}",
        f"#define CV_BLOCK {table.block}",
        "#define CV_PARAM(k, j) ((k) * CV_BLOCK + (j))",
        "#define CV_INITIAL(k, j) ((k) * CV_BLOCK + CV_NPARAM + (j))",
        "#define CV_INPUT(k, j) ((k) * CV_BLOCK + CV_NPARAM + CV_NSTATE + (j))",
        "#define CV_OUTPUT(k, j) ((k) * CV_BLOCK + CV_NPARAM + CV_NSTATE + CV_NINPUT + (j))",
        "#define CV_STATE_OUT(k, j) ((k) * CV_BLOCK + CV_NPARAM + CV_NSTATE + CV_NINPUT + CV_NOUT + (j))",
        f"#define CV_CIRCUIT_BASE {table.circuit_base}",
        *(f"#define CV_VR_{field} {table.circuit_base + j}" for j, field in enumerate(CIRCUIT_FIELDS)),
        f"#define CV_TOTAL(j) ({table.circuit_base + len(CIRCUIT_FIELDS)} + (j))",
        *(f"#define CV_INPUT_{field} {j}" for j, field in enumerate(INPUTS)),
        f"static const double CV_START[HC_NVARS] = "
        f"{{{', '.join(_c_float(0.0 if v.start is None else v.start) for v in table.variables)}}};",
        "/* 0 parameter, 1 input, 2 output */",
        "static const unsigned char CV_CAUSALITY[HC_NVARS] = {" +
        ", ".join(str(("parameter", "input", "output").index(v.causality)) for v in table.variables) + "};",
        "static const char *const CV_NAMES[HC_NVARS] = {" + ", ".join(f'"{v.name}"' for v in table.variables) + "};",
        "static const char *const CV_FUNCTION_NAMES[CV_NF] = {" + ", ".join(f'"{f}"' for f in table.names) + "};",
        "#endif",
    ]
    return "\n".join(lines) + "\n"
