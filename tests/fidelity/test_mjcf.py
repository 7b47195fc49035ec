"""The generated MJCF compiles and carries the spec's numbers."""

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

# after the importorskip: fidelity.lowfi.mjcf imports mujoco at module level, so the skip must come first
from fidelity.lowfi import mjcf  # noqa: E402
from fidelity.spec import DEFAULT_SPEC, hook_position_m  # noqa: E402


@pytest.fixture(scope="module")
def model():
    return mjcf.build_model()


def test_compiles_with_expected_sizes(model):
    assert model.nq == 9 + 7 and model.nv == 9 + 6 and model.nu == 7
    assert model.opt.timestep == pytest.approx(0.03)


def test_joint_ranges_and_masses_come_from_spec(model):
    for j in DEFAULT_SPEC.joints:
        assert np.allclose(model.jnt_range[model.joint(j.name).id], [j.lower, j.upper])
    for link in DEFAULT_SPEC.links:
        assert model.body_mass[model.body(link.name).id] == pytest.approx(link.mass_kg)
    assert model.body_mass[model.body("log").id] == pytest.approx(DEFAULT_SPEC.log.mass_kg, rel=1e-6)


def test_hook_forward_kinematics_matches_closed_form(model):
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    lo = np.array([j.lower for j in DEFAULT_SPEC.joints])
    hi = np.array([j.upper for j in DEFAULT_SPEC.joints])
    for _ in range(50):
        q = rng.uniform(lo, hi)
        data.qpos[:9] = q
        mujoco.mj_kinematics(model, data)
        assert np.allclose(data.xpos[model.body("hook").id], hook_position_m(DEFAULT_SPEC, q), atol=1e-6)


def test_position_servos_hold_loaded_crane_at_full_reach(model):
    """A held log (welded to the grapple as extra mass) at near-full reach: the servos sag < 1°."""
    data = mujoco.MjData(model)
    q = np.zeros(9)
    q[1], q[2], q[3] = 0.0, np.radians(40), 1.5  # boom 20° up, jib at -45° (its limit), telescope out: 5.95 m
    q[4] = -(mjcf.BOOM_ELEVATION_AT_ZERO_RAD + mjcf.JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2])
    m2 = mjcf.build_model()
    m2.body_mass[m2.body("grapple").id] += DEFAULT_SPEC.log.mass_kg  # a log in the grapple
    data = mujoco.MjData(m2)
    data.qpos[:9] = q
    data.ctrl[:] = q[[0, 1, 2, 3, 6, 7, 8]]
    for _ in range(200):
        mujoco.mj_step(m2, data)
    sag = np.abs(data.qpos[[1, 2]] - q[[1, 2]])
    assert np.all(sag < np.radians(1.0)), np.degrees(sag)
    assert abs(data.qpos[3] - q[3]) < 0.02


def test_cli_writes_model(tmp_path):
    out = tmp_path / "forwarder.xml"
    mjcf.main(["--out", str(out)])
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.nu == 7


def test_stakes_without_crane_contact_touch_the_log_only(model):
    """``crane_stake_contact=False`` changes the six stakes' collision bits and nothing else: a stake then pairs with
    the log (its contype 1 meets their conaffinity 1) and with no crane geom (the grapple's contype 2 meets
    conaffinity 1 nowhere, their contype 0 meets its conaffinity 1 nowhere)."""
    free = mjcf.build_model(options=mjcf.SimOptions(crane_stake_contact=False))
    stakes = [i for i in range(model.ngeom) if model.geom(i).name.startswith("stake")]
    assert len(stakes) == 6
    others = [i for i in range(model.ngeom) if i not in stakes]
    np.testing.assert_array_equal(free.geom_contype[others], model.geom_contype[others])
    np.testing.assert_array_equal(free.geom_conaffinity[others], model.geom_conaffinity[others])
    assert (model.geom_contype[stakes] == 1).all() and (model.geom_conaffinity[stakes] == 0).all()
    log = model.geom("log").id
    crane = [i for i in others if i != log and model.geom_conaffinity[i] > 0]  # the static scene has none
    assert crane

    def pairs(m, a, b):
        return bool((m.geom_contype[a] & m.geom_conaffinity[b]) or (m.geom_contype[b] & m.geom_conaffinity[a]))

    assert pairs(free, stakes[0], log) and pairs(model, stakes[0], log)
    assert any(pairs(model, stakes[0], g) for g in crane)
    assert not any(pairs(free, s, g) for s in stakes for g in crane)
