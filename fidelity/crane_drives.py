"""The crane's six hydraulic functions as every fidelity that drives the joints through valves sizes them (the
Exudyn hydraulic/FMU back-ends, :class:`fidelity.exudyn.actuation.HydraulicActuation`, the hydraulic mujoco-warp
env, :func:`fidelity.lowfi.hydraulics.crane.crane_circuit`, and the FMU tools of :mod:`fidelity.crane_fmu`),
defined once here (no simulator import).

The bore flows one way: the spec's drives (:attr:`fidelity.spec.ForwarderSpec.drives`, with the servo speeds, joint
ranges, gear ratios and grapple lever) → :func:`drive_requirement` → :func:`hydraulics.sizing.size_drive` →
:func:`hydraulics.sizing.actuator_config` → the circuit's parameter rows."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fidelity.kinematics import cylinder_length_m
from fidelity.spec import CylinderMount, ForwarderSpec
from hydraulics.actuator import ModelCylinderActuator, ModelMotorActuator
from hydraulics.circuit import HydraulicCircuit
from hydraulics.components import CylinderConfig, MotorConfig, SupplyConfig
from hydraulics.crane_functions import FUNCTION_KINDS
from hydraulics.sizing import (
    DriveRequirement,
    SizedDrive,
    sized_drives,
    sizing_table_markdown,
)

#: the hydraulic functions in circuit order (the spec's drives; checked against ``FUNCTION_KINDS``)
FUNCTIONS: tuple[str, ...] = tuple(FUNCTION_KINDS)


class DriveSpecError(ValueError):
    """Drives of a spec that do not make the crane's hydraulic functions."""


def _mount(spec: ForwarderSpec, joint: str) -> CylinderMount | None:
    for m in (spec.lift_cylinder, spec.tilt_cylinder, spec.telescope_cylinder):
        if m.joint == joint:
            return m
    return None


def drive_requirement(spec: ForwarderSpec, name: str) -> DriveRequirement:
    """The sizing requirement of function ``name`` from the spec: its drive's load, lever, stroke and hoses, the
    joint's servo speed and range, the gear ratio of the joint's rotary drive, the grapple linkage's lever (one
    cylinder between the jaw levers: stroke rate factor = number of jaws). Raises :class:`DriveSpecError` when a
    cylinder stroke does not cover its mount's length change over the joint range, or the grapple's the linkage's
    travel factor·lever·range (to 1e-12 m)."""
    d = spec.drive(name)
    j = spec.joint(d.joints[0])
    joint_range = j.upper - j.lower
    common = {"name": d.name, "joint": "+".join(d.joints), "kind": d.kind, "load": d.load,
              "speed": spec.servo(j.name).speed, "joint_range": joint_range, "min_bore_m": d.min_bore_m,
              "load_holding_a": d.load_holding_a, "hose_volume_m3": d.hose_volume_m3,
              "rated_flow_m3_s": d.rated_flow_m3_s}
    if d.kind == "motor":
        rotary = [r for r in (spec.slew_drive, spec.rotator_drive) if r.joint == j.name]
        if len(rotary) != 1:
            raise DriveSpecError(f"drive {name}: no rotary drive (gear ratio) on joint {j.name}")
        return DriveRequirement(**common, gear_ratio=rotary[0].gear_ratio, displacement_cm3_rev=d.displacement_cm3_rev)
    if d.joints == spec.grapple_drive.joints:
        factor = float(len(d.joints))
        lever = spec.grapple_drive.lever_m
        travel = factor * lever * joint_range
        stroke = travel if d.stroke_m is None else d.stroke_m
        if stroke < travel - 1e-12:
            raise DriveSpecError(f"drive {name}: stroke {stroke} m is shorter than the linkage's travel {travel:.6g} m")
        return DriveRequirement(**common, lever_m=lever, stroke_rate_factor=factor, stroke_m=stroke, bore_m=d.bore_m,
                                rod_m=d.rod_m)
    mount = _mount(spec, j.name)
    if mount is None:
        raise DriveSpecError(f"drive {name}: no cylinder mount on joint {j.name}")
    stroke = joint_range if d.stroke_m is None else d.stroke_m
    lengths = [cylinder_length_m(spec, mount, v) for v in (j.lower, j.upper)]
    if max(lengths) - min(lengths) > stroke:
        raise DriveSpecError(f"drive {name}: stroke {stroke} m is shorter than the mount's length change "
                             f"{max(lengths) - min(lengths):.4g} m over the range of {j.name}")
    return DriveRequirement(**common, lever_m=d.sizing_lever_m, stroke_m=stroke, bore_m=d.bore_m, rod_m=d.rod_m)


