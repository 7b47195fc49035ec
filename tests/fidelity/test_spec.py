"""The machine spec against the paper's tables, and its validation."""

import math
from dataclasses import replace

import pytest

from fidelity.spec import DEFAULT_SPEC, ForwarderSpec, JointSpec, SpecError, hook_position_m

PAPER_LIMITS_DEG = {  # paper table "fwdJoints" (j4 in metres)
    "j1": (-70, 70), "j2": (-30, 40), "j3": (-30, 40), "j4": (0.0, 1.5), "j5": (-90, 120),
    "j6": (-90, 90), "j7": (0, 180), "j8": (-45, 30), "j9": (-45, 30),
}
PAPER_MASSES_KG = {  # paper table "fwdBodies"
    "base": 1500, "pillar": 158, "boom": 171, "jib": 132, "extension": 75, "hook": 16, "rotator": 12,
    "grapple": 50, "jaw_left": 40, "jaw_right": 40,
}


def test_joint_limits_match_paper_table():
    for j in DEFAULT_SPEC.joints:
        lo, hi = PAPER_LIMITS_DEG[j.name]
        if j.kind == "slide":
            assert (j.lower, j.upper) == (lo, hi)
        else:
            assert math.degrees(j.lower) == pytest.approx(lo) and math.degrees(j.upper) == pytest.approx(hi)
    assert [j.name for j in DEFAULT_SPEC.joints if not j.active] == ["j5", "j6"]
    assert DEFAULT_SPEC.joint("j4").kind == "slide"


def test_masses_match_paper_table():
    for link in DEFAULT_SPEC.links:
        assert link.mass_kg == PAPER_MASSES_KG[link.name]


def test_geometry_from_urdf():
    g = DEFAULT_SPEC.geometry
    assert g.boom_length_m == 3.37
    assert 2 * g.jaw_pivot_half_spacing_m == pytest.approx(0.56)
    assert DEFAULT_SPEC.max_reach_m == pytest.approx(6.42, abs=0.01)  # URDF-derived ≈ 6.4 m
    # hook joint straight out: j2 = -20° (boom horizontal), j3 = +85° (jib in line), telescope out
    q = [0.0, -math.radians(20), math.radians(85), 1.5, 0, 0, 0, 0, 0]
    import numpy as np

    p = hook_position_m(DEFAULT_SPEC, np.array(q))
    assert p[0] == pytest.approx(6.42, abs=1e-6) and p[2] == pytest.approx(g.slew_height_m + g.pillar_height_m)


def test_log_is_realistic():
    log = DEFAULT_SPEC.log
    assert 3.0 <= log.length_m <= 5.0 and 0.1 <= log.radius_m <= 0.3
    assert 200 < log.mass_kg < 300  # 4 m x Ø0.30 m green softwood


def test_points_inside_bunk():
    b, tgt, unl = DEFAULT_SPEC.bunk, DEFAULT_SPEC.target_point_m, DEFAULT_SPEC.unloading_point_m
    assert b.x_min_m < tgt[0] < b.x_max_m and tgt[2] == pytest.approx(b.floor_top_z_m + DEFAULT_SPEC.log.radius_m)
    assert unl[2] > b.stake_top_z_m and unl[0] == tgt[0]


def test_min_above_max_is_rejected():
    joints = list(DEFAULT_SPEC.joints)
    joints[1] = JointSpec("j2", "hinge", 0.5, 0.1, True)
    with pytest.raises(SpecError, match="j2: lower limit"):
        replace(DEFAULT_SPEC, joints=tuple(joints))


def test_log_that_does_not_fit_is_rejected():
    with pytest.raises(SpecError, match="does not fit in the bunk"):
        DEFAULT_SPEC.with_log(length_m=6.0)
    with pytest.raises(SpecError, match="radius > 0"):
        DEFAULT_SPEC.with_log(radius_m=0.0)


def test_cylinder_mounts_have_positive_stroke():
    from fidelity.kinematics import cylinder_length_m

    for mount in (DEFAULT_SPEC.lift_cylinder, DEFAULT_SPEC.tilt_cylinder):
        j = DEFAULT_SPEC.joint(mount.joint)
        lengths = [cylinder_length_m(DEFAULT_SPEC, mount, v) for v in (j.lower, j.upper)]
        assert min(lengths) >= mount.dead_length_m  # never shorter than the closed cylinder
        assert 0.2 < max(lengths) - min(lengths) < 1.0  # a real stroke
    assert isinstance(DEFAULT_SPEC, ForwarderSpec)
