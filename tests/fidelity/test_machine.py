"""Machine files: the shipped paper forwarder builds exactly the Python defaults (spec, MJCF, Exudyn model, sized
circuit), the content hash ignores layout, and every bad file is refused with one line naming table and key."""

from __future__ import annotations

import math
import pathlib
import re

import mujoco
import numpy as np
import pytest

from fidelity.crane_drives import crane_sizing, crane_sizing_table
from fidelity.exudyn.model import ContactConfig, ExudynForwarderModel, ExudynModelConfig
from fidelity.kinematics import forward_kinematics, gravity_torques, joint_frames
from fidelity.lowfi import mjcf
from fidelity.lowfi.mjcf import build_mjcf
from fidelity.machine import PAPER_MACHINE_FILE, MachineError, holding_problems, load_machine
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD, ForwarderSpec
from fidelity.task import ResetConfig
from infra import cli

PAPER = load_machine()
TEXT = PAPER_MACHINE_FILE.read_text()


def _hanging(q: np.ndarray) -> np.ndarray:
    q = q.copy()
    q[4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2])
    return q


def _edited(tmp_path: pathlib.Path, old: str, new: str, count: int = 1) -> pathlib.Path:
    """The paper file with ``old`` replaced by ``new`` (``old`` must occur; the first ``count`` occurrences)."""
    assert old in TEXT, old
    path = tmp_path / "machine.toml"
    path.write_text(TEXT.replace(old, new, count))
    return path


def _refusal(path: pathlib.Path) -> str:
    with pytest.raises(MachineError) as info:
        load_machine(path)
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"machine file {path}: ")
    return text.removeprefix(f"machine file {path}: ")


# ------------------------------------------------------------------------------------------- the paper forwarder
def test_paper_file_is_the_default_and_builds_the_python_spec():
    assert PAPER_MACHINE_FILE == PAPER_MACHINE_FILE and PAPER_MACHINE_FILE.is_file()
    assert PAPER.name == "paper-forwarder"
    assert PAPER.spec == ForwarderSpec() == DEFAULT_SPEC
    assert PAPER.log_distribution == ResetConfig()
    assert re.fullmatch(r"[0-9a-f]{64}", PAPER.sha256)
    assert PAPER.record() == {"name": "paper-forwarder", "sha256": PAPER.sha256, "file": str(PAPER_MACHINE_FILE)}


def test_paper_file_generates_the_same_mjcf():
    for options in (mjcf.SimOptions(), mjcf.SimOptions(rough_cubes=4)):
        assert build_mjcf(PAPER.spec, options) == build_mjcf(DEFAULT_SPEC, options)
    assert build_mjcf(PAPER.spec, servos=False) == build_mjcf(DEFAULT_SPEC, servos=False)


def test_paper_file_gives_the_same_sized_circuit():
    ours, theirs = crane_sizing(PAPER.spec), crane_sizing(DEFAULT_SPEC)
    assert list(ours) == list(theirs)
    for name in ours:
        assert ours[name].requirement == theirs[name].requirement
        assert ours[name].row == theirs[name].row
        assert ours[name].config == theirs[name].config
    assert crane_sizing_table(PAPER.spec) == crane_sizing_table(DEFAULT_SPEC)


def test_paper_file_builds_the_same_exudyn_model():
    cfg = ExudynModelConfig(contact=ContactConfig(enabled=False))
    a, b = ExudynForwarderModel(PAPER.spec, cfg), ExudynForwarderModel(DEFAULT_SPEC, cfg)
    assert a.mbs.systemData.NumberOfObjects() == b.mbs.systemData.NumberOfObjects()
    assert a.mbs.systemData.NumberOfNodes() == b.mbs.systemData.NumberOfNodes()
    for k in range(a.mbs.systemData.NumberOfObjects()):
        assert str(a.mbs.GetObject(k)) == str(b.mbs.GetObject(k))
    q = _hanging(np.array([0.3, 0.2, -0.1, 0.7, 0.0, 0.0, 0.5, 0.1, 0.1]))
    assert np.array_equal(a.gravity_torques(q), b.gravity_torques(q))