def drive_requirements(spec: ForwarderSpec) -> tuple[DriveRequirement, ...]:
    """Every function's requirement, in :data:`FUNCTIONS` order. Raises :class:`DriveSpecError` when the spec's
    drives are not the functions and kinds of ``hydraulics.crane_functions.FUNCTION_KINDS``."""
    kinds = {d.name: d.kind for d in spec.drives}
    if list(kinds.items()) != list(FUNCTION_KINDS.items()):
        raise DriveSpecError(f"the spec's drives {kinds} must be the crane's functions {FUNCTION_KINDS}")
    return tuple(drive_requirement(spec, name) for name in FUNCTIONS)


def crane_supply(spec: ForwarderSpec) -> SupplyConfig:
    """The crane's load-sensing pump."""
    return spec.hydraulic_supply


def crane_sizing(spec: ForwarderSpec) -> dict[str, SizedDrive]:
    """Requirement, sizing row and actuator config per function (:data:`FUNCTIONS` order) on the spec's pump, with
    the hydraulics library's defaults (pressure sub-step; motor end stops at ±half the joint range)."""
    return sized_drives(drive_requirements(spec), crane_supply(spec))


def crane_actuator_configs(spec: ForwarderSpec, hydraulic_substep_s: float) -> dict[str, CylinderConfig | MotorConfig]:
    """Actuator config per function (:data:`FUNCTIONS` order): :func:`crane_sizing` with the core's pressure
    sub-step ``hydraulic_substep_s`` (s) and the spec's slew/rotator joint limits as the motors' end stops."""
    cfgs = {}
    for name, sized in crane_sizing(spec).items():
        c = replace(sized.config, max_substep_s=hydraulic_substep_s)
        if isinstance(c, MotorConfig):
            j = spec.joint(spec.drive(name).joints[0])
            c = replace(c, angle_min_rad=j.lower, angle_max_rad=j.upper)
        cfgs[name] = c
    return cfgs


def model_actuators(configs: dict[str, CylinderConfig | MotorConfig], supply: SupplyConfig
                    ) -> dict[str, ModelCylinderActuator | ModelMotorActuator]:
    """Model actuators of ``configs`` (name → config) on ``supply``, same keys."""
    return {n: ModelCylinderActuator(c, supply) if isinstance(c, CylinderConfig) else ModelMotorActuator(c, supply)
            for n, c in configs.items()}


def crane_model_actuators(spec: ForwarderSpec) -> dict[str, ModelCylinderActuator | ModelMotorActuator]:
    """The six functions of :func:`crane_sizing` (library defaults) as model actuators, keyed by function."""
    return model_actuators({n: s.config for n, s in crane_sizing(spec).items()}, crane_supply(spec))


def crane_model_circuit(spec: ForwarderSpec) -> HydraulicCircuit:
    """The six functions of :func:`crane_sizing` (library defaults) as model actuators on one shared LS pump."""
    acts = crane_model_actuators(spec)
    return HydraulicCircuit(list(acts.values()), crane_supply(spec), names=list(acts))


def crane_sizing_table(spec: ForwarderSpec) -> str:
    """The sizing table as Markdown (reproduced in hydraulics/README.md and docs/hydraulics.md)."""
    return sizing_table_markdown((s.row for s in crane_sizing(spec).values()), crane_supply(spec))


def full_opening_speeds(configs: dict[str, CylinderConfig | MotorConfig]) -> tuple[np.ndarray, np.ndarray]:
    """No-load actuator speeds at full valve opening per function (``configs`` order): extending and retracting,
    m/s of stroke for cylinders (rated flow over the piston / annulus area), rad/s at the joint for motors (rated
    flow over displacement × gear ratio, both directions)."""
    ext, ret = np.zeros(len(configs)), np.zeros(len(configs))
    for k, c in enumerate(configs.values()):
        q_rated = c.valve.rated_flow_m3_s
        if isinstance(c, CylinderConfig):
            ext[k], ret[k] = q_rated / c.area_a_m2, q_rated / c.area_b_m2
        else:
            ext[k] = ret[k] = q_rated / (c.displacement_m3_rad * c.gear_ratio)
    return ext, ret
