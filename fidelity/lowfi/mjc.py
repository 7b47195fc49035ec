"""C-MuJoCo reference backend: N independent ``MjData`` stepped with ``mj_step`` (float64, CPU).

For debugging, rendering and for cross-checking mujoco-warp trajectories; same interface as
:class:`fidelity.lowfi.mjwarp.MjWarpSim`.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from fidelity.backend import ModelIndex, SimError, WorldParams, capsule_mass_inertia
from fidelity.lowfi import mjcf
from fidelity.spec import DEFAULT_SPEC, ForwarderSpec
from fidelity.task import SimState, TaskConfig

_TIMING = TaskConfig()  # default physics step and steps per action (the task owns the timing)


class MjCSim:
    """N worlds of the forwarder in C MuJoCo (one model per world so parameters can differ)."""

    def __init__(self, num_worlds: int = 1, spec: ForwarderSpec = DEFAULT_SPEC,
                 options: mjcf.SimOptions = mjcf.SimOptions(), physics_dt_s: float = _TIMING.physics_dt_s,
                 substeps: int = _TIMING.physics_steps_per_control) -> None:
        if num_worlds <= 0:
            raise SimError(f"num_worlds must be positive, got {num_worlds}")
        self.num_worlds, self.physics_steps_per_control = num_worlds, substeps
        self.spec, self.options = spec, options
        self.mj_model = mjcf.build_model(spec, options, physics_dt_s)
        self.index = ModelIndex.of(self.mj_model)
        self.device = torch.device("cpu")
        self.models = [mjcf.build_model(spec, options, physics_dt_s) for _ in range(num_worlds)]
        self.datas = [mujoco.MjData(m) for m in self.models]
        for m, d in zip(self.models, self.datas):
            mujoco.mj_forward(m, d)

    def set_goals(self, goals: torch.Tensor) -> None:
        g = goals.detach().cpu().double().numpy()
        for i, d in enumerate(self.datas):
            d.ctrl[:] = g[i]

    def step(self) -> None:
        for m, d in zip(self.models, self.datas):
            for _ in range(self.physics_steps_per_control):
                mujoco.mj_step(m, d)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)

    def reset(self, mask: torch.Tensor, crane_q: torch.Tensor, log_pose: torch.Tensor) -> None:
        ix = self.index
        q, pose = crane_q.cpu().double().numpy(), log_pose.cpu().double().numpy()
        for i in np.flatnonzero(mask.cpu().numpy()):
            m, d = self.models[i], self.datas[i]
            mujoco.mj_resetData(m, d)
            d.qpos[ix.crane_qpos] = q[i]
            d.qpos[ix.log_qpos:ix.log_qpos + 7] = pose[i]
            d.ctrl[:] = q[i, ix.active_qpos]
            mujoco.mj_forward(m, d)

    def set_state(self, mask: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor, ctrl: torch.Tensor) -> None:
        """Put the worlds in ``mask`` into full recorded states (qpos (N, nq), qvel (N, nv), joint goals (N, 7))."""
        qp, qv, u = (t.detach().cpu().double().numpy() for t in (qpos, qvel, ctrl))
        for i in np.flatnonzero(mask.cpu().numpy()):
            m, d = self.models[i], self.datas[i]
            mujoco.mj_resetData(m, d)
            d.qpos[:], d.qvel[:], d.ctrl[:] = qp[i], qv[i], u[i]
            mujoco.mj_forward(m, d)

    def qpos(self) -> torch.Tensor:
        return torch.tensor(np.stack([d.qpos for d in self.datas]), dtype=torch.float32)

    def qvel(self) -> torch.Tensor:
        return torch.tensor(np.stack([d.qvel for d in self.datas]), dtype=torch.float32)

    def state(self) -> SimState:
        ix = self.index
        rows = []
        for m, d in zip(self.models, self.datas):
            v6 = np.zeros(6)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, ix.tcp_site, v6, 0)
            lq, lv = ix.log_qpos, ix.log_qvel
            contact = np.zeros(2, dtype=bool)
            for c in d.contact[:d.ncon]:
                g = (int(c.geom[0]), int(c.geom[1]))
                if ix.log_geom in g and c.dist <= 0.005:
                    other = g[1] if g[0] == ix.log_geom else g[0]
                    contact[0] |= other in ix.jaw_geoms_left
                    contact[1] |= other in ix.jaw_geoms_right
            rows.append(dict(
                q=d.qpos[ix.active_qpos], qd=d.qvel[ix.active_qvel], p_gb=d.site_xpos[ix.tcp_site],
                H_gb=d.xquat[ix.grapple_body], v_gb=v6[3:], p_gl=d.site_xpos[ix.jaw_tip_sites[0]],
                p_gr=d.site_xpos[ix.jaw_tip_sites[1]], p_l=d.qpos[lq:lq + 3], H_l=d.qpos[lq + 3:lq + 7],
                v_l=d.qvel[lv:lv + 3], w_l=d.qvel[lv + 3:lv + 6], jaw_contact=contact,
            ))
        out = {}
        for k in SimState._fields:
            arr = np.stack([r[k] for r in rows])
            out[k] = torch.tensor(arr) if arr.dtype == bool else torch.tensor(arr, dtype=torch.float32)
        return SimState(**out)

    def bad_worlds(self) -> torch.Tensor:
        bad = [not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all() and (np.abs(d.qvel) < 1e3).all())
               for d in self.datas]
        return torch.tensor(bad)

    def apply_params(self, params: WorldParams) -> None:
        ix = self.index
        r, length = params.log_radius_m.cpu(), params.log_length_m.cpu()
        mass, axial, trans = capsule_mass_inertia(r, length, params.log_density_kg_m3.cpu())
        for i, m in enumerate(self.models):
            m.geom_size[ix.log_geom, :2] = [float(r[i]), float(length[i] / 2 - r[i])]
            m.geom_rbound[ix.log_geom] = float(length[i] / 2)
            m.body_mass[ix.log_body] = float(mass[i])
            col = int(np.argmin(self.mj_model.body_inertia[ix.log_body]))
            inertia = np.full(3, float(trans[i]))
            inertia[col] = float(axial[i])
            m.body_inertia[ix.log_body] = inertia
            m.geom_friction[ix.log_geom] = self.mj_model.geom_friction[ix.log_geom] * float(params.friction_scale[i])
            m.geom_pos[ix.ground_geom, 2] = float(params.ground_z_m[i])
            m.opt.gravity[:] = params.gravity_m_s2[i].cpu().double().numpy()
            if ix.rough_geoms and params.rough_top_m is not None:
                for k, g in enumerate(ix.rough_geoms):
                    m.geom_pos[g] = [float(params.rough_xy_m[i, k, 0]), float(params.rough_xy_m[i, k, 1]),
                                     float(params.rough_top_m[i, k]) - self.options.rough_cube_half_m]
            mujoco.mj_setConst(m, self.datas[i])
