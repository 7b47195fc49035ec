"""Hydraulics library for the forwarder crane: valves, cylinders, motors, a shared
load-sensing pump and an FMU plug-in, all stepped by one C core (``hydraulics/_core``).
Imports no simulator.  See README.md."""

from .actuator import ActuatorOutput, ActuatorState, HydraulicActuator, ModelCylinderActuator, ModelMotorActuator
from .components import (
                         CylinderConfig,
                         EndStopConfig,
                         FluidConfig,
                         FrictionConfig,
                         MotorConfig,
                         SupplyConfig,
                         ValveConfig,
                         effective_bulk_modulus,
                         orifice_flow,
                         stribeck_friction,
                         valve_opening,
)

__all__ = [
    "CylinderConfig", "EndStopConfig", "FluidConfig", "FrictionConfig", "MotorConfig", "SupplyConfig",
    "ValveConfig", "effective_bulk_modulus", "orifice_flow", "stribeck_friction", "valve_opening",
    "ActuatorOutput", "ActuatorState", "HydraulicActuator", "ModelCylinderActuator", "ModelMotorActuator",
]
