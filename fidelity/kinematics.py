"""Joint frames of the crane's body tree and the cylinder length through the mount geometry: the one Python
implementation (pure numpy, from the spec) that the Exudyn model, its actuation, the crane drives' stroke check and
the tests use; the C (``fidelity/exudyn/_compiled/hydraulics.c``) and Warp (``fidelity/lowfi/hydraulics/crane.py``)
versions are bound to :meth:`CylinderKinematics.length` by tests."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fidelity.spec import (
    BOOM_ELEVATION_AT_ZERO_RAD,
    DEFAULT_SPEC,
    JIB_ANGLE_AT_ZERO_RAD,
    CylinderMount,
    ForwarderSpec,
)

__all__ = ["rot_x", "rot_y", "rot_z", "JointFrame", "joint_frames", "axis_rotation", "forward_kinematics",
           "gravity_torques", "CylinderKinematics", "cylinder_length_m"]


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class JointFrame:
    """Placement of one tree link: parent link (−1 = base), joint offset in the parent frame (m), fixed rotation
    parent→joint frame, Exudyn joint type name, local unit axis (spec convention) and ``sign`` (q_exu = sign·q)."""

    link: str
    joint: str
    parent: int
    offset_m: tuple[float, float, float]
    rotation: np.ndarray
    exu_type: str
    axis: tuple[float, float, float]
    sign: float

    @property
    def prismatic(self) -> bool:
        return self.exu_type.startswith("Prismatic")


def joint_frames(spec: ForwarderSpec = DEFAULT_SPEC) -> tuple[JointFrame, ...]:
    """The nine link placements of :func:`fidelity.lowfi.mjcf.build_mjcf`'s body tree, in :data:`LINK_NAMES` order."""
    g = spec.geometry
    eye = np.eye(3)
    return (
        JointFrame("pillar", "j1", -1, (0.0, 0.0, g.slew_height_m), eye, "RevoluteZ", (0, 0, 1), 1.0),
        JointFrame("boom", "j2", 0, (g.pillar_offset_m, 0.0, g.pillar_height_m), rot_y(-BOOM_ELEVATION_AT_ZERO_RAD),
                   "RevoluteY", (0, -1, 0), -1.0),
        JointFrame("jib", "j3", 1, (g.boom_length_m, 0.0, 0.0), rot_y(-JIB_ANGLE_AT_ZERO_RAD), "RevoluteY",
                   (0, -1, 0), -1.0),
        JointFrame("extension", "j4", 2, (g.telescope_retracted_m, 0.0, 0.0), eye, "PrismaticX", (1, 0, 0), 1.0),
        JointFrame("hook", "j5", 3, (0.0, 0.0, 0.0), eye, "RevoluteY", (0, -1, 0), -1.0),
        JointFrame("rotator", "j6", 4, (0.0, 0.0, -g.hook_link_m), eye, "RevoluteX", (1, 0, 0), 1.0),
        JointFrame("grapple", "j7", 5, (0.0, 0.0, -g.rotator_link_m), eye, "RevoluteZ", (0, 0, 1), 1.0),
        JointFrame("jaw_left", "j8", 6, (0.0, g.jaw_pivot_half_spacing_m, -g.jaw_pivot_drop_m), eye, "RevoluteX",
                   (-1, 0, 0), -1.0),
        JointFrame("jaw_right", "j9", 6, (0.0, -g.jaw_pivot_half_spacing_m, -g.jaw_pivot_drop_m), eye,
                   "RevoluteX", (1, 0, 0), 1.0),
    )


_AXIS_INDEX_SIGN: dict[tuple, tuple[int, float]] = {}


