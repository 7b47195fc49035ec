"""Batched mujoco-warp backend: thousands of worlds on ``cuda`` or the same code on ``cpu``.

The physics substeps of one control period, the kinematics that observations read, and the masked reset are
captured as warp graphs (CUDA graphs on GPU, warp's CPU graphs on CPU). Model/Data arrays are exposed to torch
as zero-copy views; every write to them is in place, so captured graph pointers stay valid.

Actuators (``actuators``): ``servo`` — the spec's joint position servos (MuJoCo ``position`` actuators, the
default); ``hydraulic`` — the crane's six hydraulic functions (:mod:`fidelity.lowfi.hydraulics`: the hydraulic
core's circuit step per world, the cylinder kinematics and servo layer of the Exudyn back-end), sub-cycled inside
each MuJoCo step against a linearised joint response and applied as ``qfrc_applied``. The model then has no
actuators (and the cylinders' and motors' end stops limit the active joints), and it takes
``HydraulicDriveConfig.mechanics_substeps`` MuJoCo steps per physics step of the task.
"""

from __future__ import annotations

import gc
from contextlib import contextmanager

import numpy as np
import torch

from fidelity.backend import HYDRAULIC_SCALES, ModelIndex, SimError, WorldParams, capsule_mass_inertia
from fidelity.lowfi import mjcf
from fidelity.lowfi.hydraulics.core import SUPPLY_COLUMNS
from fidelity.lowfi.hydraulics.crane import CraneHydraulics, HydraulicDriveConfig
from fidelity.servo import clamping_goals
from fidelity.spec import DEFAULT_SPEC, ForwarderSpec
from fidelity.task import SimState, TaskConfig
from hydraulics._core.binding import layout

_TIMING = TaskConfig()  # default physics step and steps per action (the task owns the timing)

# Model fields made per-world so logs, friction and ground can be randomized; derived fields are batched with them
# so that set_const writes per-world values (see shared notes §1.5).
BATCHED_FIELDS = (
    "geom_size", "geom_rbound", "geom_aabb", "geom_pos", "geom_friction",
    "body_mass", "body_inertia", "body_subtreemass", "body_invweight0", "dof_invweight0", "actuator_acc0",
)
#: with hydraulic actuators the model has no actuators
HYDRAULIC_BATCHED_FIELDS = tuple(f for f in BATCHED_FIELDS if f != "actuator_acc0")
ACTUATORS = ("servo", "hydraulic")


def _overflow_bits():
    import mujoco_warp as mjw

    solver = int(mjw.OverflowType.ITERATIONS) | int(mjw.OverflowType.LS_ITERATIONS)
    return solver, int(mjw.OverflowType.ALL) & ~solver


SOLVER_LIMIT_BITS, BUFFER_OVERFLOW_BITS = _overflow_bits()


_KERNELS: dict = {}


def _jaw_contact_kernel():
    """Warp kernel counting jaw-geom/log contacts per world and side (built once per process)."""
    if "jaw" not in _KERNELS:
        _KERNELS["jaw"] = _jaw_contact_kernel_def()
    return _KERNELS["jaw"]


def _jaw_contact_kernel_def():
    import warp as wp

    @wp.kernel
    def jaw_contact(nacon: wp.array(dtype=int), geom: wp.array(dtype=wp.vec2i), worldid: wp.array(dtype=int),
                    dist: wp.array(dtype=float), side_lut: wp.array(dtype=int), log_geom: int,
                    count: wp.array2d(dtype=int)):
        i = wp.tid()
        if i >= nacon[0] or dist[i] > 0.005:
            return
        g = geom[i]
        other = int(-1)  # noqa: UP018 - declared dynamic: a Warp kernel variable reassigned below
        if g[0] == log_geom:
            other = g[1]
        elif g[1] == log_geom:
            other = g[0]
        if other < 0:
            return
        side = side_lut[other]
        if side > 0:
            wp.atomic_add(count, worldid[i], side - 1, 1)

    return jaw_contact


