"""The compiled hot path (fidelity/exudyn/_compiled) against the numpy/Python reference implementations."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fidelity.exudyn._compiled import build
from fidelity.exudyn._compiled.tree import CompiledTree
from fidelity.exudyn.actuation import FUNCTIONS, ActuationConfig, HydraulicActuation
from fidelity.exudyn.env import make_sim_config
from fidelity.exudyn.model import (
    ContactConfig,
    ExudynForwarderModel,
    ExudynModelConfig,
    forward_kinematics,
    joint_frames,
    quat_to_matrix,
)
from fidelity.exudyn.sim import ExudynWorld
from fidelity.spec import DEFAULT_SPEC
from hydraulics import ActuatorState
from hydraulics._core import binding as core
from tests.exudyn.reference_trajectory import Q0, reset_scenario  # the shared scripted scenario
from tests.hydraulics.reference_integrator import reference_circuit_step

SPEC = DEFAULT_SPEC
RTOL = 1e-9
#: against the Python oracle, which integrates the cavitation compliance by adaptive quadrature (the core by
#: fixed Gauss-Legendre panels, 1e-9 relative)
RTOL_ORACLE = 1e-8

pytestmark = pytest.mark.skipif(build.load() is None, reason="no C compiler: the compiled path is not built")


def _close(a, b, scale_floor: float = 1.0) -> float:
    """Max |a − b| relative to max(|a|, floor) (elementwise)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(a), scale_floor))) if a.size else 0.0


def _hydraulic_pair():
    frames = joint_frames(SPEC)
    ref = HydraulicActuation(SPEC, frames, ActuationConfig(), compiled=False)
    nat = HydraulicActuation(SPEC, frames, ActuationConfig())
    assert ref.compiled_step is None and nat.compiled_step is not None
    return ref, nat


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_actuation_circuit_matches_reference_oracle(seed):
    """The core compiled into the Exudyn library, driven through fwd_actuation_step (fixed valve commands), against
    the Python test oracle: random states and commands, several steps each, incl. relief, cavitation, end stops and
    saturated flow sharing."""
    _, nat = _hydraulic_pair()
    cfgs = [nat.configs[n] for n in FUNCTIONS]
    lay = core.layout()
    out_of = {n: i for i, n in enumerate(lay.output)}
    relief, floor = nat.supply.relief_pressure_pa, cfgs[0].fluid.cavitation_floor_pa
    rng = np.random.default_rng(seed)
    seen = dict(relief=0, floor=0, stop=0, saturated=0)
    for trial in range(60):
        u = np.clip(rng.uniform(-1.5, 1.5, 6), -1, 1) * (rng.random(6) > 0.2)
        all_open = trial % 4 == 0  # every valve fully open: the pump saturates (sum of rated flows > Q_max)
        if all_open:
            u = np.sign(rng.uniform(-1, 1, 6))
        states = []
        for a, uk in zip(nat.actuators, u):
            st = ActuatorState(*rng.uniform(1e3, 2.7e7, 2), uk if all_open else rng.uniform(-1, 1),
                               0.0 if all_open else rng.uniform(-5, 5))  # pressures incl. beyond the relief
            a.set_state(st)
            states.append([st.pressure_a_pa, st.pressure_b_pa, st.spool_position, st.spool_velocity_1_s])
        nat.valve_override = u
        q = Q0 + 0.4 * rng.standard_normal(9)
        qd = rng.normal(0, 0.5, 9)
        for _ in range(4):
            res = nat.step(np.zeros(7), np.zeros(7), q, qd, 2e-3)
            pos, vel, _ = nat.kinematics(q, qd)  # the Python kinematics: the same actuator positions as the C ones
            ref, ref_totals = reference_circuit_step(cfgs, nat.supply, states, nat.valve_override, pos, vel, 2e-3)
            got = nat.compiled_step.circuit_out
            for j in range(6):
                row = dict(zip(lay.output, got[j * len(lay.output):(j + 1) * len(lay.output)].tolist()))
                err = max(abs(row[n] - ref[n][j]) / max(abs(ref[n][j]), 1e-5 if n.endswith("m3_s") else 1e2)
                          for n in ("force", "pressure_a_pa", "pressure_b_pa", "flow_a_m3_s", "meter_in_flow_m3_s"))
                assert err <= RTOL_ORACLE, (trial, j, err)
            assert res.pump_power_w == pytest.approx(ref_totals["pump_power_w"], rel=RTOL_ORACLE, abs=1e-6)
            np.testing.assert_allclose(res.pressure_a_pa, ref["pressure_a_pa"], rtol=RTOL_ORACLE)
            for s_ref, a in zip(states, nat.actuators):
                st = a.get_state()
                assert st.pressure_b_pa == pytest.approx(s_ref[1], rel=RTOL_ORACLE)
                assert st.spool_velocity_1_s == pytest.approx(s_ref[3], rel=RTOL_ORACLE, abs=1e-9)
            p = np.r_[res.pressure_a_pa, res.pressure_b_pa]
            seen["relief"] += int(np.any(np.isclose(p, relief)))
            seen["floor"] += int(np.any(np.isclose(p, floor)))
            seen["stop"] += int(any(abs(got[j * len(lay.output) + out_of["end_stop"]]) > 0 for j in range(6)))
            seen["saturated"] += int(got[6 * len(lay.output) + lay.total.index("flow_scale")] < 1.0)
            q = q + qd * 2e-3
    assert all(v > 0 for v in seen.values()), seen  # the cases the test is meant to cover were exercised


