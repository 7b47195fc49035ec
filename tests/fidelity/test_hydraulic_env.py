"""The hydraulic mode of the mujoco-warp env on the CPU (≤ 16 worlds): the same circuit rows, mount geometry and
servo layer as the Exudyn back-end, the crane holding still after the static initialisation, a goal step moving a
joint at its valve's flow limit, pressures and pump energy reported, resets, and bad input refused."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest
import torch
import warp as wp

from fidelity.backend import HYDRAULIC_SCALES, WorldParams
from fidelity.env import LogLoadingEnv, Randomization
from fidelity.exudyn.actuation import ActuationConfig, HydraulicActuation
from fidelity.exudyn.env import ExudynVecEnv, make_sim_config
from fidelity.exudyn.model import joint_frames
from fidelity.lowfi import mjcf
from fidelity.lowfi.env import make_env
from fidelity.lowfi.hydraulics.core import SUPPLY_COLUMNS
from fidelity.lowfi.hydraulics.crane import FUNCTIONS, HydraulicDriveConfig, crane_circuit
from fidelity.lowfi.mjwarp import MjWarpSim
from fidelity.spec import ACTIVE_JOINT_NAMES, BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD
from fidelity.spec import CRANE_SUPPLY as FORWARDER_SUPPLY
from fidelity.task import RELIEF_BAND_PA, TaskConfig, TaskError
from hydraulics._core.binding import layout
from infra.cli import CliError
from policies import evaluate, train
from policies.envs import HYDRAULIC_DR, make_training_env

N = 8
LOG_FAR = (3.0, -4.0, 0.15, 1.0, 0.0, 0.0, 0.0)  # the log lies away from the crane (no contact)


@pytest.fixture(scope="module")
def env():
    return make_env(N, device="cpu", seed=3, actuators="hydraulic")


def _pose(n: int, **joints: float) -> torch.Tensor:
    """(n, 9) crane joints: a mid pose with the hook hanging straight, overridden by ``joints`` (j1=..)."""
    q = torch.tensor([[0.0, 0.1, 0.1, 0.5, 0.0, 0.0, 1.0, -0.3, -0.3]] * n)
    for name, value in joints.items():
        q[:, int(name[1:]) - 1] = value
    q[:, 4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[:, 1] + q[:, 2])
    return q


def test_hydraulic_model_is_the_servo_model_without_servos_and_active_joint_limits():
    servo = mjcf.build_model(DEFAULT_SPEC)
    hyd = mjcf.build_model(DEFAULT_SPEC, servos=False)
    assert servo.nu == 7 and hyd.nu == 0
    active = [servo.joint(n).id for n in ACTIVE_JOINT_NAMES]
    assert servo.jnt_limited[active].all() and not hyd.jnt_limited[active].any()
    passive = [i for i in range(servo.njnt) if i not in active]
    assert np.array_equal(servo.jnt_limited[passive], hyd.jnt_limited[passive])
    for field in ("body_mass", "body_inertia", "body_pos", "body_quat", "jnt_range", "dof_armature", "dof_damping",
                  "geom_size", "geom_pos"):
        assert np.array_equal(getattr(servo, field), getattr(hyd, field)), field


def test_circuit_geometry_and_servo_layer_are_the_exudyn_backends():
    """Same core parameter rows as the Exudyn back-end, the same servo settings, and — from random joint states and
    goals — the same actuator positions, rates, moment arms and valve commands as its Python reference."""
    spec = DEFAULT_SPEC
    cfg = HydraulicDriveConfig()
    act = HydraulicActuation(spec, joint_frames(spec), ActuationConfig(hydraulic_substep_s=cfg.hydraulic_substep_s),
                             compiled=False)
    circuit, _ = crane_circuit(spec, cfg.hydraulic_substep_s)
    assert np.array_equal(circuit.core.params, act.circuit.core.params)
    assert circuit.supply == act.supply == FORWARDER_SUPPLY
    exu = ActuationConfig()
    assert (cfg.servo_time_constants_s, cfg.feedforward_gain, cfg.jaw_sync_stiffness_nm_rad,
            cfg.jaw_sync_damping_nms_rad) == (exu.servo_time_constants_s, exu.feedforward_gain,
                                              exu.jaw_sync_stiffness_nm_rad, exu.jaw_sync_damping_nms_rad)
    sim = MjWarpSim(N, "cpu", actuators="hydraulic")
    h = sim.hydraulics
    np.testing.assert_allclose(h.speed_ext_m_s, act.speed_ext, rtol=1e-12)
    np.testing.assert_allclose(h.speed_ret_m_s, act.speed_ret, rtol=1e-12)
    rng = np.random.default_rng(0)
    lo, hi = spec.active_lower, spec.active_upper
    q7 = lo + (hi - lo) * rng.random((N, 7))
    qd7 = rng.normal(0.0, 0.3, (N, 7))
    goal_prev = q7 + rng.normal(0.0, 0.05, (N, 7))
    goal = goal_prev + rng.normal(0.0, 0.05, (N, 7))
    h.q.assign(q7)
    h.qd.assign(qd7)
    h.goal_prev.assign(goal_prev.astype(np.float32))
    h.goal.assign(goal.astype(np.float32))
    sc, c, control_dt = h.scalar, h.circuit, h.control_dt_s
    wp.launch(h.k.inputs, dim=(N, 6), device="cpu",
              inputs=[h.geometry, h.q, h.qd, h.goal_prev, h.goal, h.valve_override, sc(0.0), sc(control_dt),
                      h.jaw_lower, h.lever, h.tau_servo, sc(cfg.feedforward_gain), h.speed_ext, h.speed_ret, h.probe],
              outputs=[c.u, c.position, c.velocity, c.probe_velocity, h.arm])
    index = [0, 1, 2, 3, 6, 7, 8]
    rtol = 1e-5  # the MJCF writes the body frames with 6 significant digits; Exudyn's frames are the spec's exactly
    for w in range(N):
        q9, qd9 = np.zeros(9), np.zeros(9)
        q9[index], qd9[index] = q7[w], qd7[w]
        pos, vel, arm = act.kinematics(q9, qd9)
        np.testing.assert_allclose(c.position.numpy()[w], pos, rtol=rtol, atol=1e-12)
        np.testing.assert_allclose(c.velocity.numpy()[w], vel, rtol=rtol, atol=1e-12)
        np.testing.assert_allclose(h.arm.numpy()[w], arm, rtol=rtol)
        g32 = goal.astype(np.float32).astype(float)[w]
        gp32 = goal_prev.astype(np.float32).astype(float)[w]
        u = act.valve_commands(gp32, (g32 - gp32) / control_dt, q9, h.arm.numpy()[w])
        np.testing.assert_allclose(c.u.numpy()[w], u, rtol=1e-9, atol=1e-12)
    assert np.allclose(c.probe_velocity.numpy(), c.velocity.numpy() + cfg.velocity_probe)


def test_crane_holds_still_under_gravity_after_the_static_initialisation(env):
    """Zero actions from the random reset poses: the holding pressures carry the crane. Over 2.7 s the joints
    whose loaded chamber sits behind a load-holding valve (no spool leakage) or carries no load move by less
    than 1 mrad or 1 mm; the jib, held by its rod-side chamber (no load-holding valve there), sinks by at most
    what that chamber's spool leakage lets out, k_s·(p_B − p_T)·t / (A_B·|dL/dq|). The jaws' mean (the cylinder)
    holds; their difference settles under the linkage. Closed valves draw no pump energy."""
    env.reset(seed=0)
    sim = env.sim
    q0 = sim.state().q.clone()
    p0 = sim.pressures()
    qs, energy = [], 0.0
    for _ in range(30):
        env.step(torch.zeros(N, 6))
        qs.append(sim.state().q.clone())
        energy += float(sim.energy().sum())
    qs = torch.stack(qs)
    drift = (qs - q0).abs().amax(dim=0).numpy()  # (worlds, 7)
    jaw_mean = ((qs[..., 5] + qs[..., 6]) - (q0[:, 5] + q0[:, 6])).abs().max().item() / 2
    params = dict(zip(layout().function, sim.hydraulics.c_circuit.core.params[2]))  # jib tilt
    assert params["spool_leakage_a_m3_s_pa"] == 0.0 and p0[:, 1, 2].min() > p0[:, 0, 2].max()  # loaded on B
    leak = params["spool_leakage_b_m3_s_pa"] * (p0[:, 1, 2].numpy() - FORWARDER_SUPPLY.tank_pressure_pa) * 2.7 / (
        params["area_b"] * np.abs(sim.hydraulics.arm.numpy()[:, 2]))
    print(f"largest drift per joint over 2.7 s {drift.max(axis=0).round(5)}, jaw mean {jaw_mean:.1e}; jib "
          f"{drift[:, 2].round(5)} vs leakage {leak.round(5)}")
    assert drift[:, [0, 1, 3, 4]].max() < 1e-3 and jaw_mean < 1e-3
    assert (drift[:, 2] <= leak + 1e-4).all()
    assert not sim.bad_worlds().any()
    assert energy == 0.0


def test_first_step_after_reset_is_at_rest():
    """The static initialisation's pressures balance gravity: from random reset poses (jaws level, so the
    linkage does not move them) no active joint reaches 3 mrad/s or 3 mm/s in the first three control periods."""
    n = 8
    sim = MjWarpSim(n, "cpu", actuators="hydraulic")
    env_task = make_env(n, device="cpu", seed=0).task  # the task's reset distribution (servo env, same spec)
    q, _ = env_task.sample_reset(torch.Generator().manual_seed(0), torch.full((n,), 0.15), torch.zeros(n))
    q[:, 8] = q[:, 7]
    sim.reset(torch.ones(n, dtype=torch.bool), q, torch.tensor([LOG_FAR] * n))
    for _ in range(3):
        sim.set_goals(sim.state().q)
        sim.step()
        assert sim.state().qd.abs().max().item() < 3e-3


def test_goal_step_moves_the_joint_at_the_valve_flow_limit():
    """A goal far away saturates the valve: the telescope retracts at Q_rated/A_B and the grapple opens at
    Q_rated/A_B shared by both jaws' levers (both motions lift their load, so the meter-in flow sets the speed)."""
    sim = MjWarpSim(2, "cpu", actuators="hydraulic")
    q = torch.cat([_pose(1, j4=1.2), _pose(1, j8=0.3, j9=0.3)])
    sim.reset(torch.ones(2, dtype=torch.bool), q, torch.tensor([LOG_FAR] * 2))
    goal = sim.state().q.clone()
    goal[0, 3] -= 1.1  # telescope in
    goal[1, 5:] -= 1.2  # jaws opening (from 0.3 towards their end stop at -0.79)
    qs = []
    for _ in range(7):
        sim.set_goals(goal)
        sim.step()
        qs.append(sim.state().q.clone())
    qs = torch.stack(qs).numpy()
    h = sim.hydraulics
    tele = (qs[6, 0, 3] - qs[1, 0, 3]) / (5 * 0.09)
    jaw = (qs[5, 1, 5:] - qs[1, 1, 5:]) / (4 * 0.09)
    tele_limit, jaw_limit = h.speed_ret_m_s[3], h.speed_ret_m_s[5] / (2 * spec_lever())
    print(f"telescope {tele:.4f} m/s (Q/A_B {tele_limit:.4f}), jaws {jaw.round(4)} rad/s (Q/A_B/(2 lever) "
          f"{jaw_limit:.4f})")
    assert tele == pytest.approx(-tele_limit, rel=0.02)
    assert jaw == pytest.approx([-jaw_limit] * 2, rel=0.02)