def test_content_hash_ignores_comments_and_order_but_not_values(tmp_path):
    stripped = "\n".join(line.split("#", 1)[0].rstrip() for line in TEXT.splitlines() if not line.startswith("#"))
    stripped = stripped.replace("grasp_depth_m = 0.20\n", "")
    stripped = stripped.replace("[geometry]\n", "[geometry]\ngrasp_depth_m = 0.2\n")  # moved and respelled
    (tmp_path / "a.toml").write_text(stripped)
    same = load_machine(tmp_path / "a.toml")
    assert same.sha256 == PAPER.sha256 and same.spec == PAPER.spec
    changed = load_machine(_edited(tmp_path, "mass_kg = 171.0", "mass_kg = 172.0"))
    assert changed.sha256 != PAPER.sha256 and changed.spec.link("boom").mass_kg == 172.0


def test_a_link_inertia_replaces_the_box_inertia(tmp_path):
    m = load_machine(_edited(tmp_path, "box_center_m = [1.62, 0.0, 0.0]",
                             "box_center_m = [1.62, 0.0, 0.0]\nprincipal_inertia_kgm2 = [3.0, 190.0, 190.0]"))
    assert m.spec.link("boom").inertia_kgm2 == (3.0, 190.0, 190.0)
    assert DEFAULT_SPEC.link("boom").inertia_kgm2 != (3.0, 190.0, 190.0)
    assert 'diaginertia="3 190 190"' in build_mjcf(m.spec)


# ------------------------------------------------------------------------------------------- gravity loads
def test_held_log_loads_each_joint_by_its_weight_times_its_lever():
    """A point payload adds m·g·(horizontal lever of the tool point about the joint axis) to the lift and tilt
    joints and m·g·sin(jib pitch) along the telescope, and nothing to the slew on level ground."""
    s, frames = DEFAULT_SPEC, joint_frames(DEFAULT_SPEC)
    q = _hanging(np.array([0.4, 0.3, -0.2, 0.8, 0.0, 0.0, 0.0, 0.0, 0.0]))
    g, m = (0.0, 0.0, -9.81), 250.0
    extra = gravity_torques(s, frames, q, g, payload_kg=m) - gravity_torques(s, frames, q, g)
    fk = forward_kinematics(frames, q)
    r, p = fk[6]
    tcp = p + r @ np.array([0.0, 0.0, -(s.geometry.jaw_pivot_drop_m + s.geometry.grasp_depth_m)])
    radial = np.array([math.cos(q[0]), math.sin(q[0]), 0.0])
    for joint in (1, 2):  # axis (0, -1, 0) in the crane plane: load up = + torque when the tool is outboard
        lever = (tcp - fk[joint][1]) @ radial
        assert extra[joint] == pytest.approx(-m * 9.81 * lever, rel=1e-12)
    pitch = BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2]
    assert extra[3] == pytest.approx(-m * 9.81 * math.sin(pitch), rel=1e-12)
    assert extra[0] == pytest.approx(0.0, abs=1e-9)


def test_paper_tilt_cylinder_cannot_hold_a_log_at_the_far_jib_down_corner():
    """Measured, not wished: at 24 MPa the sized Ø63/40 tilt cylinder pulls 44.3 kN, the jib with a 248 kg log at
    j2 40°, j3 −30°, j4 1.5 m needs 49.5 kN; its own weight alone needs 24.6 kN."""
    assert holding_problems(DEFAULT_SPEC) == []
    (problem,) = holding_problems(DEFAULT_SPEC, DEFAULT_SPEC.log.mass_kg)
    assert problem.startswith("drive jib_tilt cannot hold the crane with 248 kg in the grapple: it needs 49.5 kN "
                              "pulling at j2 40°, j3 -30°, j4 1.50 m")
    assert "Ø63/40 mm gives 44.3 kN at 24 MPa" in problem