def test_compiled_actuation_step_matches_python_servo_and_circuit():
    """Kinematics + servo + circuit + joint torques (HydraulicActuation.step) over random poses/goals: the C servo
    layer and the core compiled into the Exudyn library vs the Python servo layer and the hydraulics package's
    core library."""
    ref, nat = _hydraulic_pair()
    model = ExudynForwarderModel(SPEC)
    g = model.gravity_torques(Q0)
    ref.reset(Q0, g)
    nat.reset(Q0, g)
    rng = np.random.default_rng(3)
    for k in range(300):
        q = Q0 + 0.2 * rng.standard_normal(9)
        qd = rng.standard_normal(9)
        goal = q[[0, 1, 2, 3, 6, 7, 8]] + 0.3 * rng.standard_normal(7)
        rate = rng.standard_normal(7)
        if k % 50 == 25:  # fixed valve commands (tests drive the actuators this way)
            ref.valve_override = nat.valve_override = rng.uniform(-1, 1, 6)
        elif k % 50 == 30:
            ref.valve_override = nat.valve_override = None
        a, b = ref.step(goal, rate, q, qd, 2e-3), nat.step(goal, rate, q, qd, 2e-3)
        assert _close(a.tau, b.tau) <= RTOL and _close(a.valve, b.valve) <= RTOL
        assert _close(a.pressure_a_pa, b.pressure_a_pa) <= RTOL and _close(a.pressure_b_pa, b.pressure_b_pa) <= RTOL
        assert abs(a.pump_power_w - b.pump_power_w) <= RTOL * max(1.0, abs(a.pump_power_w))
    assert ref.max_pressure_pa == pytest.approx(nat.max_pressure_pa, rel=RTOL)
    for s0, s1 in zip(ref.get_state(), nat.get_state()):  # the core state blocks of both actuation objects
        assert s0.pressure_a_pa == pytest.approx(s1.pressure_a_pa, rel=RTOL) and s0.time_s == pytest.approx(s1.time_s)


def _contact_inputs(model, rng, kind: str):
    q = Q0 + 0.3 * rng.standard_normal(9)
    fr = forward_kinematics(model.frames, q)
    gp = fr[6][1]
    links = {k: (fr[k][0], fr[k][1], rng.standard_normal(3), rng.standard_normal(3)) for k in model.contact.links}
    r = SPEC.log.radius_m
    if kind == "grapple":  # log in / around the jaws: moving boxes, jaw flags
        pos = gp + np.array([0.0, 0.0, -0.5]) + 0.25 * rng.standard_normal(3)
    elif kind == "ground":  # lying on the ground, some points penetrating
        pos = np.array([rng.uniform(-3, 5), rng.uniform(-3, 3), r - rng.uniform(-0.01, 0.02)])
    elif kind == "bunk":  # in the bunk: floor, stakes
        pos = np.array([rng.uniform(2.5, 4.0), rng.uniform(-1.2, 1.2), SPEC.bunk.floor_top_z_m + r - 0.01])
    else:  # in the air: contact off
        pos = np.array([rng.uniform(2, 4), rng.uniform(-1, 1), rng.uniform(4.0, 6.0)])
    return pos, quat_to_matrix(rng.standard_normal(4)), rng.standard_normal(3), rng.standard_normal(3), links, gp


