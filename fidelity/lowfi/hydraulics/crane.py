"""The crane's six hydraulic functions in the batched mujoco-warp env: cylinder kinematics, the joint servo layer,
the hydraulics sub-cycled inside the MuJoCo step against a linearised joint response, pump energy, and the static
initialisation at reset.

The same coupling as the Exudyn back-end (``fidelity/exudyn/actuation.py``, ``HydraulicActuation`` and
``_compiled/hydraulics.c``), written as Warp kernels over worlds:

* Kinematics: the lift and tilt cylinders between the spec's mount points (:class:`fidelity.spec.CylinderMount`),
  bushing distance L(q), stroke s = L − dead length, stroke rate ṡ = (dL/dq)·q̇, moment arm dL/dq (from the MuJoCo
  body tree, which is built from the same spec); telescope s = j4; slew and rotator motors at the joint angle; the
  grapple cylinder between both jaw levers, s = lever·((j8 − j8_min) + (j9 − j9_min)), the same force on both.
* Servo layer: u = clip((K_ff·ġ + (g − q)/τ_servo) / q̇_max, −1, 1), the goal ramped linearly over the control
  period, q̇_max from the rated valve flow (A_A extending, A_B retracting; motors Q/(D·N)).
* Sub-cycling (the oil columns ring at 2–27 Hz, which one MuJoCo step of 30 ms cannot carry): inside each MuJoCo
  step of length H the circuit takes ``circuit_substeps`` steps of h = H / circuit_substeps against a linearised
  response of the active joints, M·q̈ = f_rest + τ: M their inertia from MuJoCo's mass matrix with the passive
  hook joints free (Schur complement), f_rest the generalised force the rest of the model put on them in the last
  MuJoCo step (gravity, contact, the passive joints; M × observed acceleration − the force applied), τ = F·dL/dq
  the cylinders' joint forces. Each circuit step holds the joint velocity; its response to that velocity (a
  second integration of the same step at v + probe, not committed: oil columns, valve flows, friction and end
  stops together) linearises the end-of-step force, τ(q̇) = τ_end − R·(q̇ − q̇_held), and the joints move by the
  mean of the start and end forces (trapezoidal; the resisting part R implicit), then q += h·q̇. The next circuit
  step compresses the chambers by the difference between the held and the actual motion (the core's
  mass-conserving coupling). One cylinder drives both jaws (common mode); the jaw linkage pulls each jaw towards
  the mean jaw angle and rate (differential mode), as in Exudyn.
* MuJoCo then takes its step with the joint forces that move the active joints to where the sub-cycled response
  ended, τ = M·((q_end − q)/H − q̇)/H − f_rest; the difference between that and where MuJoCo actually went (what
  the linear response missed) enters the next step through the joint state and the chambers' displacement
  correction.
* Static initialisation: closed valves and the chamber pressures that hold the crane's gravity load at the reset
  pose (``holding_loads`` / ``equilibrium_state`` of the hydraulics actuators, with MuJoCo's generalised gravity
  forces).
"""

# no `from __future__ import annotations`: Warp reads the kernels' annotations, which name the closure `scalar`

import math
from dataclasses import dataclass
from types import SimpleNamespace

import mujoco
import numpy as np
import warp as wp

from fidelity.crane_drives import FUNCTIONS, crane_actuator_configs, crane_supply, full_opening_speeds, model_actuators
from fidelity.lowfi.hydraulics.core import PRECISIONS, SUPPLY_COLUMNS, WarpCircuit
from fidelity.lowfi.hydraulics.core import kernels as circuit_kernels
from fidelity.servo import FEEDFORWARD_GAIN, JAW_SYNC_DAMPING_NMS_RAD, JAW_SYNC_STIFFNESS_NM_RAD, SERVO_TIME_CONSTANTS_S
from fidelity.spec import ACTIVE_JOINT_NAMES, ForwarderSpec
from hydraulics._core.binding import layout
from hydraulics.actuator import DEFAULT_BACK_PRESSURE_PA
from hydraulics.circuit import HydraulicCircuit
from hydraulics.components import DEFAULT_SUBSTEP_S

__all__ = ["FUNCTIONS", "HydraulicDriveConfig", "crane_circuit", "cylinder_geometry", "CraneHydraulics"]

#: passive joints of the crane (free in the linearised joint response)
PASSIVE_JOINTS = ("j5", "j6")