# ------------------------------------------------------------------------------------------- refusals
@pytest.mark.parametrize("old, new, message", [
    ("[contact]", "[paint]\ncolour = 1\n\n[contact]", "unknown table [paint] (known: machine, geometry, joints"),
    ("box_center_m = [1.62, 0.0, 0.0]", "box_center_m = [1.62, 0.0, 0.0]\ncolour = \"red\"",
     "[links.boom]: unknown key 'colour' (known: mass_kg, box_half_m, box_center_m, principal_inertia_kgm2)"),
    ("lower_deg = -30", "lower_m = -30", "[joints.j2]: unknown key 'lower_m' (known: kind, active, lower_deg, "
     "upper_deg, damping_nms_rad, armature_kgm2, speed_deg_s, kp_nm_rad, kv_nms_rad, force_limit_nm)"),
    ("[links.jib]", "[links.crane_cab]\nmass_kg = 1.0\n\n[links.jib]", "[links]: unknown entry 'crane_cab' (known: "
     "base, pillar, boom, jib"),
    ("slew_height_m = 1.87\n", "", "[geometry]: missing key 'slew_height_m'"),
    ("mass_kg = 171.0", "mass_kg = -171.0", "[links.boom] mass_kg must be positive, got -171.0"),
    ("mass_kg = 171.0", "mass_kg = \"heavy\"", "[links.boom] mass_kg must be a finite number, got 'heavy'"),
    ("box_center_m = [1.62, 0.0, 0.0]", "box_center_m = [1.62, 0.0, 0.0]\nprincipal_inertia_kgm2 = [3.0, -1.0, 190.0]",
     "[links.boom] principal_inertia_kgm2 must be positive, got [3.0, -1.0, 190.0]"),
    ("box_center_m = [1.62, 0.0, 0.0]", "box_center_m = [1.62, 0.0, 0.0]\nprincipal_inertia_kgm2 = [3.0, 10.0, 190.0]",
     "[links.boom] principal_inertia_kgm2 [3.0, 10.0, 190.0] violates the triangle inequality"),
    ("armature_kgm2 = 2000.0", "armature_kgm2 = -5.0", "[joints.j1] armature_kgm2 must not be negative, got -5.0"),
    ("upper_deg = 70", "upper_deg = -80", "[joints.j1] lower_deg -70 must be below upper_deg -80"),
    ("damping_nms_rad = 400.0\n", "damping_nms_rad = 400.0\nspeed_deg_s = 10\n",
     "[joints.j5]: unknown key 'speed_deg_s' (known: kind, active, lower_deg, upper_deg, damping_nms_rad, "
     "armature_kgm2)"),
    ("load_n = 6.0e3", "load_nm = 6.0e3", "[drives.telescope] load_nm given, a direct cylinder's load is a force: "
     "use load_n"),
    ("kind = \"motor\"\nload_nm = 12.0e3", "kind = \"cylinder\"\nload_nm = 12.0e3",
     "[drives.slew] kind must be 'motor' (the slew function), got 'cylinder'"),
    ("relief_pressure_pa = 26.0e6", "relief_pressure_pa = 20.0e6", "[hydraulic_supply]: relief_pressure_pa "),
    ("stroke_m = 0.68", "stroke_m = 0.5", "drive boom_lift: stroke 0.5 m is shorter than the mount's length change "
     "0.6518 m over the range of j2"),
    ("stroke_m = 0.40", "stroke_m = 0.30", "drive jib_tilt: stroke 0.3 m is shorter than the mount's length change"),
    ("stroke_m = 0.3141592653589793", "stroke_m = 0.2", "drive grapple: stroke 0.2 m is shorter than the linkage's "
     "travel 0.314159 m"),
    ("x_min_m = 0.9\nx_max_m = 5.3", "x_min_m = 6.9\nx_max_m = 11.3",
     "bunk target (x 9.1 m, z 1.25 m) is outside the crane's reach"),
    ("along_m = [1.5, 4.0]", "along_m = [1.5, 7.0]",
     "log start (x 4.25 m, y ±4 m, 5.84 m from the slew axis) is outside the crane's reach (and 5 more)"),
    ("lateral_m = [4.0, 4.0]", "lateral_m = [4.0, 6.0]",
     "log start (x 1.5 m, y ±5 m) lies at bearing ±73.3°, outside the slew range"),
    ("load_nm = 45.0e3", "load_nm = 4.0e3", "drive boom_lift cannot hold the crane's own weight: it needs "),
    ("length_m = 4.0", "length_m = 4.5", "log of 4.5 m does not fit in the bunk of 4.40 m"),
    ('joint = "j2"\nbase_body = "pillar"', 'joint = "j3"\nbase_body = "pillar"',
     "[cylinders.lift] joint must be 'j2' (the crane's layout is fixed), got 'j3'"),
    ('joints = ["j2"]', 'joints = ["j2", "j3"]',
     "[drives.boom_lift] joints must be ['j2'] (the crane's layout is fixed), got ['j2', 'j3']"),
    ('rod_body = "boom"', 'rod_body = "jib"', "[cylinders.lift] rod_body must be 'boom'"),
])
def test_a_bad_machine_file_is_refused_with_one_line(tmp_path, old, new, message):
    assert message in _refusal(_edited(tmp_path, old, new))


