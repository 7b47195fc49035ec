"""The per-step co-simulation glue of an Exudyn forwarder world in one compiled call (``fwd_coupling``).

One job: from the solver's current ODE2 coordinates, compute everything the pre-step hook needs besides the
actuators — joint values/rates (spec convention), the log's contact + rolling-resistance load, the contact's
generalized joint forces on the grapple/jaw links and the passive joint stops — and, once the actuators have run,
the tree's joint P/D control (``fwd_joint_pd``: joint damping and the actuators' linearized oil columns,
friction and end stops), with the same formulas as the reference methods of
:class:`fidelity.exudyn.model.ExudynForwarderModel` (``crane_q``, ``log_state``, ``link_states``,
``apply_contact_and_damping``, ``contact_joint_forces``, ``passive_limit_torque``, ``set_joint_pd``).
Link poses/velocities come from the compiled forward kinematics of the tree (``fwd_link_states``, the frames of
:func:`fidelity.exudyn.model.forward_kinematics`) instead of four Exudyn marker reads per link.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np

from fidelity.exudyn._compiled import build
from fidelity.exudyn._compiled.tree import CompiledTree
from fidelity.exudyn.actuation import core_step_error
from fidelity.exudyn.model import GRAPPLE_LINK


class CompiledCoupling:
    """Compiled coupling of one :class:`~fidelity.exudyn.model.ExudynForwarderModel` (its contact model and its
    grapple-scene contacts must have their compiled paths, ``LogContactModel.compiled_step`` and
    ``CraneObstacleContact.compiled_step``, when contact is enabled)."""

    def __init__(self, model, log_damping: float, lib) -> None:
        self.lib, self.model = lib, model
        frames, spec, cfg = model.frames, model.spec, model.cfg
        i32 = np.int32
        self._tree = CompiledTree(frames, lib)
        self.tree = self._tree.s
        self._keep = keep = dict(
            ltg=np.ascontiguousarray(model.ltg_kt, dtype=i32), sign=np.ascontiguousarray(model.sign, dtype=float),
            passive=np.array([not spec.joint(f.joint).active for f in frames], dtype=i32),
            lower=np.array([spec.joint(f.joint).lower for f in frames], dtype=float),
            upper=np.array([spec.joint(f.joint).upper for f in frames], dtype=float))
        dp, ip = build._dp, build._ip
        contact = model.contact.compiled_step if cfg.contact.enabled else None
        if cfg.contact.enabled and contact is None:
            raise ValueError("CompiledCoupling needs the compiled contact (LogContactModel.compiled_step)")
        links = list(model.contact.links)
        keep["contact_links"] = np.array(links, dtype=i32)
        obstacles = [o.compiled_step for o in model.obstacles] if cfg.contact.enabled else []
        if obstacles and len(frames) > 16:  # fwd_coupling's wrench buffer holds 16 links
            raise ValueError(f"the compiled grapple-scene contact takes at most 16 tree links, not {len(frames)}")
        if any(o is None for o in obstacles):
            raise ValueError("CompiledCoupling needs the compiled grapple-scene contact "
                             "(CraneObstacleContact.compiled_step)")
        # the structs copied into one array (their arrays stay alive with the model's obstacle contacts)
        self._obstacles = (build.FwdObstacle * max(len(obstacles), 1))(*(o.s for o in obstacles))
        self.s = build.FwdCoupling(
            ctypes.pointer(self.tree), ctypes.pointer(contact.s) if contact is not None else None,
            keep["ltg"].ctypes.data_as(ip), keep["sign"].ctypes.data_as(dp), int(model.ode2_log), GRAPPLE_LINK,
            len(links), keep["contact_links"].ctypes.data_as(ip), float(log_damping),
            spec.bunk.floor_top_z_m + 1.2, keep["passive"].ctypes.data_as(ip), keep["lower"].ctypes.data_as(dp),
            keep["upper"].ctypes.data_as(dp), cfg.passive_limit_stiffness, cfg.passive_limit_damping,
            len(obstacles), ctypes.cast(self._obstacles, ctypes.POINTER(build.FwdObstacle)),
            self._tree.all_links)
        self.contact = contact
        self.link_states = np.zeros((len(frames), 18))
        self.out = np.zeros(build.COUPLING_HEAD + 10 + 6 * len(links))
        self._p = (ctypes.byref(self.s), self.link_states.ctypes.data, self.out.ctypes.data)
        # views of the output (overwritten every call)
        o = self.out
        self.q, self.qd, self.log_force, self.log_torque = o[0:9], o[9:18], o[18:21], o[21:24]
        self.contact_tau, self.passive_tau = o[24:33], o[33:42]
        #: the grapple-scene contact's joint forces (9), its active points, deepest penetration (m), overlapping pairs
        self.obstacle_tau, self.obstacle_stats = o[42:51], o[51:54]
        self.contact_out = o[build.COUPLING_HEAD:]
        # joint P/D control (fwd_joint_pd): permanent joint damping copied from the model, inputs and the result
        n = len(frames)
        self._pd_in = np.zeros((4, n))  # d0, stiffness, damping, q_ref
        self._pd_in[0] = model._pd_d0
        self.pd_out = np.zeros(4 * n)
        pin = self._pd_in
        self._pd_args = (n, pin[0].ctypes.data, keep["sign"].ctypes.data, pin[1].ctypes.data, pin[2].ctypes.data,
                         pin[3].ctypes.data, self.qd.ctypes.data)
        self.p_control, self.d_control = self.pd_out[:n], self.pd_out[n:2 * n]
        self.position_offset, self.velocity_offset = self.pd_out[2 * n:3 * n], self.pd_out[3 * n:]

    def evaluate(self, coords: np.ndarray, coords_t: np.ndarray, dt: float) -> np.ndarray:
        """Run the coupling on the ODE2 coordinates / velocities (float64, C-contiguous, Exudyn layout) for a
        step of ``dt`` s; returns :attr:`out` (see the views :attr:`q` … :attr:`contact_out`)."""
        s, pl, po = self._p
        self.lib.fwd_coupling(s, coords.ctypes.data, coords_t.ctypes.data, dt, pl, po)
        return self.out

    def joint_pd(self, stiffness: np.ndarray, damping: np.ndarray, dt: float) -> np.ndarray:
        """The tree's joint P/D control vectors for the step of ``dt`` s after :meth:`evaluate` (the compiled
        :meth:`~fidelity.exudyn.model.ExudynForwarderModel.set_joint_pd`): the permanent joint damping plus the
        actuators' linearization ``stiffness``/``damping`` (9, ≥ 0), pulling towards (q + q̇·dt, q̇) with
        :attr:`q` and :attr:`qd` (the ideal back-end's servos, which read the start-of-step rates). Returns
        :attr:`pd_out` (P, D, position offsets, velocity offsets)."""
        pin = self._pd_in
        pin[1], pin[2] = stiffness, damping
        np.multiply(self.qd, dt, out=pin[3])
        pin[3] += self.q
        self.lib.fwd_joint_pd(*self._pd_args, self.pd_out.ctypes.data)
        return self.pd_out

    def contact_evaluated(self) -> bool:
        return bool(self.out[60])


def make_compiled_coupling(model, log_damping: float) -> CompiledCoupling | None:
    """The compiled coupling, or None when the library or the compiled contact is unavailable."""
    lib = build.load()
    if lib is None or (model.cfg.contact.enabled and model.contact.compiled_step is None):
        return None
    return CompiledCoupling(model, log_damping, lib)


class CompiledPrestep:
    """The whole pre-step hook of a world on a hydraulic back-end in compiled calls (``fwd_prestep``): the coupling
    glue of ``coupling``, the predicted end-of-step rates (the C twin of
    :meth:`fidelity.exudyn.sim.ExudynWorld.predicted_rate`), the goal ramp, the compiled actuation ``actuation``
    (:class:`fidelity.exudyn.actuation._CompiledActuation`) and the tree's joint inputs (force vector, P/D control).
    With the model circuit this is one call; with an FMU between the halves (the circuit FMU, FMU functions)
    ``fwd_prestep_begin`` → the actuation's :meth:`run` → ``fwd_prestep_end``. :attr:`out` (45): joint force
    vector (9, Exudyn sign), P, D, position offsets, velocity offsets (9 each). The corrector
    (:meth:`defect`, :meth:`redo`; ``rate_tolerance``, m/s | rad/s, inf: none) repeats a step from its start."""

    def __init__(self, coupling: CompiledCoupling, actuation, control_dt_s: float,
                 rate_tolerance: float = math.inf) -> None:
        self.lib, self.coupling, self.actuation = coupling.lib, coupling, actuation
        model = coupling.model
        self._keep = np.ascontiguousarray(model._pd_d0, dtype=float)
        self.s = build.FwdPrestep(ctypes.pointer(coupling.s), ctypes.pointer(actuation.s),
                                  self._keep.ctypes.data_as(build._dp), float(control_dt_s), float(rate_tolerance))
        self.out = np.zeros(45)
        self.joint_force, self.p_control, self.d_control = self.out[:9], self.out[9:18], self.out[18:27]
        self.position_offset, self.velocity_offset = self.out[27:36], self.out[36:45]
        sp = ctypes.byref(self.s)
        self._args = (sp, coupling.link_states.ctypes.data, coupling.out.ctypes.data, actuation.out.ctypes.data,
                      self.out.ctypes.data)
        off = build.FwdPrestep
        base = ctypes.addressof(self.s)
        # addresses of the goal ramp (for the actuation's run between the halves) and of the coupling's q / qd
        self._ramp = (base + off.goal_now.offset, base + off.goal_rate.offset, coupling.q.ctypes.data,
                      coupling.qd.ctypes.data)
        self._override = np.zeros(6)
        self._ov_address = self._override.ctypes.data
        # the solver's ODE2 coordinates / velocities copied into buffers of known address (cheaper per step than a
        # ctypes view of every array the solver returns)
        n2 = len(model.mbs.systemData.GetODE2Coordinates())
        self._coords, self._coords_t = np.zeros(n2), np.zeros(n2)
        self._c_address, self._v_address = self._coords.ctypes.data, self._coords_t.ctypes.data
        self.reset()

    def reset(self) -> None:
        """A new episode: no rate history, no energy, no peak pressure."""
        s = self.s
        s.start_t = s.prev_t = math.nan
        s.energy_j = s.max_pressure_pa = 0.0

    def set_goals(self, goal_prev: np.ndarray, goal: np.ndarray, t0_s: float) -> None:
        """The goal ramp of the control period starting at ``t0_s`` (7 joint goals each)."""
        s = self.s
        s.goal_prev[:] = goal_prev.tolist()
        s.goal[:] = goal.tolist()
        s.t0 = float(t0_s)

    def take_energy_j(self) -> float:
        """Pump energy (J) since the last call."""
        e = self.s.energy_j
        self.s.energy_j = 0.0
        return e

    def step(self, coords: np.ndarray, coords_t: np.ndarray, t_start: float, h: float,
             valve_override: np.ndarray | None) -> np.ndarray:
        """One pre-step on the ODE2 coordinates / velocities (Exudyn layout) for the step [t_start, t_start + h];
        returns :attr:`out`. Raises the actuation's errors (core rejection, FMU failure)."""
        sp, pls, pc, pa, po = self._args
        self._coords[:] = coords
        self._coords_t[:] = coords_t
        ov = self._valve_override(valve_override)
        act = self.actuation
        if act.circuit_in_c:
            rc = self.lib.fwd_prestep(sp, self._c_address, self._v_address, t_start, h, ov, pls, pc, pa, po)
            if rc:
                raise core_step_error(h, rc)
        else:
            self.lib.fwd_prestep_begin(sp, self._c_address, self._v_address, t_start, h, pls, pc)
            act.run(*self._ramp, ov, h, pa)
            self.lib.fwd_prestep_end(sp, pc, pa, h, po)
        return self.out

    def _valve_override(self, valve_override: np.ndarray | None) -> int | None:
        if valve_override is None:
            return None
        self._override[:] = valve_override
        return self._ov_address

    def defect(self, v: np.ndarray) -> float:
        """The corrector's criterion for the solver's ODE2 velocities ``v`` (Exudyn layout) after the step's Newton
        solve: the largest miss of the actuator rates in units of the rate tolerance. Keeps ``v`` for :meth:`redo`."""
        self._coords_t[:] = v
        return self.lib.fwd_prestep_defect(self._args[0], self._v_address)

    def redo(self, h: float, valve_override: np.ndarray | None) -> np.ndarray:
        """Run the pending step's actuators again from its start, at the solved rates given to :meth:`defect` (the
        FMUs and the Python-kept states restored by the caller: ``HydraulicActuation.restart``); returns
        :attr:`out`."""
        sp, pls, pc, pa, po = self._args
        ov = self._valve_override(valve_override)
        act = self.actuation
        if act.circuit_in_c:
            rc = self.lib.fwd_prestep_redo(sp, self._v_address, h, ov, pc, pa, po)
            if rc:
                raise core_step_error(h, rc)
        else:
            self.lib.fwd_prestep_restart(sp, self._v_address, pc)
            act.run(*self._ramp, ov, h, pa)
            self.lib.fwd_prestep_end(sp, pc, pa, h, po)
        return self.out
