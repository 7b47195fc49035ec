"""The one machine spec of the trailer forwarder, its bunk and the log.

Every number that describes the machine lives here; :mod:`fidelity.lowfi.mjcf` generates the MuJoCo model from it
and the Exudyn model is built from it too. Sources are the paper's tables (joint limits, masses) and the
paper's URDF (link lengths), see ``shared/reference/forwarder-spec-facts.md``.

Frames
------
World frame = machine frame (the trailer is fixed to the ground): origin on the ground directly below the
slew axis, **x** along the machine towards the bunk (rear), **y** to the left, **z** up. All positions in
observations are expressed in this frame.

Joint conventions (chosen so that the paper's limit ranges give a working crane; the paper's USD zero poses
are unknown)::

    j1 slew       about world z; 0 = crane plane pointing at the bunk (+x); + = towards +y (left).
    j2 boom lift  main-boom elevation = BOOM_ELEVATION_AT_ZERO + j2; + = up.
    j3 jib tilt   jib angle relative to the main boom = JIB_ANGLE_AT_ZERO + j3; + = unfold (up).
    j4 telescope  extension out of the jib, 0 = retracted (hook 1.34 m from the jib pivot), + = out.
    j5 hook pitch passive swing in the crane plane; hanging straight down when j5 = -(jib pitch).
    j6 hook roll  passive sideways swing.
    j7 rotator    grapple yaw about the hanging axis; jaw-closing plane yaw = j1 + j7 when hanging.
    j8/j9 jaws    + = closing (both jaws mirror-symmetric, so one policy output drives both).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from hydraulics.components import SupplyConfig

DEG = math.pi / 180.0

# Joint-zero conventions (see module docstring).
BOOM_ELEVATION_AT_ZERO_RAD = 20.0 * DEG
JIB_ANGLE_AT_ZERO_RAD = -85.0 * DEG


class SpecError(ValueError):
    """A machine, bunk or log spec that is physically inconsistent."""


@dataclass(frozen=True)
class JointSpec:
    """One joint of the crane.

    Attributes:
        name: ``j1`` … ``j9``.
        kind: ``hinge`` (angle, rad) or ``slide`` (stroke, m).
        lower, upper: limits in rad or m (paper table).
        active: driven by an actuator (False for the passive hook joints j5, j6).
        damping: viscous joint damping, N·m·s/rad or N·s/m (passive joints: the hook-link brake).
        armature: reflected drive inertia (hydraulic motor, gear, oil), kg·m² (hinge) or kg (slide), added to this
            joint's own diagonal entry of the joint-space mass matrix only (MuJoCo's ``armature``).
    """

    name: str
    kind: Literal["hinge", "slide"]
    lower: float
    upper: float
    active: bool
    damping: float = 0.0
    armature: float = 0.0


@dataclass(frozen=True)
class LinkSpec:
    """A rigid body of the crane.

    ``box_half_m`` is the simplified link shape (half extents, link frame): it is the collision/visual box and,
    unless ``principal_inertia_kgm2`` is given, the uniform-density body whose inertia about the COM is used (the
    URDF inertias are in CAD frames that this model does not share). ``com_m`` and ``box_center_m`` are in the
    link frame (origin at the joint that moves the link). ``principal_inertia_kgm2``: inertia about the COM along
    the link-frame axes (kg·m²), for a link whose mass is not spread like a uniform box.
    """

    name: str
    mass_kg: float
    box_half_m: tuple[float, float, float]
    box_center_m: tuple[float, float, float]
    principal_inertia_kgm2: tuple[float, float, float] | None = None

    @property
    def com_m(self) -> tuple[float, float, float]:
        return self.box_center_m

    @property
    def inertia_kgm2(self) -> tuple[float, float, float]:
        """Principal inertia about the COM (kg·m²): ``principal_inertia_kgm2``, else that of a uniform box."""
        if self.principal_inertia_kgm2 is not None:
            return self.principal_inertia_kgm2
        a, b, c = (2.0 * h for h in self.box_half_m)
        m = self.mass_kg
        return (m * (b * b + c * c) / 12.0, m * (a * a + c * c) / 12.0, m * (a * a + b * b) / 12.0)


@dataclass(frozen=True)
class ServoSpec:
    """Low-fidelity position servo of one active joint (MuJoCo ``position`` actuator).

    kp: N·m/rad or N/m; kv: N·m·s/rad or N·s/m; force_limit: N·m or N (hydraulic capacity at the joint).
    speed: the joint speed at full action (rad/s or m/s) — the action scale ``c`` of the paper.
    """

    kp: float
    kv: float
    force_limit: float
    speed: float


@dataclass(frozen=True)
class CylinderMount:
    """Hydraulic cylinder between two bodies: pivot points in each body's link frame (m)."""

    name: str
    joint: str
    base_body: str
    base_point_m: tuple[float, float, float]
    rod_body: str
    rod_point_m: tuple[float, float, float]
    dead_length_m: float  # bushing distance at zero stroke = closed length


