"""Exudyn worlds as a low-fidelity-compatible simulator backend (:class:`fidelity.backend.SimBackend` protocol).

:class:`ExudynWorld` is one Exudyn system (model + actuation back-end) with the co-simulation loop;
:class:`ExudynVecSim` holds N worlds, either in this process (``workers=0``) or spread over worker processes
(spawn context, pipes, one or more systems per process). A world whose solver fails (exception, Newton
non-convergence, NaN/exploding state) is reported by :meth:`ExudynVecSim.bad_worlds` with its reason in
:attr:`ExudynVecSim.failure_reasons`; the env then resets it (the world is rebuilt). An FMU that fails inside the
loop (a failed FMI call or a non-finite output) ends its world's episode the same way, with the FMU's own message as
the reason. A worker process that dies is restarted and its worlds are reported bad, so the vector env keeps
running.

Co-simulation (linearly implicit, per Exudyn step h = ``ExudynModelConfig.step_s``): in the solver's pre-step hook
the joint state (q, q̇) at the start of the step is read and the end-of-step rate is predicted from the last accepted
step's acceleration (:meth:`ExudynWorld.predicted_rate`); the servo layer computes valve commands from the ramped
goal, the hydraulics advance h with the actuator moving at the predicted rate (position/velocity in, force and its
slopes out, ending the step at the trapezoidal point q + (q̇ + q̇*)·h/2), and the resulting joint forces (plus
passive-joint stops and the log's rolling-resistance damping) act over the implicit step together with the slopes as
the tree's joint P/D control around that point. After Newton has converged, the corrector (:meth:`ExudynWorld._correct`,
Exudyn's post-Newton hook) has a step solved once more, with the actuators run again from the step's start at the
solved rates, where those miss the predicted ones by more than ``ActuationConfig.rate_tolerance`` (docs/exudyn.md,
"Hydraulic coupling").
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import signal
import traceback
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch

from fidelity.backend import ModelIndex, WorldParams
from fidelity.exudyn._compiled.coupling import CompiledPrestep, make_compiled_coupling
from fidelity.exudyn.actuation import ACTIVE_INDEX, ActuationConfig, HydraulicActuation, check_actuation, make_actuation
from fidelity.exudyn.contact import CompiledContactResult, ObstacleContactResult
from fidelity.exudyn.model import ExudynForwarderModel, ExudynModelConfig, matrix_to_quat
from fidelity.lowfi import mjcf
from fidelity.servo import clamping_goals
from fidelity.spec import DEFAULT_SPEC, ForwarderSpec
from fidelity.task import SimState, TaskConfig
from hydraulics.fmu import FmuError
from infra.processes import die_with_parent, sigint_ignored

HotPath = Literal["compiled", "reference"]
HOT_PATHS: tuple[str, ...] = ("compiled", "reference")


@dataclass(frozen=True)
class ExudynSimConfig:
    """Everything a world needs but the control period (which comes from :class:`fidelity.task.TaskConfig`)."""

    model: ExudynModelConfig = field(default_factory=ExudynModelConfig)
    """Multibody model, solver step and contact."""
    actuation: ActuationConfig = field(default_factory=ActuationConfig)
    """Actuator back-end (ideal servos, the hydraulic model or FMUs) and its servo layer."""
    hot_path: HotPath = "compiled"
    """``"compiled"``: the per-step work (coupling glue, penalty contact, hydraulic circuit step) in C
    (:mod:`fidelity.exudyn._compiled`); ``"reference"``: the numpy/Python reference code of the same equations."""

    def __post_init__(self) -> None:
        if self.hot_path not in HOT_PATHS:
            raise ValueError(f"unknown hot_path {self.hot_path!r}; choose one of {HOT_PATHS}")
        if self.actuation.coupling_step_s != self.model.step_s:
            raise ValueError(f"the Exudyn step is the coupling step: model.step_s = {self.model.step_s} s but "
                             f"actuation.coupling_step_s = {self.actuation.coupling_step_s} s; give both the same")


class ExudynWorld:
    """One Exudyn forwarder with its actuators; ``step`` advances one control period."""

    def __init__(self, spec: ForwarderSpec = DEFAULT_SPEC, config: ExudynSimConfig = ExudynSimConfig(),
                 control_dt_s: float = TaskConfig().control_dt_s) -> None:
        self.spec, self.cfg, self.control_dt_s = spec, config, control_dt_s
        compiled = config.hot_path == "compiled"
        self.model = ExudynForwarderModel(spec, config.model, compiled=compiled)
        self.act = make_actuation(spec, self.model.frames, config.actuation, compiled=compiled)
        h = config.model.step_s
        n = round(control_dt_s / h)
        if abs(n * h - control_dt_s) > 1e-9:
            raise ValueError(f"control period {control_dt_s} s is not a multiple of the step {h} s")
        self.n_sub = n
        self.goal_prev = np.zeros(7)
        self.goal = np.zeros(7)
        self.t0 = 0.0
        self.log_damping = spec.log.damping
        self.error = ""
        self.fmu_error = ""  # an FMU's failure in the pre-step hook (its message; ends the episode)
        self.max_pressure_pa = 0.0
        self.period_energy_j = 0.0  # pump energy of the last control period (J)
        if isinstance(self.act, HydraulicActuation):
            self.model.set_jaw_sync(config.actuation.jaw_sync_stiffness_nm_rad,
                                    config.actuation.jaw_sync_damping_nms_rad)
            for j in ("j2", "j3"):  # the library's strokes must cover the spec's joint range (no clamping)
                lo, hi = self.act.reachable_joint_range(j)
                jl = spec.joint(j)
                if lo > jl.lower + 1e-3 or hi < jl.upper - 1e-3:
                    raise ValueError(f"{j}: the hydraulics cylinder stroke reaches only [{lo:.3f}, {hi:.3f}] rad of "
                                     f"the spec range [{jl.lower:.3f}, {jl.upper:.3f}] rad")
        # start of the pending step and of the last accepted one: time (s) and joint rates (predicted_rate)
        self._rate_start_t: float | None = None
        self._rate_start = np.zeros(9)
        self._rate_prev_t: float | None = None
        self._rate_prev = np.zeros(9)
        self._rate_pred = np.zeros(9)
        #: the hydraulic back-ends are linearized at the predicted end-of-step rates (the ideal servos read q̇)
        self.hydraulic = isinstance(self.act, HydraulicActuation)
        self.coupling = None
        self.prestep: CompiledPrestep | None = None  # the whole hook compiled (hydraulic back-ends)
        if compiled:
            self.coupling = make_compiled_coupling(self.model, self.log_damping)
        #: the corrector (ActuationConfig.rate_tolerance): hydraulic back-ends whose FMUs can repeat a step
        self.corrects = bool(self.hydraulic and math.isfinite(config.actuation.rate_tolerance) and self.act.can_restart)
        self._pn_pending = False  # the pending step's first Newton solve has not been checked yet
        self._pn_h = 0.0  # its length (s)
        self._pn_start: tuple | None = None  # the reference hook's step start: q, q̇, goal, rate, stops, energy
        self.corrected_steps = 0  # steps the corrector solved twice (since construction)
        if self.coupling is not None and self.hydraulic and self.act.compiled_step is not None:
            rate_tol = config.actuation.rate_tolerance if self.corrects else math.inf
            self.prestep = CompiledPrestep(self.coupling, self.act.compiled_step, control_dt_s, rate_tol)
            self.model.set_prestep(self._prestep_fused)
            if self.corrects:
                self.model.set_corrector(self._correct_fused)
        else:
            self.model.set_prestep(self._prestep if self.coupling is None else self._prestep_compiled)
            if self.corrects:
                self.model.set_corrector(self._correct)

    # ------------------------------------------------------------------ co-simulation hook
    def _actuate(self, goal, rate, q, qd, h: float, qd_start):
        """The actuation step (hydraulic back-ends: ``qd`` the predicted end-of-step rates, ``qd_start`` the
        rates at the start); an FMU failure (FmuError: a failed FMI call or a non-finite output) is kept in
        :attr:`fmu_error` and raised on, which stops the solver; :meth:`step` then reports the FMU's message."""
        try:
            if self.hydraulic:
                return self.act.step(goal, rate, q, qd, h, qd_start)
            return self.act.step(goal, rate, q, qd, h)
        except FmuError as exc:
            self.fmu_error = " ".join(str(exc).split())
            raise

    def predicted_rate(self, t_start: float, h: float, qd: np.ndarray) -> np.ndarray:
        """Joint rates (9, spec convention) predicted for the end of the step [t_start, t_start + h] from the rates
        ``qd`` at its start and the acceleration of the last accepted step, q̇* = q̇ + (q̇ − q̇_prev)·h/h_prev (q̇ on
        the first step after a reset). The hydraulic actuators are evaluated and linearized at this point (their
        friction with the secant slope from the start-of-step rate,
        :meth:`~fidelity.exudyn.actuation.HydraulicActuation.friction_secant_slope`): a friction force held at the
        start-of-step rate lags the motion by one step, a first-order error that dominates the damping of the
        lightly damped ringing modes. A retried step (same ``t_start``) sees the same prediction. The returned
        array is reused by the next call."""
        if self._rate_start_t is not None and t_start > self._rate_start_t:  # the pending step was accepted
            self._rate_prev_t = self._rate_start_t
            self._rate_prev[:] = self._rate_start
        if self._rate_start_t != t_start:
            self._rate_start_t = t_start
            self._rate_start[:] = qd
        out = self._rate_pred
        if self._rate_prev_t is None or not t_start > self._rate_prev_t:
            out[:] = qd
            return out
        np.subtract(qd, self._rate_prev, out=out)
        out *= h / (t_start - self._rate_prev_t)
        out += qd
        return out

    def _prestep(self, t_start: float, t_end: float) -> bool:
        m = self.model
        h = t_end - t_start
        if self.fmu_error:  # failed in this period: the solver is stopping
            raise FmuError(self.fmu_error)
        if h <= 0.0:
            return True
        q, qd = m.crane_q(), m.crane_qd()
        qd_end = self.predicted_rate(t_start, h, qd) if self.hydraulic else qd
        frac = min(max((t_start - self.t0) / self.control_dt_s, 0.0), 1.0)
        goal = self.goal_prev + frac * (self.goal - self.goal_prev)
        rate = (self.goal - self.goal_prev) / self.control_dt_s
        m.apply_contact_and_damping(h, self.log_damping)  # sets m.contact_tau (contact on the grapple/jaw links)
        m.apply_obstacle_contact()  # sets m.obstacle_tau (grapple/jaw boxes vs stakes, chassis, floor, ground)
        passive = m.passive_limit_torque(q, qd)
        if self.corrects:
            self.act.save_restart()
            self._pn_start = (q, qd, goal, rate, passive, self.period_energy_j)
            self._pn_h, self._pn_pending = h, True
        self._actuate_and_load(goal, rate, q, qd, qd_end, h, passive)
        return True

    def _actuate_and_load(self, goal, rate, q, qd, qd_end, h: float, passive) -> None:
        """The actuators over the step at the rates ``qd_end`` and the tree's loads: joint forces (+ passive stops
        and the contact's joint forces) and the P/D control of the linearized actuators, pulling towards the
        point they ended the step at (trapezoidal, q + (q̇ + q̇_end)·h/2; the ideal servos: q + q̇·h)."""
        m = self.model
        out = self._actuate(goal, rate, q, qd_end, h, qd)
        self.period_energy_j += getattr(out, "pump_power_w", 0.0) * h  # hydraulic energy drawn from the pump
        m.set_joint_forces(out.tau + passive + m.contact_tau + m.obstacle_tau)
        q_ref = q + (0.5 * (qd + qd_end) if self.hydraulic else qd) * h
        m.set_joint_pd(out.joint_stiffness, out.joint_damping, q_ref, qd_end)

    def _correct(self, t_end: float) -> bool:
        """The corrector of :meth:`_prestep` (Exudyn's post-Newton hook): when the solved joint rates miss the
        rates the actuators moved at by more than ``rate_tolerance``, the actuators go back to the start of the
        step and run it again at the solved rates, and the step is solved once more with their new loads.
        Returns whether it did (once per step)."""
        if not self._pn_pending:
            return False
        self._pn_pending = False
        qd_solved = self.model.crane_qd()
        if self.act.rate_defect(qd_solved) <= 1.0:
            return False
        q, qd, goal, rate, passive, energy = self._pn_start
        self.act.restart()
        self.period_energy_j = energy
        self._actuate_and_load(goal, rate, q, qd, qd_solved, self._pn_h, passive)
        self.corrected_steps += 1
        return True

    def _prestep_compiled(self, t_start: float, t_end: float) -> bool:
        """:meth:`_prestep` of the ideal back-end with the coupling glue in one compiled call
        (:mod:`fidelity.exudyn._compiled.coupling`; the hydraulic back-ends: :meth:`_prestep_fused`)."""
        h = t_end - t_start
        if self.fmu_error:  # failed in this period: the solver is stopping
            raise FmuError(self.fmu_error)
        if h <= 0.0:
            return True
        m, cp = self.model, self.coupling
        mbs = m.mbs
        sd = mbs.systemData
        cp.evaluate(np.ascontiguousarray(sd.GetODE2Coordinates(), dtype=float),
                    np.ascontiguousarray(sd.GetODE2Coordinates_t(), dtype=float), h)
        frac = min(max((t_start - self.t0) / self.control_dt_s, 0.0), 1.0)
        gp, g = self.goal_prev, self.goal
        out = self._actuate(gp + frac * (g - gp), (g - gp) / self.control_dt_s, cp.q, cp.qd, h, None)
        if cp.contact_evaluated():
            m.last_contact = CompiledContactResult(cp.contact_out.copy(), cp.model.contact.links)
            m.contact_tau = cp.contact_tau.copy()
        mbs.SetLoadParameter(m.lLogForce, "loadVector", cp.log_force.tolist())
        mbs.SetLoadParameter(m.lLogTorque, "loadVector", cp.log_torque.tolist())
        self._take_obstacle_contact()
        tau = m.sign * (out.tau + cp.passive_tau + cp.contact_tau + cp.obstacle_tau)
        mbs.SetObjectParameter(m.oKT, "jointForceVector", tau.tolist())
        cp.joint_pd(out.joint_stiffness, out.joint_damping, h)
        okt = m.oKT
        mbs.SetObjectParameter(okt, "jointPControlVector", cp.p_control.tolist())
        mbs.SetObjectParameter(okt, "jointDControlVector", cp.d_control.tolist())
        mbs.SetObjectParameter(okt, "jointPositionOffsetVector", cp.position_offset.tolist())
        mbs.SetObjectParameter(okt, "jointVelocityOffsetVector", cp.velocity_offset.tolist())
        return True

    def _prestep_fused(self, t_start: float, t_end: float) -> bool:
        """:meth:`_prestep` for a hydraulic back-end with the whole hook compiled
        (:class:`~fidelity.exudyn._compiled.coupling.CompiledPrestep`), only the Exudyn calls left here."""
        h = t_end - t_start
        if self.fmu_error:  # failed in this period: the solver is stopping
            raise FmuError(self.fmu_error)
        if h <= 0.0:
            return True
        m, ps, cp, act = self.model, self.prestep, self.coupling, self.act
        mbs = m.mbs
        sd = mbs.systemData
        try:
            if self.corrects and not act.compiled_step.circuit_in_c:
                act.save_restart(core_states=act.compiled_step.mixed is not None)
            ps.step(sd.GetODE2Coordinates(), sd.GetODE2Coordinates_t(), t_start, h, act.valve_override)
        except FmuError as exc:
            self.fmu_error = " ".join(str(exc).split())
            raise
        self._pn_h, self._pn_pending = h, self.corrects
        act.last_in_compiled_out = True
        act.max_pressure_pa = ps.s.max_pressure_pa
        self._take_obstacle_contact()  # already in the compiled hook's joint forces
        if cp.contact_evaluated():
            m.last_contact = CompiledContactResult(cp.contact_out.copy(), cp.model.contact.links)
            m.contact_tau = cp.contact_tau.copy()
        mbs.SetLoadParameter(m.lLogForce, "loadVector", cp.log_force.tolist())
        mbs.SetLoadParameter(m.lLogTorque, "loadVector", cp.log_torque.tolist())
        self._write_joint_inputs()
        return True

    def _take_obstacle_contact(self) -> None:
        """The compiled coupling's grapple-scene contact (``fwd_obstacle``) into the model's :attr:`obstacle_tau`
        and ``last_obstacle_contact`` (one combined result; none when no box pair overlapped), as the reference
        :meth:`~fidelity.exudyn.model.ExudynForwarderModel.apply_obstacle_contact` leaves them."""
        m, cp = self.model, self.coupling
        n_active, depth_m, pairs = cp.obstacle_stats
        m.obstacle_tau[:] = cp.obstacle_tau
        m.last_obstacle_contact = [ObstacleContactResult({}, int(n_active), float(depth_m))] if pairs else []

    def _write_joint_inputs(self) -> None:
        """The compiled hook's joint force vector and P/D control into the tree."""
        m = self.model
        mbs, okt, ps = m.mbs, m.oKT, self.prestep
        mbs.SetObjectParameter(okt, "jointForceVector", ps.joint_force.tolist())
        mbs.SetObjectParameter(okt, "jointPControlVector", ps.p_control.tolist())
        mbs.SetObjectParameter(okt, "jointDControlVector", ps.d_control.tolist())
        mbs.SetObjectParameter(okt, "jointPositionOffsetVector", ps.position_offset.tolist())
        mbs.SetObjectParameter(okt, "jointVelocityOffsetVector", ps.velocity_offset.tolist())

    def _correct_fused(self, t_end: float) -> bool:
        """:meth:`_correct` with the compiled hook (:meth:`CompiledPrestep.defect` / :meth:`~CompiledPrestep.redo`)."""
        if not self._pn_pending:
            return False
        self._pn_pending = False
        ps, act = self.prestep, self.act
        if ps.defect(self.model.mbs.systemData.GetODE2Coordinates_t()) <= 1.0:
            return False
        try:
            if not act.compiled_step.circuit_in_c:
                act.restart()
            ps.redo(self._pn_h, act.valve_override)
        except FmuError as exc:
            self.fmu_error = " ".join(str(exc).split())
            raise
        act.last_in_compiled_out = True
        act.max_pressure_pa = ps.s.max_pressure_pa
        self._write_joint_inputs()
        self.corrected_steps += 1
        return True

    # ------------------------------------------------------------------ API
    def reset(self, crane_q: np.ndarray, log_pose: np.ndarray) -> np.ndarray:
        """Put the crane at ``crane_q`` (9) at rest, the log at ``log_pose`` (7), statically initialize the
        actuators (pressures that hold gravity) and return the joint values used (= ``crane_q``). Everything that
        evolves during an episode (multibody state and solver, contact stick springs, actuator and pump state,
        goal ramp, pump energy) restarts, so the episode is the one a freshly built world would play;
        :attr:`max_pressure_pa` stays the peak over the world's lifetime."""
        q = np.asarray(crane_q, dtype=float).copy()
        self.model.set_state(q, np.zeros(9), np.asarray(log_pose, dtype=float))
        self.model.set_joint_forces(np.zeros(9))
        self.act.reset(q, self.model.gravity_torques(q))
        self.goal_prev = self.goal = q[list(ACTIVE_INDEX)].copy()
        self.t0 = 0.0
        self.period_energy_j = 0.0
        self.error = self.fmu_error = ""
        self._rate_start_t = self._rate_prev_t = None
        self._pn_pending = False
        if self.prestep is not None:
            self.prestep.reset()
            self.prestep.set_goals(self.goal_prev, self.goal, self.t0)
        return q

    def set_goal(self, goal: np.ndarray) -> None:
        """The next control period's active-joint goals (7, spec convention); the hydraulic back-ends' servo layer
        sees a jaw goal at the closed end as clamping (:func:`fidelity.servo.clamping_goals`)."""
        self.goal_prev = self.goal
        self.goal = np.asarray(goal, dtype=float).reshape(7).copy()
        if self.hydraulic:
            self.goal = clamping_goals(self.goal, self.spec.joint("j8").upper)

    def step(self) -> bool:
        """One control period; False (with :attr:`error`) if the solver failed."""
        self.t0 = self.model.time_s
        self.period_energy_j = 0.0
        ps = self.prestep
        if ps is not None:
            ps.set_goals(self.goal_prev, self.goal, self.t0)
            ps.take_energy_j()
        ok = self.model.advance(self.control_dt_s)
        if ps is not None:
            self.period_energy_j = ps.take_energy_j()
        self.goal_prev = self.goal
        if not ok:  # an FMU's own message rather than the solver's report of the stopped hook
            self.error = f"FMU failure: {self.fmu_error}" if self.fmu_error else self.model.solver_error
        if isinstance(self.act, HydraulicActuation):
            self.max_pressure_pa = max(self.max_pressure_pa, self.act.max_pressure_pa)
        return ok

    def state_row(self) -> dict[str, np.ndarray]:
        m = self.model
        q, qd = m.crane_q(), m.crane_qd()
        pose = m.log_pose()
        v, w = m.log_velocity()
        return dict(
            q=q[list(ACTIVE_INDEX)], qd=qd[list(ACTIVE_INDEX)], p_gb=m.marker_position(m.mTCP),
            H_gb=matrix_to_quat(m.grapple_rotation()), v_gb=m.marker_velocity(m.mTCP),
            p_gl=m.marker_position(m.mTips[0]), p_gr=m.marker_position(m.mTips[1]), p_l=pose[:3], H_l=pose[3:],
            v_l=v, w_l=w, jaw_contact=m.jaw_contact(), crane_q=q, pressure=self.pressures(),
            pump_energy_j=np.array(self.period_energy_j),
        )

    def pressures(self) -> np.ndarray:
        """(2, 6) chamber pressures A/B of the six functions (Pa; zeros for the ideal back-end): after the last
        control period, or after :meth:`reset` the static initialization's holding pressures
        (:meth:`HydraulicActuation.pressures`)."""
        return self.act.pressures()

    def close(self) -> None:
        self.act.close()


