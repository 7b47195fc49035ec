"""Machine files: one TOML file describes a forwarder crane (units in the key names) and builds its
:class:`fidelity.spec.ForwarderSpec`, from which the MJCF, the Exudyn model and the sized hydraulic circuit follow.

The file is parsed as data (``tomllib``; nothing in it is executed). :func:`load_machine` checks the whole file
before anything is built and raises :class:`MachineError` with one line naming the file, the table and the key:

* unknown tables or keys (the message names the known ones), missing required keys, values of the wrong type;
* masses, box sizes, inertias, gains, speeds that must be positive (inertias also satisfy the triangle inequality);
* cylinder strokes that do not cover the mount's length change over the joint range
  (:func:`fidelity.crane_drives.drive_requirement`), loads no standard cylinder or motor holds;
* a bunk or a log start region outside the crane's reach (:func:`reach_problems`);
* a lift, tilt or telescope drive that cannot hold the crane's own weight at the sized system pressure somewhere
  in the joint range (:func:`holding_problems`).

The shipped paper forwarder is :data:`PAPER_MACHINE_FILE` (``fidelity/machines/paper_forwarder.toml``); it builds
exactly ``ForwarderSpec()``. The file format is documented in ``docs/machines.md``.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from fidelity.crane_drives import DriveSpecError, crane_sizing
from fidelity.kinematics import CylinderKinematics, gravity_torques, joint_frames
from fidelity.spec import (
    ACTIVE_JOINT_NAMES,
    BOOM_ELEVATION_AT_ZERO_RAD,
    DEG,
    JIB_ANGLE_AT_ZERO_RAD,
    JOINT_NAMES,
    BunkSpec,
    CraneGeometry,
    CylinderMount,
    DriveSpec,
    ForwarderSpec,
    JointSpec,
    LinkageDrive,
    LinkSpec,
    LogSpec,
    RotaryDrive,
    ServoSpec,
    SpecError,
    hook_position_m,
)
from fidelity.task import ResetConfig, TaskConfig
from hydraulics.components import SupplyConfig
from hydraulics.crane_functions import FUNCTION_KINDS
from infra import cli

__all__ = ["MachineError", "Machine", "PAPER_MACHINE_FILE", "add_machine", "load_machine", "machine_file",
           "machine_from_args", "reach_problems",
           "holding_problems", "LINK_NAMES", "GRAVITY_M_S2"]

#: The shipped paper forwarder.
PAPER_MACHINE_FILE = Path(__file__).resolve().parent / "machines" / "paper_forwarder.toml"
#: The links a machine file describes, in spec order.
LINK_NAMES = ("base", "pillar", "boom", "jib", "extension", "hook", "rotator", "grapple", "jaw_left", "jaw_right")
#: Gravity of the holding check, m/s² (world z up).
GRAVITY_M_S2 = 9.81
#: Tolerance of the reach check: a point counts as reachable when a sampled crane pose puts the tool point this close
#: to it (m); the samples are 41 × 41 × 11 poses over the j2, j3, j4 ranges.
REACH_TOLERANCE_M = 0.15


class MachineError(ValueError):
    """A machine file that cannot be read or describes an inconsistent machine (one line, naming file and key)."""


@dataclass(frozen=True)
class Machine:
    """A loaded machine file.

    Attributes:
        name: the machine's name (``[machine] name``).
        description: one line about it.
        spec: the machine spec every simulator and the hydraulic sizing are built from.
        log_distribution: where the log starts (the task's reset region, machine frame).
        sha256: SHA-256 of the file's content as data (keys sorted; comments and layout do not count).
        path: the file it was read from.
        fmu_mapping: the FMU mapping (``docs/fmu.md``) the Exudyn FMU back-end uses for this machine when none is
            given on the command line (``[fmu] mapping``, relative to the machine file); None: the reference one.
    """

    name: str
    description: str
    spec: ForwarderSpec
    log_distribution: ResetConfig
    sha256: str
    path: Path
    fmu_mapping: Path | None = None

    def identity(self) -> dict:
        """Name and content hash: what a checkpoint and a resumed run compare (the file's place does not count)."""
        return {"name": self.name, "sha256": self.sha256}

    def record(self) -> dict:
        """What a result file records of the machine: name, content hash, file."""
        return {**self.identity(), "file": str(self.path)}

    def task_config(self, base: TaskConfig | None = None) -> TaskConfig:
        """``base`` (default ``TaskConfig()``) with this machine's log start region as its reset distribution."""
        return replace(base or TaskConfig(), reset=self.log_distribution)


# ------------------------------------------------------------------------------------------- value checks
def _number(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MachineError(f"{where} {key} must be a finite number, got {value!r}")
    return value


def _vector(n: int) -> Callable[[str, str, Any], tuple]:
    def check(where: str, key: str, value: Any) -> tuple:
        if not isinstance(value, list) or len(value) != n:
            raise MachineError(f"{where} {key} must be a list of {n} numbers, got {value!r}")
        return tuple(_number(where, key, v) for v in value)
    return check


def _numbers(where: str, key: str, value: Any) -> tuple:
    if not isinstance(value, list) or not value:
        raise MachineError(f"{where} {key} must be a non-empty list of numbers, got {value!r}")
    return tuple(_number(where, key, v) for v in value)


def _string(where: str, key: str, value: Any) -> str:
    if not isinstance(value, str):
        raise MachineError(f"{where} {key} must be a string, got {value!r}")
    return value


def _strings(where: str, key: str, value: Any) -> tuple:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise MachineError(f"{where} {key} must be a non-empty list of strings, got {value!r}")
    return tuple(value)


def _boolean(where: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise MachineError(f"{where} {key} must be true or false, got {value!r}")
    return value


def _deg(where: str, key: str, value: Any) -> float:
    return _number(where, key, value) * DEG


def _l_min(where: str, key: str, value: Any) -> float:
    return _number(where, key, value) / 60000.0


@dataclass(frozen=True)
class Key:
    """One key of a table: the spec field it fills, its check/conversion, whether it is required, and the sign it
    must have (``positive``: > 0, ``nonnegative``: >= 0; numbers and vectors)."""

    field: str
    check: Callable[[str, str, Any], Any] = _number
    required: bool = True
    sign: str = ""


def _read_table(where: str, table: Any, keys: dict[str, Key]) -> dict[str, Any]:
    """The spec fields of ``table`` (a TOML table) through ``keys``: refuses unknown and missing keys, wrong types
    and signs, naming the known keys."""
    if not isinstance(table, dict):
        raise MachineError(f"{where} must be a table")
    unknown = [k for k in table if k not in keys]
    if unknown:
        raise MachineError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(keys)})")
    missing = [k for k, spec in keys.items() if spec.required and k not in table]
    if missing:
        raise MachineError(f"{where}: missing key {missing[0]!r} (required: "
                           f"{', '.join(k for k, s in keys.items() if s.required)})")
    out = {}
    for k, value in table.items():
        spec = keys[k]
        v = spec.check(where, k, value)
        values = v if isinstance(v, tuple) else (v,)
        if spec.sign == "positive" and not all(x > 0 for x in values):
            raise MachineError(f"{where} {k} must be positive, got {value!r}")
        if spec.sign == "nonnegative" and not all(x >= 0 for x in values):
            raise MachineError(f"{where} {k} must not be negative, got {value!r}")
        out[spec.field] = v
    return out


def _subtables(where: str, data: Any, names: tuple[str, ...]) -> dict[str, Any]:
    """The sub-tables of table ``where``: exactly ``names`` (unknown or missing ones refused, naming them)."""
    if not isinstance(data, dict):
        raise MachineError(f"[{where}] must be a table")
    unknown = [n for n in data if n not in names]
    if unknown:
        raise MachineError(f"[{where}]: unknown entry {unknown[0]!r} (known: {', '.join(names)})")
    missing = [n for n in names if n not in data]
    if missing:
        raise MachineError(f"[{where}]: missing [{where}.{missing[0]}] (needs: {', '.join(names)})")
    return data


# ------------------------------------------------------------------------------------------- the tables
def _geometry_keys() -> dict[str, Key]:
    keys = {}
    for f in fields(CraneGeometry):
        if f.name.endswith("_rad"):
            keys[f.name.removesuffix("_rad") + "_deg"] = Key(f.name, _deg)
        else:
            keys[f.name] = Key(f.name, sign="positive" if f.name != "grasp_depth_m" else "nonnegative")
    return keys


#: Joint keys per kind: (TOML key → (JointSpec/ServoSpec field, conversion)); hinges in degrees and per radian,
#: slides in metres.
_JOINT_UNITS = {
    "hinge": {"lower": ("lower_deg", _deg), "upper": ("upper_deg", _deg), "damping": ("damping_nms_rad", _number),
              "armature": ("armature_kgm2", _number), "speed": ("speed_deg_s", _deg), "kp": ("kp_nm_rad", _number),
              "kv": ("kv_nms_rad", _number), "force_limit": ("force_limit_nm", _number)},
    "slide": {"lower": ("lower_m", _number), "upper": ("upper_m", _number), "damping": ("damping_ns_m", _number),
              "armature": ("armature_kg", _number), "speed": ("speed_m_s", _number), "kp": ("kp_n_m", _number),
              "kv": ("kv_ns_m", _number), "force_limit": ("force_limit_n", _number)},
}
_SERVO_FIELDS = ("speed", "kp", "kv", "force_limit")


def _joint_keys(kind: str, active: bool) -> dict[str, Key]:
    u = _JOINT_UNITS[kind]
    keys = {"kind": Key("kind", _string), "active": Key("active", _boolean, required=False)}
    for f in ("lower", "upper"):
        keys[u[f][0]] = Key(f, u[f][1])
    for f in ("damping", "armature"):
        keys[u[f][0]] = Key(f, u[f][1], required=False, sign="nonnegative")
    if active:
        for f in _SERVO_FIELDS:
            keys[u[f][0]] = Key(f, u[f][1], sign="nonnegative" if f == "kv" else "positive")
    return keys


def _joints(data: Any) -> tuple[tuple[JointSpec, ...], tuple[ServoSpec, ...]]:
    tables = _subtables("joints", data, JOINT_NAMES)
    joints, servos = [], {}
    for name in JOINT_NAMES:
        where = f"[joints.{name}]"
        t = tables[name]
        kind = t.get("kind") if isinstance(t, dict) else None
        if kind not in _JOINT_UNITS:
            raise MachineError(f"{where} kind must be 'hinge' or 'slide', got {kind!r}")
        active = t.get("active", True)
        if not isinstance(active, bool):
            raise MachineError(f"{where} active must be true or false, got {active!r}")
        values = _read_table(where, t, _joint_keys(kind, active))
        if not values["lower"] < values["upper"]:
            u = _JOINT_UNITS[kind]
            raise MachineError(f"{where} {u['lower'][0]} {t[u['lower'][0]]!r} must be below {u['upper'][0]} "
                               f"{t[u['upper'][0]]!r}")
        if active:
            servos[name] = ServoSpec(**{f: values.pop(f) for f in _SERVO_FIELDS})
        joints.append(JointSpec(name=name, **{"active": True, **values}))
    return tuple(joints), tuple(servos[n] for n in ACTIVE_JOINT_NAMES if n in servos)


_LINK_KEYS = {"mass_kg": Key("mass_kg", sign="positive"), "box_half_m": Key("box_half_m", _vector(3), sign="positive"),
              "box_center_m": Key("box_center_m", _vector(3)),
              "principal_inertia_kgm2": Key("principal_inertia_kgm2", _vector(3), required=False, sign="positive")}


def _links(data: Any) -> tuple[LinkSpec, ...]:
    tables = _subtables("links", data, LINK_NAMES)
    links = []
    for name in LINK_NAMES:
        where = f"[links.{name}]"
        values = _read_table(where, tables[name], _LINK_KEYS)
        inertia = values.get("principal_inertia_kgm2")
        if inertia is not None:
            a, b, c = inertia
            if a + b < c or b + c < a or a + c < b:
                raise MachineError(f"{where} principal_inertia_kgm2 {list(inertia)} violates the triangle inequality "
                                   "(no rigid body has it)")
        links.append(LinkSpec(name=name, **values))
    return tuple(links)


_CYLINDER_KEYS = {"joint": Key("joint", _string), "base_body": Key("base_body", _string),
                  "base_point_m": Key("base_point_m", _vector(3)), "rod_body": Key("rod_body", _string),
                  "rod_point_m": Key("rod_point_m", _vector(3)),
                  "dead_length_m": Key("dead_length_m", sign="positive")}
_CYLINDERS = {"lift": "lift_cylinder", "tilt": "tilt_cylinder", "telescope": "telescope_cylinder"}
_ROTARY_KEYS = {"joint": Key("joint", _string), "gear_ratio": Key("gear_ratio", sign="positive")}
_ROTARY = {"slew": "slew_drive", "rotator": "rotator_drive"}
_LINKAGE_KEYS = {"joints": Key("joints", _strings), "lever_m_rad": Key("lever_m", sign="positive"),
                 "dead_length_m": Key("dead_length_m", sign="positive")}
_DRIVE_KEYS = {"joints": Key("joints", _strings), "kind": Key("kind", _string),
               "load_nm": Key("load", required=False, sign="positive"),
               "load_n": Key("load", required=False, sign="positive"),
               "sizing_lever_m": Key("sizing_lever_m", required=False, sign="positive"),
               "stroke_m": Key("stroke_m", required=False, sign="positive"),
               "min_bore_m": Key("min_bore_m", required=False, sign="nonnegative"),
               "load_holding_a": Key("load_holding_a", _boolean, required=False),
               "hose_volume_m3": Key("hose_volume_m3", required=False, sign="positive"),
               "bore_m": Key("bore_m", required=False, sign="positive"),
               "rod_m": Key("rod_m", required=False, sign="positive"),
               "displacement_cm3_rev": Key("displacement_cm3_rev", required=False, sign="positive"),
               "rated_flow_l_min": Key("rated_flow_m3_s", _l_min, required=False, sign="positive"),
               "note": Key("note", _string, required=False)}
_SUPPLY_KEYS = {"system_pressure_pa": Key("system_pressure_pa", sign="positive"),
                "relief_pressure_pa": Key("relief_pressure_pa", sign="positive"),
                "margin_pressure_pa": Key("margin_pressure_pa", sign="positive"),
                "max_flow_l_min": Key("max_flow_m3_s", _l_min, sign="positive"),
                "tank_pressure_pa": Key("tank_pressure_pa", sign="positive")}
_BUNK_KEYS = {"x_min_m": Key("x_min_m"), "x_max_m": Key("x_max_m"), "floor_top_z_m": Key("floor_top_z_m"),
              "floor_thickness_m": Key("floor_thickness_m", sign="positive"),
              "inner_half_width_m": Key("inner_half_width_m", sign="positive"),
              "stake_x_m": Key("stake_x_m", _numbers), "stake_height_m": Key("stake_height_m", sign="positive"),
              "stake_half_size_m": Key("stake_half_size_m", _vector(2), sign="positive"),
              "friction": Key("friction", sign="nonnegative")}
_LOG_KEYS = {"length_m": Key("length_m", sign="positive"), "radius_m": Key("radius_m", sign="positive"),
             "density_kg_m3": Key("density_kg_m3", sign="positive"), "friction": Key("friction", sign="nonnegative"),
             "damping_ns_m": Key("damping", sign="nonnegative")}
_LOG_DISTRIBUTION_KEYS = {"lateral_m": Key("lateral_m", _vector(2), sign="positive"),
                          "along_m": Key("along_m", _vector(2)),
                          "yaw_rad": Key("yaw_rad", _vector(2)),
                          "drop_height_m": Key("drop_height_m", sign="nonnegative")}
_CONTACT_KEYS = {"jaw_friction": Key("jaw_friction", sign="nonnegative"),
                 "ground_friction": Key("ground_friction", sign="nonnegative")}
_MACHINE_KEYS = {"name": Key("name", _string), "description": Key("description", _string, required=False)}
_FMU_KEYS = {"mapping": Key("mapping", _string)}

#: What the fixed layout of the crane (docs/machines.md) sets: per table, key → the only value it may have.
_LAYOUT = {
    "[cylinders.lift]": {"joint": "j2", "base_body": "pillar", "rod_body": "boom"},
    "[cylinders.tilt]": {"joint": "j3", "base_body": "boom", "rod_body": "jib"},
    "[cylinders.telescope]": {"joint": "j4", "base_body": "jib", "rod_body": "extension"},
    "[rotary_drives.slew]": {"joint": "j1"},
    "[rotary_drives.rotator]": {"joint": "j7"},
    "[grapple_linkage]": {"joints": ("j8", "j9")},
    "[drives.slew]": {"joints": ("j1",)},
    "[drives.boom_lift]": {"joints": ("j2",)},
    "[drives.jib_tilt]": {"joints": ("j3",)},
    "[drives.telescope]": {"joints": ("j4",)},
    "[drives.rotator]": {"joints": ("j7",)},
    "[drives.grapple]": {"joints": ("j8", "j9")},
}


def _layout(where: str, values: dict[str, Any]) -> dict[str, Any]:
    """``values`` of table ``where``, refused where they differ from the crane's fixed layout (:data:`_LAYOUT`)."""
    for key, want in _LAYOUT.get(where, {}).items():
        if values[key] != want:
            shown = list(want) if isinstance(want, tuple) else want
            got = list(values[key]) if isinstance(values[key], tuple) else values[key]
            raise MachineError(f"{where} {key} must be {shown!r} (the crane's layout is fixed), got {got!r}")
    return values


#: The tables of a machine file, in the order the docs list them.
TABLES = ("machine", "geometry", "joints", "links", "cylinders", "rotary_drives", "grapple_linkage", "drives",
          "hydraulic_supply", "bunk", "log", "log_distribution", "contact", "fmu")
#: The tables a machine file may leave out.
OPTIONAL_TABLES = ("fmu",)


def _drives(data: Any) -> tuple[DriveSpec, ...]:
    tables = _subtables("drives", data, tuple(FUNCTION_KINDS))
    drives = []
    for name, kind in FUNCTION_KINDS.items():
        where = f"[drives.{name}]"
        values = _layout(where, _read_table(where, tables[name], _DRIVE_KEYS))
        if values["kind"] != kind:
            raise MachineError(f"{where} kind must be {kind!r} (the {name} function), got {values['kind']!r}")
        t = tables[name]
        direct = kind == "cylinder" and name != "grapple" and "sizing_lever_m" not in t
        want, other = ("load_n", "load_nm") if direct else ("load_nm", "load_n")
        if other in t:
            what = "a direct cylinder's load is a force" if direct else "the load is a torque at the joint"
            raise MachineError(f"{where} {other} given, {what}: use {want}")
        if want not in t:
            raise MachineError(f"{where}: missing key {want!r} (the worst-case static load)")
        sizes = ("bore_m", "rod_m") if kind == "cylinder" else ("displacement_cm3_rev",)
        wrong = [k for k in ("bore_m", "rod_m", "displacement_cm3_rev") if k in t and k not in sizes]
        if wrong:
            raise MachineError(f"{where} {wrong[0]} does not apply to a {kind} (its sizes: {', '.join(sizes)})")
        if "rod_m" in t and "bore_m" not in t:
            raise MachineError(f"{where} rod_m needs bore_m (a given cylinder)")
        drives.append(DriveSpec(name=name, **values))
    return tuple(drives)


def _build(data: dict) -> tuple[str, str, ForwarderSpec, ResetConfig, str | None]:
    unknown = [t for t in data if t not in TABLES]
    if unknown:
        raise MachineError(f"unknown table [{unknown[0]}] (known: {', '.join(TABLES)})")
    missing = [t for t in TABLES if t not in data and t not in OPTIONAL_TABLES]
    if missing:
        raise MachineError(f"missing table [{missing[0]}] (needs: {', '.join(TABLES)})")
    head = _read_table("[machine]", data["machine"], _MACHINE_KEYS)
    joints, servos = _joints(data["joints"])
    cylinders = _subtables("cylinders", data["cylinders"], tuple(_CYLINDERS))
    rotary = _subtables("rotary_drives", data["rotary_drives"], tuple(_ROTARY))
    linkage = _layout("[grapple_linkage]", _read_table("[grapple_linkage]", data["grapple_linkage"], _LINKAGE_KEYS))
    try:
        supply = SupplyConfig(**_read_table("[hydraulic_supply]", data["hydraulic_supply"], _SUPPLY_KEYS))
    except ValueError as exc:
        if isinstance(exc, MachineError):
            raise
        raise MachineError(f"[hydraulic_supply]: {exc}") from None
    contact = _read_table("[contact]", data["contact"], _CONTACT_KEYS)
    kwargs = dict(
        geometry=CraneGeometry(**_read_table("[geometry]", data["geometry"], _geometry_keys())),
        joints=joints, links=_links(data["links"]), servos=servos,
        **{field: CylinderMount(name=n, **_layout(f"[cylinders.{n}]",
                                                  _read_table(f"[cylinders.{n}]", cylinders[n], _CYLINDER_KEYS)))
           for n, field in _CYLINDERS.items()},
        **{field: RotaryDrive(name=n, **_layout(f"[rotary_drives.{n}]",
                                                _read_table(f"[rotary_drives.{n}]", rotary[n], _ROTARY_KEYS)))
           for n, field in _ROTARY.items()},
        grapple_drive=LinkageDrive(name="grapple", **linkage),
        drives=_drives(data["drives"]), hydraulic_supply=supply,
        bunk=BunkSpec(**_read_table("[bunk]", data["bunk"], _BUNK_KEYS)),
        log=LogSpec(**_read_table("[log]", data["log"], _LOG_KEYS)),
        **contact,
    )
    distribution = ResetConfig(**_read_table("[log_distribution]", data["log_distribution"], _LOG_DISTRIBUTION_KEYS))
    for pair, key in ((distribution.lateral_m, "lateral_m"), (distribution.along_m, "along_m"),
                      (distribution.yaw_rad, "yaw_rad")):
        if pair[0] > pair[1]:
            raise MachineError(f"[log_distribution] {key} must be [low, high] with low <= high")
    try:
        spec = ForwarderSpec(**kwargs)
    except SpecError as exc:
        raise MachineError(str(exc)) from None
    fmu = _read_table("[fmu]", data["fmu"], _FMU_KEYS)["mapping"] if "fmu" in data else None
    return head["name"], head.get("description", ""), spec, distribution, fmu


# ------------------------------------------------------------------------------------------- physics checks
def _crane_poses(spec: ForwarderSpec, n_angle: int, n_tele: int) -> np.ndarray:
    """(n_angle² · n_tele, 9) joint vectors over the j2, j3, j4 ranges (slew, rotator, jaws at 0; hook hanging)."""
    j2, j3, j4 = (spec.joint(n) for n in ("j2", "j3", "j4"))
    grid = itertools.product(np.linspace(j2.lower, j2.upper, n_angle), np.linspace(j3.lower, j3.upper, n_angle),
                             np.linspace(j4.lower, j4.upper, n_tele))
    q = np.zeros((n_angle * n_angle * n_tele, 9))
    q[:, 1:4] = np.array(list(grid))
    # hook hanging straight down: j5 = -(jib pitch)
    q[:, 4] = -(BOOM_ELEVATION_AT_ZERO_RAD + q[:, 1] + JIB_ANGLE_AT_ZERO_RAD + q[:, 2])
    return q


def reach_problems(spec: ForwarderSpec, distribution: ResetConfig) -> list[str]:
    """Points the crane must reach and cannot: the bunk's target (:attr:`ForwarderSpec.target_point_m`, the log
    centre resting on the bunk floor), the unloading point above it (:attr:`ForwarderSpec.unloading_point_m`) and
    the corners and edge midpoints of the log start region (either side, log centre on flat ground), each as tool
    point (hook joint plus ``hook_to_tcp_m`` straight below) within :data:`REACH_TOLERANCE_M` of a sampled pose;
    and the start region's bearing within the slew range."""
    hook = hook_position_m(spec, _crane_poses(spec, 41, 11))
    r_tcp, z_tcp = hook[:, 0], hook[:, 2] - spec.geometry.hook_to_tcp_m
    log = spec.log

    def reachable(r: float, z: float) -> bool:
        return bool(np.min(np.hypot(r_tcp - r, z_tcp - z)) <= REACH_TOLERANCE_M)

    problems = []
    for what, point in (("bunk target", spec.target_point_m), ("unloading point", spec.unloading_point_m)):
        if not reachable(float(point[0]), float(point[2])):
            problems.append(f"{what} (x {point[0]:.3g} m, z {point[2]:.3g} m) is outside the crane's reach")
    xs, ys = distribution.along_m, distribution.lateral_m
    slew = spec.joint("j1")
    for x in (xs[0], 0.5 * (xs[0] + xs[1]), xs[1]):
        for y in (ys[0], 0.5 * (ys[0] + ys[1]), ys[1]):
            bearing = math.atan2(y, x)
            if not (slew.lower <= -bearing and bearing <= slew.upper):
                problems.append(f"log start (x {x:.3g} m, y ±{y:.3g} m) lies at bearing ±{math.degrees(bearing):.1f}°,"
                                f" outside the slew range")
            elif not reachable(math.hypot(x, y), log.radius_m):
                problems.append(f"log start (x {x:.3g} m, y ±{y:.3g} m, {math.hypot(x, y):.3g} m from the slew "
                                "axis) is outside the crane's reach")
    return problems


def holding_problems(spec: ForwarderSpec, payload_kg: float = 0.0) -> list[str]:
    """Lift, tilt and telescope drives that cannot hold the crane's own weight (plus ``payload_kg`` at the grapple's
    tool point) at the sized system pressure: over a 9 × 9 × 3 grid of the j2, j3, j4 ranges (hook hanging), the
    cylinder
    force ``F = −τ_g / (dL/dq)`` (τ_g the joint's gravity load, :func:`fidelity.kinematics.gravity_torques`) must
    stay within ``p_sys·A_A − p_T·A_B`` pushing and ``p_sys·A_B − p_T·A_A`` pulling (bore and rod of the sized
    circuit)."""
    sized = crane_sizing(spec)
    supply = spec.hydraulic_supply
    frames = joint_frames(spec)
    q = _crane_poses(spec, 9, 3)
    tau = np.array([gravity_torques(spec, frames, qi, (0.0, 0.0, -GRAVITY_M_S2), payload_kg=payload_kg)
                    for qi in q])
    problems = []
    for name, mount, index in (("boom_lift", spec.lift_cylinder, 1), ("jib_tilt", spec.tilt_cylinder, 2),
                               ("telescope", spec.telescope_cylinder, 3)):
        c = sized[name].config
        push = supply.system_pressure_pa * c.area_a_m2 - supply.tank_pressure_pa * c.area_b_m2
        pull = supply.system_pressure_pa * c.area_b_m2 - supply.tank_pressure_pa * c.area_a_m2
        if index == 3:
            ratio = np.ones(len(q))  # direct cylinder: dL/dq = 1
        else:
            kin = CylinderKinematics(frames, mount)
            ratio = np.array([kin.length(v)[1] for v in q[:, index]])
        force = -tau[:, index] / ratio
        worst = int(np.argmax(np.maximum(force / push, -force / pull)))
        f = force[worst]
        if f > push or -f > pull:
            side, cap = ("pushing", push) if f > 0 else ("pulling", pull)
            qd = q[worst]
            pose = f"j2 {math.degrees(qd[1]):.0f}°, j3 {math.degrees(qd[2]):.0f}°, j4 {qd[3]:.2f} m"
            load = "the crane" + (f" with {payload_kg:.0f} kg in the grapple" if payload_kg else "'s own weight")
            problems.append(f"drive {name} cannot hold {load}: it needs {abs(f) / 1e3:.1f} kN "
                            f"{side} at {pose}, the sized cylinder Ø{c.bore_m * 1e3:.0f}/{c.rod_m * 1e3:.0f} mm "
                            f"gives {cap / 1e3:.1f} kN at {supply.system_pressure_pa / 1e6:g} MPa")
    return problems


# ------------------------------------------------------------------------------------------- loading
def _content_sha256(data: dict) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                                     default=str).encode()).hexdigest()