@dataclass(frozen=True)
class RotaryDrive:
    """Hydraulic motor driving a joint through a gear (slew ring / rotator)."""

    name: str
    joint: str
    gear_ratio: float  # motor rad per joint rad


@dataclass(frozen=True)
class LinkageDrive:
    """Cylinder driving a joint through a linkage with a constant lever (grapple)."""

    name: str
    joints: tuple[str, ...]
    lever_m: float  # stroke per joint angle, m/rad
    dead_length_m: float


@dataclass(frozen=True)
class DriveSpec:
    """Hydraulic drive of one crane function: the data its actuator is sized from that no other part of the spec
    holds. The required speed is the joint's servo speed (:attr:`ForwarderSpec.servos`), the range the joint
    limits, the gear ratio the function's :class:`RotaryDrive`, the grapple's lever its :class:`LinkageDrive`
    (:func:`fidelity.crane_drives.drive_requirement` assembles them).

    Attributes:
        name: hydraulic function (``hydraulics.crane_functions.FUNCTION_KINDS``: slew, boom_lift, jib_tilt, telescope,
            rotator, grapple).
        joints: the joint(s) it drives (grapple: both jaws).
        kind: ``cylinder`` or ``motor``.
        load: worst-case static load, N·m at the joint (lever cylinders, motors) or N (direct telescope cylinder).
        sizing_lever_m: lever the joint load acts through on a lift/tilt cylinder, m (None: direct cylinder, motor,
            or the grapple linkage's lever).
        stroke_m: cylinder stroke, m (None: the telescope's joint range); it must cover the mount's length change
            (lift/tilt) or the linkage's travel (grapple), :func:`fidelity.crane_drives.drive_requirement` checks.
        min_bore_m: smallest bore allowed, m (telescope: buckling of the long rod).
        load_holding_a: load-holding valve on the A side.
        hose_volume_m3: hose volume of each chamber side, m³.
        bore_m, rod_m, displacement_cm3_rev, rated_flow_m3_s: sizing overrides: the machine's own cylinder (m), motor
            (cm³/rev) or valve rated flow (m³/s) instead of the sized ones (None: sized,
            :class:`hydraulics.sizing.DriveRequirement`).
        note: where the numbers come from.
    """

    name: str
    joints: tuple[str, ...]
    kind: Literal["cylinder", "motor"]
    load: float
    sizing_lever_m: float | None = None
    stroke_m: float | None = None
    min_bore_m: float = 0.0
    load_holding_a: bool = False
    hose_volume_m3: float = 2.0e-4
    bore_m: float | None = None
    rod_m: float | None = None
    displacement_cm3_rev: float | None = None
    rated_flow_m3_s: float | None = None
    note: str = ""


#: Load-sensing pump of the crane: system pressure 24 MPa, relief 26 MPa, LS margin 2 MPa, 180 l/min, tank 0.1 MPa.
CRANE_SUPPLY = SupplyConfig(system_pressure_pa=24.0e6, relief_pressure_pa=26.0e6, margin_pressure_pa=2.0e6,
                            max_flow_m3_s=180.0 / 60000.0, tank_pressure_pa=1.0e5)


