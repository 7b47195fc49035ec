"""The crane's hydraulic circuit: its functions (slew, boom_lift, jib_tilt, telescope, rotator, grapple) on ONE
load-sensing pump, as the model circuit, the circuit FMU, or FMU functions beside model functions — one factory
(:func:`build_crane_circuit`), each behind the interface of :class:`hydraulics.circuit.HydraulicCircuit` — and the
restart point that repeats a step of any of them (:class:`CircuitRestartPoint`)."""

from __future__ import annotations

import os
from collections.abc import Mapping

from .actuator import ModelCylinderActuator, ModelMotorActuator
from .circuit import HydraulicCircuit
from .components import CylinderConfig, MotorConfig, SupplyConfig
from .fmu.circuit import FmuCircuit
from .fmu.mixed import MixedCircuit
from .fmu.plan import FmuPlan

__all__ = ["CircuitRestartPoint", "CraneCircuit", "build_crane_circuit"]

#: What :func:`build_crane_circuit` returns (each with the HydraulicCircuit interface).
CraneCircuit = HydraulicCircuit | FmuCircuit | MixedCircuit


def build_crane_circuit(configs: Mapping[str, CylinderConfig | MotorConfig], supply: SupplyConfig,
                        fmu_plan: FmuPlan | None = None,
                        circuit_fmu: str | os.PathLike | None = None) -> CraneCircuit:
    """The crane circuit of the functions ``configs`` (name → cylinder or motor config, in the order of the step's
    arrays) on the pump ``supply``:

    * neither ``fmu_plan`` nor ``circuit_fmu``: the model circuit (:class:`HydraulicCircuit`, the hydraulic core);
    * ``circuit_fmu`` (a circuit FMU, e.g. :func:`hydraulics.fmu.plan.reference_circuit_fmu`): that FMU set to the
      model circuit's parameter rows, supply, names and state (:class:`hydraulics.fmu.circuit.FmuCircuit`);
    * ``fmu_plan`` (:func:`hydraulics.fmu.plan.plan_fmu_functions`): the functions it names as FMUs beside the
      other functions' model actuators (:class:`hydraulics.fmu.mixed.MixedCircuit`)."""
    if fmu_plan is not None and circuit_fmu is not None:
        raise ValueError("build_crane_circuit: give fmu_plan (FMU functions) or circuit_fmu (the whole circuit), "
                         "not both")
    names = list(configs)
    models = [ModelCylinderActuator(c, supply) if isinstance(c, CylinderConfig) else ModelMotorActuator(c, supply)
              for c in configs.values()]
    if fmu_plan is not None:
        return MixedCircuit(models, names, supply, fmu_plan)
    circuit = HydraulicCircuit(models, supply, names=names)
    if circuit_fmu is None:
        return circuit
    return FmuCircuit.from_circuit(circuit, circuit_fmu, instance_name="forwarder_circuit")


class CircuitRestartPoint:
    """The start of a step of a crane circuit, to repeat that step (a coupling's corrector): every FMU's state
    (FMI get/set FMU state), the flow the shared-pump FMUs drew and the model actuators' core states."""

    def __init__(self, circuit: CraneCircuit) -> None:
        self.circuit = circuit
        #: the part whose FMUs save and restore themselves (None: the model circuit)
        self._fmus = circuit if isinstance(circuit, (FmuCircuit, MixedCircuit)) else None
        #: the model actuators whose core states the host steps (an FMU keeps its own)
        self.model_actuators: list = (list(circuit.actuators) if isinstance(circuit, HydraulicCircuit)
                                      else list(circuit.model_actuators) if isinstance(circuit, MixedCircuit)
                                      else [])
        self._states: list | None = None

    @property
    def can_restart(self) -> bool:
        """Every FMU of the circuit saves and restores its state (``canGetAndSetFMUstate``)."""
        return self._fmus is None or self._fmus.can_restart

    def save(self, core_states: bool = True) -> None:
        """Save the circuit's state for :meth:`restore`; ``core_states``: the model actuators' core states too
        (False where the caller keeps them itself)."""
        if self._fmus is not None:
            self._fmus.save()
        self._states = [a.core_state.copy() for a in self.model_actuators] if core_states else None

    def restore(self) -> None:
        """Back to the last :meth:`save`: the next step repeats that step."""
        if self._fmus is not None:
            self._fmus.restore()
        if self._states is not None:
            for a, st in zip(self.model_actuators, self._states):
                a.core_state[:] = st
