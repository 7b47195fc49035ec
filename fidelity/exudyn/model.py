"""The high-fidelity Exudyn model of the forwarder, bunk and log, built from :mod:`fidelity.spec`.

One job: own one Exudyn ``MainSystem`` (crane + log + contact), set its state, apply joint forces and advance it.
Actuators (ideal PD, hydraulics, FMU) live in :mod:`fidelity.exudyn.actuation`; the task/env in
:mod:`fidelity.exudyn.env`.

Kinematics (identical to :mod:`fidelity.lowfi.mjcf`)
----------------------------------------------
The crane is one minimal-coordinate ``ObjectKinematicTree`` with the nine joints j1…j9 (link i is moved by joint
``JOINT_NAMES[i]``). Link frames, joint offsets and the fixed frame rotations (boom −BOOM_ELEVATION_AT_ZERO about
y, jib −JIB_ANGLE_AT_ZERO about y) are the MJCF's. MuJoCo joint axes −y / −x are realized as Exudyn RevoluteY /
RevoluteX joints with a coordinate sign: ``q_exudyn = sign · q_spec`` (:data:`JointFrame.sign`); everything
outside this module uses the spec convention. The trailer (with bunk and chassis) is the fixed base (world).

Mass properties: the spec's link masses, COMs and uniform-box inertias. Joint armature (reflected drive inertia,
kg·m² for a revolute joint, kg for the prismatic j4) is added to that joint's own diagonal entry of the
joint-space mass matrix and nowhere else, as MuJoCo's ``armature`` does: a constant diagonal mass matrix on the
tree's coordinates (an Exudyn ``ObjectGenericODE2`` on the tree's node, :attr:`ExudynForwarderModel.oArmature`),
so the system mass matrix is M_tree(q) + diag(armature). Joint damping (hook brake of j5/j6) is the tree's
D-control with zero velocity offset (implicit in the solver).

Joint limits: the active joints are limited by their actuators (PD goals inside the limits, hydraulic cylinder
and motor end stops); passive j5/j6 get a one-sided penalty stop computed per coupling step
(:meth:`ExudynForwarderModel.passive_limit_torque`).

Contact
-------
Penalty contact of the log with the ground, chassis, bunk, grapple body and jaws (and of the jaw tines with the
ground and bunk floor), computed once per coupling step by :mod:`fidelity.exudyn.contact` (compiled in
``_compiled/contact.c``) and applied as loads over the step. Friction per pair is MuJoCo's rule (max of the two
geoms' friction). Jaw contact flags are geometric (a log point within 5 mm of a jaw box, as the MuJoCo backends'
``dist ≤ 5 mm``).

Solver: implicit generalized-α with a fixed step ``step_s`` (no adaptive step: the hydraulic co-simulation
needs a constant coupling step), modified Newton; a pre-step user function (:meth:`set_prestep`) is the coupling
hook called once per step, and an optional post-Newton user function (:meth:`set_corrector`) may have a step's
Newton solve repeated once with re-evaluated loads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import exudyn as exu
import exudyn.itemInterface as eii
import numpy as np
import torch

from fidelity.backend import capsule_mass_inertia
from fidelity.exudyn.contact import (
    ContactBox,
    CraneObstacleContact,
    LogContactModel,
    PenaltyContactConfig,
    ground_box,
)
from fidelity.kinematics import (  # noqa: F401
    JointFrame,
    axis_rotation,
    forward_kinematics,
    gravity_torques,
    joint_frames,
    rot_x,
    rot_y,
    rot_z,
)
from fidelity.spec import DEFAULT_SPEC, ForwarderSpec

LINK_NAMES = ("pillar", "boom", "jib", "extension", "hook", "rotator", "grapple", "jaw_left", "jaw_right")
GRAPPLE_LINK = LINK_NAMES.index("grapple")
JAW_LINKS = (LINK_NAMES.index("jaw_left"), LINK_NAMES.index("jaw_right"))
CONTACT_MARGIN_M = 0.005  # jaw contact flag: sphere surface within this distance of a jaw box (MuJoCo backends)

class ExudynModelError(RuntimeError):
    """An Exudyn model that cannot be built or stepped as asked."""


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w ≥ 0, of a rotation matrix (Shepperd's method)."""
    t = np.trace(r)
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array([(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s])
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array([(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array([(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


@dataclass(frozen=True)
class BoxGeom:
    """An oriented box in a link frame (m); ``link`` −1 = base/world."""

    name: str
    link: int
    center_m: np.ndarray
    rotation: np.ndarray
    half_m: np.ndarray


def jaw_boxes(spec: ForwarderSpec = DEFAULT_SPEC) -> list[BoxGeom]:
    """The two boxes (arm, tip) of each jaw in its link frame, as :func:`fidelity.lowfi.mjcf._jaw` places them."""
    g = spec.geometry
    half_w, thick = g.jaw_width_m / 2 + 0.025, 0.03  # same tine width/thickness as the MJCF
    out = []
    for side, link in (("left", JAW_LINKS[0]), ("right", JAW_LINKS[1])):
        sgn = 1.0 if side == "left" else -1.0
        arm_dir = np.array([0.0, sgn * math.sin(g.jaw_arm_angle_rad), -math.cos(g.jaw_arm_angle_rad)])
        out.append(BoxGeom(f"jaw_{side}_arm", link, arm_dir * g.jaw_arm_length_m / 2, rot_x(sgn * g.jaw_arm_angle_rad),
                           np.array([half_w, thick, g.jaw_arm_length_m / 2])))
        bend = arm_dir * g.jaw_arm_length_m
        tip_dir = np.array([0.0, -sgn * math.sin(g.jaw_tip_angle_rad), -math.cos(g.jaw_tip_angle_rad)])
        out.append(BoxGeom(f"jaw_{side}_tip", link, bend + tip_dir * g.jaw_tip_length_m / 2,
                           rot_x(-sgn * g.jaw_tip_angle_rad), np.array([half_w, thick, g.jaw_tip_length_m / 2])))
    return out


def jaw_tip_points(spec: ForwarderSpec = DEFAULT_SPEC) -> tuple[np.ndarray, np.ndarray]:
    """Jaw tip sites (left, right) in their jaw link frames."""
    g = spec.geometry
    pts = []
    for sgn in (1.0, -1.0):
        arm_dir = np.array([0.0, sgn * math.sin(g.jaw_arm_angle_rad), -math.cos(g.jaw_arm_angle_rad)])
        tip_dir = np.array([0.0, -sgn * math.sin(g.jaw_tip_angle_rad), -math.cos(g.jaw_tip_angle_rad)])
        pts.append(arm_dir * g.jaw_arm_length_m + tip_dir * g.jaw_tip_length_m)
    return pts[0], pts[1]


def static_boxes(spec: ForwarderSpec = DEFAULT_SPEC) -> list[BoxGeom]:
    """Chassis, bunk floor and stakes (world frame), as in the MJCF."""
    b, eye = spec.bunk, np.eye(3)
    bl = spec.link("base")
    out = [BoxGeom("chassis", -1, np.array(bl.box_center_m), eye, np.array(bl.box_half_m)),
           BoxGeom("bunk_floor", -1, np.array([b.center_x_m, 0.0, b.floor_top_z_m - b.floor_thickness_m / 2]), eye,
                   np.array([b.length_m / 2, b.inner_half_width_m + 0.1, b.floor_thickness_m / 2]))]
    sx, sy = b.stake_half_size_m
    for i, x in enumerate(b.stake_x_m):
        for side, y in (("l", b.inner_half_width_m + sy), ("r", -(b.inner_half_width_m + sy))):
            out.append(BoxGeom(f"stake_{i}{side}", -1, np.array([x, y, b.floor_top_z_m + b.stake_height_m / 2]), eye,
                               np.array([sx, sy, b.stake_height_m / 2])))
    return out


def replace_friction(box: ContactBox, friction: float) -> ContactBox:
    """``box`` with the friction coefficient ``friction``."""
    return ContactBox(box.name, box.link, box.center_m, box.rotation, box.half_m, friction, box.jaw, box.floor)


def box_distance(point: np.ndarray, box_center: np.ndarray, box_rot: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Euclidean distance (m) of points (k, 3) to an oriented box (0 inside)."""
    local = (point - box_center) @ box_rot
    d = np.maximum(np.abs(local) - half, 0.0)
    return np.linalg.norm(d, axis=-1)


@dataclass(frozen=True)
class ContactConfig:
    """Log contact. ``enabled=False`` removes the log's contact entirely (benchmark 'without contact'; the log then
    floats in place with gravity off). ``penalty``: the numpy penalty-contact parameters
    (:class:`fidelity.exudyn.contact.PenaltyContactConfig`)."""

    enabled: bool = True
    crane_scene: bool = True
    """The grapple and jaw boxes collide with the stakes, chassis, bunk floor and ground (the MuJoCo backends'
    ``SimOptions.crane_stake_contact``); False: only the log and the jaw tines have contact."""
    penalty: PenaltyContactConfig = field(default_factory=PenaltyContactConfig)


#: The Exudyn step = co-simulation coupling step, s (ExudynModelConfig.step_s, ActuationConfig.coupling_step_s).
EXUDYN_STEP_S = 2.0e-3


@dataclass(frozen=True)
class ExudynModelConfig:
    """Solver and model settings.

    step_s: fixed implicit step = co-simulation coupling step (s); spectral_radius: generalized-α ρ∞;
    passive_limit_stiffness / _damping: penalty stop of j5/j6 (N·m/rad, N·m·s/rad).
    """

    step_s: float = EXUDYN_STEP_S
    spectral_radius: float = 0.8
    newton_tolerance: float = 1e-6
    contact: ContactConfig = field(default_factory=ContactConfig)
    passive_limit_stiffness: float = 2.0e4
    passive_limit_damping: float = 1.0e3
    gravity_m_s2: tuple[float, float, float] = (0.0, 0.0, -9.81)

    def __post_init__(self) -> None:
        if not (0.0 < self.step_s <= 0.01):
            raise ExudynModelError(f"step_s must be in (0, 0.01] s, got {self.step_s}")
        if not (0.0 <= self.spectral_radius <= 1.0):
            raise ExudynModelError(f"spectral_radius must be in [0, 1], got {self.spectral_radius}")


def log_mass_inertia(spec: ForwarderSpec) -> tuple[float, float, float]:
    """Mass (kg), axial and transverse inertia (kg·m²) of the spec's log capsule (same formula as the MuJoCo side)."""
    lg = spec.log
    m, ax, tr = capsule_mass_inertia(torch.tensor(lg.radius_m, dtype=torch.float64),
                                     torch.tensor(lg.length_m, dtype=torch.float64),
                                     torch.tensor(lg.density_kg_m3, dtype=torch.float64))
    return float(m), float(ax), float(tr)


class ExudynForwarderModel:
    """One Exudyn system of crane + log (+ contact). All joint values in the spec convention (9 joints)."""

    def __init__(self, spec: ForwarderSpec = DEFAULT_SPEC, config: ExudynModelConfig = ExudynModelConfig(),
                 compiled: bool = True) -> None:
        """``compiled``: the penalty contact in C (False: the numpy reference)."""
        self.spec, self.cfg, self.compiled = spec, config, compiled
        self.frames = joint_frames(spec)
        self.sign = np.array([f.sign for f in self.frames])
        self._ancestors = []
        for k, f in enumerate(self.frames):
            chain, j = {k}, f.parent
            while j >= 0:
                chain.add(j)
                j = self.frames[j].parent
            self._ancestors.append(chain)
        self.SC = exu.SystemContainer()
        self.mbs = self.SC.AddSystem()
        self._build()
        self._setup_solver()
        self.time_s = 0.0
        self.solver_error = ""

    # ------------------------------------------------------------------ building
    def _link_inertia(self, i: int) -> tuple[float, np.ndarray, np.ndarray]:
        """Mass (kg), COM (m, link frame) and inertia about the COM (kg·m², link frame) of tree link ``i``."""
        link = self.spec.link(self.frames[i].link)
        return link.mass_kg, np.asarray(link.com_m, dtype=float), np.diag(link.inertia_kgm2)

    def armature_diagonal(self) -> np.ndarray:
        """Joint armature (9, tree order: kg·m² for revolute joints, kg for the prismatic j4): the constant
        diagonal added to the tree's joint-space mass matrix (the same in the spec and the Exudyn sign
        convention, since sign² = 1)."""
        return np.array([self.spec.joint(f.joint).armature for f in self.frames], dtype=float)

    def _build(self) -> None:
        mbs, spec, cfg = self.mbs, self.spec, self.cfg
        grav = list(cfg.gravity_m_s2)
        n = len(self.frames)
        self.nKT = mbs.AddNode(eii.NodeGenericODE2(referenceCoordinates=[0.0] * n, initialCoordinates=[0.0] * n,
                                                   initialCoordinates_t=[0.0] * n, numberOfODE2Coordinates=n))
        masses, coms, inertias = zip(*(self._link_inertia(i) for i in range(n)))
        damping = np.array([spec.joint(f.joint).damping for f in self.frames])
        self.oKT = mbs.AddObject(eii.ObjectKinematicTree(
            nodeNumber=self.nKT, gravity=grav, baseOffset=[0.0, 0.0, 0.0],
            jointTypes=[getattr(exu.JointType, f.exu_type) for f in self.frames],
            linkParents=[f.parent for f in self.frames],
            jointTransformations=exu.Matrix3DList([f.rotation for f in self.frames]),
            jointOffsets=exu.Vector3DList([list(f.offset_m) for f in self.frames]),
            linkInertiasCOM=exu.Matrix3DList(list(inertias)), linkCOMs=exu.Vector3DList([list(c) for c in coms]),
            linkMasses=list(masses), jointForceVector=[0.0] * n, jointPositionOffsetVector=[0.0] * n,
            jointVelocityOffsetVector=[0.0] * n, jointPControlVector=[0.0] * n, jointDControlVector=list(damping),
            visualization=eii.VObjectKinematicTree(show=False)))
        # joint armature: a constant diagonal mass matrix on the tree's coordinates (no stiffness, damping, force)
        self.oArmature = mbs.AddObject(eii.ObjectGenericODE2(
            nodeNumbers=[self.nKT], massMatrix=np.diag(self.armature_diagonal()),
            visualization=eii.VObjectGenericODE2(show=False)))
        self._pd_d0 = np.asarray(damping, dtype=float)  # permanent joint damping (D control, no offset)
        self._pd_linearized = False
        self.oJawSync = None  # jaw synchronization spring-damper (set_jaw_sync)
        g = spec.geometry
        self.mTCP = mbs.AddMarker(eii.MarkerKinematicTreeRigid(
            objectNumber=self.oKT, linkNumber=GRAPPLE_LINK,
            localPosition=[0.0, 0.0, -g.jaw_pivot_drop_m - g.grasp_depth_m]))
        self.mGrapple = mbs.AddMarker(eii.MarkerKinematicTreeRigid(objectNumber=self.oKT, linkNumber=GRAPPLE_LINK,
                                                                   localPosition=[0.0, 0.0, 0.0]))
        tips = jaw_tip_points(spec)
        self.mTips = [mbs.AddMarker(eii.MarkerKinematicTreeRigid(objectNumber=self.oKT, linkNumber=JAW_LINKS[k],
                                                                 localPosition=list(tips[k]))) for k in range(2)]
        # ---- log: free rigid body (Euler parameters), capsule along local x
        m, ax, tr = log_mass_inertia(spec)
        self.log_mass_kg = m
        contact = cfg.contact
        self.nLog = mbs.AddNode(eii.NodeRigidBodyEP(referenceCoordinates=[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
                                                    initialCoordinates=[0.0] * 7, initialVelocities=[0.0] * 7))
        self.oLog = mbs.AddObject(eii.ObjectRigidBody(physicsMass=m, physicsInertia=[ax, tr, tr, 0.0, 0.0, 0.0],
                                                      physicsCenterOfMass=[0.0, 0.0, 0.0], nodeNumber=self.nLog,
                                                      visualization=eii.VObjectRigidBody(show=False)))
        mLogCOM = mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=self.nLog))
        if contact.enabled:
            mbs.AddLoad(eii.LoadMassProportional(markerNumber=mbs.AddMarker(eii.MarkerBodyMass(bodyNumber=self.oLog)),
                                                 loadVector=grav))
        # contact + rolling-resistance load of the log: force at its centre and torque, both world, set per step
        mLogBody = mbs.AddMarker(eii.MarkerBodyRigid(bodyNumber=self.oLog, localPosition=[0.0, 0.0, 0.0]))
        self.lLogForce = mbs.AddLoad(eii.LoadForceVector(markerNumber=mLogBody, loadVector=[0.0, 0.0, 0.0],
                                                         bodyFixed=False))
        self.lLogTorque = mbs.AddLoad(eii.LoadTorqueVector(markerNumber=mLogBody, loadVector=[0.0, 0.0, 0.0],
                                                           bodyFixed=False))
        del mLogCOM
        self.jaw_box_geoms = jaw_boxes(spec)
        gl = spec.link("grapple")
        self.grapple_box = BoxGeom("grapple_body", GRAPPLE_LINK, np.asarray(gl.box_center_m, dtype=float), np.eye(3),
                                   np.asarray(gl.box_half_m, dtype=float))
        # contact wrenches on the grapple and jaw links are applied as generalized joint forces τ = Jᵀ·(F, T)
        # (:meth:`contact_joint_forces`, added to the tree's jointForceVector): Exudyn loads on
        # MarkerKinematicTreeRigid cost a marker Jacobian per residual evaluation (≈ 95 µs per 2 ms step for the six)
        self.contact_links = (GRAPPLE_LINK, *JAW_LINKS)
        self.mLinks: dict[int, int] = {}
        for k in self.contact_links:
            self.mLinks[k] = mbs.AddMarker(eii.MarkerKinematicTreeRigid(objectNumber=self.oKT, linkNumber=k,
                                                                        localPosition=[0.0, 0.0, 0.0]))
        self.contact_tau = np.zeros(9)
        self._axes_local = [np.asarray(f.axis, dtype=float) for f in self.frames]
        self.contact = self._make_contact_model()
        self.log_sphere_x_m = self.contact.axis_x_m
        self.last_contact = None
        self.obstacles = self._make_obstacle_contacts()
        self.obstacle_tau = np.zeros(9)
        self.last_obstacle_contact: list = []

    def _make_contact_model(self) -> LogContactModel:
        """The numpy penalty contact (:mod:`fidelity.exudyn.contact`) with this model's boxes. Friction per pair is
        MuJoCo's rule (max of the two geoms' friction)."""
        spec = self.spec
        mu_log = spec.log.friction
        static = [ground_box(spec)]
        for b in static_boxes(spec):
            static.append(ContactBox(b.name, -1, b.center_m, b.rotation, b.half_m, max(spec.bunk.friction, mu_log),
                                     floor=b.name == "bunk_floor"))
        mu_jaw = max(spec.jaw_friction, mu_log)
        moving = [ContactBox(self.grapple_box.name, GRAPPLE_LINK, self.grapple_box.center_m, self.grapple_box.rotation,
                             self.grapple_box.half_m, mu_jaw)]
        tines: dict[int, np.ndarray] = {}
        for b in self.jaw_box_geoms:
            moving.append(ContactBox(b.name, b.link, b.center_m, b.rotation, b.half_m, mu_jaw,
                                     jaw=JAW_LINKS.index(b.link)))
            if b.name.endswith("tip"):
                hx, hy, hz = b.half_m
                corners = [b.center_m + b.rotation @ np.array([x, y, -hz]) for x in (-hx, hx) for y in (-hy, hy)]
                tines[b.link] = np.array(corners)
        return LogContactModel(spec, static, moving, tines, self.cfg.contact.penalty, grapple_link=GRAPPLE_LINK,
                               compiled=self.compiled)

    def _make_obstacle_contacts(self) -> list[CraneObstacleContact]:
        """The grapple/jaw boxes against the static scene, MuJoCo's contype-2 × contype-1 pairs that the log contact
        does not cover: every box against the stakes (with their edge points) and the chassis; the grapple body and
        the jaw arms against the ground and the bunk floor (the jaw tips meet those through their corner points in
        the log contact model, :meth:`_make_contact_model`). Friction per pair is MuJoCo's max rule."""
        if not self.cfg.contact.crane_scene:
            return []
        spec, cfg = self.spec, self.cfg.contact.penalty
        gl = self.grapple_box
        boxes = [ContactBox(gl.name, GRAPPLE_LINK, gl.center_m, gl.rotation, gl.half_m, spec.jaw_friction)]
        boxes += [ContactBox(b.name, b.link, b.center_m, b.rotation, b.half_m, spec.jaw_friction,
                             jaw=JAW_LINKS.index(b.link)) for b in self.jaw_box_geoms]
        scene = {b.name: ContactBox(b.name, -1, b.center_m, b.rotation, b.half_m, spec.bunk.friction)
                 for b in static_boxes(spec)}
        walls = [b for name, b in scene.items() if name.startswith("stake_")] + [scene["chassis"]]
        g = ground_box(spec)
        floors = [replace_friction(g, spec.ground_friction), scene["bunk_floor"]]
        upper = [b for b in boxes if not b.name.endswith("_tip")]

        def reach(bs: list[ContactBox]) -> float:
            """Largest distance of a box corner from the grapple origin at any jaw angle (m, + 1 cm)."""
            r = 0.0
            for b in bs:
                corners = b.center_m + np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
                                                ) * b.half_m @ b.rotation.T
                pivot = 0.0 if b.link == GRAPPLE_LINK else float(np.linalg.norm(self.frames[b.link].offset_m))
                r = max(r, pivot + float(np.linalg.norm(corners, axis=1).max()))
            return r + 0.01

        return [CraneObstacleContact(boxes, walls, [b.name.startswith("stake_") for b in walls], cfg,
                                     reach_m=reach(boxes), reach_origin_link=GRAPPLE_LINK, compiled=self.compiled),
                CraneObstacleContact(upper, floors, [False, False], cfg, reach_m=reach(upper),
                                     reach_origin_link=GRAPPLE_LINK, compiled=self.compiled)]

    def _grapple_poses(self, q: np.ndarray) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """World (R, origin) of the grapple and jaw links: the grapple's from Exudyn, the jaws' from it and the jaw
        angles of ``q`` (9, spec convention)."""
        ovt, gm = exu.OutputVariableType, self.mbs.GetMarkerOutput
        rg = np.asarray(gm(self.mGrapple, ovt.RotationMatrix)).reshape(3, 3)
        og = np.asarray(gm(self.mGrapple, ovt.Position))
        out = {GRAPPLE_LINK: (rg, og)}
        for k in JAW_LINKS:
            f = self.frames[k]
            out[k] = (rg @ f.rotation @ axis_rotation(f.axis, float(q[k])), og + rg @ np.asarray(f.offset_m))
        return out

    def apply_obstacle_contact(self) -> np.ndarray:
        """Evaluate the grapple/jaw contact with the static scene at the current state and keep its generalized joint
        forces (9, spec convention) in :attr:`obstacle_tau` for the next step (explicit, like the log contact);
        returns them. Skipped (zeros) when contact is disabled or the grapple is farther than the reach of every
        obstacle. The reference path; the compiled coupling evaluates the same contact in C (``fwd_obstacle``)."""
        tau = self.obstacle_tau
        tau[:] = 0.0
        self.last_obstacle_contact = []
        if not self.cfg.contact.enabled:
            return tau
        gp = self.mbs.GetMarkerOutput(self.mGrapple, exu.OutputVariableType.Position)
        near = [o.near_static(gp) for o in self.obstacles]
        if not any(near):
            return tau
        poses = self._grapple_poses(self.crane_q())
        if not any(o.overlapping(poses, n) for o, n in zip(self.obstacles, near)):
            return tau
        links = self.link_states()
        wrench: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for o, n in zip(self.obstacles, near):
            res = o.compute(links, n)
            self.last_obstacle_contact.append(res)
            for k, (f, t) in res.link_wrench.items():
                f0, t0 = wrench.get(k, (np.zeros(3), np.zeros(3)))
                wrench[k] = (f0 + f, t0 + t)
        tau += self.contact_joint_forces(wrench)
        return tau

    def log_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Log centre (3), rotation body→world (3, 3), linear velocity (3) and angular velocity (3), all world,
        from the current ODE2 coordinates (Euler parameters: ω_world = 2·G(e)·ė)."""
        sd = self.mbs.systemData
        i = self.ode2_log
        c = np.asarray(sd.GetODE2Coordinates())[i:i + 7]
        v = np.asarray(sd.GetODE2Coordinates_t())[i:i + 7]
        e0, e1, e2, e3 = (float(c[3]) + 1.0, float(c[4]), float(c[5]), float(c[6]))
        n2 = e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3
        w, x, y, z = (e / math.sqrt(n2) for e in (e0, e1, e2, e3))  # scalar quat_to_matrix (same formula)
        rot = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])
        d0, d1, d2, d3 = (float(t) for t in v[3:])  # ω = 2·G(e)·ė
        omega = np.array([2.0 * (-e1 * d0 + e0 * d1 - e3 * d2 + e2 * d3),
                          2.0 * (-e2 * d0 + e3 * d1 + e0 * d2 - e1 * d3),
                          2.0 * (-e3 * d0 - e2 * d1 + e1 * d2 + e0 * d3)])
        return c[:3].copy(), rot, v[:3].copy(), omega

    def link_states(self) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """Grapple/jaw links: (R body→world, origin, origin velocity, angular velocity), world."""
        out, ovt, gm = {}, exu.OutputVariableType, self.mbs.GetMarkerOutput
        for k, mk in self.mLinks.items():
            out[k] = (np.asarray(gm(mk, ovt.RotationMatrix)).reshape(3, 3), np.asarray(gm(mk, ovt.Position)),
                      np.asarray(gm(mk, ovt.Velocity)), np.asarray(gm(mk, ovt.AngularVelocity)))
        return out

    def apply_contact_and_damping(self, dt: float, log_damping: float) -> None:
        """Evaluate the penalty contact at the current state and set the log/link loads for the next step of
        ``dt`` s; adds the log's rolling resistance −d·v, −d·ω (the MuJoCo free-joint damping, N·s/m, N·m·s/rad)."""
        pos, rot, vel, omega = self.log_state()
        force = -log_damping * vel
        torque = -log_damping * omega
        if self.cfg.contact.enabled:
            gp = np.asarray(self.mbs.GetMarkerOutput(self.mGrapple, exu.OutputVariableType.Position))
            a = rot[:, 0]
            s = float(np.clip((gp - pos) @ a, -self.contact.half_axis_m, self.contact.half_axis_m))
            near = float(np.linalg.norm(gp - pos - s * a)) < self.contact.cfg.near_distance_m
            low = gp[2] < self.spec.bunk.floor_top_z_m + 1.2  # jaw tines may reach the ground or the bunk floor
            links = self.link_states() if (near or low) else None
            res = self.contact.compute(pos, rot, vel, omega, links, dt, grapple_pos=gp)
            self.last_contact = res
            force = force + res.log_force
            torque = torque + res.log_torque
            self.contact_tau = self.contact_joint_forces(res.link_wrench) if links is not None else np.zeros(9)
        self.mbs.SetLoadParameter(self.lLogForce, "loadVector", force.tolist())
        self.mbs.SetLoadParameter(self.lLogTorque, "loadVector", torque.tolist())

    def contact_joint_forces(self, link_wrench: dict[int, tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        """Generalized joint forces (9, spec convention) of world wrenches (force at the link origin, torque) on
        tree links: τ_i = a_i·(T + (o_k − p_i)×F) (revolute) or a_i·F (prismatic) for every joint i that moves
        link k (a_i world axis, p_i joint origin), i.e. Jᵀ(q)·(F, T) at the state of the start of the step."""
        tau = np.zeros(9)
        active = [(k, f, t) for k, (f, t) in link_wrench.items() if f.any() or t.any()]
        if not active:
            return tau
        frames = forward_kinematics(self.frames, self.crane_q())
        axes = [r @ a for (r, _), a in zip(frames, self._axes_local)]
        for k, fk, tk in active:
            ok = frames[k][1]
            for i in self._ancestors[k]:
                a = axes[i]
                if self.frames[i].prismatic:
                    tau[i] += a @ fk
                else:
                    d = ok - frames[i][1]
                    tau[i] += a @ (tk + np.array([d[1] * fk[2] - d[2] * fk[1], d[2] * fk[0] - d[0] * fk[2],
                                                  d[0] * fk[1] - d[1] * fk[0]]))
        return tau

    def _setup_solver(self) -> None:
        self.mbs.Assemble()
        self.ltg_kt = np.array(self.mbs.systemData.GetObjectLTGODE2(self.oKT))
        self.ode2_log = self.mbs.GetNodeODE2Index(self.nLog)
        ss = exu.SimulationSettings()
        ti = ss.timeIntegration
        ti.verboseMode = 0
        ti.adaptiveStep = False  # fixed coupling step: contact and hydraulics are explicit loads (no retries)
        ti.automaticStepSize = False
        ti.generalizedAlpha.spectralRadius = self.cfg.spectral_radius
        ti.generalizedAlpha.computeInitialAccelerations = True
        ti.newton.useModifiedNewton = True
        ti.newton.relativeTolerance = self.cfg.newton_tolerance
        ti.newton.absoluteTolerance = 1e-8
        ti.newton.maxIterations = 12
        ti.discontinuous.maxIterations = 1  # one Newton pass, no PostNewton re-solve: nothing discontinuous inside
        ti.discontinuous.ignoreMaxIterations = True
        ss.solutionSettings.writeSolutionToFile = False
        ss.solutionSettings.sensorsWritePeriod = 1e9
        ss.displayStatistics = False
        ss.displayComputationTime = False
        ss.linearSolverType = exu.LinearSolverType.EXUdense
        self.ss = ss
        self.solver = exu.MainSolverImplicitSecondOrder()
        self._initialized = False

    # ------------------------------------------------------------------ state
    def set_state(self, q: np.ndarray, qd: np.ndarray, log_pose: np.ndarray,
                  log_velocity: np.ndarray | None = None) -> None:
        """Set the crane joints (9, spec convention), their rates and the log pose (x y z qw qx qy qz, world) with
        its velocity (6: linear world, angular local; default 0); time restarts at 0, the friction stick springs
        and the loads the co-simulation hook writes are cleared and the solver is re-initialized at the next
        :meth:`advance`, so the system continues exactly as a freshly built one set to the same state."""
        q, qd, log_pose = (np.asarray(x, dtype=float).reshape(-1) for x in (q, qd, log_pose))
        if q.shape != (9,) or qd.shape != (9,) or log_pose.shape != (7,):
            raise ExudynModelError(f"set_state needs q (9,), qd (9,), log pose (7,), got {q.shape}, {qd.shape}, "
                                   f"{log_pose.shape}")
        lv = np.zeros(6) if log_velocity is None else np.asarray(log_velocity, dtype=float).reshape(6)
        if not (np.isfinite(q).all() and np.isfinite(qd).all() and np.isfinite(log_pose).all()):
            raise ExudynModelError("set_state: non-finite state")
        sd = self.mbs.systemData
        c = np.array(sd.GetODE2Coordinates(configuration=exu.ConfigurationType.Initial))
        v = np.array(sd.GetODE2Coordinates_t(configuration=exu.ConfigurationType.Initial))
        c[self.ltg_kt] = self.sign * q
        v[self.ltg_kt] = self.sign * qd
        ep = log_pose[3:] / np.linalg.norm(log_pose[3:])
        i = self.ode2_log
        c[i:i + 3] = log_pose[:3]
        c[i + 3:i + 7] = ep - np.array([1.0, 0.0, 0.0, 0.0])
        # EP velocities: ep_t = 0.5 * G^T(ep) * w_local
        w, x, y, z = ep
        g_loc = np.array([[-x, w, z, -y], [-y, -z, w, x], [-z, y, -x, w]])
        v[i:i + 3] = lv[:3]
        v[i + 3:i + 7] = 0.5 * g_loc.T @ lv[3:]
        sd.SetODE2Coordinates(c, configuration=exu.ConfigurationType.Initial)
        sd.SetODE2Coordinates_t(v, configuration=exu.ConfigurationType.Initial)
        sd.SetODE2Coordinates(c, configuration=exu.ConfigurationType.Current)
        sd.SetODE2Coordinates_t(v, configuration=exu.ConfigurationType.Current)
        self._clear_coupling_loads()
        self.time_s = 0.0
        self.t_accepted = 0.0
        self._initialized = False
        self.solver_error = ""
        self.contact.reset()
        self.last_contact = None
        self.contact_tau = np.zeros(9)
        self.obstacle_tau[:] = 0.0
        self.last_obstacle_contact = []

    def _clear_coupling_loads(self) -> None:
        """Put every load the co-simulation hook writes back to its value in a freshly built system: log force
        and torque, joint forces and the linearized actuators' P/D control all zero. The solver's initialization
        computes the initial accelerations from these before the first pre-step hook of the episode runs, so a
        value left over from the previous episode would change the new episode's trajectory."""
        zero3, zero9 = [0.0] * 3, [0.0] * len(self.frames)
        self.mbs.SetLoadParameter(self.lLogForce, "loadVector", zero3)
        self.mbs.SetLoadParameter(self.lLogTorque, "loadVector", zero3)
        self.mbs.SetObjectParameter(self.oKT, "jointForceVector", zero9)
        self.mbs.SetObjectParameter(self.oKT, "jointPositionOffsetVector", zero9)
        self.mbs.SetObjectParameter(self.oKT, "jointVelocityOffsetVector", zero9)
        self.mbs.SetObjectParameter(self.oKT, "jointPControlVector", zero9)
        self.mbs.SetObjectParameter(self.oKT, "jointDControlVector", self._pd_d0.tolist())
        self._pd_linearized = False

    def crane_q(self) -> np.ndarray:
        """Current joint values (9, spec convention)."""
        return self.sign * np.asarray(self.mbs.systemData.GetODE2Coordinates())[self.ltg_kt]

    def crane_qd(self) -> np.ndarray:
        return self.sign * np.asarray(self.mbs.systemData.GetODE2Coordinates_t())[self.ltg_kt]

    def log_pose(self) -> np.ndarray:
        """Log centre (3) and quaternion (w, x, y, z) in the world frame."""
        c = np.asarray(self.mbs.systemData.GetODE2Coordinates())
        i = self.ode2_log
        ep = c[i + 3:i + 7] + np.array([1.0, 0.0, 0.0, 0.0])
        return np.concatenate([c[i:i + 3], ep / np.linalg.norm(ep)])

    def log_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """Log linear velocity (world) and angular velocity (log frame, as MuJoCo's free-joint qvel)."""
        v = np.asarray(self.mbs.GetNodeOutput(self.nLog, exu.OutputVariableType.Velocity))
        w = np.asarray(self.mbs.GetNodeOutput(self.nLog, exu.OutputVariableType.AngularVelocityLocal))
        return v, w

    def marker_position(self, marker: int) -> np.ndarray:
        return np.asarray(self.mbs.GetMarkerOutput(marker, exu.OutputVariableType.Position))

    def marker_velocity(self, marker: int) -> np.ndarray:
        return np.asarray(self.mbs.GetMarkerOutput(marker, exu.OutputVariableType.Velocity))

    def grapple_rotation(self) -> np.ndarray:
        return np.asarray(self.mbs.GetMarkerOutput(self.mGrapple, exu.OutputVariableType.RotationMatrix)).reshape(3, 3)

    # ------------------------------------------------------------------ forces and stepping
    def set_joint_forces(self, tau: np.ndarray) -> None:
        """Generalized joint forces (9, spec convention: N·m about the spec axis / N along the slide)."""
        self.mbs.SetObjectParameter(self.oKT, "jointForceVector", list(self.sign * np.asarray(tau, dtype=float)))

    def set_jaw_sync(self, stiffness_nm_rad: float, damping_nms_rad: float) -> None:
        """Mechanical jaw synchronization (the linkage that makes both jaws of a one-cylinder grapple move
        mirror-symmetrically): each jaw pulled towards the mean of j8/j9, τ_j8 = −τ_j9 = −(k/2)(q8 − q9) −
        (d/2)(q̇8 − q̇9) (N·m/rad, N·m·s/rad per jaw), so only the differential mode is stiffened. A constant
        spring-damper on the tree's coordinates (an Exudyn ObjectGenericODE2 with stiffness and damping matrices,
        inside the implicit solve with its exact Jacobian): the common mode the grapple cylinder drives sees none
        of it at any step size. Call before the first :meth:`advance`."""
        k, d = float(stiffness_nm_rad), float(damping_nms_rad)
        if not (math.isfinite(k) and math.isfinite(d) and k >= 0.0 and d >= 0.0):
            raise ExudynModelError(f"jaw synchronization needs finite stiffness/damping >= 0, got {k!r}, {d!r}")
        a, b = JAW_LINKS
        g = np.zeros(len(self.frames))  # d(q8 - q9)/d(Exudyn coordinates)
        g[a], g[b] = self.sign[a], -self.sign[b]
        gg = np.outer(g, g)
        if self.oJawSync is None:
            if k == 0.0 and d == 0.0:
                return
            self.oJawSync = self.mbs.AddObject(eii.ObjectGenericODE2(  # no mass matrix, no force vector
                nodeNumbers=[self.nKT], stiffnessMatrix=0.5 * k * gg, dampingMatrix=0.5 * d * gg,
                visualization=eii.VObjectGenericODE2(show=False)))
            self.mbs.Assemble()
            self._initialized = False
        else:
            self.mbs.SetObjectParameter(self.oJawSync, "stiffnessMatrix", 0.5 * k * gg)
            self.mbs.SetObjectParameter(self.oJawSync, "dampingMatrix", 0.5 * d * gg)

    def set_joint_pd(self, stiffness: np.ndarray, damping: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray) -> None:
        """The tree's joint P/D control for the next step: the permanent joint damping plus the actuators'
        linearized oil columns, friction and end stops (``stiffness``/``damping``, 9, ≥ 0, pulling towards their
        evaluation point ``q_ref``/``qd_ref``, spec convention), so that Exudyn's implicit step sees
        τ + K·(q_ref − q) + D·(q̇_ref − q̇) with the Jacobian of the stiff part. With K = D = 0 this is exactly the
        permanent setting."""
        mbs, okt = self.mbs, self.oKT
        lin = bool(stiffness.any() or damping.any())
        if lin:
            d = self._pd_d0 + damping
            off = np.where(stiffness > 0.0, self.sign * q_ref, 0.0)
            voff = np.where(damping > 0.0, damping * self.sign * qd_ref / np.where(d > 0.0, d, 1.0), 0.0)
            mbs.SetObjectParameter(okt, "jointPControlVector", np.asarray(stiffness, dtype=float).tolist())
            mbs.SetObjectParameter(okt, "jointDControlVector", d.tolist())
        elif self._pd_linearized:
            off = voff = np.zeros(len(self.frames))
            mbs.SetObjectParameter(okt, "jointPControlVector", off.tolist())
            mbs.SetObjectParameter(okt, "jointDControlVector", self._pd_d0.tolist())
        if lin or self._pd_linearized:
            mbs.SetObjectParameter(okt, "jointPositionOffsetVector", off.tolist())
            mbs.SetObjectParameter(okt, "jointVelocityOffsetVector", voff.tolist())
        self._pd_linearized = lin

    def passive_limit_torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Penalty stop torque (9,) for the passive joints beyond their limits (spec convention)."""
        tau = np.zeros(9)
        k, d = self.cfg.passive_limit_stiffness, self.cfg.passive_limit_damping
        for i, f in enumerate(self.frames):
            j = self.spec.joint(f.joint)
            if j.active:
                continue
            if q[i] > j.upper:
                tau[i] = min(-k * (q[i] - j.upper) - d * qd[i], 0.0)
            elif q[i] < j.lower:
                tau[i] = max(k * (j.lower - q[i]) - d * qd[i], 0.0)
        return tau

    def set_prestep(self, fn, on_accept=None) -> None:
        """Register the co-simulation hook ``fn(t_start, t_end) -> bool`` called before every solver step attempt
        (``t_start`` = time of the last accepted step, so a retried step after a step-size reduction sees the same
        start), and ``on_accept(t)`` called after every accepted step."""
        self.t_accepted = self.time_s

        def pre(mbs, t):
            return bool(fn(self.t_accepted, t))

        def post(mbs, t):
            self.t_accepted = t
            if on_accept is not None:
                on_accept(t)
            return True

        self.mbs.SetPreStepUserFunction(pre)
        self.mbs.SetPostStepUserFunction(post)

    def set_corrector(self, fn) -> None:
        """Register ``fn(t_end) -> bool``, called after Newton has converged on a step (Exudyn's post-Newton user
        function): True when it has re-evaluated the step's loads and the step must be solved again (once: the
        repeated solve is accepted whatever ``fn`` says then). None: no corrector, one Newton solve per step."""
        ti = self.ss.timeIntegration
        if fn is None:
            self.mbs.SetPostNewtonUserFunction(0)
            ti.discontinuous.maxIterations = 1
            return

        def post_newton(mbs, t):
            return [1.0, -1.0] if fn(t) else [0.0, -1.0]

        self.mbs.SetPostNewtonUserFunction(post_newton)
        ti.discontinuous.maxIterations = 2  # the first solve, and at most one repeated with the corrected loads
        ti.discontinuous.iterationTolerance = 0.5

    def advance(self, duration_s: float) -> bool:
        """Advance ``duration_s`` (a whole number of steps). Returns False (with :attr:`solver_error`) on a solver
        failure, non-convergence or non-finite state."""
        h = self.cfg.step_s
        n = int(round(duration_s / h))
        if n < 1 or abs(n * h - duration_s) > 1e-9:
            raise ExudynModelError(f"duration {duration_s} s is not a whole number of {h} s steps")
        ss = self.ss
        ss.timeIntegration.startTime = self.time_s
        ss.timeIntegration.endTime = self.time_s + n * h
        ss.timeIntegration.numberOfSteps = n
        try:
            if not self._initialized:
                self.solver.InitializeSolver(self.mbs, ss)
                self._initialized = True
            else:
                self.solver.InitializeSolverInitialConditions(self.mbs, ss)
            ok = self.solver.SolveSteps(self.mbs, ss)
        except Exception as exc:  # exudyn raises RuntimeError on Newton failure / user-function errors
            self.solver_error = f"solver exception: {exc}"
            return False
        if not ok:
            self.solver_error = f"solver failed: {self.solver.GetErrorString() or 'Newton did not converge'}"
            return False
        sd = self.mbs.systemData
        sd.SetSystemState(sd.GetSystemState(), configuration=exu.ConfigurationType.Initial)
        self.time_s += n * h
        self.t_accepted = self.time_s
        c = np.asarray(sd.GetODE2Coordinates())
        v = np.asarray(sd.GetODE2Coordinates_t())
        if not (np.isfinite(c).all() and np.isfinite(v).all()) or np.abs(v).max() > 1e3:
            self.solver_error = "non-finite or exploding state"
            return False
        return True

    # ------------------------------------------------------------------ geometry helpers
    def link_frames(self, q: np.ndarray | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        return forward_kinematics(self.frames, self.crane_q() if q is None else q)

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """Generalized gravity forces (9, spec convention, N·m or N) of the crane links at pose q (log excluded):
        τ_i = Σ_{k below i} m_k g·∂p_com,k/∂q_i."""
        return gravity_torques(self.spec, self.frames, q, self.cfg.gravity_m_s2)

    def log_sphere_centers(self, log_pose: np.ndarray | None = None) -> np.ndarray:
        pose = self.log_pose() if log_pose is None else log_pose
        r = quat_to_matrix(pose[3:])
        return pose[:3] + np.outer(self.log_sphere_x_m, r[:, 0])

    def jaw_contact(self, margin_m: float = CONTACT_MARGIN_M) -> np.ndarray:
        """(2,) bool: a log sphere within ``margin_m`` of the left / right jaw boxes."""
        frames = self.link_frames()
        centers = self.log_sphere_centers()
        r = self.spec.log.radius_m
        out = np.zeros(2, dtype=bool)
        for b in self.jaw_box_geoms:
            rl, pl = frames[b.link]
            d = box_distance(centers, pl + rl @ b.center_m, rl @ b.rotation, b.half_m)
            out[JAW_LINKS.index(b.link)] |= bool((d <= r + margin_m).any())
        return out