def load_machine(path: Path | str = PAPER_MACHINE_FILE) -> Machine:
    """Read and check a machine file (see the module docstring); raises :class:`MachineError` with one line."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MachineError(f"machine file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MachineError(f"machine file {path} cannot be read ({exc.__class__.__name__})") from None
    except tomllib.TOMLDecodeError as exc:
        raise MachineError(f"machine file {path} is not valid TOML ({exc})") from None
    try:
        name, description, spec, distribution, fmu = _build(data)
        fmu_mapping = None if fmu is None else (path.parent / fmu)
        if fmu_mapping is not None and not fmu_mapping.is_file():
            raise MachineError(f"[fmu] mapping {fmu!r}: {fmu_mapping} does not exist")
        try:
            crane_sizing(spec)
        except (DriveSpecError, ValueError) as exc:
            raise MachineError(str(exc)) from None
        problems = reach_problems(spec, distribution) + holding_problems(spec)
        if problems:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise MachineError(problems[0] + more)
    except MachineError as exc:
        raise MachineError(f"machine file {path}: {exc}") from None
    return Machine(name, description, spec, distribution, _content_sha256(data), path, fmu_mapping)


def machine_from_args(args: Any) -> Machine:
    """The machine of a parsed command line's ``--machine`` (:func:`infra.add_machine`); a bad file ends the
    command with one line ``error: ...`` (exit code 2)."""
    with cli.refusing(MachineError):
        return load_machine(args.machine)


# ------------------------------------------------------------------------------------------- the --machine flag
def machine_file(text: str) -> Path:
    """argparse type of ``--machine``: a machine file that exists (its content is checked when it is loaded,
    :func:`fidelity.machine.machine_from_args`)."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"machine file {text!r} does not exist" if not path.exists()
                                         else f"{text!r} is not a file")
    return path


def add_machine(parser: argparse.ArgumentParser) -> None:
    """``--machine FILE``: the machine file (TOML, ``docs/machines.md``) the command builds its crane from; the
    shipped paper forwarder by default. Read it with :func:`fidelity.machine.machine_from_args`."""
    parser.add_argument("--machine", type=machine_file, default=PAPER_MACHINE_FILE, metavar="FILE",
                        help="machine file (TOML) describing the crane, bunk and log; see docs/machines.md")
