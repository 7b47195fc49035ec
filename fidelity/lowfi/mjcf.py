"""Generate the MuJoCo model (MJCF) of the forwarder, bunk and log from :mod:`fidelity.spec`.

Contact design (why these settings):

* Collision geometry is primitive only, so mujoco-warp uses analytic colliders: jaws and grapple body are boxes
  (as in the paper), the log is a capsule, the bunk floor and stakes are boxes, the ground is a plane.
  Crane links (pillar, booms) do not collide (no self-collision is needed).
  ``nativeccd`` is disabled so box–box (jaw–bunk) uses MuJoCo's analytic box–box collider in mujoco-warp too.
* Collision bits: static scene (ground, bunk) contype 1 / conaffinity 0; grapple (body and jaws) contype 2 /
  conaffinity 1; log contype 1 / conaffinity 3. So jaws touch log, ground and bunk; the log touches everything;
  jaws never touch each other.
* Friction: jaw–log 0.9 (steel tines on bark), log–ground 0.6, log–bunk 0.6 (MuJoCo takes the max of a pair).
  A held log is caged, not only squeezed: at full closure the jaws' outward-angled arms hang vertically and their
  inward tips meet under the log, so it cannot slip out under gravity even where friction alone would not hold it.
* Pyramidal friction cones with ``impratio`` 1: elliptic cones with a larger ``impratio`` made the servo-driven
  jaws touching the ground while hanging on the passive hook joints unstable (docs/design.md, contact).
* The paper's physics step of 0.03 s is kept (3 steps per 0.09 s action). MuJoCo clamps contact time constants
  to 2·dt, so contacts are soft (cm-level penetration for the log on the ground); ``solimp`` close to 1 keeps
  penetration small. Joint armature (reflected hydraulic drive inertia) and implicit actuator damping keep the
  stiff position servos stable at this step.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from fidelity.machine import add_machine, machine_from_args
from fidelity.names import GRAPPLE_BODY, GROUND_GEOM, LOG_BODY, LOG_GEOM, ROUGH_GEOM_PREFIX, TCP_SITE, jaw_part
from fidelity.spec import (
    ACTIVE_JOINT_NAMES,
    BOOM_ELEVATION_AT_ZERO_RAD,
    DEFAULT_SPEC,
    JIB_ANGLE_AT_ZERO_RAD,
    ForwarderSpec,
)
from fidelity.task import TaskConfig
from infra import cli
from infra.files import atomic_write_text

# Collision bit masks (see module docstring).
STATIC_BITS = (1, 0)
GRAPPLE_BITS = (2, 1)
LOG_BITS = (1, 3)



@dataclass(frozen=True)
class SimOptions:
    """Physics settings of the low-fidelity model.

    iterations/ls_iterations: Newton solver budget (the physics step comes from
    :attr:`fidelity.task.TaskConfig.physics_dt_s`).
    rough_cubes: number of terrain cubes reserved for the rough-ground scenario (0 = flat ground only);
    their heights are set per world at reset (hidden below ground when unused).
    crane_stake_contact: the crane (links, jaws, grapple) collides with the bunk stakes (True, the machine as
    shipped); False: the stakes touch the log only (contype 0 / conaffinity 1), for measuring the stake contact's
    share of a difference between simulators (``benchmarks/sim_agreement.py``).
    """

    iterations: int = 12
    ls_iterations: int = 6
    cone: str = "pyramidal"
    impratio: float = 1.0
    solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    rough_cubes: int = 0
    rough_cube_half_m: float = 0.25
    crane_stake_contact: bool = True


def _fmt(v) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        return " ".join(_fmt(x) for x in v)
    return f"{float(v):.6g}"


def _quat_y(angle_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation about +y."""
    return (math.cos(angle_rad / 2), 0.0, math.sin(angle_rad / 2), 0.0)


def _quat_x(angle_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(angle_rad / 2), math.sin(angle_rad / 2), 0.0, 0.0)