@dataclass(frozen=True)
class BunkSpec:
    """Load bed (bunk) of the trailer, world frame.

    The floor is a box whose top is at ``floor_top_z_m``; stakes stand on both sides at ``stake_x_m``.
    """

    x_min_m: float = 0.9
    x_max_m: float = 5.3
    floor_top_z_m: float = 1.10
    floor_thickness_m: float = 0.15
    inner_half_width_m: float = 1.10
    stake_x_m: tuple[float, ...] = (1.05, 3.1, 5.15)
    stake_height_m: float = 1.40
    stake_half_size_m: tuple[float, float] = (0.06, 0.06)
    friction: float = 0.5

    @property
    def center_x_m(self) -> float:
        return 0.5 * (self.x_min_m + self.x_max_m)

    @property
    def length_m(self) -> float:
        return self.x_max_m - self.x_min_m

    @property
    def stake_top_z_m(self) -> float:
        return self.floor_top_z_m + self.stake_height_m


@dataclass(frozen=True)
class LogSpec:
    """The log: a capsule of total length ``length_m`` (green spruce/pine pulpwood).

    Density 900 kg/m³ is green softwood with bark; 4 m × Ø0.30 m gives ≈ 250 kg.
    """

    length_m: float = 4.0
    radius_m: float = 0.15
    density_kg_m3: float = 900.0
    friction: float = 0.6
    damping: float = 20.0  # free-joint damping, N·s/m and N·m·s/rad: rolling resistance of bark on the ground

    @property
    def mass_kg(self) -> float:
        r, length = self.radius_m, self.length_m
        cyl = math.pi * r * r * (length - 2.0 * r)
        return self.density_kg_m3 * (cyl + 4.0 / 3.0 * math.pi * r**3)


@dataclass(frozen=True)
class CraneGeometry:
    """Link lengths and offsets (m) from the paper's URDF, see ``forwarder-spec-facts.md``."""

    slew_height_m: float = 1.87  # slew bearing above ground
    pillar_height_m: float = 1.10  # boom pivot above the slew bearing
    pillar_offset_m: float = 0.21  # boom pivot off the slew axis, along the crane plane
    boom_length_m: float = 3.37  # main boom pivot-to-pivot
    telescope_retracted_m: float = 1.34  # jib pivot -> hook joint at j4 = 0
    hook_link_m: float = 0.24  # j5 -> j6
    rotator_link_m: float = 0.22  # j6 -> j7
    jaw_pivot_drop_m: float = 0.36  # j7 -> jaw pivot line
    jaw_pivot_half_spacing_m: float = 0.28  # jaw pivots 0.56 m apart
    # Each jaw is a bent tine approximated by two boxes: an upper arm angled outwards and an inward tip, so that at
    # full closure (j8 = j9 = 30°) the arms hang vertically and the tips meet under the log (a closed cage, no
    # scissor action of crossing jaws).
    jaw_arm_length_m: float = 0.35  # jaw pivot -> bend
    jaw_arm_angle_rad: float = 30.0 * DEG  # arm angled outwards from the vertical at j = 0
    jaw_tip_length_m: float = 0.30  # bend -> tine tip
    jaw_tip_angle_rad: float = 60.0 * DEG  # tip bent inwards from the vertical at j = 0
    jaw_width_m: float = 0.55  # two tines 0.55 m apart along the log axis
    grasp_depth_m: float = 0.20  # tool centre point below the jaw pivot line (log centre when held)

    @property
    def hanging_length_m(self) -> float:
        """Hook joint to the lowest point of the closed grapple, hanging straight (m)."""
        return self.hook_link_m + self.rotator_link_m + self.jaw_pivot_drop_m + self.jaw_arm_length_m + 0.05

    @property
    def hook_to_tcp_m(self) -> float:
        """Hook joint to the tool-centre point, hanging straight (m)."""
        return self.hook_link_m + self.rotator_link_m + self.jaw_pivot_drop_m + self.grasp_depth_m


