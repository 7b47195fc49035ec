"""Penalty contact of the Exudyn forwarder: resting log, grasp–lift–slew with the hydraulic crane, force law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fidelity.exudyn.contact import ContactModelError, LogContactModel, PenaltyContactConfig, ground_box
from fidelity.exudyn.env import make_sim_config
from fidelity.exudyn.model import JAW_LINKS, forward_kinematics, matrix_to_quat, rot_z
from fidelity.exudyn.sim import ExudynWorld
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD

SPEC = DEFAULT_SPEC
R = SPEC.log.radius_m
ACTIVE = [0, 1, 2, 3, 6, 7, 8]


def _hang(q: np.ndarray) -> np.ndarray:
    q = q.copy()
    q[4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2])
    q[5] = 0.0
    return q


def _tcp(world: ExudynWorld, q: np.ndarray) -> np.ndarray:
    g = SPEC.geometry
    rg, pg = forward_kinematics(world.model.frames, q)[6]
    return pg + rg @ np.array([0.0, 0.0, -g.jaw_pivot_drop_m - g.grasp_depth_m])


def _pose_with_tcp(tcp_m: np.ndarray, j4_m: float, j7: float, jaw: float) -> np.ndarray:
    """Hanging crane pose whose TCP is at ``tcp_m`` (world), from the oracle's closed-form hook IK."""
    import torch

    from fidelity.oracle import CraneIK

    hook = np.asarray(tcp_m, dtype=float) + np.array([0.0, 0.0, SPEC.geometry.hook_to_tcp_m])
    qa, ok = CraneIK(SPEC, torch.device("cpu")).solve(torch.tensor(hook[None]), torch.tensor([j4_m]))
    assert bool(ok[0])
    j1, j2, j3, j4 = qa[0].double().numpy()
    return _hang(np.array([j1, j2, j3, j4, 0.0, 0.0, j7, jaw, jaw]))


def test_log_rests_on_ground_and_in_bunk_at_its_radius():
    w = ExudynWorld(SPEC, make_sim_config("ideal"))
    q = _hang(np.array([0.0, 0.3, 0.0, 0.0, 0, 0, 1.0, -0.7, -0.7]))
    for pose, floor_z in ((np.array([3.0, 4.0, R + 0.05, *matrix_to_quat(rot_z(0.3))]), 0.0),
                          (np.array([3.1, 0.0, SPEC.bunk.floor_top_z_m + R + 0.05, 1.0, 0.0, 0.0, 0.0]),
                           SPEC.bunk.floor_top_z_m)):
        w.reset(q, pose)
        for _ in range(15):  # 1.35 s: dropped from 5 cm, settles
            w.set_goal(q[ACTIVE])
            assert w.step(), w.error
        p = w.model.log_pose()
        v, om = w.model.log_velocity()
        pen = floor_z + R - p[2]
        assert 0.0 < pen < 2e-3  # mm-level penetration: m g / (n k) = 0.6 mm
        assert np.linalg.norm(p[:2] - pose[:2]) < 1e-3  # no creep
        assert np.abs(v).max() < 1e-3 and np.abs(om).max() < 1e-3
        assert abs(abs(p[3:] @ pose[3:]) - 1.0) < 1e-6  # orientation kept


def test_closed_grapple_holds_log_while_lifting_and_slewing():
    """The log is released inside the closed cage (tips meeting under it), drops onto the tines, is lifted 0.6 m
    and slewed at full speed; it stays in the cage. Hydraulic crane (lifting off the ground: oracle test)."""
    w = ExudynWorld(SPEC, make_sim_config("hydraulic"))
    j8_closed = SPEC.joint("j8").upper
    xy = np.array([3.6, 1.6])
    q = _pose_with_tcp(np.r_[xy, 1.2], 1.0, 1.2, j8_closed)
    tcp = _tcp(w, q)
    assert np.abs(tcp - np.r_[xy, 1.2]).max() < 1e-3  # IK and Exudyn FK agree
    yaw = q[0] + q[6]  # hanging grapple: jaw-closing plane yaw = j1 + j7, log along grapple x
    w.reset(q, np.array([tcp[0], tcp[1], tcp[2] + 0.05, *matrix_to_quat(rot_z(yaw))]))
    goal = q[ACTIVE].copy()
    dt = w.control_dt_s
    speed = np.array(SPEC.action_speed)
    q_lift = _pose_with_tcp(np.r_[xy, 1.8], q[3], q[6], j8_closed)
    for k in range(30):
        goal[:4] = q[:4] + (q_lift[:4] - q[:4]) * min(max(k - 5, 0) / 20, 1.0)
        w.set_goal(goal)
        assert w.step(), w.error
    row = w.state_row()
    # the log rocks in the closed cage: which jaws touch it at one instant is chaotic (one or both), so only
    # "carried by the jaws" is asserted
    assert row["jaw_contact"].any()
    assert row["p_l"][2] > 1.2 + 0.4, row["p_l"]  # lifted with the grapple
    assert np.linalg.norm(row["p_l"] - row["p_gb"]) < 0.12
    # slew at full speed for 2.2 s (25°/s, ≈ 55°), the log stays in the cage
    worst = 0.0
    for k in range(25):
        goal[0] = min(goal[0] + speed[0] * dt, SPEC.joint("j1").upper)
        w.set_goal(goal)
        assert w.step(), w.error
        row = w.state_row()
        worst = max(worst, float(np.linalg.norm(row["p_l"] - row["p_gb"])))
    assert row["crane_q"][0] > q[0] + 0.8  # slewed
    # the log bouncing in the cage is chaotic: ±1 µm on the initial log height moves ``worst`` from 0.114 m to
    # 0.157–0.177 m with the original implementation (marker loads on the jaw links); the generalized-force
    # coupling of the link wrenches gives 0.160 m here. 0.2 m still means "in the cage" (jaw tip spacing)
    assert worst < 0.2, worst
    assert row["p_l"][2] > 1.6
    assert w.model.last_contact.max_penetration_m < 0.03  # log vs jaws: cm-level at most while slewing


def test_force_law_normal_friction_and_bad_config():
    cfg = PenaltyContactConfig()
    model = LogContactModel(SPEC, [ground_box(SPEC)], [], {}, cfg)
    n = len(model.axis_x_m)
    pen = 1e-3
    pos, rot = np.array([0.0, 0.0, R - pen]), np.eye(3)
    res = model.compute(pos, rot, np.zeros(3), np.zeros(3), None, 2e-3)
    assert res.log_force == pytest.approx([0.0, 0.0, n * cfg.stiffness_n_m * pen], rel=1e-9)
    assert np.abs(res.log_torque).max() < 1e-9
    # sliding along x: friction saturates at μ·f_n and opposes the motion
    model.reset()
    for _ in range(50):
        res = model.compute(pos, rot, np.array([0.5, 0.0, 0.0]), np.zeros(3), None, 2e-3)
    mu = max(SPEC.ground_friction, SPEC.log.friction)
    assert res.log_force[0] == pytest.approx(-mu * res.log_force[2], rel=1e-6)
    # a small tangential creep is held by the stick spring (no slip below μ·f_n)
    model.reset()
    res = model.compute(pos, rot, np.array([1e-3, 0.0, 0.0]), np.zeros(3), None, 2e-3)
    assert 0.0 > res.log_force[0] > -mu * res.log_force[2]
    with pytest.raises(ContactModelError):
        PenaltyContactConfig(stiffness_n_m=0.0)
    assert math.isfinite(res.max_penetration_m) and res.max_penetration_m == pytest.approx(pen)
    assert JAW_LINKS == (7, 8)
