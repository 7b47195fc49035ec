"""Validation of an FMU and its mapping before its binary is loaded.

:func:`validate_fmu` checks the archive (a zip with a valid ``modelDescription.xml``, FMI 2.0/3.0, a co-simulation
interface, the Linux x86_64 binary) and, with a mapping, every mapped variable (exists, causality, Real/Float64
type) and its unit against the unit the FMU declares (:func:`hydraulics.units.check_unit`): a mismatch is refused
with one line naming the entry, both units and the fix. Entries whose variable declares no unit keep the mapping's
unit; one :class:`~hydraulics.fmu.errors.FmuUnitWarning` names them all. :func:`validate_machine_mapping` does this
for every function of a machine mapping.
"""

from __future__ import annotations

import difflib
import os
import pathlib
import warnings
import zipfile
from dataclasses import dataclass, field
from typing import Any

from fmpy import read_model_description

from ..units import UnitError, check_unit, declared_unit
from .errors import FmuError, FmuUnitWarning
from .mapping import FmuMapping, MachineMapping, expected_dimension
from .reference import REFERENCE_PARAMETER_NAMES

__all__ = ["validate_fmu", "check_mapping", "validate_machine_mapping", "MachineValidation", "host_parameter_names"]

_REAL_TYPES = ("Real", "Float64")


def _platform_dir(fmi_version: str) -> str:
    return "linux64" if fmi_version.startswith("2") else "x86_64-linux"


def _archive(fmu_path: pathlib.Path):
    if not fmu_path.is_file():
        raise FmuError(f"FMU file not found: {fmu_path}")
    if not zipfile.is_zipfile(fmu_path):
        raise FmuError(f"{fmu_path} is not an FMU (not a zip archive)")
    try:
        md = read_model_description(str(fmu_path), validate=True)
    except Exception as exc:
        raise FmuError(f"{fmu_path}: invalid modelDescription.xml: {' '.join(str(exc).split())}") from exc
    if not (md.fmiVersion.startswith("2.") or md.fmiVersion.startswith("3.")):
        raise FmuError(f"{fmu_path}: FMI version {md.fmiVersion} is not supported (need 2.0 or 3.0)")
    if md.coSimulation is None:
        raise FmuError(f"{fmu_path}: the FMU has no co-simulation interface (model exchange only?)")
    binary = f"binaries/{_platform_dir(md.fmiVersion)}/{md.coSimulation.modelIdentifier}.so"
    with zipfile.ZipFile(fmu_path) as z:
        names = z.namelist()
    if binary not in names:
        present = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        raise FmuError(f"{fmu_path}: no binary for this platform ({binary}); the FMU has binaries for "
                       f"{present or 'no platform'}")
    return md


def _settable_start(var) -> bool:
    """A parameter, or a variable whose start value may be set before initialisation (FMI initial exact/approx)."""
    if var.causality == "parameter":
        return var.variability in ("fixed", "tunable")
    return var.causality in ("local", "output") and var.initial in ("exact", "approx") and var.variability != "constant"


