"""What every low-fidelity simulator backend shares: model indices, the backend protocol, randomization.

A backend owns N worlds of the generated MuJoCo model and exposes: set the 7 joint goals, advance one control
period, reset a masked subset of worlds to given states (or to full recorded states), report a
:class:`fidelity.task.SimState`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Protocol

import mujoco
import numpy as np
import torch

from fidelity import names
from fidelity.spec import ACTIVE_JOINT_NAMES, JOINT_NAMES, ForwarderSpec
from fidelity.task import SimState


class SimError(RuntimeError):
    """A simulator that cannot be created as asked (e.g. no GPU for ``cuda``)."""


@dataclass(frozen=True)
class ModelIndex:
    """Indices into qpos/qvel/bodies/sites/geoms of the generated model."""

    crane_qpos: np.ndarray  # (9,)
    active_qpos: np.ndarray  # (7,)
    active_qvel: np.ndarray  # (7,)
    log_qpos: int  # start of the log free joint (x y z qw qx qy qz)
    log_qvel: int  # start of the log free joint velocity (v world, w local)
    grapple_body: int
    log_body: int
    root_of_grapple: int
    tcp_site: int
    jaw_tip_sites: tuple[int, int]
    log_geom: int
    ground_geom: int
    jaw_geoms_left: tuple[int, ...]
    jaw_geoms_right: tuple[int, ...]
    rough_geoms: tuple[int, ...]

    @staticmethod
    def of(m: mujoco.MjModel) -> ModelIndex:
        def jid(n):
            return m.joint(n).id

        crane_qpos = np.array([m.jnt_qposadr[jid(n)] for n in JOINT_NAMES])
        active_qpos = np.array([m.jnt_qposadr[jid(n)] for n in ACTIVE_JOINT_NAMES])
        active_qvel = np.array([m.jnt_dofadr[jid(n)] for n in ACTIVE_JOINT_NAMES])
        log_j = m.joint("log").id
        gb = m.body(names.GRAPPLE_BODY).id
        rough = tuple(i for i in range(m.ngeom) if (m.geom(i).name or "").startswith(names.ROUGH_GEOM_PREFIX))
        return ModelIndex(
            crane_qpos=crane_qpos, active_qpos=active_qpos, active_qvel=active_qvel,
            log_qpos=int(m.jnt_qposadr[log_j]), log_qvel=int(m.jnt_dofadr[log_j]),
            grapple_body=gb, log_body=m.body(names.LOG_BODY).id, root_of_grapple=int(m.body_rootid[gb]),
            tcp_site=m.site(names.TCP_SITE).id, jaw_tip_sites=tuple(m.site(s).id for s in names.JAW_TIP_SITES),
            log_geom=m.geom(names.LOG_GEOM).id, ground_geom=m.geom(names.GROUND_GEOM).id,
            jaw_geoms_left=tuple(m.geom(g).id for g in names.JAW_GEOMS if "left" in g),
            jaw_geoms_right=tuple(m.geom(g).id for g in names.JAW_GEOMS if "right" in g),
            rough_geoms=rough,
        )


#: The hydraulic parameters a world's :attr:`WorldParams.hydraulic_scale` multiplies, in its column order: the pump's
#: flow limit, the load-sensing margin, the oil's bulk modulus, the valves' spool bandwidth (natural frequency) and
#: the cylinders' and motors' friction (Coulomb, static and viscous together).
HYDRAULIC_SCALES = ("pump_flow", "margin_pressure", "oil_bulk_modulus", "valve_bandwidth", "hydraulic_friction")


@dataclass
class WorldParams:
    """Per-world physical parameters (randomization / scenarios), each a tensor of shape (N,) or (N, 3).

    log_radius_m, log_length_m, log_density_kg_m3: the log; friction_scale: multiplies log friction;
    ground_z_m: height of the ground plane the log lies on; gravity_m_s2: (N, 3) gravity in the machine frame
    (a tilted machine = tilted gravity); rough_heights_m: (N, n_cubes) top heights of terrain cubes (or None);
    actuator_rate_scale (N, 7, share of the spec's action speed a joint's set-point may move at) and
    actuator_lag_s (N, 7, first-order lag of the set-point, s) per active joint: the low-fidelity stand-in for
    slow, flow-limited hydraulic functions (applied by the environment, not the simulator); hydraulic_scale
    (N, :data:`HYDRAULIC_SCALES`): factors on the hydraulic model's nominal parameters (applied by a simulator with
    per-world hydraulic parameters; 1 = the spec's machine).
    """

    log_radius_m: torch.Tensor
    log_length_m: torch.Tensor
    log_density_kg_m3: torch.Tensor
    friction_scale: torch.Tensor
    ground_z_m: torch.Tensor
    gravity_m_s2: torch.Tensor
    rough_xy_m: torch.Tensor | None = None  # (N, n_cubes, 2)
    rough_top_m: torch.Tensor | None = None  # (N, n_cubes)
    actuator_rate_scale: torch.Tensor | None = None  # (N, 7); None = 1 (the ideal servo)
    actuator_lag_s: torch.Tensor | None = None  # (N, 7); None = 0
    hydraulic_scale: torch.Tensor | None = None  # (N, 5); None = 1

    def where(self, mask: torch.Tensor, other: WorldParams) -> WorldParams:
        """Per world: this object's parameters where ``mask`` (N,) is set, ``other``'s elsewhere. A field that is
        None on one side takes the other side's value everywhere (e.g. no terrain cubes in one of them)."""
        out = {}
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            out[f.name] = b if a is None else a if b is None else \
                torch.where(mask.view(-1, *[1] * (a.dim() - 1)), a, b)
        return WorldParams(**out)

    @staticmethod
    def nominal(spec: ForwarderSpec, n: int, device: torch.device | str) -> WorldParams:
        def full(v):
            return torch.full((n,), float(v), device=device)

        return WorldParams(
            log_radius_m=full(spec.log.radius_m), log_length_m=full(spec.log.length_m),
            log_density_kg_m3=full(spec.log.density_kg_m3), friction_scale=full(1.0), ground_z_m=full(0.0),
            gravity_m_s2=torch.tensor([0.0, 0.0, -9.81], device=device).repeat(n, 1),
            actuator_rate_scale=torch.ones((n, 7), device=device), actuator_lag_s=torch.zeros((n, 7), device=device),
            hydraulic_scale=torch.ones((n, len(HYDRAULIC_SCALES)), device=device),
        )