def _rows_to_state(rows: list[dict[str, np.ndarray]]) -> SimState:
    out = {}
    for k in SimState._fields:
        arr = np.stack([r[k] for r in rows])
        out[k] = torch.tensor(arr) if arr.dtype == bool else torch.tensor(arr, dtype=torch.float32)
    return SimState(**out)


def _worker(conn, spec: ForwarderSpec, config: ExudynSimConfig, control_dt_s: float, n: int, parent_pid: int) -> None:
    """Worker process loop: owns ``n`` worlds; commands (name, payload) → reply. Ends with its parent (also one
    killed with SIGKILL) and leaves Ctrl-C to it."""
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # also when the parent started it outside its main thread
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch.set_num_threads(1)
    worlds: list[ExudynWorld | None] = [None] * n

    def world(i: int) -> ExudynWorld:
        if worlds[i] is None:
            worlds[i] = ExudynWorld(spec, config, control_dt_s)
        return worlds[i]

    while True:
        try:
            cmd, payload = conn.recv()
        except EOFError:
            return
        try:
            if cmd == "close":
                for w in worlds:
                    if w is not None:
                        w.close()
                conn.send(("ok", None))
                return
            if cmd == "reset":
                rep = []
                for i, q, pose in payload:
                    if worlds[i] is not None and worlds[i].error:
                        worlds[i].close()
                        worlds[i] = None  # rebuild a world whose solver failed
                    used = world(i).reset(q, pose)
                    rep.append((i, used, world(i).state_row()))
                conn.send(("ok", rep))
            elif cmd == "step":
                rep = []
                for i, goal in enumerate(payload):
                    w = world(i)
                    if w.error:  # failed and not yet reset: report again
                        rep.append((False, w.error, None))
                        continue
                    w.set_goal(goal)
                    ok = w.step()
                    row = w.state_row() if ok else None
                    if ok and not all(np.isfinite(v).all() for v in row.values()):
                        ok, w.error = False, "non-finite state"
                    rep.append((ok, w.error, row))
                conn.send(("ok", rep))
            elif cmd == "max_pressure":
                conn.send(("ok", [w.max_pressure_pa if w else 0.0 for w in worlds]))
            else:
                conn.send(("error", f"unknown command {cmd!r}"))
        except Exception:
            conn.send(("error", traceback.format_exc()))