def test_unreadable_machine_files_are_refused(tmp_path):
    with pytest.raises(MachineError, match="does not exist"):
        load_machine(tmp_path / "none.toml")
    (tmp_path / "bad.toml").write_text("[machine\nname = 1")
    with pytest.raises(MachineError, match=r"bad.toml is not valid TOML \("):
        load_machine(tmp_path / "bad.toml")


def test_mjcf_command_takes_a_machine_file(tmp_path, capsys):
    heavier = _edited(tmp_path, "mass_kg = 171.0", "mass_kg = 190.5")
    mjcf.main(["--out", str(tmp_path / "a.xml"), "--machine", str(heavier)])
    assert 'mass="190.5"' in (tmp_path / "a.xml").read_text()
    assert "machine paper-forwarder" in capsys.readouterr().out
    bad = _edited(tmp_path, "mass_kg = 171.0", "mass_kg = -1.0")
    with pytest.raises(SystemExit) as info:
        mjcf.main(["--out", str(tmp_path / "b.xml"), "--machine", str(bad)])
    assert info.value.code == cli.USAGE_EXIT_CODE and not (tmp_path / "b.xml").exists()
    err = capsys.readouterr().err.strip()
    assert err == f"error: machine file {bad}: [links.boom] mass_kg must be positive, got -1.0"
    with pytest.raises(SystemExit):
        mjcf.main(["--out", str(tmp_path / "c.xml"), "--machine", str(tmp_path / "missing.toml")])
    assert "argument --machine: machine file" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------- the large forwarder
LARGE_FILE = PAPER_MACHINE_FILE.with_name("large_forwarder.toml")


def test_large_forwarder_is_another_machine_that_builds_everywhere():
    large = load_machine(LARGE_FILE)
    s = large.spec
    assert large.name == "large-forwarder" and large.sha256 != PAPER.sha256
    assert s.max_reach_m == pytest.approx(9.95) and DEFAULT_SPEC.max_reach_m == pytest.approx(6.42)
    assert s.log.mass_kg == pytest.approx(354.19, abs=0.01) and s.bunk.inner_half_width_m == 1.40
    model = mujoco.MjModel.from_xml_string(build_mjcf(s))
    boom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "boom")
    assert model.body_mass[boom] == pytest.approx(420.0)
    sized = crane_sizing(s)
    assert (sized["boom_lift"].row.bore_m, sized["boom_lift"].row.rod_m) == (0.11, 0.07)
    assert (sized["jib_tilt"].row.bore_m, sized["jib_tilt"].row.rod_m) == (0.1, 0.063)
    assert holding_problems(s) == [] and holding_problems(s, s.log.mass_kg) == []
    cfg = ExudynModelConfig(contact=ContactConfig(enabled=False))
    q = _hanging(np.array([0.3, 0.2, -0.1, 0.7, 0.0, 0.0, 0.5, 0.1, 0.1]))
    ours = ExudynForwarderModel(s, cfg).gravity_torques(q)
    assert abs(ours[1]) > 2 * abs(ExudynForwarderModel(DEFAULT_SPEC, cfg).gravity_torques(q)[1])


def test_paper_tilt_mounts_on_the_large_crane_pass_through_dead_centre(tmp_path):
    """The first design of the large crane (the paper's tilt pivots with its wider j3 range) is refused."""
    text = LARGE_FILE.read_text()
    old = "base_point_m = [3.10, 0.0, 0.65]\nrod_body = \"jib\"\nrod_point_m = [-0.50, 0.0, 0.10]\ndead_length_m = 1.22"
    assert old in text
    path = tmp_path / "large.toml"
    path.write_text(text.replace(old, "base_point_m = [2.20, 0.0, 0.35]\nrod_body = \"jib\"\n"
                                      "rod_point_m = [-0.25, 0.0, 0.30]\ndead_length_m = 1.18"))
    assert _refusal(path).startswith("drive jib_tilt cannot hold the crane's own weight: it needs ")


