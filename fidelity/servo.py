"""Settings of the joint servo layer of the hydraulic crane, shared by every fidelity that drives the joints through
valves (the Exudyn hydraulic/FMU back-ends, :class:`fidelity.exudyn.actuation.ActuationConfig`, and the hydraulic
mujoco-warp env, :class:`fidelity.lowfi.hydraulics.crane.HydraulicDriveConfig`): their config defaults are these
values, defined once here (no simulator import)."""

from __future__ import annotations

#: position-feedback time constant τ_servo per function (slew, boom_lift, jib_tilt, telescope, rotator, grapple), s.
#: The rotator motor (oil-column resonance with the grapple inertia, little valve damping) needs the slower
#: 0.3 s to stay out of a limit cycle (docs/design.md, hydraulics).
SERVO_TIME_CONSTANTS_S: tuple[float, ...] = (0.15, 0.25, 0.25, 0.15, 0.3, 0.15)
#: gain K_ff on the goal rate ġ (velocity feed-forward)
FEEDFORWARD_GAIN: float = 1.0
#: grapple jaw synchronizing linkage: stiffness (N·m/rad) and damping (N·m·s/rad) of each jaw towards the mean
JAW_SYNC_STIFFNESS_NM_RAD: float = 2.0e4
JAW_SYNC_DAMPING_NMS_RAD: float = 5.0e2