@dataclass(frozen=True)
class HydraulicDriveConfig:
    """How the hydraulic functions drive the mujoco-warp crane.

    mechanics_substeps: MuJoCo steps per physics step of the task (the model's time step is the task's
    ``physics_dt_s`` / this); circuit_substeps: circuit steps per MuJoCo step (the sub-cycling against the
    linearised joint response); hydraulic_substep_s: the core's pressure sub-step inside each circuit step
    (``max_substep_s``, s); velocity_probe: the actuator-velocity step of the probe integration that linearises a
    circuit step in its held velocity (m/s | rad/s of the core's coordinates). The defaults are the cheapest
    setting the convergence check (``benchmarks/hydraulic_env_convergence.py``) accepted.
    servo_time_constants_s (per function, :data:`FUNCTIONS` order), feedforward_gain, jaw_sync_stiffness_nm_rad and
    jaw_sync_damping_nms_rad: the servo layer and grapple linkage, defaults from :mod:`fidelity.servo` (as the Exudyn
    back-end's ``ActuationConfig``). precision: the circuit's floating-point type on the device. fused: one kernel
    launch per MuJoCo step with a thread per world looping over the circuit steps and functions, instead of a
    launch per circuit step and stage with a thread per world and function (the default); both give the same
    results bit for bit (``tests/fidelity/test_hydraulic_env.py``). The default is the faster layout on a GPU
    (docs/results.md, hydraulic env throughput): each circuit step is a long chain of dependent float64
    operations, and the per-world thread runs six functions' chains one after the other on a sixth of the threads.
    per_world_params: every world has its own parameter rows and supply (hydraulic domain randomization,
    :meth:`fidelity.lowfi.mjwarp.MjWarpSim.apply_params`); off, all worlds read one shared block.
    """

    mechanics_substeps: int = 2
    circuit_substeps: int = 60
    hydraulic_substep_s: float = DEFAULT_SUBSTEP_S
    velocity_probe: float = 1.0e-3
    servo_time_constants_s: tuple[float, ...] = SERVO_TIME_CONSTANTS_S
    feedforward_gain: float = FEEDFORWARD_GAIN
    jaw_sync_stiffness_nm_rad: float = JAW_SYNC_STIFFNESS_NM_RAD
    jaw_sync_damping_nms_rad: float = JAW_SYNC_DAMPING_NMS_RAD
    precision: str = "float64"
    fused: bool = False
    per_world_params: bool = False

    def __post_init__(self) -> None:
        for name in ("mechanics_substeps", "circuit_substeps"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        for name in ("hydraulic_substep_s", "velocity_probe"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        tc = self.servo_time_constants_s
        if len(tc) != len(FUNCTIONS) or not all(math.isfinite(t) and t > 0 for t in tc):
            raise ValueError(f"servo_time_constants_s needs {len(FUNCTIONS)} finite values > 0, got {tc}")
        for name in ("feedforward_gain", "jaw_sync_stiffness_nm_rad", "jaw_sync_damping_nms_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"unknown precision {self.precision!r}; choose one of {tuple(PRECISIONS)}")


def crane_circuit(spec: ForwarderSpec, hydraulic_substep_s: float) -> tuple[HydraulicCircuit, dict]:
    """The crane's circuit in the C core and the actuator configs by function
    (:func:`fidelity.crane_drives.crane_actuator_configs`, the ones the Exudyn back-end builds)."""
    cfgs = crane_actuator_configs(spec, hydraulic_substep_s)
    supply = crane_supply(spec)
    return HydraulicCircuit(list(model_actuators(cfgs, supply).values()), supply, names=list(cfgs)), cfgs


def cylinder_geometry(mj_model: mujoco.MjModel, spec: ForwarderSpec) -> np.ndarray:
    """(2, 19) rows of the lift and tilt cylinders from the MuJoCo body tree: the rod body's fixed rotation in its
    parent (9, row-major), the joint axis in the rod body (3), the rod point in the rod body (3), the rod body's
    origin minus the base point in the parent (3), the dead length (m)."""
    rows = []
    for mount in (spec.lift_cylinder, spec.tilt_cylinder):
        body, parent = mj_model.body(mount.rod_body), mj_model.body(mount.base_body)
        joint = mj_model.joint(mount.joint)
        if int(mj_model.body_parentid[body.id]) != parent.id or int(mj_model.jnt_bodyid[joint.id]) != body.id:
            raise ValueError(f"cylinder {mount.name}: {mount.rod_body} must be the child of {mount.base_body} through "
                             f"{mount.joint}")
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, mj_model.body_quat[body.id])
        rows.append(np.concatenate([rot, mj_model.jnt_axis[joint.id], mount.rod_point_m,
                                    mj_model.body_pos[body.id] - np.asarray(mount.base_point_m),
                                    [mount.dead_length_m]]))
    return np.array(rows)


def mass_matrix_addresses(mj_model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Addresses in MuJoCo's sparse mass matrix (``M``, row-major lower triangle, as mujoco-warp's ``d.M``; −1 where
    the tree couples two joints not at all) of the active joints' block (7, 7), their rows to the passive hook
    joints (7, 2) and the passive block (3: 55 65 66)."""
    elem = np.full((mj_model.nv, mj_model.nv), -1, dtype=np.int32)
    for i in range(mj_model.nv):
        for k in range(mj_model.M_rownnz[i]):
            adr = mj_model.M_rowadr[i] + k
            elem[i, mj_model.M_colind[adr]] = adr
    dof = {n: int(mj_model.jnt_dofadr[mj_model.joint(n).id]) for n in (*ACTIVE_JOINT_NAMES, *PASSIVE_JOINTS)}

    def at(a: str, b: str) -> int:
        return int(elem[max(dof[a], dof[b]), min(dof[a], dof[b])])

    p5, p6 = PASSIVE_JOINTS
    active = np.array([[at(a, b) for b in ACTIVE_JOINT_NAMES] for a in ACTIVE_JOINT_NAMES], dtype=np.int32)
    cross = np.array([[at(n, p5), at(n, p6)] for n in ACTIVE_JOINT_NAMES], dtype=np.int32)
    passive = np.array([at(p5, p5), at(p6, p5), at(p6, p6)], dtype=np.int32)
    if (np.diag(active) < 0).any() or (passive < 0).any():
        raise ValueError("the mass matrix lacks an active joint's diagonal or the passive hook block")
    return active, cross, passive


_KERNELS: dict[str, SimpleNamespace] = {}


def kernels(precision: str) -> SimpleNamespace:
    """The coupling kernels in ``precision``, built once per process."""
    if precision not in _KERNELS:
        _KERNELS[precision] = _build(PRECISIONS[precision], circuit_kernels(precision).circuit_step,
                                     f"fidelity_lowfi_hydraulics_crane_{precision}")
    return _KERNELS[precision]


def _build(scalar, circuit_step, module: str) -> SimpleNamespace:
    lay = layout()
    F = {n: i for i, n in enumerate(lay.function)}
    S = {n: i for i, n in enumerate(lay.state)}
    O = {n: i for i, n in enumerate(lay.output)}  # noqa: E741
    T = {n: i for i, n in enumerate(lay.total)}
    ROTARY, AREA_A, AREA_B, GEAR = F["rotary"], F["area_a"], F["area_b"], F["gear_ratio"]
    S_PA, S_PB, S_XV, S_XVD, S_T, S_PRED = (S["pressure_a_pa"], S["pressure_b_pa"], S["spool_position"],
                                            S["spool_velocity_1_s"], S["time_s"], S["predicted_position"])
    O_FORCE = O["force"]
    T_EP = T["pump_energy_j"]
    SP_TANK, SP_RELIEF, SP_MARGIN, SP_FLOW = range(len(SUPPLY_COLUMNS))  # in SUPPLY_COLUMNS order
    ZERO, HALF, ONE, TWO = (scalar(v) for v in (0.0, 0.5, 1.0, 2.0))
    BACK = scalar(DEFAULT_BACK_PRESSURE_PA)
    # active joints (index i: j1 j2 j3 j4 j7 j8 j9); function k drives joint k (k < 5) or the jaws 5 and 6
    A_JAW_L, A_JAW_R = 5, 6
    wp.get_module(module).options["enable_backward"] = False

    def func(f):
        return wp.func(f, module=module)

    def kernel(f):
        return wp.kernel(f, module=module)

    @func
    def cylinder_length(g: wp.array2d(dtype=scalar), c: int, q: scalar):
        """Bushing distance L (m) and dL/dq (m/rad) of cylinder row c (CylinderKinematics.length)."""
        ax = wp.vector(g[c, 9], g[c, 10], g[c, 11])
        rod = wp.vector(g[c, 12], g[c, 13], g[c, 14])
        cs = wp.cos(q)
        sn = wp.sin(q)
        ra = rod * cs + wp.cross(ax, rod) * sn + ax * (wp.dot(ax, rod) * (ONE - cs))  # R_axis(q)·rod
        rot = wp.matrix(g[c, 0], g[c, 1], g[c, 2], g[c, 3], g[c, 4], g[c, 5], g[c, 6], g[c, 7], g[c, 8],
                        shape=(3, 3))
        rv = rot * ra
        d = wp.vector(g[c, 15], g[c, 16], g[c, 17]) + rv
        length = wp.length(d)
        return length, wp.dot(d, wp.cross(rot * ax, rv)) / length

    @func
    def kinematics(g: wp.array2d(dtype=scalar), q: wp.array2d(dtype=scalar), qd: wp.array2d(dtype=scalar),
                   jaw_lower: wp.array(dtype=scalar), lever: scalar, w: int, k: int):
        """Actuator position, rate and ∂position/∂q_joint of function k from the active joints (7) of world w
        (HydraulicActuation.kinematics)."""
        if k == 1 or k == 2:
            length, arm = cylinder_length(g, k - 1, q[w, k])
            return length - g[k - 1, 18], arm * qd[w, k], arm
        if k == 5:
            return (lever * ((q[w, A_JAW_L] - jaw_lower[0]) + (q[w, A_JAW_R] - jaw_lower[1])),
                    lever * (qd[w, A_JAW_L] + qd[w, A_JAW_R]), lever)
        return q[w, k], qd[w, k], ONE

    @func
    def joint_rate(q: wp.array2d(dtype=scalar), goal_prev: wp.array2d(dtype=float), goal: wp.array2d(dtype=float),
                   frac: scalar, control_dt: scalar, tau_servo: wp.array(dtype=scalar), ff_gain: scalar, w: int,
                   i: int):
        """K_ff·ġ + (g − q)/τ_servo of active joint i, the goal ramped linearly over the control period."""
        gp = scalar(goal_prev[w, i])
        gg = scalar(goal[w, i])
        return ff_gain * (gg - gp) / control_dt + (gp + frac * (gg - gp) - q[w, i]) / tau_servo[i]

    @func
    def mass(M: wp.array2d(dtype=float), adr: int, w: int):
        if adr < 0:
            return ZERO
        return scalar(M[w, adr])

    @func
    def cholesky_solve(A: wp.array3d(dtype=scalar), x: wp.array2d(dtype=scalar), w: int):
        """x ← A⁻¹ x for the symmetric positive definite 7×7 A[w] (overwritten by its Cholesky factor)."""
        for j in range(7):
            t = A[w, j, j]
            for c in range(j):
                t -= A[w, j, c] * A[w, j, c]
            ljj = wp.sqrt(t)
            A[w, j, j] = ljj
            for r in range(j + 1, 7):
                t2 = A[w, r, j]
                for c in range(j):
                    t2 -= A[w, r, c] * A[w, j, c]
                A[w, r, j] = t2 / ljj
        for r in range(7):
            t3 = x[w, r]
            for c in range(r):
                t3 -= A[w, r, c] * x[w, c]
            x[w, r] = t3 / A[w, r, r]
        for rr in range(7):
            r = 6 - rr
            t4 = x[w, r]
            for c in range(r + 1, 7):
                t4 -= A[w, c, r] * x[w, c]
            x[w, r] = t4 / A[w, r, r]

    @func
    def begin_one(qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float), M: wp.array2d(dtype=float),
                  qadr: wp.array(dtype=int), dadr: wp.array(dtype=int), m_active: wp.array2d(dtype=int),
                  m_cross: wp.array2d(dtype=int), m_passive: wp.array(dtype=int), h_mech: scalar,
                  fresh: wp.array(dtype=int), tau_app: wp.array2d(dtype=scalar), v_target: wp.array2d(dtype=scalar),
                  q: wp.array2d(dtype=scalar), qd: wp.array2d(dtype=scalar), v_start: wp.array2d(dtype=scalar),
                  inertia: wp.array3d(dtype=scalar), rest: wp.array2d(dtype=scalar), w: int):
        """Start of a MuJoCo step in world w: the linearised joint response of the active joints (their inertia
        with the passive hook joints free, the Schur complement of MuJoCo's mass matrix; the generalised force the
        rest of the model put on them in the last step, inertia × observed acceleration − the applied force) and
        the joint state the sub-cycling starts from."""
        m55 = mass(M, m_passive[0], w)
        m65 = mass(M, m_passive[1], w)
        m66 = mass(M, m_passive[2], w)
        det = m55 * m66 - m65 * m65
        for i in range(7):
            ci5 = mass(M, m_cross[i, 0], w)
            ci6 = mass(M, m_cross[i, 1], w)
            for j in range(7):
                cj5 = mass(M, m_cross[j, 0], w)
                cj6 = mass(M, m_cross[j, 1], w)
                inertia[w, i, j] = mass(M, m_active[i, j], w) - (m66 * ci5 * cj5 - m65 * (ci5 * cj6 + ci6 * cj5)
                                                                  + m55 * ci6 * cj6) / det
        for i in range(7):
            v1 = scalar(qvel[w, dadr[i]])
            f = -tau_app[w, i]
            if fresh[w] != 0:  # after a reset: at rest against the holding load (tau_app = the gravity load)
                qd[w, i] = v1
            else:
                for j in range(7):
                    f += inertia[w, i, j] * (scalar(qvel[w, dadr[j]]) - v_start[w, j]) / h_mech
                qd[w, i] = qd[w, i] + (v1 - v_target[w, i])  # what MuJoCo did beyond the response
            rest[w, i] = f
        for i in range(7):
            q[w, i] = scalar(qpos[w, qadr[i]])
            v_start[w, i] = scalar(qvel[w, dadr[i]])

    @func
    def inputs_one(g: wp.array2d(dtype=scalar), q: wp.array2d(dtype=scalar), qd: wp.array2d(dtype=scalar),
                   goal_prev: wp.array2d(dtype=float), goal: wp.array2d(dtype=float),
                   override: wp.array2d(dtype=scalar), frac: scalar, control_dt: scalar,
                   jaw_lower: wp.array(dtype=scalar), lever: scalar, tau_servo: wp.array(dtype=scalar),
                   ff_gain: scalar, speed_ext: wp.array(dtype=scalar), speed_ret: wp.array(dtype=scalar),
                   probe: scalar, u: wp.array2d(dtype=scalar), position: wp.array2d(dtype=scalar),
                   velocity: wp.array2d(dtype=scalar), probe_velocity: wp.array2d(dtype=scalar),
                   arm: wp.array2d(dtype=scalar), w: int, k: int):
        """Kinematics and servo layer of world w, function k: the circuit's inputs (fwd_actuation_inputs), and the
        velocity of the probe step (held velocity + probe)."""
        p, v, a = kinematics(g, q, qd, jaw_lower, lever, w, k)
        position[w, k] = p
        velocity[w, k] = v
        probe_velocity[w, k] = v + probe
        arm[w, k] = a
        ov = override[w, k]
        if not wp.isnan(ov):
            u[w, k] = ov
            return
        # wanted actuator rate from the wanted joint rate(s); the grapple: the mean of both jaws, both levers move it
        want = joint_rate(q, goal_prev, goal, frac, control_dt, tau_servo, ff_gain, w, k) * a
        if k == 5:
            want = HALF * (want + joint_rate(q, goal_prev, goal, frac, control_dt, tau_servo, ff_gain, w, 6) * a) * TWO
        speed = speed_ret[k]
        if want >= ZERO:
            speed = speed_ext[k]
        u[w, k] = wp.clamp(want / speed, -ONE, ONE)

    @func
    def advance_one(out: wp.array3d(dtype=scalar), probe_out: wp.array3d(dtype=scalar), probe: scalar,
                    arm: wp.array2d(dtype=scalar), totals: wp.array2d(dtype=scalar), status: wp.array(dtype=int),
                    inertia: wp.array3d(dtype=scalar), rest: wp.array2d(dtype=scalar), h: scalar, sync_k: scalar,
                    sync_d: scalar, q: wp.array2d(dtype=scalar), qd: wp.array2d(dtype=scalar),
                    tau_prev: wp.array2d(dtype=scalar), work: wp.array3d(dtype=scalar),
                    dv: wp.array2d(dtype=scalar), energy: wp.array(dtype=scalar), failed: wp.array(dtype=int), w: int):
        """One circuit step of world w: the active joints move by the linearised response to the cylinder forces
        (their mean over the step, trapezoidal: the start is the last step's force at the velocity reached, the end
        this step's force linearised in the velocity, τ(q̇) = τ_end − R·(q̇ − q̇_held), R = −∂τ/∂q̇ where it resists
        motion) and to the jaw linkage (implicit), (M + h·R/2)·Δq̇ = h·(f_rest + (τ_start + τ_end)/2), then
        q += h·q̇; pump energy and rejected circuit steps are recorded."""
        if status[w] != 0:
            failed[w] = 1
            return
        energy[w] = energy[w] + totals[w, T_EP]
        for i in range(7):
            for j in range(7):
                work[w, i, j] = inertia[w, i, j]
        for k in range(6):
            a = arm[w, k]
            # response of the end-of-step force to the held actuator velocity (the probe step)
            slope = (probe_out[w, k, O_FORCE] - out[w, k, O_FORCE]) / probe
            r = HALF * h * wp.max(-a * a * slope, ZERO)
            tau = out[w, k, O_FORCE] * a
            if k < 5:
                work[w, k, k] = work[w, k, k] + r
                dv[w, k] = h * (rest[w, k] + HALF * (tau_prev[w, k] + tau))
                tau_prev[w, k] = tau  # the end force at the held velocity; the velocity change follows below
            else:  # one cylinder on both jaws: its force and stiffness act on their common mode
                for ii in range(2):
                    for jj in range(2):
                        work[w, A_JAW_L + ii, A_JAW_L + jj] = work[w, A_JAW_L + ii, A_JAW_L + jj] + r
                # jaw linkage: each jaw pulled to the mean jaw angle and rate (stiffness implicit over h)
                dq = q[w, A_JAW_L] - q[w, A_JAW_R]
                dvel = qd[w, A_JAW_L] - qd[w, A_JAW_R]
                link = -HALF * (sync_k * (dq + h * dvel) + sync_d * dvel)
                rl = HALF * h * (sync_k * h + sync_d)
                for ii in range(2):
                    for jj in range(2):
                        sgn = ONE
                        if ii != jj:
                            sgn = -ONE
                        work[w, A_JAW_L + ii, A_JAW_L + jj] = work[w, A_JAW_L + ii, A_JAW_L + jj] + sgn * rl
                dv[w, A_JAW_L] = h * (rest[w, A_JAW_L] + HALF * (tau_prev[w, A_JAW_L] + tau) + link)
                dv[w, A_JAW_R] = h * (rest[w, A_JAW_R] + HALF * (tau_prev[w, A_JAW_R] + tau) - link)
                tau_prev[w, A_JAW_L] = tau
                tau_prev[w, A_JAW_R] = tau
        cholesky_solve(work, dv, w)
        for i in range(7):
            v = qd[w, i] + dv[w, i]
            qd[w, i] = v
            q[w, i] = q[w, i] + h * v
        # the cylinder forces at the velocity reached: the next step's start, τ_end − R·Δq̇
        for k in range(6):
            a = arm[w, k]
            resist = wp.max(-a * a * (probe_out[w, k, O_FORCE] - out[w, k, O_FORCE]) / probe, ZERO)
            if k < 5:
                tau_prev[w, k] = tau_prev[w, k] - resist * dv[w, k]
            else:
                rj = resist * (dv[w, A_JAW_L] + dv[w, A_JAW_R])
                tau_prev[w, A_JAW_L] = tau_prev[w, A_JAW_L] - rj
                tau_prev[w, A_JAW_R] = tau_prev[w, A_JAW_R] - rj

    @func
    def end_one(qpos: wp.array2d(dtype=float), qadr: wp.array(dtype=int), dadr: wp.array(dtype=int),
                h_mech: scalar, q: wp.array2d(dtype=scalar), v_start: wp.array2d(dtype=scalar),
                inertia: wp.array3d(dtype=scalar), rest: wp.array2d(dtype=scalar), failed: wp.array(dtype=int),
                fresh: wp.array(dtype=int), tau_app: wp.array2d(dtype=scalar), v_target: wp.array2d(dtype=scalar),
                qfrc_applied: wp.array2d(dtype=float), w: int):
        """Joint forces of world w that move MuJoCo's semi-implicit step to where the sub-cycled response ended,
        τ = M·(q̇_target − q̇)/H − f_rest with q̇_target = (q_end − q)/H (zero where the circuit was rejected)."""
        for i in range(7):
            v_target[w, i] = (q[w, i] - scalar(qpos[w, qadr[i]])) / h_mech
        for i in range(7):
            tau = -rest[w, i]
            for j in range(7):
                tau += inertia[w, i, j] * (v_target[w, j] - v_start[w, j]) / h_mech
            if failed[w] != 0:
                tau = ZERO
            tau_app[w, i] = tau
            qfrc_applied[w, dadr[i]] = float(tau)
        fresh[w] = 0

    @kernel
    def begin_step(qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float), M: wp.array2d(dtype=float),
                   qadr: wp.array(dtype=int), dadr: wp.array(dtype=int), m_active: wp.array2d(dtype=int),
                   m_cross: wp.array2d(dtype=int), m_passive: wp.array(dtype=int), h_mech: scalar,
                   fresh: wp.array(dtype=int), tau_app: wp.array2d(dtype=scalar), v_target: wp.array2d(dtype=scalar),
                   q: wp.array2d(dtype=scalar), qd: wp.array2d(dtype=scalar), v_start: wp.array2d(dtype=scalar),
                   inertia: wp.array3d(dtype=scalar), rest: wp.array2d(dtype=scalar)):
        w = wp.tid()
        begin_one(qpos, qvel, M, qadr, dadr, m_active, m_cross, m_passive, h_mech, fresh, tau_app, v_target, q, qd,
                  v_start, inertia, rest, w)

    @kernel
    def inputs(g: wp.array2d(dtype=scalar), q: wp.array2d(dtype=scalar), qd: wp.array2d(dtype=scalar),
               goal_prev: wp.array2d(dtype=float), goal: wp.array2d(dtype=float), override: wp.array2d(dtype=scalar),
               frac: scalar, control_dt: scalar, jaw_lower: wp.array(dtype=scalar), lever: scalar,
               tau_servo: wp.array(dtype=scalar), ff_gain: scalar, speed_ext: wp.array(dtype=scalar),
               speed_ret: wp.array(dtype=scalar), probe: scalar, u: wp.array2d(dtype=scalar),
               position: wp.array2d(dtype=scalar), velocity: wp.array2d(dtype=scalar),
               probe_velocity: wp.array2d(dtype=scalar), arm: wp.array2d(dtype=scalar)):
        w, k = wp.tid()
        inputs_one(g, q, qd, goal_prev, goal, override, frac, control_dt, jaw_lower, lever, tau_servo, ff_gain,
                   speed_ext, speed_ret, probe, u, position, velocity, probe_velocity, arm, w, k)

    @kernel
    def advance_joints(out: wp.array3d(dtype=scalar), probe_out: wp.array3d(dtype=scalar), probe: scalar,
                       arm: wp.array2d(dtype=scalar), totals: wp.array2d(dtype=scalar), status: wp.array(dtype=int),
                       inertia: wp.array3d(dtype=scalar), rest: wp.array2d(dtype=scalar), h: scalar, sync_k: scalar,
                       sync_d: scalar, q: wp.array2d(dtype=scalar), qd: wp.array2d(dtype=scalar),
                       tau_prev: wp.array2d(dtype=scalar), work: wp.array3d(dtype=scalar),
                       dv: wp.array2d(dtype=scalar), energy: wp.array(dtype=scalar), failed: wp.array(dtype=int)):
        w = wp.tid()
        advance_one(out, probe_out, probe, arm, totals, status, inertia, rest, h, sync_k, sync_d, q, qd, tau_prev,
                    work, dv, energy, failed, w)

    @kernel
    def end_step(qpos: wp.array2d(dtype=float), qadr: wp.array(dtype=int), dadr: wp.array(dtype=int),
                 h_mech: scalar, q: wp.array2d(dtype=scalar), v_start: wp.array2d(dtype=scalar),
                 inertia: wp.array3d(dtype=scalar), rest: wp.array2d(dtype=scalar), failed: wp.array(dtype=int),
                 fresh: wp.array(dtype=int), tau_app: wp.array2d(dtype=scalar), v_target: wp.array2d(dtype=scalar),
                 qfrc_applied: wp.array2d(dtype=float)):
        w = wp.tid()
        end_one(qpos, qadr, dadr, h_mech, q, v_start, inertia, rest, failed, fresh, tau_app, v_target, qfrc_applied,
                w)

    @kernel
    def mechanics_step(  # MuJoCo state and the coupling's constants
            qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float), M: wp.array2d(dtype=float),
            qadr: wp.array(dtype=int), dadr: wp.array(dtype=int), m_active: wp.array2d(dtype=int),
            m_cross: wp.array2d(dtype=int), m_passive: wp.array(dtype=int), g: wp.array2d(dtype=scalar),
            goal_prev: wp.array2d(dtype=float), goal: wp.array2d(dtype=float), override: wp.array2d(dtype=scalar),
            jaw_lower: wp.array(dtype=scalar), lever: scalar, tau_servo: wp.array(dtype=scalar), ff_gain: scalar,
            speed_ext: wp.array(dtype=scalar), speed_ret: wp.array(dtype=scalar), probe: scalar, sync_k: scalar,
            sync_d: scalar, index: int, count: int, sub: int, h_mech: scalar, h: scalar, control_dt: scalar,
            # the circuit (WarpCircuit's arrays and supply rows)
            P: wp.array2d(dtype=scalar), pw: int, cstate: wp.array3d(dtype=scalar),
            next_state: wp.array3d(dtype=scalar),
            u: wp.array2d(dtype=scalar), position: wp.array2d(dtype=scalar), velocity: wp.array2d(dtype=scalar),
            probe_velocity: wp.array2d(dtype=scalar), probe_state: wp.array3d(dtype=scalar),
            probe_out: wp.array3d(dtype=scalar), out: wp.array3d(dtype=scalar), totals: wp.array2d(dtype=scalar),
            status: wp.array(dtype=int), Sp: wp.array2d(dtype=scalar),
            # the coupling's state
            fresh: wp.array(dtype=int), tau_app: wp.array2d(dtype=scalar), v_target: wp.array2d(dtype=scalar),
            q: wp.array2d(dtype=scalar), qd: wp.array2d(dtype=scalar), v_start: wp.array2d(dtype=scalar),
            inertia: wp.array3d(dtype=scalar), rest: wp.array2d(dtype=scalar), arm: wp.array2d(dtype=scalar),
            tau_prev: wp.array2d(dtype=scalar), work: wp.array3d(dtype=scalar), dv: wp.array2d(dtype=scalar),
            energy: wp.array(dtype=scalar), failed: wp.array(dtype=int), qfrc_applied: wp.array2d(dtype=float)):
        """MuJoCo step ``index`` of ``count`` in a control period for world w in one thread: begin_step, then
        ``sub`` times (inputs of every function, the circuit step with its velocity probe, advance_joints), then
        end_step — the same functions in the same order as the per-launch path of :meth:`CraneHydraulics.pre_step`,
        so the results are the same to the last bit, without a launch per circuit step."""
        w = wp.tid()
        pt, prel, dpm, max_flow = Sp[w, SP_TANK], Sp[w, SP_RELIEF], Sp[w, SP_MARGIN], Sp[w, SP_FLOW]
        if index == 0:
            energy[w] = ZERO
        begin_one(qpos, qvel, M, qadr, dadr, m_active, m_cross, m_passive, h_mech, fresh, tau_app, v_target, q, qd,
                  v_start, inertia, rest, w)
        for j in range(sub):
            # the goal ramp's fraction, in double as the per-launch path computes it on the host
            frac = scalar(wp.float64(index * sub + j) / wp.float64(count * sub))
            for k in range(6):
                inputs_one(g, q, qd, goal_prev, goal, override, frac, control_dt, jaw_lower, lever, tau_servo,
                           ff_gain, speed_ext, speed_ret, probe, u, position, velocity, probe_velocity, arm, w, k)
            circuit_step(P, cstate, next_state, u, position, velocity, probe_velocity, probe_state, probe_out, out,
                         totals, status, h, pt, prel, dpm, max_flow, w, pw)
            advance_one(out, probe_out, probe, arm, totals, status, inertia, rest, h, sync_k, sync_d, q, qd,
                        tau_prev, work, dv, energy, failed, w)
        end_one(qpos, qadr, dadr, h_mech, q, v_start, inertia, rest, failed, fresh, tau_app, v_target, qfrc_applied,
                w)

    @kernel
    def static_init(P: wp.array2d(dtype=scalar), pw: int, g: wp.array2d(dtype=scalar), qadr: wp.array(dtype=int),
                    dadr: wp.array(dtype=int), qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float),
                    qfrc_bias: wp.array2d(dtype=float), jaw_lower: wp.array(dtype=scalar), lever: scalar,
                    Sp: wp.array2d(dtype=scalar), mask: wp.array(dtype=bool), q: wp.array2d(dtype=scalar),
                    qd: wp.array2d(dtype=scalar), state: wp.array3d(dtype=scalar), tau_app: wp.array2d(dtype=scalar),
                    tau_prev: wp.array2d(dtype=scalar), fresh: wp.array(dtype=int), energy: wp.array(dtype=scalar),
                    failed: wp.array(dtype=int)):
        """Closed valves and the pressures that hold gravity at the current pose, for the worlds in mask
        (HydraulicActuation.holding_loads + the actuators' equilibrium_state; pressures capped at the relief)."""
        w = wp.tid()
        if not mask[w]:
            return
        prel = Sp[w, SP_RELIEF]
        for i in range(7):
            q[w, i] = scalar(qpos[w, qadr[i]])
            qd[w, i] = scalar(qvel[w, dadr[i]])
            tau_app[w, i] = scalar(qfrc_bias[w, dadr[i]])  # at rest MuJoCo's bias force is minus the gravity load
        for i in range(7):
            tau_prev[w, i] = tau_app[w, i]  # the holding forces (the jaws: their mean, one cylinder)
        tau_prev[w, A_JAW_L] = HALF * (tau_app[w, A_JAW_L] + tau_app[w, A_JAW_R])
        tau_prev[w, A_JAW_R] = tau_prev[w, A_JAW_L]
        fresh[w] = 1
        energy[w] = ZERO
        failed[w] = 0
        for k in range(6):
            p, v, a = kinematics(g, q, qd, jaw_lower, lever, w, k)
            r = w * pw + k  # world w's parameter row of function k
            load = tau_app[w, k] / a  # holding load = - gravity torque / arm (one cylinder, two jaws: their mean)
            if k == 5:
                load = HALF * (tau_app[w, A_JAW_L] + tau_app[w, A_JAW_R]) / a
            pa = BACK
            pb = BACK
            if P[r, ROTARY] != ZERO:
                dp = load / (P[r, GEAR] * P[r, AREA_A])
                if dp >= ZERO:
                    pa = BACK + dp
                else:
                    pb = BACK - dp
            else:
                pa = (load + BACK * P[r, AREA_B]) / P[r, AREA_A]
                if pa < BACK:
                    pa = BACK
                    pb = (BACK * P[r, AREA_A] - load) / P[r, AREA_B]
            state[w, k, S_PA] = wp.min(pa, prel)
            state[w, k, S_PB] = wp.min(pb, prel)
            state[w, k, S_XV] = ZERO
            state[w, k, S_XVD] = ZERO
            state[w, k, S_T] = ZERO
            state[w, k, S_PRED] = scalar(wp.nan)

    return SimpleNamespace(begin_step=begin_step, inputs=inputs, advance_joints=advance_joints, end_step=end_step,
                           mechanics_step=mechanics_step, static_init=static_init, scalar=scalar)


class CraneHydraulics:
    """The hydraulic functions of ``num_worlds`` mujoco-warp forwarders (arrays on the model's device).

    The env writes the joint goals into :attr:`goal` (worlds, 7; the previous period's are :attr:`goal_prev`);
    :meth:`pre_step` (before every MuJoCo step, graph-capturable) sub-cycles the circuit with the servo layer and
    writes the active joints' ``qfrc_applied``; :meth:`static_init` sets the closed-valve holding pressures of
    masked worlds. :attr:`valve_override` (worlds, 6): a finite entry replaces the servo layer's valve command of
    that function (scripted valve sequences); NaN = servo layer.
    """

    def __init__(self, mj_model: mujoco.MjModel, m, d, spec: ForwarderSpec, config: HydraulicDriveConfig,
                 num_worlds: int, device, control_dt_s: float, mechanics_dt_s: float) -> None:
        self.config, self.num_worlds = config, num_worlds
        self.control_dt_s, self.mechanics_dt_s = control_dt_s, mechanics_dt_s
        self.circuit_dt_s = mechanics_dt_s / config.circuit_substeps
        self.c_circuit, cfgs = crane_circuit(spec, config.hydraulic_substep_s)
        self.configs = cfgs
        self.circuit = WarpCircuit.from_circuit(self.c_circuit, num_worlds, device, config.precision,
                                                per_world=config.per_world_params)
        self.k = kernels(config.precision)
        sc = self.k.scalar
        self.scalar, self.m, self.d = sc, m, d
        speed_ext, speed_ret = full_opening_speeds(cfgs)
        self.speed_ext_m_s, self.speed_ret_m_s = speed_ext, speed_ret  # stroke m/s, or joint rad/s (motors)
        tc = config.servo_time_constants_s
        tau7 = np.array([tc[0], tc[1], tc[2], tc[3], tc[4], tc[5], tc[5]])
        qadr = [int(mj_model.jnt_qposadr[mj_model.joint(n).id]) for n in ACTIVE_JOINT_NAMES]
        dadr = [int(mj_model.jnt_dofadr[mj_model.joint(n).id]) for n in ACTIVE_JOINT_NAMES]
        m_active, m_cross, m_passive = mass_matrix_addresses(mj_model)
        self.lever = sc(spec.grapple_drive.lever_m)
        n = num_worlds
        with wp.ScopedDevice(self.circuit.device):
            self.geometry = wp.array(cylinder_geometry(mj_model, spec), dtype=sc)
            self.qadr, self.dadr = wp.array(qadr, dtype=int), wp.array(dadr, dtype=int)
            self.m_active, self.m_cross = wp.array(m_active, dtype=int), wp.array(m_cross, dtype=int)
            self.m_passive = wp.array(m_passive, dtype=int)
            self.jaw_lower = wp.array([spec.joint(j).lower for j in spec.grapple_drive.joints], dtype=sc)
            self.tau_servo = wp.array(tau7, dtype=sc)
            self.speed_ext, self.speed_ret = wp.array(speed_ext, dtype=sc), wp.array(speed_ret, dtype=sc)
            self.arm = wp.zeros((n, 6), dtype=sc)
            self.goal, self.goal_prev = wp.zeros((n, 7), dtype=float), wp.zeros((n, 7), dtype=float)
            self.valve_override = wp.full((n, 6), math.nan, dtype=sc)
            # the linearised joint response and the sub-cycled joint state (active joints)
            self.q, self.qd = wp.zeros((n, 7), dtype=sc), wp.zeros((n, 7), dtype=sc)
            self.inertia = wp.zeros((n, 7, 7), dtype=sc)  # kg·m² | kg, the hook free
            self.rest = wp.zeros((n, 7), dtype=sc)  # generalised force of the rest of the model, N·m | N
            self.work, self.dv = wp.zeros((n, 7, 7), dtype=sc), wp.zeros((n, 7), dtype=sc)
            self.tau_prev = wp.zeros((n, 7), dtype=sc)  # cylinder joint forces at the last circuit step's end
            self.v_start, self.v_target = wp.zeros((n, 7), dtype=sc), wp.zeros((n, 7), dtype=sc)
            self.tau_app = wp.zeros((n, 7), dtype=sc)  # joint force of the last MuJoCo step (N·m | N)
            self.fresh = wp.ones(n, dtype=int)  # reset since the last step
            self.energy = wp.zeros(n, dtype=sc)  # pump energy of the last control period, J
            self.failed = wp.zeros(n, dtype=int)  # a circuit step was rejected since the last reset
        self.probe = sc(config.velocity_probe)

    def pre_step(self, index: int, count: int) -> None:
        """Sub-cycled circuit and the joint forces for MuJoCo step ``index`` of the ``count`` in a control period."""
        k, c, d, sc, cfg = self.k, self.circuit, self.d, self.scalar, self.config
        n, hm = self.num_worlds, sc(self.mechanics_dt_s)
        if cfg.fused:
            self._mechanics_step(index, count)
            return
        with wp.ScopedDevice(c.device):
            if index == 0:
                self.energy.zero_()
            wp.launch(k.begin_step, dim=n,
                      inputs=[d.qpos, d.qvel, d.M, self.qadr, self.dadr, self.m_active, self.m_cross, self.m_passive,
                              hm, self.fresh, self.tau_app, self.v_target],
                      outputs=[self.q, self.qd, self.v_start, self.inertia, self.rest])
            sub = cfg.circuit_substeps
            for j in range(sub):
                frac = (index * sub + j) / (count * sub)
                wp.launch(k.inputs, dim=(n, 6),
                          inputs=[self.geometry, self.q, self.qd, self.goal_prev, self.goal, self.valve_override,
                                  sc(frac), sc(self.control_dt_s), self.jaw_lower, self.lever, self.tau_servo,
                                  sc(cfg.feedforward_gain), self.speed_ext, self.speed_ret, self.probe],
                          outputs=[c.u, c.position, c.velocity, c.probe_velocity, self.arm])
                c.step(self.circuit_dt_s, velocity_probe=True)
                wp.launch(k.advance_joints, dim=n,
                          inputs=[c.out, c.probe_out, self.probe, self.arm, c.totals, c.status, self.inertia,
                                  self.rest, sc(self.circuit_dt_s), sc(cfg.jaw_sync_stiffness_nm_rad),
                                  sc(cfg.jaw_sync_damping_nms_rad)],
                          outputs=[self.q, self.qd, self.tau_prev, self.work, self.dv, self.energy, self.failed])
            wp.launch(k.end_step, dim=n,
                      inputs=[d.qpos, self.qadr, self.dadr, hm, self.q, self.v_start, self.inertia, self.rest,
                              self.failed],
                      outputs=[self.fresh, self.tau_app, self.v_target, d.qfrc_applied])

    def _mechanics_step(self, index: int, count: int) -> None:
        k, c, d, sc, cfg = self.k, self.circuit, self.d, self.scalar, self.config
        with wp.ScopedDevice(c.device):
            wp.launch(k.mechanics_step, dim=self.num_worlds, inputs=[
                d.qpos, d.qvel, d.M, self.qadr, self.dadr, self.m_active, self.m_cross, self.m_passive,
                self.geometry, self.goal_prev, self.goal, self.valve_override, self.jaw_lower, self.lever,
                self.tau_servo, sc(cfg.feedforward_gain), self.speed_ext, self.speed_ret, self.probe,
                sc(cfg.jaw_sync_stiffness_nm_rad), sc(cfg.jaw_sync_damping_nms_rad), index, count,
                cfg.circuit_substeps, sc(self.mechanics_dt_s), sc(self.circuit_dt_s), sc(self.control_dt_s),
                c.params, c.world_row_stride, c.state, c.next_state, c.u, c.position, c.velocity, c.probe_velocity,
                c.probe_state, c.probe_out, c.out, c.totals, c.status, c.supply_rows,
                self.fresh, self.tau_app, self.v_target, self.q, self.qd, self.v_start, self.inertia, self.rest,
                self.arm, self.tau_prev, self.work, self.dv, self.energy, self.failed, d.qfrc_applied])

    def end_period(self) -> None:
        """After the last MuJoCo step of a control period: the goal reached becomes the next ramp's start."""
        wp.copy(self.goal_prev, self.goal)

    def static_init(self, mask) -> None:
        """Holding pressures at the current pose for the worlds in ``mask`` (Warp bool array; the caller has run
        MuJoCo's kinematics and RNE at the current velocity, so ``qfrc_bias`` holds the gravity load)."""
        k, c, d = self.k, self.circuit, self.d
        with wp.ScopedDevice(c.device):
            wp.launch(k.static_init, dim=self.num_worlds,
                      inputs=[c.params, c.world_row_stride, self.geometry, self.qadr, self.dadr, d.qpos, d.qvel,
                              d.qfrc_bias, self.jaw_lower, self.lever, c.supply_rows, mask],
                      outputs=[self.q, self.qd, c.state, self.tau_app, self.tau_prev, self.fresh, self.energy,
                               self.failed])