def spec_lever() -> float:
    return DEFAULT_SPEC.grapple_drive.lever_m


def test_pressures_and_pump_energy_are_reported():
    """Chamber pressures lie between the cavitation floor and the relief setting; lifting the boom draws more
    energy from the pump than the potential energy it gains."""
    sim = MjWarpSim(2, "cpu", actuators="hydraulic")
    sim.reset(torch.ones(2, dtype=torch.bool), _pose(2), torch.tensor([LOG_FAR] * 2))
    p = sim.pressures()
    assert p.shape == (2, 2, 6) and p.dtype == torch.float64
    goal = sim.state().q.clone()
    goal[0, 1] += 0.15  # boom up in world 0, world 1 holds
    z0 = sim._subtree_com[:, sim.mj_model.body("boom").id, 2].clone()
    energy = torch.zeros(2, dtype=torch.float64)
    for _ in range(12):
        sim.set_goals(goal)
        sim.step()
        energy += sim.energy()
        p = sim.pressures()
        assert ((p >= 5.0e3 - 1.0) & (p <= FORWARDER_SUPPLY.relief_pressure_pa + 1.0)).all()
    mass = float(sim.mj_model.body_subtreemass[sim.mj_model.body("boom").id])
    lift = mass * 9.81 * float(sim._subtree_com[0, sim.mj_model.body("boom").id, 2] - z0[0])
    assert sim.state().q[0, 1] - _pose(1)[0, 1] > 0.12
    assert lift > 1e3 and energy[0] > lift, (float(energy[0]), lift)
    assert energy[1] == 0.0  # closed valves draw nothing


