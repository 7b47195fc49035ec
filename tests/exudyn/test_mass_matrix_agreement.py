"""The joint-space mass matrix of the crane is the same in both simulators: MuJoCo's (``mj_fullM`` of the generated
MJCF) and Exudyn's (the system mass matrix of the kinematic tree plus its armature), 9×9 in the spec convention,
at poses across and at the ends of the joint ranges. Joint armature is each joint's own diagonal entry only
(kg·m² for the revolute joints, kg for the prismatic j4)."""

from __future__ import annotations

from dataclasses import replace

import exudyn as exu
import mujoco
import numpy as np
import pytest

from fidelity import names
from fidelity.exudyn.model import ContactConfig, ExudynForwarderModel, ExudynModelConfig
from fidelity.lowfi import mjcf
from fidelity.spec import DEFAULT_SPEC, JOINT_NAMES, ForwarderSpec

SPEC = DEFAULT_SPEC
LOWER = np.array([SPEC.joint(n).lower for n in JOINT_NAMES])
UPPER = np.array([SPEC.joint(n).upper for n in JOINT_NAMES])
J = {n: i for i, n in enumerate(JOINT_NAMES)}
LOG_FAR = np.array([30.0, -30.0, 0.5, 1.0, 0.0, 0.0, 0.0])  # log pose, far from the crane (no contact)

#: poses (spec convention): the zero pose, all joints at their lower / upper limits, the two extremes mixed
#: (slewed, boom down / jib up, telescope out, hook swung, jaws apart) and three random poses inside the ranges
_RNG = np.random.default_rng(7)
POSES = {
    "zero": np.zeros(9),
    "lower": LOWER.copy(),
    "upper": UPPER.copy(),
    "mixed_a": np.where(np.arange(9) % 2 == 0, UPPER, LOWER),
    "mixed_b": np.where(np.arange(9) % 2 == 0, LOWER, UPPER),
    **{f"random_{k}": LOWER + (UPPER - LOWER) * _RNG.random(9) for k in range(3)},
}

#: MJCF numbers are written with 6 significant digits (:func:`fidelity.lowfi.mjcf._fmt`): masses, COMs, inertias
#: and frame quaternions are rounded at ≤ 5e-7 relative, which bounds the agreement at a few 1e-7 of the largest
#: entry (with 17 digits it is at float level: the last test)
REL_TOL = 1e-6


def _without_armature(spec: ForwarderSpec) -> ForwarderSpec:
    return replace(spec, joints=tuple(replace(j, armature=0.0) for j in spec.joints))


def _mujoco_model(spec: ForwarderSpec):
    m = mjcf.build_model(spec)
    dof = np.array([m.jnt_dofadr[m.joint(n).id] for n in JOINT_NAMES])
    log_dof = int(m.jnt_dofadr[m.joint(names.LOG_BODY).id]) if _has_joint(m, names.LOG_BODY) else None
    return m, mujoco.MjData(m), dof, log_dof


def _has_joint(m, name: str) -> bool:
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0


def _mujoco_full(m, d, q: np.ndarray, dof: np.ndarray) -> np.ndarray:
    """Full nv×nv mass matrix of MuJoCo at crane pose q (the log where the model puts it)."""
    d.qpos[:] = m.qpos0
    d.qpos[[m.jnt_qposadr[m.joint(n).id] for n in JOINT_NAMES]] = q
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    return full