@dataclass(frozen=True)
class ForwarderSpec:
    """Everything that defines the machine; see the module docstring for frames and conventions."""

    geometry: CraneGeometry = field(default_factory=CraneGeometry)
    joints: tuple[JointSpec, ...] = (
        JointSpec("j1", "hinge", -70 * DEG, 70 * DEG, True, armature=2000.0),
        JointSpec("j2", "hinge", -30 * DEG, 40 * DEG, True, armature=2000.0),
        JointSpec("j3", "hinge", -30 * DEG, 40 * DEG, True, armature=1000.0),
        JointSpec("j4", "slide", 0.0, 1.5, True, armature=200.0),
        JointSpec("j5", "hinge", -90 * DEG, 120 * DEG, False, damping=400.0, armature=2.0),
        JointSpec("j6", "hinge", -90 * DEG, 90 * DEG, False, damping=400.0, armature=2.0),
        JointSpec("j7", "hinge", 0.0, 180 * DEG, True, armature=20.0),
        JointSpec("j8", "hinge", -45 * DEG, 30 * DEG, True, armature=20.0),
        JointSpec("j9", "hinge", -45 * DEG, 30 * DEG, True, armature=20.0),
    )
    # Paper table masses (kg). Boxes: simplified shapes in each link frame.
    links: tuple[LinkSpec, ...] = (
        LinkSpec("base", 1500.0, (3.0, 1.0, 0.25), (2.4, 0.0, 0.60)),
        LinkSpec("pillar", 158.0, (0.20, 0.20, 0.60), (0.0, 0.0, 0.45)),
        LinkSpec("boom", 171.0, (1.80, 0.12, 0.17), (1.62, 0.0, 0.0)),
        LinkSpec("jib", 132.0, (0.80, 0.11, 0.14), (0.65, 0.0, 0.0)),
        LinkSpec("extension", 75.0, (0.80, 0.08, 0.10), (-0.72, 0.0, 0.0)),
        LinkSpec("hook", 16.0, (0.05, 0.05, 0.12), (0.0, 0.0, -0.12)),
        LinkSpec("rotator", 12.0, (0.08, 0.08, 0.11), (0.0, 0.0, -0.11)),
        LinkSpec("grapple", 50.0, (0.22, 0.24, 0.10), (0.0, 0.0, -0.26)),
        LinkSpec("jaw_left", 40.0, (0.30, 0.10, 0.18), (0.0, 0.0, -0.22)),
        LinkSpec("jaw_right", 40.0, (0.30, 0.10, 0.18), (0.0, 0.0, -0.22)),
    )
    # Low-fidelity servos of the active joints, in ACTIVE_JOINTS order. Speeds: slew 25°/s, booms 20°/s,
    # telescope 0.5 m/s, rotator and jaws 60°/s (realistic forestry-crane function speeds).
    servos: tuple[ServoSpec, ...] = (
        ServoSpec(kp=3.0e6, kv=4.0e5, force_limit=4.0e4, speed=25 * DEG),
        ServoSpec(kp=6.0e6, kv=8.0e5, force_limit=1.2e5, speed=20 * DEG),
        ServoSpec(kp=3.0e6, kv=4.0e5, force_limit=6.0e4, speed=20 * DEG),
        ServoSpec(kp=4.0e5, kv=6.0e4, force_limit=2.0e4, speed=0.5),
        ServoSpec(kp=4.0e4, kv=4.0e3, force_limit=3.0e3, speed=60 * DEG),
        ServoSpec(kp=6.0e4, kv=4.0e3, force_limit=8.0e3, speed=60 * DEG),
        ServoSpec(kp=6.0e4, kv=4.0e3, force_limit=8.0e3, speed=60 * DEG),
    )
    # Hydraulic actuator mounting (used by the Exudyn model). Points in each body's link frame.
    lift_cylinder: CylinderMount = CylinderMount(
        "lift", "j2", "pillar", (0.16, 0.0, 0.25), "boom", (1.00, 0.0, -0.18), dead_length_m=1.10
    )
    tilt_cylinder: CylinderMount = CylinderMount(
        "tilt", "j3", "boom", (2.20, 0.0, 0.35), "jib", (-0.25, 0.0, 0.30), dead_length_m=1.18
    )
    telescope_cylinder: CylinderMount = CylinderMount(
        "telescope", "j4", "jib", (-0.50, 0.0, 0.0), "extension", (-0.04, 0.0, 0.0), dead_length_m=1.80
    )
    slew_drive: RotaryDrive = RotaryDrive("slew", "j1", gear_ratio=12.0)
    rotator_drive: RotaryDrive = RotaryDrive("rotator", "j7", gear_ratio=1.0)
    grapple_drive: LinkageDrive = LinkageDrive("grapple", ("j8", "j9"), lever_m=0.12, dead_length_m=0.35)
    # Hydraulic functions in circuit order: worst-case loads and what sizes each actuator (fidelity.crane_drives).
    drives: tuple[DriveSpec, ...] = (
        DriveSpec("slew", ("j1",), "motor", load=12.0e3,
                  note="12 kN·m with the machine inclined 10°; motor + pinion on the slew ring"),
        DriveSpec("boom_lift", ("j2",), "cylinder", load=45.0e3, sizing_lever_m=0.5, stroke_m=0.68,
                  load_holding_a=True,
                  note="lever 0.29–0.74 m over the range, 0.5 m used for sizing; stroke 0.65 m needed by the mounts"),
        DriveSpec("jib_tilt", ("j3",), "cylinder", load=18.0e3, sizing_lever_m=0.4, stroke_m=0.40,
                  load_holding_a=True, note="stroke 0.36 m needed by the mounts"),
        DriveSpec("telescope", ("j4",), "cylinder", load=6.0e3, min_bore_m=0.05, hose_volume_m3=3.0e-4,
                  note="direct; min bore 50 mm: Ø32 rod, Euler buckling ≈ 12 kN (2× load) at 1.5 m"),
        DriveSpec("rotator", ("j7",), "motor", load=0.6e3, hose_volume_m3=3.0e-4, note="direct-drive rotator motor"),
        DriveSpec("grapple", ("j8", "j9"), "cylinder", load=5.0e3, stroke_m=0.3141592653589793, hose_volume_m3=3.0e-4,
                  note="one cylinder between both jaw levers: 5 kN·m per jaw, both jaws move; stroke = the "
                       "linkage's travel 2 × 0.12 m × 75°"),
    )
    hydraulic_supply: SupplyConfig = CRANE_SUPPLY
    bunk: BunkSpec = field(default_factory=BunkSpec)
    log: LogSpec = field(default_factory=LogSpec)
    jaw_friction: float = 0.9
    ground_friction: float = 0.6

    def __post_init__(self) -> None:
        validate_spec(self)

    # ------------------------------------------------------------------ lookups
    def joint(self, name: str) -> JointSpec:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"no joint named {name!r}")

    def drive(self, name: str) -> DriveSpec:
        for d in self.drives:
            if d.name == name:
                return d
        raise KeyError(f"no hydraulic drive named {name!r}")

    def servo(self, joint: str) -> ServoSpec:
        """The servo of active joint ``joint``."""
        return self.servos[ACTIVE_JOINT_NAMES.index(joint)]

    def link(self, name: str) -> LinkSpec:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(f"no link named {name!r}")

    @property
    def active_joints(self) -> tuple[JointSpec, ...]:
        return tuple(j for j in self.joints if j.active)

    @property
    def active_lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.active_joints])

    @property
    def active_upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.active_joints])

    @property
    def action_speed(self) -> np.ndarray:
        """Joint speed at |action| = 1 for the 7 active joints (rad/s, m/s): the paper's ``c``."""
        return np.array([s.speed for s in self.servos])

    @property
    def unloading_point_m(self) -> np.ndarray:
        """Point above the bunk centre the log is carried through (world frame, m): 0.7 m over the stakes."""
        b = self.bunk
        return np.array([b.center_x_m, 0.0, b.stake_top_z_m + 0.7])

    @property
    def target_point_m(self) -> np.ndarray:
        """Log-centre target at the bottom of the bunk (world frame, m): resting on the floor."""
        b = self.bunk
        return np.array([b.center_x_m, 0.0, b.floor_top_z_m + self.log.radius_m])

    @property
    def max_reach_m(self) -> float:
        """Horizontal reach of the hook joint from the slew axis, booms straight and telescope out."""
        g = self.geometry
        return g.pillar_offset_m + g.boom_length_m + g.telescope_retracted_m + self.joint("j4").upper

    def with_log(self, **changes: float) -> ForwarderSpec:
        return replace(self, log=replace(self.log, **changes))