def capsule_mass_inertia(radius_m: torch.Tensor, length_m: torch.Tensor, density: torch.Tensor):
    """Mass (kg) and principal inertia (axial, transverse) in kg·m² of a solid capsule of total length L."""
    r, h = radius_m, (length_m - 2 * radius_m)
    m_cyl = density * math.pi * r * r * h
    m_hemi = density * (2.0 / 3.0) * math.pi * r**3  # one hemisphere
    axial = m_cyl * r * r / 2 + 2 * m_hemi * 2 * r * r / 5
    # transverse: cylinder + two hemispheres (parallel axis from each hemisphere's COM at h/2 + 3r/8)
    i_cyl = m_cyl * (3 * r * r + h * h) / 12
    i_hemi_cm = m_hemi * (83.0 / 320.0) * r * r
    dist = h / 2 + 3 * r / 8
    transverse = i_cyl + 2 * (i_hemi_cm + m_hemi * dist * dist)
    return m_cyl + 2 * m_hemi, axial, transverse


class SimBackend(Protocol):
    num_worlds: int
    device: torch.device
    index: ModelIndex
    mj_model: mujoco.MjModel
    physics_steps_per_control: int

    def set_goals(self, goals: torch.Tensor) -> None: ...
    def step(self) -> None: ...
    def reset(self, mask: torch.Tensor, crane_q: torch.Tensor, log_pose: torch.Tensor) -> None: ...
    def set_state(self, mask: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor, ctrl: torch.Tensor) -> None: ...
    def state(self) -> SimState: ...
    def bad_worlds(self) -> torch.Tensor: ...
    def apply_params(self, params: WorldParams) -> None: ...
    def qpos(self) -> torch.Tensor: ...
    def qvel(self) -> torch.Tensor: ...
