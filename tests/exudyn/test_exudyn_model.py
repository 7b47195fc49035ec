"""Kinematics, static initialization and hydraulic coupling of the Exudyn forwarder (fast physics checks)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from fidelity.backend import ModelIndex
from fidelity.exudyn.actuation import ActuationConfig, ActuationError, CylinderKinematics
from fidelity.exudyn.model import EXUDYN_STEP_S, ContactConfig, ExudynForwarderModel, ExudynModelConfig, joint_frames
from fidelity.exudyn.sim import ExudynSimConfig, ExudynWorld
from fidelity.kinematics import cylinder_length_m
from fidelity.lowfi import mjcf
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD

SPEC = DEFAULT_SPEC


def _hanging(q: np.ndarray) -> np.ndarray:
    q = q.copy()
    q[4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2])
    q[5] = 0.0
    return q


def test_grapple_fk_matches_mujoco_within_1mm():
    model = ExudynForwarderModel(SPEC, ExudynModelConfig(contact=ContactConfig(enabled=False)))
    mm = mjcf.build_model(SPEC)
    d = mujoco.MjData(mm)
    ix = ModelIndex.of(mm)
    rng = np.random.default_rng(1)
    lo = np.array([j.lower for j in SPEC.joints])
    hi = np.array([j.upper for j in SPEC.joints])
    worst_p = worst_r = 0.0
    for _ in range(100):
        q = lo + (hi - lo) * rng.random(9)
        model.set_state(q, np.zeros(9), np.array([3.0, 4.0, 0.15, 1.0, 0.0, 0.0, 0.0]))
        d.qpos[ix.crane_qpos] = q
        mujoco.mj_kinematics(mm, d)
        worst_p = max(worst_p, np.abs(model.marker_position(model.mGrapple) - d.xpos[ix.grapple_body]).max(),
                      np.abs(model.marker_position(model.mTCP) - d.site_xpos[ix.tcp_site]).max(),
                      np.abs(model.marker_position(model.mTips[1]) - d.site_xpos[ix.jaw_tip_sites[1]]).max())
        worst_r = max(worst_r, np.abs(model.grapple_rotation() - d.xmat[ix.grapple_body].reshape(3, 3)).max())
    assert worst_p < 1e-3
    assert worst_r < 1e-4


def _plane_length(mount, q: float) -> float:
    """Independent check: the bushing distance in the crane plane (x, z) from the spec's geometry."""
    g = SPEC.geometry
    if mount.joint == "j2":
        pivot, ang = np.array([g.pillar_offset_m, g.pillar_height_m]), BOOM_ELEVATION_AT_ZERO_RAD + q
    else:
        pivot, ang = np.array([g.boom_length_m, 0.0]), JIB_ANGLE_AT_ZERO_RAD + q
    a = np.array([mount.base_point_m[0], mount.base_point_m[2]]) - pivot
    c, s = math.cos(ang), math.sin(ang)
    bx, bz = mount.rod_point_m[0], mount.rod_point_m[2]
    return float(np.linalg.norm(np.array([c * bx - s * bz, s * bx + c * bz]) - a))


def test_cylinder_closed_loop_geometry_matches_spec_and_is_consistent():
    frames = joint_frames(SPEC)
    for mount in (SPEC.lift_cylinder, SPEC.tilt_cylinder):
        kin = CylinderKinematics(frames, mount)
        for q in np.linspace(SPEC.joint(mount.joint).lower, SPEC.joint(mount.joint).upper, 7):
            length, arm = kin.length(q)
            assert length == pytest.approx(_plane_length(mount, q), abs=1e-12) == cylinder_length_m(SPEC, mount, q)
            num = (kin.length(q + 1e-6)[0] - kin.length(q - 1e-6)[0]) / 2e-6
            assert arm == pytest.approx(num, rel=1e-5)
    # the moment arm varies with the angle, as on the real crane
    kin = CylinderKinematics(frames, SPEC.lift_cylinder)
    arms = [kin.length(q)[1] for q in (-0.5, 0.0, 0.5)]
    assert max(arms) / min(arms) > 1.5


def test_gravity_torques_hold_the_crane():
    model = ExudynForwarderModel(SPEC, ExudynModelConfig(contact=ContactConfig(enabled=False)))
    q = _hanging(np.array([0.3, 0.1, -0.1, 0.6, 0, 0, 1.0, -0.2, -0.2]))
    model.set_state(q, np.zeros(9), np.array([3.0, 4.0, 2.0, 1.0, 0.0, 0.0, 0.0]))
    model.set_joint_forces(-model.gravity_torques(q))
    assert model.advance(0.5)
    assert np.abs(model.crane_q() - q).max() < 1e-5
    model.set_state(q, np.zeros(9), np.array([3.0, 4.0, 2.0, 1.0, 0.0, 0.0, 0.0]))
    model.set_joint_forces(np.zeros(9))
    assert model.advance(0.5)
    assert model.crane_q()[1] < q[1] - 0.05  # without the torques the boom falls