class ExudynVecSim:
    """N Exudyn worlds behind the :class:`fidelity.backend.SimBackend` protocol (CPU tensors)."""

    def __init__(self, num_worlds: int, spec: ForwarderSpec = DEFAULT_SPEC, config: ExudynSimConfig = ExudynSimConfig(),
                 workers: int = 0, control_dt_s: float = TaskConfig().control_dt_s) -> None:
        if num_worlds <= 0:
            raise ValueError(f"num_worlds must be positive, got {num_worlds}")
        if workers < 0:
            raise ValueError(f"workers must be >= 0, got {workers}")
        self.num_worlds, self.spec, self.cfg, self.control_dt_s = num_worlds, spec, config, control_dt_s
        # the FMU mapping and every FMU are validated here, before any world or worker starts
        plan = check_actuation(config.actuation)
        #: every function's pump energy is known (False: an FMU function supplies itself without a pump_power)
        self.energy_available = plan is None or plan.energy_available
        self.device = torch.device("cpu")
        # MuJoCo model: index/qpos layout for the shared env and the replay; its timestep = one control period
        self.mj_model = mjcf.build_model(spec, mjcf.SimOptions(), timestep_s=control_dt_s)
        self.index = ModelIndex.of(self.mj_model)
        self.physics_steps_per_control = 1
        self.workers = min(workers, num_worlds)
        self.goals = np.zeros((num_worlds, 7))
        self._bad = np.zeros(num_worlds, dtype=bool)
        self.failure_reasons: dict[int, str] = {}
        self.failure_log: list[tuple[int, str]] = []
        self._rows: list[dict | None] = [None] * num_worlds
        if self.workers == 0:
            self.local = [ExudynWorld(spec, config, control_dt_s) for _ in range(num_worlds)]
        else:
            self.local = None
            self.split = np.array_split(np.arange(num_worlds), self.workers)
            self.ctx = mp.get_context("spawn")
            self.procs: list = [None] * self.workers
            self.conns: list = [None] * self.workers
            for k in range(self.workers):
                self._start(k)
        # a first valid state (every world at rest at the zero pose, log at the spec's MJCF default)
        q = np.zeros(9)
        pose = np.array([3.0, 4.0, spec.log.radius_m, 1.0, 0.0, 0.0, 0.0])
        self.reset(torch.ones(num_worlds, dtype=torch.bool), torch.tensor(q).repeat(num_worlds, 1),
                   torch.tensor(pose).repeat(num_worlds, 1))

    # ------------------------------------------------------------------ workers
    def _start(self, k: int) -> None:
        parent, child = self.ctx.Pipe()
        p = self.ctx.Process(target=_worker, args=(child, self.spec, self.cfg, self.control_dt_s, len(self.split[k]),
                                                   os.getpid()), daemon=True)
        with sigint_ignored():  # the worker inherits the ignored SIGINT: Ctrl-C reaches this process, which closes it
            p.start()
        child.close()
        self.procs[k], self.conns[k] = p, parent

    def _call(self, k: int, cmd: str, payload) -> object:
        self.conns[k].send((cmd, payload))
        return self._recv(k)

    def _recv(self, k: int):
        try:
            status, rep = self.conns[k].recv()
        except (EOFError, OSError, BrokenPipeError) as exc:
            raise _WorkerDied(k, str(exc)) from exc
        if status != "ok":
            raise RuntimeError(f"Exudyn worker {k}: {rep}")
        return rep

    def _restart(self, k: int, reason: str) -> None:
        try:
            self.procs[k].kill()
        except Exception:
            pass
        self._start(k)
        for i in self.split[k]:
            self._mark_bad(int(i), f"worker process died ({reason}); restarted")

    def _mark_bad(self, i: int, reason: str) -> None:
        self._bad[i] = True
        self.failure_reasons[i] = reason
        self.failure_log.append((i, reason))

    # ------------------------------------------------------------------ SimBackend
    def set_goals(self, goals: torch.Tensor) -> None:
        self.goals = goals.detach().cpu().double().numpy().reshape(self.num_worlds, 7)

    def step(self) -> None:
        if self.local is not None:
            for i, w in enumerate(self.local):
                if w.error:
                    continue
                w.set_goal(self.goals[i])
                ok = w.step()
                row = w.state_row() if ok else None
                if ok and not all(np.isfinite(v).all() for v in row.values()):
                    ok, w.error = False, "non-finite state"
                if ok:
                    self._rows[i] = row
                else:
                    self._mark_bad(i, w.error)
            return
        for k in range(self.workers):
            try:
                self.conns[k].send(("step", [self.goals[i] for i in self.split[k]]))
            except (OSError, BrokenPipeError) as exc:
                self._restart(k, str(exc))
        for k in range(self.workers):
            try:
                rep = self._recv(k)
            except _WorkerDied as exc:
                self._restart(k, exc.reason)
                continue
            for i, (ok, err, row) in zip(self.split[k], rep):
                if ok:
                    self._rows[int(i)] = row
                elif not self._bad[int(i)]:
                    self._mark_bad(int(i), err)

    def reset(self, mask: torch.Tensor, crane_q: torch.Tensor, log_pose: torch.Tensor) -> None:
        idx = [int(i) for i in torch.nonzero(mask.cpu()).flatten()]
        q = crane_q.detach().cpu().double().numpy()
        pose = log_pose.detach().cpu().double().numpy()
        if self.local is not None:
            for i in idx:
                if self.local[i].error:
                    self.local[i].close()
                    self.local[i] = ExudynWorld(self.spec, self.cfg, self.control_dt_s)
                self.local[i].reset(q[i], pose[i])
                self._rows[i] = self.local[i].state_row()
        else:
            for k in range(self.workers):
                mine = [(j, int(i)) for j, i in enumerate(self.split[k]) if int(i) in idx]
                if not mine:
                    continue
                try:
                    rep = self._call(k, "reset", [(j, q[i], pose[i]) for j, i in mine])
                except _WorkerDied as exc:
                    self._restart(k, exc.reason)
                    rep = self._call(k, "reset", [(j, q[int(i)], pose[int(i)]) for j, i in enumerate(self.split[k])])
                    mine = [(j, int(i)) for j, i in enumerate(self.split[k])]
                for (j, i), (_, _, row) in zip(mine, rep):
                    self._rows[i] = row
        for i in idx:
            self._bad[i] = False
            self.failure_reasons.pop(i, None)

    def state(self) -> SimState:
        return _rows_to_state(self._rows)

    def bad_worlds(self) -> torch.Tensor:
        return torch.tensor(self._bad.copy())

    def apply_params(self, params: WorldParams) -> None:
        raise NotImplementedError("the Exudyn backend runs the nominal scene only (no randomization yet)")

    def qpos(self) -> torch.Tensor:
        """(N, nq) positions in the MuJoCo model's qpos layout (for the replay writer / renderer)."""
        ix, out = self.index, np.zeros((self.num_worlds, self.mj_model.nq))
        for i, r in enumerate(self._rows):
            out[i, ix.crane_qpos] = r["crane_q"]
            out[i, ix.log_qpos:ix.log_qpos + 3] = r["p_l"]
            out[i, ix.log_qpos + 3:ix.log_qpos + 7] = r["H_l"]
        return torch.tensor(out)

    def energy(self) -> np.ndarray | None:
        """(N,) hydraulic energy drawn from the pump in the last control period (J; 0 for ideal actuators), or None
        when it is not available (an FMU function that supplies itself reports no pump power)."""
        if not self.energy_available:
            return None
        return np.array([float(r.get("pump_energy_j", 0.0)) for r in self._rows])

    def pressures(self) -> np.ndarray:
        """(N, 2, 6) chamber pressures (Pa) of each world's last control period, or of its reset (the static
        initialization's holding pressures; zeros for the ideal back-end)."""
        return np.stack([r["pressure"] for r in self._rows])

    def max_pressure_pa(self) -> float:
        if self.local is not None:
            return max(w.max_pressure_pa for w in self.local)
        return max(max(self._call(k, "max_pressure", None)) for k in range(self.workers))

    def close(self) -> None:
        if self.local is not None:
            for w in self.local:
                w.close()
            return
        for k in range(self.workers):
            try:
                self._call(k, "close", None)
            except Exception:
                pass
            self.procs[k].join(timeout=5)
            if self.procs[k].is_alive():
                self.procs[k].kill()


class _WorkerDied(RuntimeError):
    def __init__(self, k: int, reason: str) -> None:
        super().__init__(f"worker {k} died: {reason}")
        self.k, self.reason = k, reason