def test_energy_reward_is_the_weighted_pump_energy_of_the_step_and_needs_hydraulics(tmp_path):
    """In the hydraulic env the energy-aware variant's re term is −weight × the pump energy the sim reports for the
    same control step; the servo env and the training CLI without hydraulic actuators refuse it before any work."""
    cfg = TaskConfig(reward="r1r2+r3", reward_variant="grip-release-energy", stage=1, energy_weight_per_kj=3.0)
    env = make_env(2, device="cpu", seed=3, task_config=cfg, actuators="hydraulic")
    env.reset(seed=1)
    action = torch.zeros(2, 6)
    action[0, 1] = 1.0  # boom up in world 0, world 1 holds
    seen = []
    for _ in range(4):
        env.step(action)
        e = env.sim.energy()
        seen.append(e[0].item())
        assert env.last_terms["re"].tolist() == pytest.approx((-3.0e-3 * e).tolist(), rel=1e-6)
    assert max(seen) > 100.0 and env.last_terms["re"][1].item() == 0.0  # lifting draws energy, holding none
    with pytest.raises(TaskError, match="pump energy"):
        make_env(1, device="cpu", task_config=cfg)
    ex = ExudynVecEnv(1, make_sim_config("hydraulic"), workers=0, task_config=cfg, seed=0)  # the same in Exudyn
    ex.reset(seed=0)
    ex.step(action[:1])
    assert ex.sim.energy()[0] > 0 and ex.last_terms["re"].item() == pytest.approx(-3.0e-3 * ex.sim.energy()[0])
    with pytest.raises(TaskError, match="pump energy"):  # Exudyn with ideal drives reports 0 J, not an energy
        ExudynVecEnv(1, make_sim_config("ideal"), workers=0, task_config=cfg)
    args = train.build_parser().parse_args(["--out", str(tmp_path / "run"), "--device", "cpu",
                                            "--reward-variant", "grip-release-energy"])
    with pytest.raises(CliError, match="--actuators hydraulic"):
        train.check_args(args)
    assert "energy_weight" in train.CONFIG_KEYS


