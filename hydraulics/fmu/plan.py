"""Which crane functions FMUs drive: the machine mapping with its FMU paths resolved, validated before any FMU binary
is loaded (:class:`FmuPlan`), and the reference FMUs built on demand into ``hydraulics/fmus/build/``."""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, replace
from typing import Any

from ..circuit import HydraulicCircuit
from ..fmus.build import build_circuit_fmu, build_fmu, fmu_filename
from .mapping import MachineMapping
from .reference import REFERENCE_BUILD_DIR
from .validate import validate_machine_mapping

__all__ = ["FmuPlan", "plan_fmu_functions", "reference_circuit_fmu"]


@dataclass(frozen=True)
class FmuPlan:
    """What a machine mapping runs, validated before any FMU binary is loaded.

    ``machine``: the functions the FMUs drive (the others stay model actuators); ``model_descriptions``: per
    function its FMU's model description; ``shared``: the FMU functions on the shared pump (a ``supply_flow``
    output); ``own_energy``: the FMU functions that supply themselves and report a ``pump_power``; ``no_energy``:
    those that supply themselves without one (then the energy is not available)."""

    machine: MachineMapping
    model_descriptions: dict[str, Any]
    shared: tuple[str, ...]
    own_energy: tuple[str, ...]
    no_energy: tuple[str, ...]

    @property
    def energy_available(self) -> bool:
        """Every function's pump energy is known (model functions and FMUs on the shared pump always are)."""
        return not self.no_energy


def reference_circuit_fmu(circuit: HydraulicCircuit) -> pathlib.Path:
    """The reference circuit FMU with ``circuit``'s functions, parameter rows and reset state as start values, built
    on demand into ``hydraulics/fmus/build/`` (cached by source hash and table)."""
    return pathlib.Path(build_circuit_fmu(REFERENCE_BUILD_DIR, circuit))


def _reference_build(path: pathlib.Path) -> pathlib.Path:
    """Build a reference cylinder FMU that ``path`` names in the package's build folder (cached); other paths are
    returned as they are."""
    for version in (2, 3):
        if path.resolve() == (REFERENCE_BUILD_DIR / fmu_filename(version)).resolve():
            return pathlib.Path(build_fmu(REFERENCE_BUILD_DIR, fmi_version=version))
    return path


def plan_fmu_functions(machine: MachineMapping, fmu_path: str | pathlib.Path | None = None) -> FmuPlan:
    """The :class:`FmuPlan` of ``machine``: ``fmu_path`` (given: replaces every function's FMU), a function without
    an FMU path runs the reference cylinder FMU, a reference cylinder FMU named in ``hydraulics/fmus/build/`` is
    built on demand; then every FMU validates (archive, platform binary, variables, units against the declared ones;
    :func:`hydraulics.fmu.validate_machine_mapping`). Raises :class:`hydraulics.fmu.FmuError` (one-line messages)."""
    if fmu_path:
        machine = replace(machine, functions={n: replace(m, fmu_path=pathlib.Path(fmu_path))
                                              for n, m in machine.functions.items()})
    reference = REFERENCE_BUILD_DIR / fmu_filename(2)
    machine = replace(machine, functions={name: replace(m, fmu_path=_reference_build(pathlib.Path(m.fmu_path
                                                                                                   or reference)))
                                          for name, m in machine})
    validation = validate_machine_mapping(machine)
    shared = tuple(n for n, m in machine if "supply_flow" in m.outputs)
    own = tuple(n for n, m in machine if n not in shared and "pump_power" in m.outputs)
    none = tuple(n for n, _ in machine if n not in shared and n not in own)
    return FmuPlan(machine, validation.model_descriptions, shared, own, none)