def _sub(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    el = ET.SubElement(parent, tag)
    for k, v in attrs.items():
        el.set(k, v if isinstance(v, str) else _fmt(v))
    return el


def _inertial(body: ET.Element, spec: ForwarderSpec, link_name: str) -> None:
    link = spec.link(link_name)
    _sub(body, "inertial", pos=link.com_m, mass=link.mass_kg, diaginertia=link.inertia_kgm2)


def _visual_box(body: ET.Element, spec: ForwarderSpec, link_name: str, material: str) -> None:
    link = spec.link(link_name)
    _sub(body, "geom", name=f"{link_name}_vis", type="box", size=link.box_half_m, pos=link.box_center_m,
         contype="0", conaffinity="0", group="1", material=material, mass="0")


def _joint(body: ET.Element, spec: ForwarderSpec, name: str, axis) -> None:
    j = spec.joint(name)
    attrs = dict(name=name, type=j.kind, axis=axis, range=(j.lower, j.upper), limited="true")
    if j.damping:
        attrs["damping"] = j.damping
    if j.armature:
        attrs["armature"] = j.armature
    _sub(body, "joint", **attrs)


def _jaw(parent: ET.Element, spec: ForwarderSpec, side: str) -> None:
    g = spec.geometry
    sgn = 1.0 if side == "left" else -1.0  # left jaw at +y
    body = _sub(parent, "body", name=f"jaw_{side}", pos=(0.0, sgn * g.jaw_pivot_half_spacing_m, -g.jaw_pivot_drop_m))
    _inertial(body, spec, f"jaw_{side}")
    # + closes both jaws: the left jaw's tip moves to -y, the right jaw's to +y.
    _joint(body, spec, "j8" if side == "left" else "j9", (-sgn, 0.0, 0.0))
    half_w = g.jaw_width_m / 2 + 0.025
    thick = 0.03
    fr = (spec.jaw_friction, 0.02, 0.002)
    # upper arm: angled outwards (left jaw: towards +y) by jaw_arm_angle
    arm_dir = np.array([0.0, sgn * math.sin(g.jaw_arm_angle_rad), -math.cos(g.jaw_arm_angle_rad)])
    _sub(body, "geom", name=jaw_part(side, "arm"), type="box", size=(half_w, thick, g.jaw_arm_length_m / 2),
         pos=arm_dir * g.jaw_arm_length_m / 2, quat=_quat_x(sgn * g.jaw_arm_angle_rad),
         contype=GRAPPLE_BITS[0], conaffinity=GRAPPLE_BITS[1], friction=fr, material="steel", mass="0")
    bend = arm_dir * g.jaw_arm_length_m
    tip_dir = np.array([0.0, -sgn * math.sin(g.jaw_tip_angle_rad), -math.cos(g.jaw_tip_angle_rad)])
    _sub(body, "geom", name=jaw_part(side, "tip"), type="box", size=(half_w, thick, g.jaw_tip_length_m / 2),
         pos=bend + tip_dir * g.jaw_tip_length_m / 2, quat=_quat_x(-sgn * g.jaw_tip_angle_rad),
         contype=GRAPPLE_BITS[0], conaffinity=GRAPPLE_BITS[1], friction=fr, material="steel", mass="0")
    _sub(body, "site", name=jaw_part(side, "tip"), pos=bend + tip_dir * g.jaw_tip_length_m, size="0.04",
         rgba="1 0 0 1", group="3")


def _bunk(base: ET.Element, spec: ForwarderSpec, crane_stake_contact: bool = True) -> None:
    b = spec.bunk
    stake_bits = STATIC_BITS if crane_stake_contact else (0, 1)  # the latter: touched by the log only
    cx = b.center_x_m
    _sub(base, "geom", name="bunk_floor", type="box",
         size=(b.length_m / 2, b.inner_half_width_m + 0.1, b.floor_thickness_m / 2),
         pos=(cx, 0.0, b.floor_top_z_m - b.floor_thickness_m / 2), contype=STATIC_BITS[0],
         conaffinity=STATIC_BITS[1], friction=(b.friction, 0.02, 0.002), material="bunk")
    sx, sy = b.stake_half_size_m
    for i, x in enumerate(b.stake_x_m):
        for side, y in (("l", b.inner_half_width_m + sy), ("r", -(b.inner_half_width_m + sy))):
            _sub(base, "geom", name=f"stake_{i}{side}", type="box", size=(sx, sy, b.stake_height_m / 2),
                 pos=(x, y, b.floor_top_z_m + b.stake_height_m / 2), contype=stake_bits[0],
                 conaffinity=stake_bits[1], friction=(b.friction, 0.02, 0.002), material="bunk")


def build_mjcf(spec: ForwarderSpec = DEFAULT_SPEC, options: SimOptions = SimOptions(),
               timestep_s: float = TaskConfig().physics_dt_s, servos: bool = True) -> str:
    """Return the MJCF XML string of the forwarder scene with physics step ``timestep_s`` (s). ``servos``: the
    active joints carry the position servos of the spec and their joint limits; False: no actuators and no limits
    on the active joints — they are driven by forces the simulator applies, the hydraulic functions of
    :mod:`fidelity.lowfi.hydraulics`, whose cylinder and motor end stops limit them (as in the Exudyn model)."""
    g = spec.geometry
    root = ET.Element("mujoco", model="forwarder")
    _sub(root, "compiler", angle="radian", autolimits="true")
    opt = _sub(root, "option", timestep=timestep_s, integrator="implicitfast", cone=options.cone,
               impratio=options.impratio, solver="Newton", iterations=str(options.iterations),
               ls_iterations=str(options.ls_iterations))
    _sub(opt, "flag", nativeccd="disable")
    default = _sub(root, "default")
    _sub(default, "geom", solimp=options.solimp, condim="3")
    visual = _sub(root, "visual")
    _sub(visual, "global", offwidth="1280", offheight="720")
    _sub(visual, "quality", shadowsize="2048")
    asset = _sub(root, "asset")
    _sub(asset, "texture", name="grid", type="2d", builtin="checker", rgb1=".42 .45 .35", rgb2=".36 .39 .30",
         width="512", height="512")
    _sub(asset, "material", name="ground", texture="grid", texrepeat="8 8", reflectance="0")
    _sub(asset, "material", name="crane", rgba="0.98 0.71 0.0 1")
    _sub(asset, "material", name="trailer", rgba="0.2 0.44 0.08 1")
    _sub(asset, "material", name="steel", rgba="0.15 0.15 0.15 1")
    _sub(asset, "material", name="bunk", rgba="0.25 0.3 0.25 1")
    _sub(asset, "material", name="wood", rgba="0.55 0.38 0.2 1")

    world = _sub(root, "worldbody")
    _sub(world, "light", name="sun", pos=(2, -4, 12), dir=(-0.1, 0.3, -1), directional="true",
         diffuse=".8 .8 .8", castshadow="true")
    _sub(world, "camera", name="overview", pos=(2.5, -14.0, 8.5), xyaxes=(1, 0, 0, 0, 0.5, 0.866))
    _sub(world, "geom", name=GROUND_GEOM, type="plane", size=(30, 30, 0.1), material="ground",
         contype=STATIC_BITS[0], conaffinity=STATIC_BITS[1], friction=(spec.ground_friction, 0.02, 0.002))
    for i in range(options.rough_cubes):
        _sub(world, "geom", name=f"{ROUGH_GEOM_PREFIX}{i}", type="box", size=[options.rough_cube_half_m] * 3,
             pos=(0.0, 0.0, -5.0 - i), contype=STATIC_BITS[0], conaffinity=STATIC_BITS[1],
             friction=(spec.ground_friction, 0.02, 0.002), rgba="0.4 0.35 0.25 1")

    # Base: the trailer, welded to the ground (no joint), carrying the bunk.
    base = _sub(world, "body", name="base", pos=(0, 0, 0))
    _inertial(base, spec, "base")
    bl = spec.link("base")
    _sub(base, "geom", name="chassis", type="box", size=bl.box_half_m, pos=bl.box_center_m, material="trailer",
         contype=STATIC_BITS[0], conaffinity=STATIC_BITS[1], mass="0")
    for x in (1.4, 3.9):
        for y in (-1.05, 1.05):
            _sub(base, "geom", type="cylinder", size=(0.45, 0.2), pos=(x, y, 0.45), quat=_quat_x(math.pi / 2),
                 contype="0", conaffinity="0", group="1", rgba="0.1 0.1 0.1 1", mass="0")
    _bunk(base, spec, options.crane_stake_contact)

    pillar = _sub(base, "body", name="pillar", pos=(0, 0, g.slew_height_m))
    _inertial(pillar, spec, "pillar")
    _joint(pillar, spec, "j1", (0, 0, 1))
    _visual_box(pillar, spec, "pillar", "crane")

    boom = _sub(pillar, "body", name="boom", pos=(g.pillar_offset_m, 0, g.pillar_height_m),
                quat=_quat_y(-BOOM_ELEVATION_AT_ZERO_RAD))
    _inertial(boom, spec, "boom")
    _joint(boom, spec, "j2", (0, -1, 0))  # rotation about -y raises the boom tip
    _visual_box(boom, spec, "boom", "crane")

    jib = _sub(boom, "body", name="jib", pos=(g.boom_length_m, 0, 0), quat=_quat_y(-JIB_ANGLE_AT_ZERO_RAD))
    _inertial(jib, spec, "jib")
    _joint(jib, spec, "j3", (0, -1, 0))
    _visual_box(jib, spec, "jib", "crane")

    ext = _sub(jib, "body", name="extension", pos=(g.telescope_retracted_m, 0, 0))
    _inertial(ext, spec, "extension")
    _joint(ext, spec, "j4", (1, 0, 0))
    _visual_box(ext, spec, "extension", "crane")

    hook = _sub(ext, "body", name="hook", pos=(0, 0, 0))
    _inertial(hook, spec, "hook")
    _joint(hook, spec, "j5", (0, -1, 0))
    _visual_box(hook, spec, "hook", "steel")

    rot = _sub(hook, "body", name="rotator", pos=(0, 0, -g.hook_link_m))
    _inertial(rot, spec, "rotator")
    _joint(rot, spec, "j6", (1, 0, 0))
    _visual_box(rot, spec, "rotator", "steel")

    grapple = _sub(rot, "body", name=GRAPPLE_BODY, pos=(0, 0, -g.rotator_link_m))
    _inertial(grapple, spec, "grapple")
    _joint(grapple, spec, "j7", (0, 0, 1))
    gl = spec.link("grapple")
    _sub(grapple, "geom", name="grapple_body", type="box", size=gl.box_half_m, pos=gl.box_center_m,
         contype=GRAPPLE_BITS[0], conaffinity=GRAPPLE_BITS[1], friction=(spec.jaw_friction, 0.02, 0.002),
         material="steel", mass="0")
    _sub(grapple, "site", name=TCP_SITE, pos=(0, 0, -g.jaw_pivot_drop_m - g.grasp_depth_m), size="0.05",
         rgba="0 0 1 1", group="3")
    _jaw(grapple, spec, "left")
    _jaw(grapple, spec, "right")

    # The log: free body, capsule along its local x axis.
    lg = spec.log
    half = lg.length_m / 2 - lg.radius_m
    log = _sub(world, "body", name=LOG_BODY, pos=(3.0, 4.0, lg.radius_m))
    _sub(log, "joint", name="log", type="free", damping=lg.damping)
    _sub(log, "geom", name=LOG_GEOM, type="capsule", size=(lg.radius_m, half), quat=_quat_y(math.pi / 2),
         density=lg.density_kg_m3, contype=LOG_BITS[0], conaffinity=LOG_BITS[1],
         friction=(lg.friction, 0.02, 0.002), material="wood")

    # Unloading and target markers (visual only).
    unl, tgt = spec.unloading_point_m, spec.target_point_m
    _sub(world, "site", name="unloading_point", pos=unl, size="0.1", rgba="1 0 0 0.5", group="2")
    _sub(world, "site", name="target_point", pos=tgt, size="0.12", rgba="0 1 0 0.5", group="2")

    if not servos:
        for joint in root.iter("joint"):
            if joint.get("name") in ACTIVE_JOINT_NAMES:
                joint.set("limited", "false")
    if servos:
        act = _sub(root, "actuator")
        for name, servo in zip(ACTIVE_JOINT_NAMES, spec.servos):
            j = spec.joint(name)
            _sub(act, "position", name=f"a_{name}", joint=name, kp=servo.kp, kv=servo.kv,
                 ctrlrange=(j.lower, j.upper), forcerange=(-servo.force_limit, servo.force_limit))

    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def build_model(spec: ForwarderSpec = DEFAULT_SPEC, options: SimOptions = SimOptions(),
                timestep_s: float = TaskConfig().physics_dt_s, servos: bool = True) -> mujoco.MjModel:
    """Compile the generated MJCF into a ``mujoco.MjModel`` (arguments of :func:`build_mjcf`)."""
    return mujoco.MjModel.from_xml_string(build_mjcf(spec, options, timestep_s, servos))


@cli.entry_point()
def main(argv: list[str] | None = None) -> None:
    parser = cli.ArgumentParser(prog="python -m fidelity.lowfi.mjcf",
                                description="Write the generated forwarder MJCF (open it in MuJoCo's viewer).")
    parser.add_argument("--out", type=Path, default=Path("forwarder.xml"), help="output MJCF path")
    parser.add_argument("--rough-cubes", type=cli.nonnegative_int, default=0,
                        help="terrain cubes reserved for rough ground")
    add_machine(parser)
    args = parser.parse_args(argv)
    with cli.refusing():
        cli.refuse_unwritable_file(args.out, "--out")
    machine = machine_from_args(args)
    xml = build_mjcf(machine.spec, SimOptions(rough_cubes=args.rough_cubes))
    mujoco.MjModel.from_xml_string(xml)  # fail here, not in the viewer, if it does not compile
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, xml)
    print(f"wrote {args.out} ({len(xml)} bytes, machine {machine.name})")


if __name__ == "__main__":
    main()