def test_relief_reward_counts_the_chambers_the_sim_reports_at_relief(tmp_path):
    """In the hydraulic env the relief-aware variant's rr term is −weight × the chambers whose pressure the sim
    reports within the band of the relief setting after the same control step (a boom driven up against its end stop
    reaches relief); the servo env and the training CLI without hydraulic actuators refuse it before any work."""
    cfg = TaskConfig(reward="r1r2+r3", reward_variant="grip-release-energy-relief", stage=1, relief_weight=5.0)
    env = make_env(2, device="cpu", seed=3, task_config=cfg, actuators="hydraulic")
    env.reset(seed=1)
    action = torch.zeros(2, 6)
    action[0, 1] = 1.0  # boom up in world 0 (into its end stop), world 1 holds
    relief = DEFAULT_SPEC.hydraulic_supply.relief_pressure_pa
    counts = []
    for _ in range(40):
        env.step(action)
        at = (env.sim.pressures().reshape(2, -1) >= relief - RELIEF_BAND_PA).sum(dim=1)
        assert env.last_terms["rr"].tolist() == (-5.0 * at).tolist()
        counts.append(int(at[0]))
    assert max(counts) >= 1 and env.last_terms["rr"][1].item() == 0.0  # the stalled boom reaches relief
    with pytest.raises(TaskError, match="no hydraulics"):
        make_env(1, device="cpu", task_config=cfg)
    args = train.build_parser().parse_args(["--out", str(tmp_path / "run"), "--device", "cpu",
                                            "--reward-variant", "grip-release-energy-relief"])
    with pytest.raises(CliError, match="--actuators hydraulic"):
        train.check_args(args)
    assert "relief_weight" in train.CONFIG_KEYS