ACTIVE_JOINT_NAMES = ("j1", "j2", "j3", "j4", "j7", "j8", "j9")
JOINT_NAMES = ("j1", "j2", "j3", "j4", "j5", "j6", "j7", "j8", "j9")


def validate_spec(spec: ForwarderSpec) -> None:
    """Raise :class:`SpecError` for an inconsistent spec (limits, masses, a log that does not fit the bunk)."""
    names = tuple(j.name for j in spec.joints)
    if names != JOINT_NAMES:
        raise SpecError(f"joints must be {JOINT_NAMES}, got {names}")
    for j in spec.joints:
        if not (j.lower < j.upper):
            raise SpecError(f"joint {j.name}: lower limit {j.lower} is not below upper limit {j.upper}")
        if j.damping < 0 or j.armature < 0:
            raise SpecError(f"joint {j.name}: damping and armature must be >= 0")
    if tuple(j.name for j in spec.active_joints) != ACTIVE_JOINT_NAMES:
        raise SpecError(f"active joints must be {ACTIVE_JOINT_NAMES}")
    if len(spec.servos) != len(ACTIVE_JOINT_NAMES):
        raise SpecError(f"need {len(ACTIVE_JOINT_NAMES)} servos, got {len(spec.servos)}")
    for link in spec.links:
        if link.mass_kg <= 0 or min(link.box_half_m) <= 0:
            raise SpecError(f"link {link.name}: mass and box size must be positive")
        if link.principal_inertia_kgm2 is not None and min(link.principal_inertia_kgm2) <= 0:
            raise SpecError(f"link {link.name}: principal inertias must be positive")
    for s, name in zip(spec.servos, ACTIVE_JOINT_NAMES):
        if s.kp <= 0 or s.kv < 0 or s.force_limit <= 0 or s.speed <= 0:
            raise SpecError(f"servo of {name}: kp, force_limit, speed must be positive and kv >= 0")
    log, bunk = spec.log, spec.bunk
    if log.radius_m <= 0 or log.length_m <= 2 * log.radius_m or log.density_kg_m3 <= 0:
        raise SpecError(
            f"log must have radius > 0, length > 2*radius and density > 0 (got r={log.radius_m}, "
            f"L={log.length_m}, rho={log.density_kg_m3})"
        )
    if log.length_m > bunk.length_m:
        raise SpecError(f"log of {log.length_m} m does not fit in the bunk of {bunk.length_m:.2f} m")
    if 2 * log.radius_m >= 2 * bunk.inner_half_width_m:
        raise SpecError(f"log diameter {2 * log.radius_m} m does not fit between the stakes")
    if bunk.x_min_m <= spec.geometry.pillar_offset_m:
        raise SpecError("bunk must start behind the crane pillar")


def hook_position_m(spec: ForwarderSpec, q: np.ndarray) -> np.ndarray:
    """Closed-form forward kinematics of the hook joint j5 (world frame, m) from the 9 joint values.

    Used by the oracle's inverse kinematics and checked against MuJoCo in the tests.
    """
    g = spec.geometry
    j1, j2, j3, j4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    e = BOOM_ELEVATION_AT_ZERO_RAD + j2
    phi = e + JIB_ANGLE_AT_ZERO_RAD + j3
    tele = g.telescope_retracted_m + j4
    r = g.pillar_offset_m + g.boom_length_m * np.cos(e) + tele * np.cos(phi)
    z = g.slew_height_m + g.pillar_height_m + g.boom_length_m * np.sin(e) + tele * np.sin(phi)
    return np.stack([r * np.cos(j1), r * np.sin(j1), z], axis=-1)


DEFAULT_SPEC = ForwarderSpec()