@pytest.mark.parametrize("kind", ["grapple", "ground", "bunk", "free"])
def test_compiled_contact_matches_numpy_reference(kind):
    """Contact forces, link wrenches, flags and the friction stick state vs the numpy code, over sequences of
    random states (stick and slip), with and without the grapple/jaw links (links=None: far from the grapple)."""
    model = ExudynForwarderModel(SPEC)
    cm = model.contact
    nat = cm.compiled_step
    assert nat is not None
    rng = np.random.default_rng({"grapple": 0, "ground": 1, "bunk": 2, "free": 3}[kind])
    active = jaw = 0
    state = lambda: [cm._u_static.copy(), cm._u_moving.copy(), cm._u_tine_buf.copy()]  # noqa: E731
    for trial in range(400):
        pos, rot, vel, om, links, gp = _contact_inputs(model, rng, kind)
        if trial % 5 == 4 or kind == "free":  # far from the grapple: static boxes only
            links = None
        before = state()
        cm.compiled_step = None
        a = cm.compute(pos, rot, vel, om, links, 2e-3, grapple_pos=gp)
        ua = state()
        cm._u_static[:], cm._u_moving[:], cm._u_tine_buf[:] = before
        cm.compiled_step = nat
        b = cm.compute(pos, rot, vel, om, links, 2e-3, grapple_pos=gp)
        scale = max(1.0, float(np.abs(a.log_force).max()))
        assert np.abs(a.log_force - b.log_force).max() <= RTOL * scale
        assert np.abs(a.log_torque - b.log_torque).max() <= RTOL * max(1.0, float(np.abs(a.log_torque).max()))
        for k in a.link_wrench:
            for x, y in zip(a.link_wrench[k], b.link_wrench[k]):
                assert np.abs(x - y).max() <= RTOL * max(1.0, float(np.abs(x).max()))
        assert a.n_active == b.n_active and (a.jaw_contact == b.jaw_contact).all()
        assert a.max_penetration_m == pytest.approx(b.max_penetration_m, rel=RTOL, abs=1e-15)
        for x, y in zip(ua, state()):
            assert np.abs(x - y).max() <= RTOL * max(1e-6, float(np.abs(x).max()))
        active += a.n_active > 0
        jaw += bool(a.jaw_contact.any())
    if kind == "free":
        assert active == 0
    else:
        assert active > 50
    if kind == "grapple":
        assert jaw > 20


def _world(backend: str, contact: bool, compiled: bool) -> ExudynWorld:
    w = ExudynWorld(SPEC, replace(make_sim_config(backend, contact=contact),
                                  hot_path="compiled" if compiled else "reference"))
    assert (w.coupling is not None) == compiled
    return w


def test_compiled_link_states_and_joint_forces_match_exudyn_and_numpy():
    """fwd_link_states vs Exudyn's marker outputs; fwd_joint_forces vs ExudynForwarderModel.contact_joint_forces."""
    w = _world("hydraulic", True, True)
    m, cp = w.model, w.coupling
    rng = np.random.default_rng(5)
    for _ in range(20):
        q, qd = Q0 + 0.3 * rng.standard_normal(9), rng.standard_normal(9)
        m.set_state(q, qd, np.array([4.0, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0]))
        sd = m.mbs.systemData
        cp.evaluate(np.asarray(sd.GetODE2Coordinates(), dtype=float),
                    np.asarray(sd.GetODE2Coordinates_t(), dtype=float), 2e-3)
        np.testing.assert_allclose(cp.q, m.crane_q(), rtol=1e-12, atol=1e-14)
        for k, (r, o, v, om) in m.link_states().items():
            ls = cp.link_states[k]
            for x, y in ((ls[:9], r.reshape(9)), (ls[9:12], o), (ls[12:15], v), (ls[15:18], om)):
                np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12)
        wrench = {k: (rng.standard_normal(3) * 1e3, rng.standard_normal(3) * 1e2) for k in m.contact.links}
        ref = m.contact_joint_forces(wrench)
        got = np.zeros(9)
        lib = build.load()
        links = np.array(list(wrench), dtype=np.int32)
        wr = np.ascontiguousarray([np.r_[f, t] for f, t in wrench.values()])
        import ctypes

        lib.fwd_joint_forces(ctypes.byref(cp.tree), cp.link_states.ctypes.data, len(links), links.ctypes.data,
                             wr.ctypes.data, got.ctypes.data)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
        np.testing.assert_allclose(cp.passive_tau, m.passive_limit_torque(m.crane_q(), m.crane_qd()), rtol=1e-12)