def test_hydraulic_parameter_randomization_scales_each_worlds_rows():
    """Per-world hydraulic factors: a world's supply and parameter rows are the nominal ones times its factors; a
    world at factor 1 steps exactly as the shared-parameter sim; a pump at 30 % of its flow slows the crane
    moving all functions at once, and the env refuses the ranges without hydraulic actuators."""
    n = 3
    q0 = _pose(n)
    shared = MjWarpSim(n, "cpu", actuators="hydraulic")
    sim = MjWarpSim(n, "cpu", actuators="hydraulic", hydraulic=HydraulicDriveConfig(per_world_params=True))
    params = WorldParams.nominal(DEFAULT_SPEC, n, "cpu")
    scale = torch.ones(n, len(HYDRAULIC_SCALES))
    scale[1, HYDRAULIC_SCALES.index("pump_flow")] = 0.3
    scale[2] = torch.tensor([0.8, 1.3, 0.6, 0.5, 2.0])
    shared.apply_params(params)  # the same scene (the log written by apply_params), the shared hydraulic rows
    params.hydraulic_scale = scale
    sim.apply_params(params)
    c, lay = sim.hydraulics.circuit, layout().function
    rows, sup = c.params.numpy().reshape(n, c.n, -1), c.supply_rows.numpy()
    nominal_sup = np.array([getattr(c.supply, k) for k in SUPPLY_COLUMNS])
    assert np.array_equal(rows[0], c.nominal_params) and np.array_equal(rows[1], c.nominal_params)
    assert sup[1, SUPPLY_COLUMNS.index("max_flow_m3_s")] == pytest.approx(0.3 * nominal_sup[3], rel=1e-6)
    assert sup[2] == pytest.approx(nominal_sup * np.array([1.0, 1.0, 1.3, 0.8]), rel=1e-6)
    for col, f in (("oil_bulk_modulus_pa", 0.6), ("spool_omega_rad_s", 0.5), ("friction_coulomb", 2.0),
                   ("friction_static", 2.0), ("friction_viscous", 2.0)):
        j = lay.index(col)
        assert rows[2, :, j] == pytest.approx(f * c.nominal_params[:, j], rel=1e-6)
    for s_ in (sim, shared):
        s_.reset(torch.ones(s_.num_worlds, dtype=torch.bool), q0[:s_.num_worlds],
                 torch.tensor([LOG_FAR] * s_.num_worlds))
    goal = sim.state().q.clone()
    goal[:, :4] += torch.tensor([0.4, 0.2, -0.2, 0.3])  # slew, boom, jib and telescope together: flow-saturated
    for _ in range(3):  # before the nominal crane reaches the goals
        sim.set_goals(goal)
        shared.set_goals(goal)
        sim.step()
        shared.step()
    q = sim.state().q
    assert torch.equal(q[0], shared.state().q[0])
    travel = (q[:, :4] - q0[:, [0, 1, 2, 3]]).abs().sum(dim=1)
    assert travel[1] < 0.6 * travel[0], travel  # the small pump (flow-sharing scale about 0.34)
    with pytest.raises(TaskError, match="actuators='hydraulic'"):
        make_env(1, device="cpu", randomization=Randomization(pump_flow_scale=(0.5, 1.0)))
    with pytest.raises(TaskError, match="per-world hydraulic"):
        LogLoadingEnv(MjWarpSim(1, "cpu", actuators="hydraulic"), randomization=Randomization(
            margin_pressure_scale=(0.8, 1.2)))
    with pytest.raises(TaskError, match="0 < low <= high"):
        Randomization(oil_bulk_modulus_scale=(0.0, 1.0))
    env = make_env(2, device="cpu", seed=1, actuators="hydraulic",
                   randomization=Randomization(valve_bandwidth_scale=(0.5, 0.7)))
    omega = env.sim.hydraulics.circuit.params.numpy().reshape(2, 6, -1)[:, :, lay.index("spool_omega_rad_s")]
    assert ((omega >= 0.5 * c.nominal_params[:, lay.index("spool_omega_rad_s")] - 1e-9)
            & (omega <= 0.7 * c.nominal_params[:, lay.index("spool_omega_rad_s")] + 1e-9)).all()