def axis_rotation(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    """Rotation by ``angle`` about a coordinate axis given as a signed unit vector (rad)."""
    key = tuple(float(a) for a in axis)
    hit = _AXIS_INDEX_SIGN.get(key)
    if hit is None:
        ax = int(np.argmax(np.abs(key)))
        hit = _AXIS_INDEX_SIGN[key] = (ax, float(np.sign(key[ax])))
    return (rot_x, rot_y, rot_z)[hit[0]](angle * hit[1])


def forward_kinematics(frames: tuple[JointFrame, ...], q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """World (R, p) of each link frame for joint values q (9, spec convention) — numpy mirror of the tree, used for
    cylinder geometry, gravity loads and contact flags (the tests check it against Exudyn and MuJoCo)."""
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for i, f in enumerate(frames):
        rp, pp = (np.eye(3), np.zeros(3)) if f.parent < 0 else out[f.parent]
        r = rp @ f.rotation
        p = pp + rp @ np.asarray(f.offset_m)
        if f.prismatic:
            p = p + r @ (np.asarray(f.axis, dtype=float) * q[i])
        else:
            r = r @ axis_rotation(f.axis, q[i])
        out.append((r, p))
    return out


def gravity_torques(spec: ForwarderSpec, frames: tuple[JointFrame, ...], q: np.ndarray,
                    gravity_m_s2: tuple[float, float, float] | np.ndarray, payload_kg: float = 0.0) -> np.ndarray:
    """Generalized gravity forces (9, spec convention, N·m or N) of the crane links at pose q (9): τ_i = Σ_{k below i}
    m_k g·∂p_com,k/∂q_i. ``payload_kg``: a point mass at the tool-centre point of the grapple (a held log; 0 = the
    crane alone)."""
    fk = forward_kinematics(frames, q)
    g = np.asarray(gravity_m_s2, dtype=float)
    masses = [spec.link(f.link).mass_kg for f in frames]
    points = [r @ np.asarray(spec.link(f.link).com_m) + p for f, (r, p) in zip(frames, fk)]
    chains = []  # each body's joint chain: itself and every link above it
    for k, f in enumerate(frames):
        chain, j = {k}, f.parent
        while j >= 0:
            chain.add(j)
            j = frames[j].parent
        chains.append(chain)
    if payload_kg:
        grapple = next(k for k, f in enumerate(frames) if f.link == "grapple")
        r, p = fk[grapple]
        geo = spec.geometry
        masses.append(payload_kg)
        points.append(r @ np.array([0.0, 0.0, -(geo.jaw_pivot_drop_m + geo.grasp_depth_m)]) + p)
        chains.append(chains[grapple])
    tau = np.zeros(len(frames))
    for i, f in enumerate(frames):
        r, p = fk[i]
        axis = r @ np.asarray(f.axis, dtype=float)
        for k in range(len(masses)):
            if i in chains[k]:
                tau[i] += masses[k] * g @ (axis if f.prismatic else np.cross(axis, points[k] - p))
    return tau


class CylinderKinematics:
    """L(q), dL/dq of a cylinder between a link and its parent (both points fixed in their link frames).

    The base point is expressed in the parent link frame; the rod point moves with the joint:
    p_rod = offset + R_fixed·R_axis(q)·rod_point (parent frame).
    """

    def __init__(self, frames: tuple[JointFrame, ...], mount: CylinderMount) -> None:
        names = [f.link for f in frames]
        ir, ib = names.index(mount.rod_body), names.index(mount.base_body)
        f = frames[ir]
        if f.parent != ib or f.joint != mount.joint:
            raise ValueError(f"cylinder {mount.name}: rod body {mount.rod_body} must be the child of "
                                 f"{mount.base_body} through {mount.joint}")
        self.frame, self.mount = f, mount
        self.base = np.asarray(mount.base_point_m, dtype=float)
        self.rod = np.asarray(mount.rod_point_m, dtype=float)
        self.offset = np.asarray(f.offset_m, dtype=float)
        self.axis_parent = f.rotation @ np.asarray(f.axis, dtype=float)
        self.axis_list = self.axis_parent.tolist()
        self.off_minus_base = (self.offset - self.base).tolist()

    def length(self, q: float) -> tuple[float, float]:
        """Bushing distance L (m) and dL/dq (m/rad)."""
        r = self.frame.rotation @ axis_rotation(self.frame.axis, q)
        rx, ry, rz = (r @ self.rod).tolist()
        ox, oy, oz = self.off_minus_base
        ax, ay, az = self.axis_list
        dx, dy, dz = ox + rx, oy + ry, oz + rz
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        # dL/dq = d·(a × r)/L
        return length, (dx * (ay * rz - az * ry) + dy * (az * rx - ax * rz) + dz * (ax * ry - ay * rx)) / length

    def stroke(self, q: float) -> float:
        return self.length(q)[0] - self.mount.dead_length_m


def cylinder_length_m(spec: ForwarderSpec, mount: CylinderMount, joint_value: float) -> float:
    """Bushing distance of a cylinder mount at ``joint_value`` (m): a lift/tilt cylinder through its mount geometry
    (:meth:`CylinderKinematics.length`), the direct telescope cylinder its dead length plus the extension."""
    frames = joint_frames(spec)
    frame = next(f for f in frames if f.joint == mount.joint)
    if frame.prismatic:
        return mount.dead_length_m + joint_value
    return CylinderKinematics(frames, mount).length(joint_value)[0]