def _run(backend: str, contact: bool, compiled: bool, grasp: bool, n: int = 6) -> np.ndarray:
    w = _world(backend, contact, compiled)
    q = reset_scenario(w, grasp)
    amp = np.array([0.3, 0.15, 0.15, 0.3, 0.5, 0.3, 0.3])
    rows = []
    for k in range(n):
        goal = q[[0, 1, 2, 3, 6, 7, 8]] + (0.2 if grasp else 1.0) * amp * np.sin(2 * np.pi * 0.3 * k * 0.09)
        goal[5:] = -0.3 + 0.03 * k
        w.set_goal(goal)
        assert w.step(), w.error
        r = w.state_row()
        rows.append(np.concatenate([r["crane_q"], r["p_l"], r["H_l"], r["v_l"], r["pressure"].ravel() * 1e-7,
                                    [r["pump_energy_j"] * 1e-3], r["jaw_contact"]]))
    if contact:
        assert w.model.last_contact is not None and w.model.last_contact.max_penetration_m >= 0.0
    return np.array(rows)


@pytest.mark.parametrize("backend,contact,grasp", [("hydraulic", True, False), ("hydraulic", True, True),
                                                   ("hydraulic", False, False), ("ideal", True, True)])
def test_world_with_compiled_path_follows_reference_trajectory(backend, contact, grasp):
    """Whole worlds, compiled vs reference path: the same trajectory to round-off (measured ≤ 3e-12 over 0.54 s)."""
    a, b = _run(backend, contact, False, grasp), _run(backend, contact, True, grasp)
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9)


def test_missing_compiler_falls_back_to_numpy_with_one_warning(monkeypatch, tmp_path):
    """Without the Exudyn library the world runs the Python kinematics, contact and servo layer around the hydraulic
    core (loaded before: a machine with no compiler at all needs the prebuilt core, see the next test)."""
    core.load()
    monkeypatch.setattr(build, "_LIB", None)
    monkeypatch.setattr(build, "_TRIED", False)
    monkeypatch.setenv("FORWARDER_COMPILED_CACHE", str(tmp_path))
    monkeypatch.setattr(build, "find_compiler", lambda: None)
    with pytest.warns(RuntimeWarning, match="numpy reference"):
        w = ExudynWorld(SPEC, make_sim_config("hydraulic", contact=True))
    assert w.coupling is None and w.act.compiled_step is None and w.model.contact.compiled_step is None
    w.reset(Q0, np.array([4.0, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0]))
    assert w.step(), w.error  # the hydraulic circuit still steps (the core)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        ExudynWorld(SPEC, make_sim_config("hydraulic", contact=True))  # no second warning
    assert not list(tmp_path.iterdir())


