"""The crane's six hydraulic functions as every fidelity that drives the joints through valves sizes them (the
Exudyn hydraulic/FMU back-ends, :class:`fidelity.exudyn.actuation.HydraulicActuation`, and the hydraulic
mujoco-warp env, :func:`fidelity.lowfi.hydraulics.crane.crane_circuit`), defined once here (no simulator import)."""

from __future__ import annotations

from dataclasses import replace

from fidelity.spec import ForwarderSpec
from hydraulics.forwarder import FORWARDER_SUPPLY, forwarder_actuator_configs

#: the hydraulic functions, in the order of ``hydraulics.forwarder.JOINT_REQUIREMENTS``
FUNCTIONS: tuple[str, ...] = ("slew", "boom_lift", "jib_tilt", "telescope", "rotator", "grapple")


def crane_actuator_configs(spec: ForwarderSpec, hydraulic_substep_s: float) -> dict:
    """Actuator config per function (:data:`FUNCTIONS` order): the forwarder sizing on ``FORWARDER_SUPPLY``, the
    core's pressure sub-step ``hydraulic_substep_s`` (s), the spec's slew/rotator gear ratios and joint ranges as the
    motors' end stops. Raises ValueError when ``hydraulics.forwarder`` no longer lists :data:`FUNCTIONS`."""
    rows = forwarder_actuator_configs(FORWARDER_SUPPLY)
    names = tuple(r[0].name for r in rows)
    if names != FUNCTIONS:
        raise ValueError(f"hydraulics.forwarder functions changed: {names}, expected {FUNCTIONS}")
    j1, j7 = spec.joint(spec.slew_drive.joint), spec.joint(spec.rotator_drive.joint)
    cfgs = {}
    for req, _, c in rows:
        c = replace(c, max_substep_s=hydraulic_substep_s)
        if req.name == "slew":
            c = replace(c, gear_ratio=spec.slew_drive.gear_ratio, angle_min_rad=j1.lower, angle_max_rad=j1.upper)
        elif req.name == "rotator":
            c = replace(c, gear_ratio=spec.rotator_drive.gear_ratio, angle_min_rad=j7.lower, angle_max_rad=j7.upper)
        cfgs[req.name] = c
    return cfgs
