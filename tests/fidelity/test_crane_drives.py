"""The crane's hydraulic drives come from the machine spec: requirements assembled from the spec's drives, servo
speeds, joint ranges, gear ratios and lever; sized by the generic hydraulics sizing; refused when inconsistent."""

import ast
import dataclasses
import math
import pathlib

import pytest

from fidelity.crane_drives import (
    FUNCTIONS,
    DriveSpecError,
    crane_actuator_configs,
    crane_model_circuit,
    crane_sizing,
    drive_requirements,
    full_opening_speeds,
)
from fidelity.exudyn.actuation import ActuationConfig
from fidelity.kinematics import cylinder_length_m
from fidelity.lowfi.hydraulics.crane import HydraulicDriveConfig, crane_circuit
from fidelity.spec import DEFAULT_SPEC
from hydraulics.components import DEFAULT_SUBSTEP_S, CylinderConfig, MotorConfig
from hydraulics.crane_functions import FUNCTION_KINDS
from hydraulics.sizing import size_drive

ROOT = pathlib.Path(__file__).resolve().parents[2]
REQ = {r.name: r for r in drive_requirements(DEFAULT_SPEC)}


def test_requirements_are_the_specs_speeds_ranges_ratios_and_levers():
    s = DEFAULT_SPEC
    assert tuple(REQ) == FUNCTIONS == tuple(FUNCTION_KINDS)
    for d in s.drives:
        r, j = REQ[d.name], s.joint(d.joints[0])
        assert (r.kind, r.load, r.speed, r.joint_range) == (d.kind, d.load, s.servo(j.name).speed, j.upper - j.lower)
    assert REQ["slew"].gear_ratio == s.slew_drive.gear_ratio and REQ["rotator"].gear_ratio == s.rotator_drive.gear_ratio
    g = REQ["grapple"]
    assert g.lever_m == s.grapple_drive.lever_m and g.stroke_rate_factor == 2.0
    assert g.stroke_m == pytest.approx(2.0 * s.grapple_drive.lever_m * g.joint_range, abs=1e-15)
    assert REQ["telescope"].stroke_m == s.joint("j4").upper - s.joint("j4").lower and REQ["telescope"].lever_m is None


def test_cylinder_strokes_cover_the_joint_ranges():
    for mount, name in ((DEFAULT_SPEC.lift_cylinder, "boom_lift"), (DEFAULT_SPEC.tilt_cylinder, "jib_tilt")):
        j = DEFAULT_SPEC.joint(mount.joint)
        lengths = [cylinder_length_m(DEFAULT_SPEC, mount, j.lower), cylinder_length_m(DEFAULT_SPEC, mount, j.upper)]
        assert max(lengths) - min(lengths) <= REQ[name].stroke_m, name


def test_inconsistent_drives_are_refused():
    short = dataclasses.replace(DEFAULT_SPEC, drives=tuple(
        dataclasses.replace(d, stroke_m=0.3) if d.name == "boom_lift" else d for d in DEFAULT_SPEC.drives))
    with pytest.raises(DriveSpecError, match="boom_lift: stroke 0.3 m is shorter"):
        drive_requirements(short)
    short_jaws = dataclasses.replace(DEFAULT_SPEC, drives=tuple(
        dataclasses.replace(d, stroke_m=0.3) if d.name == "grapple" else d for d in DEFAULT_SPEC.drives))
    with pytest.raises(DriveSpecError, match="grapple: stroke 0.3 m is shorter than the linkage's travel"):
        drive_requirements(short_jaws)
    with pytest.raises(DriveSpecError, match="functions"):
        drive_requirements(dataclasses.replace(DEFAULT_SPEC, drives=DEFAULT_SPEC.drives[:-1]))


def test_sizing_is_unchanged_and_the_bore_flows_one_way():
    """ISO bores/rods and motor displacements of the crane, and the same bore in the sizing row, the actuator
    config and the circuit's parameter row (area A = π/4·bore²)."""
    sized = crane_sizing(DEFAULT_SPEC)
    got = {n: (s.row.bore_m, s.row.rod_m) if s.row.kind == "cylinder" else s.row.displacement_cm3_rev
           for n, s in sized.items()}
    assert got == {"slew": 400, "boom_lift": (0.08, 0.05), "jib_tilt": (0.063, 0.04), "telescope": (0.05, 0.032),
                   "rotator": 250, "grapple": (0.063, 0.04)}
    cfgs = crane_actuator_configs(DEFAULT_SPEC, DEFAULT_SUBSTEP_S)
    circuit, _ = crane_circuit(DEFAULT_SPEC, DEFAULT_SUBSTEP_S)
    for k, (name, s) in enumerate(sized.items()):
        assert size_drive(s.requirement, DEFAULT_SPEC.hydraulic_supply) == s.row
        if isinstance(cfgs[name], CylinderConfig):
            assert cfgs[name].bore_m == s.row.bore_m == s.config.bore_m
            assert circuit.core.params[k][1] == pytest.approx(math.pi / 4 * s.row.bore_m ** 2, rel=1e-15)
        else:
            assert isinstance(cfgs[name], MotorConfig)
            j = DEFAULT_SPEC.joint(DEFAULT_SPEC.drive(name).joints[0])
            assert (cfgs[name].angle_min_rad, cfgs[name].angle_max_rad) == (j.lower, j.upper)
    assert crane_model_circuit(DEFAULT_SPEC).names == list(FUNCTIONS)


def test_full_opening_speeds_are_the_required_joint_speeds():
    ext, ret = full_opening_speeds(crane_actuator_configs(DEFAULT_SPEC, DEFAULT_SUBSTEP_S))
    for k, r in enumerate(REQ.values()):
        per_joint = r.lever_m * r.stroke_rate_factor if r.kind == "cylinder" and r.lever_m else 1.0
        assert ext[k] / per_joint == pytest.approx(r.speed, rel=1e-12) and ret[k] >= ext[k]


def test_one_hydraulic_substep_default():
    assert ActuationConfig().hydraulic_substep_s == HydraulicDriveConfig().hydraulic_substep_s == DEFAULT_SUBSTEP_S
    assert CylinderConfig.__dataclass_fields__["max_substep_s"].default == DEFAULT_SUBSTEP_S
    assert MotorConfig.__dataclass_fields__["max_substep_s"].default == DEFAULT_SUBSTEP_S


def test_hydraulics_imports_no_simulator_and_nothing_from_fidelity():
    banned = ("fidelity", "mujoco", "mujoco_warp", "warp", "exudyn", "policies", "transfer")
    for path in (ROOT / "hydraulics").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            for n in names:
                assert n.split(".")[0] not in banned, f"{path.relative_to(ROOT)} imports {n}"