def test_prebuilt_library_is_used_without_compiler_only_for_these_sources(monkeypatch, tmp_path):
    """A compiler-less machine loads the exported libraries (hot path and hydraulic core) keyed by the source hash,
    and nothing else."""
    exported = build.export(tmp_path / "pre")
    assert exported.parent.name == build.source_hash(None)
    assert (tmp_path / "pre" / core.LIBRARY.source_hash(None) / "libhydraulics_core.so").is_file()
    monkeypatch.setenv("FORWARDER_COMPILED_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(build, "find_compiler", lambda: None)
    monkeypatch.setattr(core, "find_compiler", lambda: None)
    monkeypatch.setenv("FORWARDER_COMPILED_PREBUILT", str(tmp_path / "pre"))
    assert build.build() == exported
    monkeypatch.setattr(build, "_LIB", None)
    monkeypatch.setattr(build, "_TRIED", False)
    monkeypatch.setattr(core, "_LIB", None)
    monkeypatch.setattr(core, "_LAYOUT", None)
    w = ExudynWorld(SPEC, make_sim_config("hydraulic", contact=True))
    assert w.coupling is not None and core._LIB is not None
    assert not (tmp_path / "cache").exists()  # nothing compiled: both libraries came from the export
    # a library exported from other sources sits under another hash: not picked up
    exported.parent.rename(tmp_path / "pre" / "0000000000000000")
    with pytest.raises(build.CompiledBuildError, match="no prebuilt library"):
        build.build()


def test_compiled_obstacle_contact_matches_numpy_reference():
    """fwd_obstacle (grapple/jaw boxes vs stakes, chassis, bunk floor, ground) vs CraneObstacleContact.compute on
    the same link states, at random joint states (many of them in contact), and the joint forces of the summed
    wrenches (fwd_joint_forces vs the model's reference formula)."""
    model = ExudynForwarderModel(SPEC)
    assert len(model.obstacles) == 2 and all(o.compiled_step is not None for o in model.obstacles)
    tree = CompiledTree(model.frames, build.load())
    rng = np.random.default_rng(11)
    lo = np.array([SPEC.joint(f.joint).lower for f in model.frames])
    hi = np.array([SPEC.joint(f.joint).upper for f in model.frames])
    ls = np.zeros((9, 18))
    in_contact = [0, 0]
    for _ in range(600):
        q, qd = lo + (hi - lo) * rng.random(9), rng.standard_normal(9)
        tree.link_states(q, qd, ls)
        links = {k: (ls[k, :9].reshape(3, 3).copy(), ls[k, 9:12].copy(), ls[k, 12:15].copy(), ls[k, 15:18].copy())
                 for k in range(9)}
        total_ref, total = {}, np.zeros((9, 6))
        for i, o in enumerate(model.obstacles):
            ref = o.compute(links)
            w = np.zeros((9, 6))
            pairs = o.compiled_step.run(ls, w)
            got = o.compiled_step.result(w)
            assert got.n_active == ref.n_active
            assert got.max_penetration_m == pytest.approx(ref.max_penetration_m, rel=RTOL, abs=1e-15)
            assert pairs > 0 or ref.n_active == 0
            for k, (f, t) in ref.link_wrench.items():
                scale = max(1.0, float(np.abs(f).max()), float(np.abs(t).max()))
                assert np.abs(w[k, :3] - f).max() <= RTOL * scale and np.abs(w[k, 3:] - t).max() <= RTOL * scale
                f0, t0 = total_ref.get(k, (np.zeros(3), np.zeros(3)))
                total_ref[k] = (f0 + f, t0 + t)
            total += w
            in_contact[i] += ref.n_active > 0
        model.set_state(q, qd, np.array([4.0, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0]))
        ref_tau = model.contact_joint_forces(total_ref)
        tau = tree.joint_forces(ls, total, np.zeros(9))
        np.testing.assert_allclose(tau, ref_tau, rtol=1e-9, atol=1e-9 * max(1.0, float(np.abs(ref_tau).max())))
    assert min(in_contact) > 40, in_contact  # both sets: stakes + chassis, and ground + bunk floor


def test_compiled_coupling_evaluates_the_grapple_scene_contact_as_the_reference():
    """A world on the compiled path: the coupling's grapple-scene joint forces (fwd_coupling → fwd_obstacle) equal
    the model's numpy apply_obstacle_contact at the same states, the grapple pushed into the ground and the bunk."""
    w = _world("hydraulic", True, True)
    m, cp = w.model, w.coupling
    assert cp.s.n_obstacles == 2
    rng = np.random.default_rng(7)
    lo = np.array([SPEC.joint(f.joint).lower for f in m.frames])
    hi = np.array([SPEC.joint(f.joint).upper for f in m.frames])
    hits = 0
    for _ in range(300):
        q, qd = lo + (hi - lo) * rng.random(9), rng.standard_normal(9)
        m.set_state(q, qd, np.array([4.0, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0]))
        sd = m.mbs.systemData
        cp.evaluate(np.asarray(sd.GetODE2Coordinates(), dtype=float),
                    np.asarray(sd.GetODE2Coordinates_t(), dtype=float), 2e-3)
        ref = m.apply_obstacle_contact().copy()
        n_ref = sum(r.n_active for r in m.last_obstacle_contact)
        assert int(cp.obstacle_stats[0]) == n_ref
        np.testing.assert_allclose(cp.obstacle_tau, ref, rtol=1e-7, atol=1e-7 * max(1.0, float(np.abs(ref).max())))
        hits += n_ref > 0
    assert hits > 40


def test_compiled_obstacle_contact_is_used_only_on_the_compiled_path():
    """The reference model keeps the numpy obstacle contact; the compiled one has the C twins; without the crane's
    scene contact there is none."""
    assert all(o.compiled_step is None for o in ExudynForwarderModel(SPEC, compiled=False).obstacles)
    assert all(o.compiled_step is not None for o in ExudynForwarderModel(SPEC).obstacles)
    cfg = ExudynModelConfig(contact=ContactConfig(crane_scene=False))
    assert ExudynForwarderModel(SPEC, cfg).obstacles == []