def _exudyn_full(model: ExudynForwarderModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(crane 9×9 block in the spec convention, full system ODE2 mass matrix) of Exudyn at crane pose q."""
    model.set_state(q, np.zeros(9), LOG_FAR)
    solver = exu.MainSolverImplicitSecondOrder()
    solver.InitializeSolver(model.mbs, model.ss)
    solver.ComputeMassMatrix(model.mbs)
    full = np.array(solver.GetSystemMassMatrix())
    kt, s = model.ltg_kt, np.diag(model.sign)
    return s @ full[np.ix_(kt, kt)] @ s, full


@pytest.fixture(scope="module")
def sims():
    cfg = ExudynModelConfig(contact=ContactConfig(enabled=False))
    return {"exudyn": ExudynForwarderModel(SPEC, cfg),
            "exudyn_bare": ExudynForwarderModel(_without_armature(SPEC), cfg),
            "mujoco": _mujoco_model(SPEC), "mujoco_bare": _mujoco_model(_without_armature(SPEC))}


def test_mujoco_model_has_the_crane_and_the_log_only():
    m, _, dof, log_dof = _mujoco_model(SPEC)
    assert sorted(dof.tolist()) == list(range(9))
    assert log_dof is not None and m.nv == 9 + 6


@pytest.mark.parametrize("pose", list(POSES))
def test_crane_mass_matrices_agree(sims, pose):
    q = POSES[pose]
    m, d, dof, log_dof = sims["mujoco"]
    full_mj = _mujoco_full(m, d, q, dof)
    mj = full_mj[np.ix_(dof, dof)]
    ex, full_ex = _exudyn_full(sims["exudyn"], q)
    scale = np.abs(mj).max()
    np.testing.assert_allclose(ex, ex.T, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(ex, mj, rtol=0, atol=REL_TOL * scale)
    # the log is a free body: no inertial coupling to the crane in either simulator
    assert np.abs(full_mj[np.ix_(dof, np.arange(log_dof, log_dof + 6))]).max() == 0.0
    log = sims["exudyn"].ode2_log + np.arange(7)
    assert np.abs(full_ex[np.ix_(sims["exudyn"].ltg_kt, log)]).max() == 0.0
    # the terms a link-inertia armature (I·a·aᵀ on the link moved by the joint) gets wrong, one by one
    for a, b in (("j4", "j4"), ("j3", "j3"), ("j2", "j3"), ("j2", "j2"), ("j1", "j1")):
        assert ex[J[a], J[b]] == pytest.approx(mj[J[a], J[b]], rel=REL_TOL, abs=REL_TOL * scale), (a, b)
    for hook in ("j5", "j6"):
        for tool in ("j7", "j8", "j9"):
            assert ex[J[hook], J[tool]] == pytest.approx(mj[J[hook], J[tool]], abs=REL_TOL * scale), (hook, tool)
    # the rotator's coupling to the jaws (the tool joints among themselves)
    np.testing.assert_allclose(ex[J["j7"], [J["j8"], J["j9"]]], mj[J["j7"], [J["j8"], J["j9"]]],
                               atol=REL_TOL * scale)


@pytest.mark.parametrize("pose", ["zero", "upper", "mixed_a"])
def test_armature_is_each_joints_own_diagonal_entry(sims, pose):
    """Both simulators: M(spec) − M(spec without armature) = diag(armature) exactly (float level), with the
    prismatic j4's 200 kg on its diagonal and nothing off the diagonal."""
    q = POSES[pose]
    armature = np.array([SPEC.joint(n).armature for n in JOINT_NAMES])
    assert armature[J["j4"]] == 200.0 and SPEC.joint("j4").kind == "slide"
    ex = _exudyn_full(sims["exudyn"], q)[0] - _exudyn_full(sims["exudyn_bare"], q)[0]
    mj_models = []
    for key in ("mujoco", "mujoco_bare"):
        m, d, dof, _ = sims[key]
        mj_models.append(_mujoco_full(m, d, q, dof)[np.ix_(dof, dof)])
    mj = mj_models[0] - mj_models[1]
    np.testing.assert_allclose(ex, np.diag(armature), rtol=0, atol=1e-9)
    np.testing.assert_allclose(mj, np.diag(armature), rtol=0, atol=1e-9)


def test_mass_matrices_agree_at_float_level_with_a_full_precision_mjcf(sims, monkeypatch):
    """Written with 17 significant digits, the MJCF's mass matrix is Exudyn's to rounding error: what is left at
    :data:`REL_TOL` is the MJCF's 6-digit number format, not a difference of the models."""
    fmt = mjcf._fmt

    def fmt17(v):
        return " ".join(fmt17(x) for x in v) if isinstance(v, (list, tuple, np.ndarray)) else f"{float(v):.17g}"

    monkeypatch.setattr(mjcf, "_fmt", fmt17)
    m, d, dof, _ = _mujoco_model(SPEC)
    monkeypatch.setattr(mjcf, "_fmt", fmt)
    for q in POSES.values():
        mj = _mujoco_full(m, d, q, dof)[np.ix_(dof, dof)]
        ex = _exudyn_full(sims["exudyn"], q)[0]
        np.testing.assert_allclose(ex, mj, rtol=0, atol=1e-12 * np.abs(mj).max())
