"""The hydraulic parameter set fits the machine spec's actuator geometry (the two are written in separate packages
because hydraulics/ imports no simulator; this test keeps them consistent)."""

import math

from fidelity.spec import DEFAULT_SPEC, cylinder_length_m
from hydraulics.forwarder import JOINT_REQUIREMENTS

REQ = {r.name: r for r in JOINT_REQUIREMENTS}


def test_cylinder_strokes_cover_the_joint_ranges():
    for mount, name in ((DEFAULT_SPEC.lift_cylinder, "boom_lift"), (DEFAULT_SPEC.tilt_cylinder, "jib_tilt")):
        j = DEFAULT_SPEC.joint(mount.joint)
        lengths = [cylinder_length_m(DEFAULT_SPEC, mount, j.lower), cylinder_length_m(DEFAULT_SPEC, mount, j.upper)]
        assert max(lengths) - min(lengths) <= REQ[name].stroke_m, name
    assert REQ["telescope"].stroke_m >= DEFAULT_SPEC.joint("j4").upper - DEFAULT_SPEC.joint("j4").lower


def test_drive_ratios_and_speeds_match_the_spec():
    assert REQ["slew"].gear_ratio == DEFAULT_SPEC.slew_drive.gear_ratio
    assert REQ["rotator"].gear_ratio == DEFAULT_SPEC.rotator_drive.gear_ratio
    assert REQ["grapple"].arm_m == DEFAULT_SPEC.grapple_drive.lever_m
    speeds = dict(zip(("j1", "j2", "j3", "j4", "j7", "j8"), DEFAULT_SPEC.action_speed))
    for r in JOINT_REQUIREMENTS:
        assert math.isclose(r.speed, speeds[r.joint.split("+")[0]], rel_tol=1e-9), r.name