def _warp():
    import mujoco_warp as mjw
    import warp as wp

    wp.config.quiet = True
    wp.init()
    return wp, mjw


class MjWarpSim:
    """N worlds of the forwarder in mujoco-warp."""

    def __init__(self, num_worlds: int, device: str = "cpu", spec: ForwarderSpec = DEFAULT_SPEC,
                 options: mjcf.SimOptions = mjcf.SimOptions(), physics_dt_s: float = _TIMING.physics_dt_s,
                 substeps: int = _TIMING.physics_steps_per_control, nconmax: int | None = None,
                 njmax: int | None = None, use_graphs: bool = True, actuators: str = "servo",
                 hydraulic: HydraulicDriveConfig | None = None) -> None:
        """``actuators``: ``servo`` or ``hydraulic`` (see the module docstring); ``hydraulic``: its settings
        (default :class:`HydraulicDriveConfig`; only with hydraulic actuators)."""
        if num_worlds <= 0:
            raise SimError(f"num_worlds must be positive, got {num_worlds}")
        if actuators not in ACTUATORS:
            raise SimError(f"unknown actuators {actuators!r}; choose one of {ACTUATORS}")
        if hydraulic is not None and actuators != "hydraulic":
            raise SimError("hydraulic drive settings were given, but the actuators are the servos")
        wp, mjw = _warp()
        self._wp, self._mjw = wp, mjw
        if device.startswith("cuda") and not wp.is_cuda_available():
            raise SimError("device 'cuda' was asked for, but warp finds no CUDA GPU on this machine; use --device cpu")
        self.num_worlds, self.physics_steps_per_control = num_worlds, substeps
        self.spec, self.options, self.actuators = spec, options, actuators
        hyd = (hydraulic or HydraulicDriveConfig()) if actuators == "hydraulic" else None
        self.hydraulic_config = hyd
        mech = hyd.mechanics_substeps if hyd else 1
        self._mujoco_steps = substeps * mech  # MuJoCo steps per control period
        self.mj_model = mjcf.build_model(spec, options, physics_dt_s / mech, servos=hyd is None)
        self.index = ModelIndex.of(self.mj_model)
        self.wp_device = wp.get_device(device)
        self.device = torch.device("cuda", self.wp_device.ordinal) if self.wp_device.is_cuda else torch.device("cpu")
        n = num_worlds
        # per-world contact and constraint-row capacity (hard limits in mujoco-warp). Flat ground: 32 / 160. Terrain
        # cubes under the log and the grapple add contacts: with 160 rows the DR demonstrations overflowed ("nefc
        # overflow", 17 times in the first minute of 4096 DR episodes on CPU) and the overflowing constraints of
        # that step were dropped
        rough = options.rough_cubes > 0
        nconmax = nconmax or (64 if rough else 32)
        njmax = njmax or (400 if rough else 160)
        batched = BATCHED_FIELDS if hyd is None else HYDRAULIC_BATCHED_FIELDS
        with wp.ScopedDevice(self.wp_device):
            self.m = mjw.put_model(self.mj_model, batch_sizes={f: n for f in batched})
            self.d = mjw.make_data(self.mj_model, nworld=n, nconmax=nconmax, njmax=njmax)
            # Solver iteration limits are reported in d.overflow but are not buffer overflows: do not print them.
            self.m.opt.warn_overflow = int(mjw.OverflowType.ALL) & ~SOLVER_LIMIT_BITS
            self.m.opt.gravity = wp.array(np.tile(self.mj_model.opt.gravity, (n, 1)), dtype=wp.vec3)
            self._mask_wp = wp.zeros(n, dtype=bool)
        if self.wp_device.is_cuda:
            self._stream = wp.stream_to_torch(wp.get_stream(self.wp_device))
        else:
            self._stream = None
        t = wp.to_torch
        d, m = self.d, self.m
        self._qpos, self._qvel, self._ctrl = t(d.qpos), t(d.qvel), t(d.ctrl)
        self._xquat, self._site_xpos = t(d.xquat), t(d.site_xpos)
        self._geom_xpos = t(d.geom_xpos)
        self._cvel, self._subtree_com = t(d.cvel), t(d.subtree_com)
        self._overflow = t(d.overflow)
        self._mask = t(self._mask_wp)
        c = d.contact
        self._con_geom, self._con_world, self._con_dist = t(c.geom), t(c.worldid), t(c.dist)
        self._nacon = t(d.nacon)
        self._slot = torch.arange(self._con_dist.shape[0], device=self.device)
        ix = self.index
        self._active_qpos_t = torch.tensor(ix.active_qpos, device=self.device)
        self._active_qvel_t = torch.tensor(ix.active_qvel, device=self.device)
        self._crane_qpos_t = torch.tensor(ix.crane_qpos, device=self.device)
        lut = torch.zeros(self.mj_model.ngeom, dtype=torch.long, device=self.device)
        lut[list(ix.jaw_geoms_left)] = 1
        lut[list(ix.jaw_geoms_right)] = 2
        self._side_lut = lut
        with wp.ScopedDevice(self.wp_device):
            self._side_lut_wp = wp.array(lut.cpu().numpy().astype(np.int32), dtype=int)
            self._jaw_count_wp = wp.zeros((n, 2), dtype=int)
        self._jaw_count = wp.to_torch(self._jaw_count_wp)
        self._m_fields = {f: t(getattr(m, f)) for f in batched}
        self.hydraulics = None
        self._jaw_upper_rad = spec.joint("j8").upper
        if hyd is not None:
            with wp.ScopedDevice(self.wp_device):
                self.hydraulics = CraneHydraulics(self.mj_model, m, d, spec, hyd, n, self.wp_device,
                                                  physics_dt_s * substeps, physics_dt_s / mech)
                self._hyd_mask = wp.zeros(n, dtype=bool)
            h = self.hydraulics
            self._goal, self._goal_prev = t(h.goal), t(h.goal_prev)  # the joint goals the servo layer tracks
            lay = layout().state
            self._state = t(h.circuit.state)  # (N, 6, core state): zero-copy
            self._pressure_columns = [lay.index("pressure_a_pa"), lay.index("pressure_b_pa")]
            self._energy, self._failed = t(h.energy), t(h.failed)
            self._hyd_mask_t = t(self._hyd_mask)
            if h.circuit.per_world:  # zero-copy views of the per-world rows and their nominal values
                c = h.circuit
                self._hyd_params = t(c.params).view(n, c.n, -1)
                self._hyd_supply = t(c.supply_rows)
                self._hyd_params_nominal = self._hyd_params[0].clone()
                self._hyd_supply_nominal = self._hyd_supply[0].clone()
                # which factor of HYDRAULIC_SCALES scales which supply column and which parameter column
                fn, ix = layout().function, HYDRAULIC_SCALES.index
                supply = [(SUPPLY_COLUMNS.index("max_flow_m3_s"), ix("pump_flow")),
                          (SUPPLY_COLUMNS.index("margin_pressure_pa"), ix("margin_pressure"))]
                rows = [(fn.index("oil_bulk_modulus_pa"), ix("oil_bulk_modulus")),
                        (fn.index("spool_omega_rad_s"), ix("valve_bandwidth")),
                        *((fn.index(c), ix("hydraulic_friction"))
                          for c in ("friction_coulomb", "friction_static", "friction_viscous"))]
                self._hyd_supply_cols, self._hyd_supply_factor = torch.tensor(supply, device=self.device).T
                self._hyd_param_cols, self._hyd_param_factor = torch.tensor(rows, device=self.device).T
        else:
            self._goal = self._ctrl  # the servos' set-points
        self._gravity = t(m.opt.gravity)
        self._nominal_inertia = self._m_fields["body_inertia"][0, self.index.log_body].clone()
        self._nominal_geom_pos = self._m_fields["geom_pos"][0].clone()
        self._use_graphs = use_graphs
        with self.on_stream():
            self._sense()  # initial kinematics; also compiles kernels before capture
            if self.hydraulics is not None:  # the crane starts held by its cylinders, as after a reset
                self._hyd_mask_t.fill_(True)
                self._goal.copy_(self._qpos[:, self._active_qpos_t])
                self._goal_prev.copy_(self._goal)
                self._static_init()
            self._physics()
        self._graphs = {}
        if use_graphs:
            self._graphs["physics"] = self._capture(self._physics)
            self._graphs["sense"] = self._capture(self._sense)
            self._graphs["reset"] = self._capture(lambda: mjw.reset_data(self.m, self.d, self._mask_wp))
            if self.hydraulics is not None:
                self._graphs["static_init"] = self._capture(self._static_init)

    # ------------------------------------------------------------------ graphs
    def _physics(self) -> None:
        if self.hydraulics is not None:
            self._physics_hydraulic()
            return
        for _ in range(self.physics_steps_per_control):
            self._mjw.step(self.m, self.d)
        self._sense()

    def _physics_hydraulic(self) -> None:
        h, n = self.hydraulics, self._mujoco_steps
        for i in range(n):
            h.pre_step(i, n)
            self._mjw.step(self.m, self.d)
        h.end_period()
        self._sense()

    def _static_init(self) -> None:
        # gravity load (RNE) and mass matrix (the joint response of the first step) on the kinematics of _sense
        self._mjw.rne(self.m, self.d)
        self._mjw.crb(self.m, self.d)
        self.hydraulics.static_init(self._hyd_mask)

    def _sense(self) -> None:
        # positions/orientations and com-based velocities that observations read (no collision, no solver),
        # and the jaw-log contact flags from the last collision pass
        wp = self._wp
        self._mjw.kinematics(self.m, self.d)
        self._mjw.com_pos(self.m, self.d)
        self._mjw.com_vel(self.m, self.d)
        self._jaw_count_wp.zero_()
        c = self.d.contact
        wp.launch(_jaw_contact_kernel(), dim=c.dist.shape[0],
                  inputs=[self.d.nacon, c.geom, c.worldid, c.dist, self._side_lut_wp, self.index.log_geom],
                  outputs=[self._jaw_count_wp])

    def _capture(self, fn):
        wp = self._wp
        gc_was_enabled = gc.isenabled()
        gc.disable()  # stale graph destructors must not be recorded into the new graph
        try:
            with wp.ScopedDevice(self.wp_device), wp.ScopedCapture() as cap:
                fn()
        finally:
            if gc_was_enabled:
                gc.enable()
        return cap.graph

    def _run(self, name: str, fn) -> None:
        if self._use_graphs:
            self._wp.capture_launch(self._graphs[name])
        else:
            with self._wp.ScopedDevice(self.wp_device):
                fn()

    @contextmanager
    def on_stream(self):
        """Run torch work on warp's stream (CUDA), ordered with the captured graphs."""
        if self._stream is None:
            yield
            return
        caller = torch.cuda.current_stream(self.device)
        self._stream.wait_stream(caller)
        with torch.cuda.stream(self._stream):
            yield
        caller.wait_stream(self._stream)

    # ------------------------------------------------------------------ API
    def set_goals(self, goals: torch.Tensor) -> None:
        """The active-joint goals (N, 7): the servos' set-points, or the goals the hydraulic servo layer tracks (a
        jaw goal at the closed end as clamping, :func:`fidelity.servo.clamping_goals`)."""
        if self.hydraulics is not None:
            goals = clamping_goals(goals, self._jaw_upper_rad)
        self._goal.copy_(goals)

    def step(self) -> None:
        self._run("physics", self._physics)

    def reset(self, mask: torch.Tensor, crane_q: torch.Tensor, log_pose: torch.Tensor) -> None:
        ix = self.index
        self._mask.copy_(mask)
        self._run("reset", lambda: self._mjw.reset_data(self.m, self.d, self._mask_wp))
        qpos = self._qpos.clone()
        qpos[:, self._crane_qpos_t] = crane_q  # device index tensors: no host→GPU copy per reset
        qpos[:, ix.log_qpos:ix.log_qpos + 7] = log_pose
        mk = mask[:, None]
        self._qpos.copy_(torch.where(mk, qpos, self._qpos))
        self._qvel.copy_(torch.where(mk, torch.zeros_like(self._qvel), self._qvel))
        self._goal.copy_(torch.where(mk, crane_q[:, self._active_qpos_t], self._goal))
        self._run("sense", self._sense)
        self._reset_hydraulics(mask)

    def set_state(self, mask: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor, ctrl: torch.Tensor) -> None:
        """Put the worlds in ``mask`` into full recorded states (qpos (N, nq), qvel (N, nv), joint goals (N, 7));
        solver warm-start and other derived data are cleared as at a reset."""
        self._mask.copy_(mask)
        self._run("reset", lambda: self._mjw.reset_data(self.m, self.d, self._mask_wp))
        mk = mask[:, None]
        self._qpos.copy_(torch.where(mk, qpos, self._qpos))
        self._qvel.copy_(torch.where(mk, qvel, self._qvel))
        self._goal.copy_(torch.where(mk, ctrl, self._goal))
        self._run("sense", self._sense)
        self._reset_hydraulics(mask)

    def _reset_hydraulics(self, mask: torch.Tensor) -> None:
        """Hydraulic worlds in ``mask``: the goal ramp starts at the goal, and the static initialisation (closed
        valves, the chamber pressures that hold MuJoCo's bias forces at the pose: gravity, and for a recorded
        state the velocity terms)."""
        if self.hydraulics is None:
            return
        self._goal_prev.copy_(torch.where(mask[:, None], self._goal, self._goal_prev))
        self._hyd_mask_t.copy_(mask)
        self._run("static_init", self._static_init)

    def qpos(self) -> torch.Tensor:
        return self._qpos.clone()

    def qvel(self) -> torch.Tensor:
        return self._qvel.clone()

    def state(self) -> SimState:
        """Current state. The tensors are views/copies of simulator memory valid until the next ``step``/``reset``
        (the task reads them at once; observations built from them are fresh tensors)."""
        ix = self.index
        qpos, qvel = self._qpos, self._qvel
        site = self._site_xpos
        p_tcp = site[:, ix.tcp_site]
        cv = self._cvel[:, ix.grapple_body]
        v_tcp = cv[:, 3:] + torch.cross(cv[:, :3], p_tcp - self._subtree_com[:, ix.root_of_grapple], dim=-1)
        lq, lv = ix.log_qpos, ix.log_qvel
        return SimState(
            q=qpos[:, self._active_qpos_t], qd=qvel[:, self._active_qvel_t],
            p_gb=p_tcp, H_gb=self._xquat[:, ix.grapple_body], v_gb=v_tcp,
            p_gl=site[:, ix.jaw_tip_sites[0]], p_gr=site[:, ix.jaw_tip_sites[1]],
            p_l=qpos[:, lq:lq + 3], H_l=qpos[:, lq + 3:lq + 7], v_l=qvel[:, lv:lv + 3], w_l=qvel[:, lv + 3:lv + 6],
            jaw_contact=self._jaw_contact(),
        )

    def _jaw_contact(self) -> torch.Tensor:
        """(N, 2) bool: a left / right jaw geom touches the log (counted in-graph by :func:`_jaw_contact_kernel`)."""
        return self._jaw_count > 0

    def bad_worlds(self) -> torch.Tensor:
        """Worlds with NaN/Inf or exploding state, or a contact/constraint buffer overflow (not solver limits),
        or (hydraulic actuators) a circuit step the hydraulic core rejected since the world's reset."""
        ok = torch.isfinite(self._qpos).all(1) & (self._qvel.abs() < 1e3).all(1)  # NaN fails the comparison
        bad = ~ok | ((self._overflow & BUFFER_OVERFLOW_BITS) != 0)
        if self.hydraulics is not None:
            bad = bad | (self._failed != 0)
        return bad

    # ------------------------------------------------------------------ hydraulic readings
    def pressures(self) -> torch.Tensor:
        """(N, 2, 6) chamber pressures A / B of the six functions after the last step (Pa, absolute; the
        :mod:`fidelity.exudyn` backend's layout). Hydraulic actuators only."""
        self._require_hydraulics("pressures")
        return self._state[..., self._pressure_columns].transpose(1, 2)  # indexing copies

    def energy(self) -> torch.Tensor:
        """(N,) hydraulic energy drawn from the pump in the last control period (J). Hydraulic actuators only."""
        self._require_hydraulics("energy")
        return self._energy.clone()

    def _require_hydraulics(self, what: str) -> None:
        if self.hydraulics is None:
            raise SimError(f"{what}: the servo actuators have no hydraulics (build the sim with actuators='hydraulic')")

    def apply_params(self, params: WorldParams) -> None:
        """Write per-world log size/mass, friction, ground height and gravity into the batched model (in place)."""
        ix, f = self.index, self._m_fields
        r, length = params.log_radius_m, params.log_length_m
        f["geom_size"][:, ix.log_geom, 0] = r
        f["geom_size"][:, ix.log_geom, 1] = length / 2 - r
        mass, axial, trans = capsule_mass_inertia(r, length, params.log_density_kg_m3)
        f["body_mass"][:, ix.log_body] = mass
        nominal = self._nominal_inertia
        axial_col = int(torch.argmin(nominal))
        inertia = trans[:, None].repeat(1, 3)
        inertia[:, axial_col] = axial
        f["body_inertia"][:, ix.log_body] = inertia
        base = torch.tensor(self.mj_model.geom_friction[ix.log_geom], device=self.device, dtype=torch.float32)
        f["geom_friction"][:, ix.log_geom] = base[None] * params.friction_scale[:, None]
        f["geom_pos"][:, ix.ground_geom, 2] = params.ground_z_m
        if ix.rough_geoms and params.rough_top_m is not None:
            half = self.options.rough_cube_half_m
            g = torch.tensor(ix.rough_geoms, device=self.device)
            f["geom_pos"][:, g, 0] = params.rough_xy_m[..., 0]
            f["geom_pos"][:, g, 1] = params.rough_xy_m[..., 1]
            f["geom_pos"][:, g, 2] = params.rough_top_m - half
        # geoms of the world body are static: mujoco-warp computes their world pose once (make_data) and its
        # kinematics never updates it, so the moved ground/terrain geoms' geom_xpos is written here as well
        static = [ix.ground_geom, *ix.rough_geoms]
        self._geom_xpos[:, static] = f["geom_pos"][:, static]
        self._gravity.copy_(params.gravity_m_s2)
        if self.hydraulics is not None and self.hydraulics.circuit.per_world and params.hydraulic_scale is not None:
            self._apply_hydraulic_scale(params.hydraulic_scale)
        with self._wp.ScopedDevice(self.wp_device):
            self._mjw.set_const(self.m, self.d)

    def _apply_hydraulic_scale(self, scale: torch.Tensor) -> None:
        """Each world's hydraulic rows = the nominal rows × its factors (N, :data:`HYDRAULIC_SCALES`): the pump's
        flow limit and margin in the supply row, the oil bulk modulus, the spool natural frequency and the friction
        (Coulomb, static, viscous) of all six functions. In place on the device, no host synchronisation."""
        s = scale.to(self._hyd_params)
        sc, sf = self._hyd_supply_cols, self._hyd_supply_factor
        self._hyd_supply[:, sc] = self._hyd_supply_nominal[sc] * s[:, sf]
        pc, pf = self._hyd_param_cols, self._hyd_param_factor
        self._hyd_params[:, :, pc] = self._hyd_params_nominal[None, :, pc] * s[:, None, pf]
