"""Hydraulics library for the forwarder crane: valves, cylinders, motors, a shared
load-sensing pump and an FMU plug-in.  Imports no simulator.  See README.md."""

from .components import (CylinderConfig, EndStopConfig, FluidConfig, FrictionConfig, MotorConfig, SupplyConfig,
                         ValveConfig, effective_bulk_modulus, orifice_flow, stribeck_friction, valve_opening)
from .actuator import (ActuatorOutput, ActuatorState, HydraulicActuator, NativeCylinderActuator,
                       NativeMotorActuator)

__all__ = [
    "CylinderConfig", "EndStopConfig", "FluidConfig", "FrictionConfig", "MotorConfig", "SupplyConfig",
    "ValveConfig", "effective_bulk_modulus", "orifice_flow", "stribeck_friction", "valve_opening",
    "ActuatorOutput", "ActuatorState", "HydraulicActuator", "NativeCylinderActuator", "NativeMotorActuator",
]