def _world(backend: str, contact: bool = False) -> ExudynWorld:
    cfg = ExudynSimConfig(model=ExudynModelConfig(step_s=2e-3, contact=ContactConfig(enabled=contact)),
                          actuation=ActuationConfig(backend=backend))
    return ExudynWorld(SPEC, cfg)


Q_HOLD = _hanging(np.array([0.4, 0.15, 0.05, 0.7, 0, 0, 1.2, -0.3, -0.3]))
LOG_AWAY = np.array([3.0, 4.0, 0.155, 1.0, 0.0, 0.0, 0.0])


def test_static_hold_with_closed_valves_drifts_less_than_5mm_in_5s():
    w = _world("hydraulic")
    w.reset(Q_HOLD, LOG_AWAY)
    w.act.valve_override = np.zeros(6)
    p0 = w.state_row()["p_gb"]
    for _ in range(56):  # 5.04 s
        assert w.step(), w.error
    drift = np.linalg.norm(w.state_row()["p_gb"] - p0)
    assert drift < 5e-3
    # and the static initialization is what holds it: zero pressures let it sag
    w2 = _world("hydraulic")
    w2.reset(Q_HOLD, LOG_AWAY)
    from hydraulics.actuator import ActuatorState

    for a in w2.act.actuators:
        a.reset(ActuatorState(1e6, 1e6))
    w2.act.valve_override = np.zeros(6)
    for _ in range(12):
        assert w2.step(), w2.error
    assert np.linalg.norm(w2.state_row()["p_gb"] - p0) > 2 * drift


def test_valve_step_gives_hydraulic_lag_and_pressure_rise():
    """Boom-lift valve step from static hold: the piston pressure rises above the holding pressure (acceleration of
    the boom), the boom starts with a lag (spool + compression) and then rises at the library's full-opening speed."""
    w = _world("hydraulic")
    w.reset(Q_HOLD, LOG_AWAY)
    u = np.zeros(6)
    u[1] = 1.0
    w.act.valve_override = u
    pa_hold = w.act.actuators[1].get_state().pressure_a_pa
    assert w.step(), w.error
    pa1 = w.act.last.pressure_a_pa[1]
    assert pa1 > pa_hold + 1e5
    _, _, arm = w.act.kinematics(w.state_row()["crane_q"], np.zeros(9))
    full_rate = w.act.speed_ext[1] / arm[1]  # joint rate at full opening, rad/s
    dq = w.state_row()["crane_q"][1] - Q_HOLD[1]
    assert 0.0 < dq < 0.9 * full_rate * 0.09  # lag: less than full speed over the first period
    for _ in range(3):
        assert w.step(), w.error
    qd2 = w.state_row()["crane_q"][1]
    rate = w.state_row()["qd"][1]
    assert 0.6 * full_rate < rate < 1.1 * full_rate, (rate, full_rate)
    assert qd2 > Q_HOLD[1]


def test_peak_pressure_below_relief_under_aggressive_commands():
    w = _world("hydraulic")
    w.reset(Q_HOLD, LOG_AWAY)
    rng = np.random.default_rng(0)
    for k in range(20):
        w.act.valve_override = np.sign(rng.standard_normal(6))
        assert w.step(), w.error
    relief = w.act.supply.relief_pressure_pa
    assert 0.3 * relief < w.act.max_pressure_pa <= relief * (1 + 1e-9)


def test_reachable_range_and_bad_backend_are_clear_errors():
    w = _world("hydraulic")
    for j in ("j2", "j3"):  # the library's lift/tilt strokes (0.68 / 0.40 m) cover the spec's joint ranges
        lo, hi = w.act.reachable_joint_range(j)
        assert lo == pytest.approx(SPEC.joint(j).lower, abs=1e-3)
        assert hi == pytest.approx(SPEC.joint(j).upper, abs=1e-3)
    with pytest.raises(ActuationError, match="back-end"):
        ActuationConfig(backend="magic")
    assert math.isfinite(hi)


def test_exudyn_step_is_defined_once_and_disagreeing_steps_are_refused():
    """The model's step and the actuation's coupling step default to the one Exudyn step (the default command
    lines' 2 ms); a sim config with two different steps is refused."""
    cfg = ExudynSimConfig()
    assert cfg.model.step_s == cfg.actuation.coupling_step_s == EXUDYN_STEP_S == 2.0e-3
    with pytest.raises(ValueError, match="the Exudyn step is the coupling step"):
        ExudynSimConfig(model=ExudynModelConfig(step_s=1e-3))
    ExudynSimConfig(model=ExudynModelConfig(step_s=1e-3), actuation=ActuationConfig(coupling_step_s=1e-3))
