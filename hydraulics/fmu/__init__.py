"""FMU plug-in: hydraulic FMUs (FMI 2.0 / 3.0 co-simulation, via fmpy) behind the actuator interface.

Security note: an FMU contains native code that runs inside this process. Only run FMUs you trust. Every FMU and
its mapping are validated before its binary is loaded (:mod:`hydraulics.fmu.validate`).

Modules: :mod:`~hydraulics.fmu.mapping` (mapping files), :mod:`~hydraulics.fmu.validate` (FMU + mapping checks,
units against the FMU's declared units), :mod:`~hydraulics.fmu.actuator` (:class:`FmuActuator`),
:mod:`~hydraulics.fmu.check` (every function's valve step beside the model actuator of a machine's sized drive; the
crane's: ``python -m fidelity.crane_fmu check MAP.toml``), :mod:`~hydraulics.fmu.reference` (the reference cylinder
FMU's parameters),
:mod:`~hydraulics.fmu.plan` (:class:`FmuPlan`: which crane functions FMUs drive, validated),
:mod:`~hydraulics.fmu.mixed` (:class:`MixedCircuit`: FMU functions beside model functions on one pump),
:mod:`~hydraulics.fmu.circuit` (:class:`FmuCircuit`: the whole circuit as one FMU).

Single-FMU mapping (TOML, or JSON by suffix; ``hydraulics/fmus/hydraulic_cylinder.toml``)::

    [fmu]
    path = "build/hydraulic_cylinder.fmu"   # optional, relative to the mapping file
    kind = "cylinder"                       # or "motor" (force is then N·m, position rad)

    [inputs]                                # FMU value = (SI − offset)/scale
    valve_command = { name = "cmd.valve_percent", unit = "%" }   # host u ∈ [−1, 1]: +100 % at u = 1
    position      = { name = "s", unit = "mm" }                  # stroke (m) | joint angle (rad)
    velocity      = { name = "v", unit = "mm/s" }
    # supply_pressure = { name = "pS", unit = "bar" }            (optional: FmuActuator.supply_pressure_pa)

    [outputs]                               # SI = FMU value·scale + offset
    force = { name = "F", unit = "kN" }     # required (N along +stroke | N·m about the joint)
    pressure_a = { name = "pA", unit = "bar" }   # optional: pressure_b, flow_a, flow_b, pump_pressure,
                                                 # pump_flow, pump_power, spool_position, spool_velocity,
                                                 # supply_flow, supply_pressure, predicted_position
    [parameters]                            # SI value, or { value = …(SI), unit = …, name = FMU name }
    A_piston = 5.0e-3
    bore_m = { name = "geometry.bore_mm", value = 0.1, unit = "mm" }

    [state]                                 # optional: what sets the initial state (reset(state), set_state,
    pressure_a = { name = "p_A0", unit = "bar" }   # equilibrium initialisation); FMU parameters or variables
    pressure_b = { name = "p_B0", unit = "bar" }   # with a settable start value; spool_position/velocity and
                                                   # predicted_position (NaN: none) too

    [geometry]                              # optional: for equilibrium_state()
    area_a_m2 = 5.0265e-3                   # or bore_m/rod_m; motors: displacement_m3_rad, gear_ratio

Every number must be finite; ``[geometry]`` values and the ``[parameters]`` the host knows by name (``bore_m``,
``rod_m``, ``stroke_m``, volumes, pressures, ...: :data:`hydraulics.fmu.mapping.VALUE_RANGES`) must lie in their
physical range (a rod thinner than its bore), else the mapping is refused with one line naming the entry, the value and
the allowed range.

An entry is ``"fmu_name"`` (SI), ``{ name, unit }`` (:mod:`hydraulics.units`) or ``{ name, scale, offset }``.
Each unit is checked against the unit the FMU declares (dimension, factor, offset); a mismatch is refused with one
line and the fix. ``scale`` is the way to flip a sign (``scale = -0.01`` on a % command) or to normalise a command
signal (``scale = 0.1`` for ±10 V). Without ``[state]`` the initial state is the FMU's own:
:meth:`FmuActuator.settle` brings it to rest against a static load (:meth:`FmuActuator.initialize_at_rest` picks).
Energy: a mapped ``pump_power``, else ``supply_flow`` × (supply pressure − tank pressure), else None.

Machine mapping (``hydraulics/fmus/reference_machine.toml``): one table per crane function an FMU drives, any
subset of slew, boom_lift, jib_tilt, telescope, rotator, grapple (the others stay on the model)::

    [functions.boom_lift]
    fmu = "vendor/lift.fmu"          # relative to this file
    kind = "cylinder"                # optional: the function's own kind (slew/rotator are motors)
    sizing = "mapping"               # or "host": the host sets the reference cylinder FMU's sizing parameters
    # mapping = "lift.toml"          # optional base: a single-FMU mapping; the tables below add to / override it
    [functions.boom_lift.inputs]     # .outputs, .parameters, .state, .geometry as above
    valve_command = { name = "cmd.valve_percent", unit = "%" }
"""

from __future__ import annotations

from ..units import UNIT_TABLE
from .actuator import FmuActuator, FmuLog, SettleResult
from .errors import FmuError, FmuUnitWarning
from .mapping import (
                      FUNCTION_KINDS,
                      FUNCTIONS,
                      FmuMapping,
                      MachineMapping,
                      VariableMap,
                      load_machine_mapping,
                      load_mapping,
)
from .reference import REFERENCE_MACHINE_MAPPING, REFERENCE_MAPPING, reference_cylinder_parameters
from .validate import MachineValidation, check_mapping, validate_fmu, validate_machine_mapping

__all__ = ["FmuError", "FmuUnitWarning", "VariableMap", "FmuMapping", "MachineMapping", "MachineValidation",
           "load_mapping", "load_machine_mapping", "validate_fmu", "validate_machine_mapping", "check_mapping",
           "FmuActuator", "FmuLog", "SettleResult", "UNITS", "FUNCTIONS", "FUNCTION_KINDS",
           "reference_cylinder_parameters", "REFERENCE_MAPPING", "REFERENCE_MACHINE_MAPPING"]

#: Unit name → SI factor (SI = value·factor) of the units without an offset; the full table with dimensions and
#: offsets is :data:`hydraulics.units.UNIT_TABLE`.
UNITS: dict[str, float] = {name: u.factor for name, u in UNIT_TABLE.items() if not u.offset}