def test_a_machine_file_may_name_its_fmu_mapping(tmp_path):
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "boom.toml").write_text("# an FMU mapping (read by the FMU back-end, not here)\n")
    m = load_machine(_edited(tmp_path, "[contact]", "[fmu]\nmapping = \"maps/boom.toml\"\n\n[contact]"))
    assert m.fmu_mapping == tmp_path / "maps" / "boom.toml" and PAPER.fmu_mapping is None
    assert m.spec == PAPER.spec and m.sha256 != PAPER.sha256
    missing = _edited(tmp_path, "[contact]", "[fmu]\nmapping = \"maps/none.toml\"\n\n[contact]")
    assert _refusal(missing) == f"[fmu] mapping 'maps/none.toml': {tmp_path / 'maps' / 'none.toml'} does not exist"


def test_sizing_overrides_take_the_machines_own_cylinder_motor_and_valve(tmp_path):
    path = _edited(tmp_path, "stroke_m = 0.68\n", "stroke_m = 0.68\nbore_m = 0.125\n")
    path.write_text(path.read_text().replace("stroke_m = 0.40\n", "stroke_m = 0.40\nrated_flow_l_min = 30.0\n")
                    .replace('kind = "motor"\nload_nm = 12.0e3', 'kind = "motor"\nload_nm = 12.0e3\n'
                             'displacement_cm3_rev = 500'))
    m = load_machine(path)
    rows = {n: s.row for n, s in crane_sizing(m.spec).items()}
    paper = {n: s.row for n, s in crane_sizing(DEFAULT_SPEC).items()}
    lift = rows["boom_lift"]
    assert (lift.bore_m, lift.rod_m) == (0.125, 0.08) and paper["boom_lift"].bore_m == 0.08
    area = math.pi / 4 * 0.125**2
    assert lift.static_pressure_pa == pytest.approx((90e3 + 1e5 * (area - math.pi / 4 * 0.08**2)) / area)
    assert lift.rated_flow_m3_s == pytest.approx(area * 0.5 * 20 * math.pi / 180)  # the joint speed at 0.5 m
    tilt = rows["jib_tilt"]
    assert tilt.rated_flow_m3_s == pytest.approx(30.0 / 60000) and tilt.bore_m == paper["jib_tilt"].bore_m
    assert tilt.actuator_speed == pytest.approx(30.0 / 60000 / (math.pi / 4 * tilt.bore_m**2))
    assert rows["slew"].displacement_cm3_rev == 500 and paper["slew"].displacement_cm3_rev == 400
    for name in ("telescope", "rotator", "grapple"):
        assert rows[name] == paper[name]


@pytest.mark.parametrize("old, new, message", [
    ("stroke_m = 0.68\n", "stroke_m = 0.68\nbore_m = 0.063\n",
     "boom_lift: the given bore 63 mm needs 28.9 MPa for 90 kN, above the 19.2 MPa allowed"),
    ("stroke_m = 0.68\n", "stroke_m = 0.68\nrod_m = 0.05\n", "[drives.boom_lift] rod_m needs bore_m"),
    ("stroke_m = 0.68\n", "stroke_m = 0.68\nbore_m = 0.1\nrod_m = 0.12\n",
     "boom_lift: rod 0.12 m must be thinner than the bore 0.1 m"),
    ('kind = "motor"\nload_nm = 12.0e3', 'kind = "motor"\nload_nm = 12.0e3\nbore_m = 0.1',
     "[drives.slew] bore_m does not apply to a motor (its sizes: displacement_cm3_rev)"),
    ('kind = "motor"\nload_nm = 12.0e3', 'kind = "motor"\nload_nm = 12.0e3\ndisplacement_cm3_rev = 100',
     "slew: the given motor of 100 cm³/rev needs 68.4 MPa for 12 kN·m, above the 19.2 MPa allowed"),
])
def test_a_sizing_override_that_does_not_hold_the_load_is_refused(tmp_path, old, new, message):
    assert message in _refusal(_edited(tmp_path, old, new))