def check_mapping(md, mapping: FmuMapping, fmu_path: str | os.PathLike) -> list[str]:
    """Check every mapped variable of ``mapping`` against the model description ``md``; returns the entries whose
    variable declares no unit (``inputs.position (s)``); raises :class:`FmuError` on the first problem."""
    fmu_path = pathlib.Path(fmu_path)
    label = f"{mapping.function} FMU {fmu_path.name!r}" if mapping.function else f"FMU {fmu_path.name!r}"
    by_name = {v.name: v for v in md.modelVariables}
    undeclared: list[str] = []

    def variable(where: str, name: str, causalities: tuple[str, ...] | None):
        var = by_name.get(name)
        if var is None:
            close = difflib.get_close_matches(name, list(by_name), n=3)
            hint = f" (similar: {', '.join(close)})" if close else ""
            raise FmuError(f"{label}: {where}: variable {name!r} does not exist in the FMU{hint}")
        if causalities is None:
            if not _settable_start(var):
                raise FmuError(f"{label}: {where}: variable {name!r} (causality {var.causality!r}) is neither a "
                               "parameter nor a variable with a settable start value (initial exact/approx)")
        elif var.causality not in causalities:
            raise FmuError(f"{label}: {where}: variable {name!r} has causality {var.causality!r}, expected "
                           f"{' or '.join(causalities)}")
        if var.type not in _REAL_TYPES:
            raise FmuError(f"{label}: {where}: variable {name!r} has type {var.type}, expected Real/Float64")
        return var

    def unit(where: str, var, vm, expected) -> None:
        entry = f"{where} ({var.name})" if var.name != where.rsplit(".", 1)[-1] else where
        try:
            declared = declared_unit(md, var)
            if vm is None:  # a value the host gives in SI
                check_unit(entry, None, declared, expected)
            else:
                check_unit(entry, vm.unit, declared, expected, scale=vm.scale if vm.scale_given else None,
                           offset=vm.offset)
        except UnitError as exc:
            raise FmuError(str(exc) if str(exc).startswith(entry) else f"{entry}: {exc}") from None
        if declared is None:
            undeclared.append(entry)

    w, kind = mapping.where, mapping.kind
    for key, vm in mapping.inputs.items():
        unit(f"{w}inputs.{key}", variable(f"{w}inputs.{key}", vm.name, ("input",)), vm, expected_dimension(key, kind))
    for key, vm in mapping.outputs.items():
        unit(f"{w}outputs.{key}", variable(f"{w}outputs.{key}", vm.name, ("output",)), vm,
             expected_dimension(key, kind))
    for key, (vm, _) in mapping.parameters.items():
        unit(f"{w}parameters.{key}", variable(f"{w}parameters.{key}", vm.name, ("parameter",)), vm, None)
    for key, vm in mapping.state.items():
        unit(f"{w}state.{key}", variable(f"{w}state.{key}", vm.name, None), vm, expected_dimension(key, kind))
    if mapping.sizing == "host":
        for name in host_parameter_names(mapping):
            if name in mapping.parameters:
                continue
            var = by_name.get(name)
            if var is None or var.causality != "parameter":
                raise FmuError(f"{label}: sizing = \"host\" sets parameter {name!r}, which is not a parameter of the "
                               f"FMU: rename it in {w}parameters ({name} = {{ name = \"…\", value = … }}) or use "
                               "sizing = \"mapping\"")
            unit(f"{w}parameters.{name}", var, None, None)
    return undeclared


def host_parameter_names(mapping: FmuMapping) -> tuple[str, ...]:
    """The parameter names a host with ``sizing = "host"`` sets (the reference cylinder FMU's sizing parameters)."""
    return REFERENCE_PARAMETER_NAMES


def _warn(undeclared: list[str], where: str) -> None:
    if undeclared:
        names = ", ".join(u.split(" (", 1)[0] for u in undeclared)
        warnings.warn(f"{where}: the FMU declares no unit for {len(undeclared)} mapped variable(s) ({names}): the "
                      "mapping's units stand unchecked", FmuUnitWarning, stacklevel=3)


def validate_fmu(fmu_path: str | os.PathLike, mapping: FmuMapping | None = None, *, warn: bool = True):
    """Validate the FMU file (and ``mapping`` against it) without loading the binary; returns the fmpy
    ModelDescription.

    Raises :class:`FmuError` for: missing file, not a zip, invalid modelDescription, no co-simulation interface,
    unsupported FMI version, missing Linux x86_64 binary, a mapped variable missing or of the wrong causality or
    type, a mapping unit that does not match the FMU's. ``warn``: one :class:`FmuUnitWarning` naming the mapped
    variables without a declared unit."""
    fmu_path = pathlib.Path(fmu_path)
    md = _archive(fmu_path)
    if mapping is not None:
        undeclared = check_mapping(md, mapping, fmu_path)
        if warn:
            _warn(undeclared, fmu_path.name)
    return md


@dataclass
class MachineValidation:
    """What validating a machine mapping found: per function the model description and the entries whose
    variable declares no unit."""

    model_descriptions: dict[str, Any] = field(default_factory=dict)
    undeclared_units: dict[str, list[str]] = field(default_factory=dict)


def validate_machine_mapping(machine: MachineMapping, *, warn: bool = True) -> MachineValidation:
    """Validate every FMU of ``machine`` and its mapping (archive, platform binary, variables, units) before any
    instantiation; one :class:`FmuUnitWarning` for the whole machine names the entries without a declared unit."""
    result = MachineValidation()
    for name, mapping in machine:
        md = _archive(mapping.fmu_path)
        result.model_descriptions[name] = md
        undeclared = check_mapping(md, mapping, mapping.fmu_path)
        if undeclared:
            result.undeclared_units[name] = [u if u.startswith("functions.") else f"{name}: {u}" for u in undeclared]
    if warn:
        _warn([u for us in result.undeclared_units.values() for u in us], pathlib.Path(machine.source).name)
    return result
