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
#: grapple clamping (hydraulic back-ends): a jaw goal at the closed end of the jaw range (within
#: GRAPPLE_CLAMP_TOLERANCE_RAD of the upper limit) is moved this far beyond it before the servo layer sees it, so
#: that the grapple valve stays open towards closing and the cylinder clamps at the pump's pressure — what an
#: operator holding the grapple lever on "close" does. Without it the position feedback parks the valve in its
#: deadband as the jaws reach their end stop, and the chambers keep whatever pressure the last milliseconds of
#: valve motion left (docs/design.md, hydraulics).
GRAPPLE_CLAMP_OVERTRAVEL_RAD: float = 0.1
GRAPPLE_CLAMP_TOLERANCE_RAD: float = 1.0e-4
#: the jaw goals' columns among the seven active-joint goals (j8, j9)
JAW_GOAL_COLUMNS: tuple[int, int] = (5, 6)


def clamping_goals(goals, jaw_upper_rad: float):
    """The active-joint goals (…, 7; numpy array or torch tensor, spec convention) the servo layer tracks: a copy of
    ``goals`` whose jaw goals at the closed end (≥ ``jaw_upper_rad`` − :data:`GRAPPLE_CLAMP_TOLERANCE_RAD`) are moved
    :data:`GRAPPLE_CLAMP_OVERTRAVEL_RAD` beyond ``jaw_upper_rad`` (rad)."""
    out = goals.clone() if hasattr(goals, "clone") else goals.copy()
    jaws = out[..., list(JAW_GOAL_COLUMNS)]
    clamp = jaws >= jaw_upper_rad - GRAPPLE_CLAMP_TOLERANCE_RAD
    jaws[clamp] = jaw_upper_rad + GRAPPLE_CLAMP_OVERTRAVEL_RAD
    out[..., list(JAW_GOAL_COLUMNS)] = jaws
    return out