def test_training_takes_the_hydraulic_randomization_with_hydraulic_actuators_only(tmp_path):
    """``--hydraulic-dr`` builds the training env with HYDRAULIC_DR's ranges and per-world rows; without
    ``--actuators hydraulic`` the trainer refuses it before any work."""
    env = make_training_env(2, "cpu", TaskConfig(), 0, actuators="hydraulic", hydraulic_randomization=True)
    assert env.randomization.pump_flow_scale == HYDRAULIC_DR["pump_flow_scale"]
    assert env.sim.hydraulics.circuit.per_world
    with pytest.raises(ValueError, match="hydraulic actuators"):
        make_training_env(1, "cpu", TaskConfig(), 0, hydraulic_randomization=True)
    args = train.build_parser().parse_args(["--out", str(tmp_path / "run"), "--device", "cpu", "--hydraulic-dr"])
    with pytest.raises(CliError, match="--actuators hydraulic"):
        train.check_args(args)
    assert "hydraulic_dr" in train.CONFIG_KEYS


def test_masked_reset_reinitialises_only_the_reset_worlds(env):
    env.reset(seed=2)
    for _ in range(3):
        env.step(torch.rand(N, 6, generator=torch.Generator().manual_seed(4)) * 2 - 1)
    state = wp.to_torch(env.sim.hydraulics.circuit.state).clone()
    mask = torch.zeros(N, dtype=torch.bool)
    mask[[1, 6]] = True
    env._reset_worlds(mask)
    after = wp.to_torch(env.sim.hydraulics.circuit.state)
    assert torch.equal(after[~mask], state[~mask])
    assert (after[mask][..., 2:5] == 0).all() and torch.isnan(after[mask][..., 5]).all()  # closed, fresh


