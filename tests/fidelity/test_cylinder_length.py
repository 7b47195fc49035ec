"""The cylinder length through the mount geometry has one Python implementation
(:meth:`fidelity.kinematics.CylinderKinematics.length`); the C version of the Exudyn hot path and the Warp version
of the hydraulic mujoco-warp env are bound to it here at many joint values."""

import ctypes

import numpy as np
import pytest
import warp as wp

from fidelity.exudyn.actuation import ActuationConfig, HydraulicActuation
from fidelity.kinematics import CylinderKinematics, cylinder_length_m, joint_frames
from fidelity.lowfi.hydraulics.crane import kernels
from fidelity.spec import DEFAULT_SPEC

SPEC = DEFAULT_SPEC
FRAMES = joint_frames(SPEC)
MOUNTS = (SPEC.lift_cylinder, SPEC.tilt_cylinder)
N = 257


def _joint_values(mount) -> np.ndarray:
    j = SPEC.joint(mount.joint)
    return np.linspace(j.lower - 0.2, j.upper + 0.2, N)


def _python(mount, qs) -> tuple[np.ndarray, np.ndarray]:
    kin = CylinderKinematics(FRAMES, mount)
    out = np.array([kin.length(float(q)) for q in qs])
    return out[:, 0], out[:, 1]


def test_spec_level_length_is_the_kinematics_one():
    for mount in MOUNTS:
        qs = _joint_values(mount)
        length, _ = _python(mount, qs)
        assert [cylinder_length_m(SPEC, mount, float(q)) for q in qs] == length.tolist()
    assert cylinder_length_m(SPEC, SPEC.telescope_cylinder, 0.7) == SPEC.telescope_cylinder.dead_length_m + 0.7


def test_compiled_c_length_matches_python():
    act = HydraulicActuation(SPEC, FRAMES, ActuationConfig(), compiled=True)
    cs = act.compiled_step
    if cs is None:
        pytest.skip("compiled actuation library not available")
    idx = {"j2": 1, "j3": 2}
    for mount in MOUNTS:
        qs = _joint_values(mount)
        length, rate = _python(mount, qs)
        for q_val, l_ref, a_ref in zip(qs, length, rate):
            q, qd = np.zeros(9), np.zeros(9)
            q[idx[mount.joint]] = q_val
            goal, goal_rate = np.zeros(7), np.zeros(7)
            u, pos, vel, arm = np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6)
            cs.lib.fwd_actuation_inputs(cs._p[0], goal.ctypes.data, goal_rate.ctypes.data, q.ctypes.data,
                                        qd.ctypes.data, None, ctypes.c_double(0.0), u.ctypes.data, pos.ctypes.data,
                                        vel.ctypes.data, arm.ctypes.data)
            k = idx[mount.joint]
            assert pos[k] + mount.dead_length_m == pytest.approx(l_ref, rel=1e-13, abs=1e-13)
            assert arm[k] == pytest.approx(a_ref, rel=1e-12, abs=1e-13)


def test_warp_length_matches_python():
    """Warp's kinematics (float64) on rows written from the Python kinematics' own frames (the env's rows come
    from the MJCF body tree, written with 6 significant digits; tests/fidelity/test_hydraulic_env.py binds those)."""
    k = kernels("float64")
    rows = np.array([np.concatenate([np.asarray(c.frame.rotation, dtype=float).reshape(9), c.frame.axis, c.rod,
                                     c.offset - c.base, [c.mount.dead_length_m]])
                     for c in (CylinderKinematics(FRAMES, m) for m in MOUNTS)])
    q7 = np.zeros((N, 7))
    q7[:, 1], q7[:, 2] = _joint_values(MOUNTS[0]), _joint_values(MOUNTS[1])
    with wp.ScopedDevice("cpu"):
        g = wp.array(rows, dtype=wp.float64)
        q, qd = wp.array(q7, dtype=wp.float64), wp.zeros((N, 7), dtype=wp.float64)
        goal = wp.zeros((N, 7), dtype=float)
        override = wp.full((N, 6), 0.0, dtype=wp.float64)
        jaw_lower = wp.array([SPEC.joint(j).lower for j in SPEC.grapple_drive.joints], dtype=wp.float64)
        tau = wp.array(np.ones(7), dtype=wp.float64)
        speeds = wp.array(np.ones(6), dtype=wp.float64)
        u, pos, vel, probe, arm = (wp.zeros((N, 6), dtype=wp.float64) for _ in range(5))
        f64 = wp.float64
        wp.launch(k.inputs, dim=(N, 6), inputs=[g, q, qd, goal, goal, override, f64(0.0), f64(0.09), jaw_lower,
                                                f64(SPEC.grapple_drive.lever_m), tau, f64(1.0), speeds, speeds,
                                                f64(1e-3)],
                  outputs=[u, pos, vel, probe, arm])
    for c, mount in enumerate(MOUNTS):
        length, rate = _python(mount, q7[:, c + 1])
        np.testing.assert_allclose(pos.numpy()[:, c + 1] + mount.dead_length_m, length, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(arm.numpy()[:, c + 1], rate, rtol=1e-12, atol=1e-13)