def test_config_fields_and_bad_input_are_refused():
    assert {f.name for f in fields(HydraulicDriveConfig)} >= {"mechanics_substeps", "circuit_substeps",
                                                               "hydraulic_substep_s"}
    with pytest.raises(TaskError, match="actuators"):
        make_env(2, actuators="pneumatic")
    with pytest.raises(TaskError, match="mjwarp"):
        make_env(2, backend="mjc", actuators="hydraulic")
    with pytest.raises(TaskError, match="hydraulic"):
        make_env(2, hydraulic=HydraulicDriveConfig())
    for bad in (dict(mechanics_substeps=0), dict(circuit_substeps=1.5), dict(hydraulic_substep_s=-1e-3),
                dict(velocity_probe=math.nan), dict(precision="float16"), dict(servo_time_constants_s=(0.1,))):
        with pytest.raises(ValueError):
            HydraulicDriveConfig(**bad)
    servo = MjWarpSim(1, "cpu")
    with pytest.raises(Exception, match="hydraulics"):
        servo.pressures()
    assert len(FUNCTIONS) == 6


def test_actuators_flag_on_train_and_evaluate(tmp_path):
    """``--actuators`` (default servo) reaches the env; the servo env's stand-ins for slow hydraulics are refused
    with the hydraulic actuators, before any work."""
    assert train.build_parser().parse_args(["--out", str(tmp_path)]).actuators == "servo"
    args = train.build_parser().parse_args(["--out", str(tmp_path / "run"), "--actuators", "hydraulic",
                                            "--device", "cpu", "--actuator-dr"])
    with pytest.raises(CliError, match="actuator-dr"):
        train.check_args(args)
    assert "actuators" in train.CONFIG_KEYS  # a resumed run keeps its actuators
    with pytest.raises(SystemExit) as exc:
        evaluate.main(["--actuators", "hydraulic", "--actuator-rate-scale", "0.5", "--episodes", "1"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit):
        evaluate.build_parser().parse_args(["--actuators", "pneumatic"])
    with pytest.raises(ValueError, match="slow-actuator"):
        make_training_env(2, "cpu", None, 0, actuator_randomization=True, actuators="hydraulic")


@pytest.mark.parametrize("hydraulic_dr", [False, True])
def test_fused_mechanics_step_is_the_per_launch_path_bit_for_bit(hydraulic_dr):
    """One launch per MuJoCo step (a thread per world looping over the circuit steps) gives the per-launch path's
    joint states, chamber states, pump energy and applied forces exactly, over goal steps that open every valve,
    a masked reset in between, and a scripted valve override; also with per-world hydraulic parameters."""
    n = 4
    rand = Randomization(**{k: v for k, v in HYDRAULIC_DR.items() if k != "nominal_fraction"}) if hydraulic_dr \
        else Randomization()
    envs = [make_env(n, device="cpu", seed=5, actuators="hydraulic", hydraulic=HydraulicDriveConfig(fused=f),
                     randomization=rand) for f in (True, False)]
    actions = torch.rand(8, n, 6, generator=torch.Generator().manual_seed(11)) * 2 - 1
    records = []
    for e in envs:
        e.reset(seed=9)
        rows = []
        for t in range(8):
            if t == 4:
                mask = torch.zeros(n, dtype=torch.bool)
                mask[2] = True
                e._reset_worlds(mask)
            if t == 6:
                e.sim.hydraulics.valve_override.assign(
                    np.array([[0.8, math.nan, -0.5, math.nan, math.nan, math.nan]] * n))
            e.step(actions[t])
            h = e.sim.hydraulics
            rows.append([wp.to_torch(a).clone() for a in (h.q, h.qd, h.circuit.state, h.circuit.out, h.energy,
                                                            h.tau_app)]
                        + [e.sim.state().q.clone(), e.sim.pressures().clone()])
        records.append(rows)
    for t, (fused, launches) in enumerate(zip(*records)):
        for a, b in zip(fused, launches):
            assert torch.equal(torch.nan_to_num(a, nan=-7.0), torch.nan_to_num(b, nan=-7.0)), t
    assert (records[0][-1][4] > 0).all()  # the valves opened: the pump did work in every world
