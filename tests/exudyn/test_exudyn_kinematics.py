"""The compiled tree kinematics (``fwd_link_states``, ``fwd_joint_forces`` in fidelity/exudyn/_compiled/kinematics.c)
against Exudyn's own kinematics of the same ``ObjectKinematicTree``.

At random joint states (positions inside the spec's limits, random rates): every link's world rotation, origin,
origin velocity and angular velocity from the C against ``MarkerKinematicTreeRigid`` outputs; the C's Jᵀ·(F, T) of
random wrenches on every link against three Exudyn-side answers — the tree's own generalized forces of the same
wrenches (``linkForces``/``linkTorques``, read from the object's ODE2 left-hand side, with the convention Exudyn
1.13.6 applies them in, measured here), the marker Jacobians (``ComputeItem``: the generalized forces a
``LoadForceVector``/``LoadTorqueVector`` on the marker applies) and the power balance Σ F·v + T·ω = τ·q̇ with
Exudyn's link velocities — and that ``jointForceVector`` (where the hot path puts τ) applies exactly τ. All at 1e-9
relative.
"""

from __future__ import annotations

import ctypes

import exudyn as exu
import exudyn.itemInterface as eii
import numpy as np
import pytest

from fidelity.exudyn._compiled import build
from fidelity.exudyn._compiled.coupling import make_compiled_coupling
from fidelity.exudyn.model import ExudynForwarderModel
from fidelity.spec import DEFAULT_SPEC

SPEC = DEFAULT_SPEC
N_STATES = 60
RTOL = 1e-9
LOG_POSE = np.array([4.0, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0])

pytestmark = pytest.mark.skipif(build.load() is None, reason="no C compiler: the compiled path is not built")


def _rel(a, b, floor: float = 1.0) -> float:
    """max |a − b| / max(max |b|, floor)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max() / max(float(np.abs(b).max()), floor))


class Tree:
    """One Exudyn model with an origin marker on every link, and the compiled tree of the same frames."""

    def __init__(self) -> None:
        self.m = m = ExudynForwarderModel(SPEC)
        self.n = len(m.frames)
        self.markers = [m.mbs.AddMarker(eii.MarkerKinematicTreeRigid(objectNumber=m.oKT, linkNumber=k,
                                                                     localPosition=[0.0, 0.0, 0.0]))
                        for k in range(self.n)]
        m.mbs.Assemble()
        self.cp = make_compiled_coupling(m, SPEC.log.damping)
        self.lib = build.load()
        joints = [SPEC.joint(f.joint) for f in m.frames]
        self.lower = np.array([j.lower for j in joints])
        self.upper = np.array([j.upper for j in joints])

    def random_state(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        q = rng.uniform(self.lower, self.upper)
        qd = rng.normal(0.0, 0.8, self.n)
        self.m.set_state(q, qd, LOG_POSE)
        return q, qd

    def c_link_states(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        q, qd = np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(qd, dtype=float)
        out = np.zeros((self.n, 18))
        self.lib.fwd_link_states(ctypes.byref(self.cp.tree), q.ctypes.data, qd.ctypes.data, out.ctypes.data)
        return out

    def c_joint_forces(self, link_states: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        links = np.arange(self.n, dtype=np.int32)
        wrench = np.ascontiguousarray(wrench, dtype=float)
        tau = np.zeros(self.n)
        self.lib.fwd_joint_forces(ctypes.byref(self.cp.tree), link_states.ctypes.data, self.n, links.ctypes.data,
                                  wrench.ctypes.data, tau.ctypes.data)
        return tau

    def exudyn_link_states(self) -> np.ndarray:
        gm, ovt = self.m.mbs.GetMarkerOutput, exu.OutputVariableType
        return np.array([np.concatenate([np.asarray(gm(mk, ovt.RotationMatrix)).reshape(9), gm(mk, ovt.Position),
                                         gm(mk, ovt.Velocity), gm(mk, ovt.AngularVelocity)])
                         for mk in self.markers])

    def tree_lhs(self) -> np.ndarray:
        return np.asarray(self.m.mbs.ComputeItem(self.m.oKT, exu.ComputeItemType.ODE2LHS), dtype=float)

    def _applied(self, set_load, zero_load) -> np.ndarray:
        """Generalized force (spec convention) a load puts on the tree at the current state: minus the change of
        the tree's ODE2 left-hand side (``jointForceVector`` = τ gives exactly sign·τ, checked below)."""
        zero_load()
        base = self.tree_lhs()
        set_load()
        loaded = self.tree_lhs()
        zero_load()
        return -self.m.sign * (loaded - base)

    def link_wrench_forces(self, forces: np.ndarray, torques: np.ndarray) -> np.ndarray:
        """What the tree's own ``linkForces``/``linkTorques`` (n, 3 each, world, as passed) apply."""
        mbs, okt = self.m.mbs, self.m.oKT

        def put(f, t):
            mbs.SetObjectParameter(okt, "linkForces", exu.Vector3DList(np.asarray(f, dtype=float).tolist()))
            mbs.SetObjectParameter(okt, "linkTorques", exu.Vector3DList(np.asarray(t, dtype=float).tolist()))

        zero = np.zeros((self.n, 3))
        return self._applied(lambda: put(forces, torques), lambda: put(zero, zero))

    def joint_force_vector_forces(self, tau: np.ndarray) -> np.ndarray:
        """What ``jointForceVector`` = sign·τ (τ spec convention: how the hot path applies its joint forces)
        applies."""
        mbs, okt = self.m.mbs, self.m.oKT
        return self._applied(lambda: mbs.SetObjectParameter(okt, "jointForceVector", (self.m.sign * tau).tolist()),
                             lambda: mbs.SetObjectParameter(okt, "jointForceVector", [0.0] * self.n))


@pytest.fixture(scope="module")
def tree() -> Tree:
    return Tree()


def _random_wrench(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 6): world force at each link origin (N) and torque (N m), contact-sized."""
    return np.concatenate([rng.normal(0.0, 3e3, (n, 3)), rng.normal(0.0, 3e2, (n, 3))], axis=1)


def test_compiled_link_states_match_exudyn_markers_on_every_link(tree):
    rng = np.random.default_rng(11)
    worst = np.zeros(4)
    for _ in range(N_STATES):
        q, qd = tree.random_state(rng)
        sd = tree.m.mbs.systemData
        np.testing.assert_allclose(tree.m.crane_q(), q, rtol=0, atol=1e-15)  # the state Exudyn holds is q
        c = tree.c_link_states(tree.m.crane_q(), tree.m.crane_qd())
        e = tree.exudyn_link_states()
        assert np.isfinite(np.asarray(sd.GetODE2Coordinates_t())).all()
        for j, sl in enumerate((slice(0, 9), slice(9, 12), slice(12, 15), slice(15, 18))):
            worst[j] = max(worst[j], _rel(c[:, sl], e[:, sl]))
        # the rates matter: a link far out on the crane moves at m/s
        assert np.abs(e[:, 12:15]).max() > 0.5
    assert worst.max() < RTOL, f"rotation/origin/velocity/angular velocity worst relative errors {worst}"


def test_exudyn_link_wrenches_act_reversed_about_the_world_origin(tree):
    """The convention the comparison below relies on, measured: in Exudyn 1.13.6 the tree's ``linkForces`` /
    ``linkTorques`` (documented as world vectors acting at the link's joint frame origin) act as the opposite
    wrench, taken about the world origin. So (F at the link origin o, T) is passed as (−F, −(T + o×F)).

    A torque about +z on the pillar drives the slew negative; a vertical force at the boom's origin, which lies on
    the luffing axis (j2), has no luffing moment there but gets one about the world origin."""
    rng = np.random.default_rng(3)
    q, qd = tree.random_state(rng)
    ls = tree.c_link_states(q, qd)
    zero = np.zeros((tree.n, 3))
    torque = zero.copy()
    torque[0] = [0.0, 0.0, 1.0e3]
    slew = tree.link_wrench_forces(zero, torque)
    assert slew[0] == pytest.approx(-1.0e3, rel=RTOL) and np.abs(slew[1:]).max() < 1e-9
    force = zero.copy()
    force[1] = [0.0, 0.0, 1.0e3]
    got = tree.link_wrench_forces(force, zero)
    at_origin = tree.c_joint_forces(ls, np.concatenate([force, zero], axis=1))
    # the same force through the world origin = the force at the link origin o plus the couple (0 − o) × F
    about_world = tree.c_joint_forces(ls, np.concatenate([force, -np.cross(ls[:, 9:12], force)], axis=1))
    assert abs(at_origin[1]) < 1e-9 * 1e3 and abs(about_world[1]) > 1.0
    assert _rel(got, -about_world) < RTOL, "Exudyn's linkForces convention changed: revisit the (−F, −(T + o×F))"


def test_compiled_joint_forces_match_exudyn_generalized_forces(tree):
    rng = np.random.default_rng(12)
    m = tree.m
    worst = {"tree link wrenches": 0.0, "marker Jacobians": 0.0, "joint force vector": 0.0, "power": 0.0}
    for _ in range(N_STATES):
        q, qd = tree.random_state(rng)
        ls = tree.c_link_states(q, qd)
        wrench = _random_wrench(rng, tree.n)
        tau = tree.c_joint_forces(ls, wrench)  # spec convention
        f, t = wrench[:, :3], wrench[:, 3:]
        # the tree's own equations with the same wrenches (the convention tested above)
        worst["tree link wrenches"] = max(worst["tree link wrenches"],
                                          _rel(tree.link_wrench_forces(-f, -(t + np.cross(ls[:, 9:12], f))), tau))
        # the hot path's way: jointForceVector = sign·tau applies exactly tau
        worst["joint force vector"] = max(worst["joint force vector"], _rel(tree.joint_force_vector_forces(tau), tau))
        # marker loads: J_pos^T F + J_rot^T T from Exudyn's marker Jacobians (tree coordinates, Exudyn sign)
        g = np.zeros(tree.n)
        for mk, fk, tk in zip(tree.markers, f, t):
            g += np.asarray(m.mbs.ComputeItem(mk, exu.ComputeItemType.PositionJacobian)).T @ fk
            g += np.asarray(m.mbs.ComputeItem(mk, exu.ComputeItemType.RotationJacobian)).T @ tk
        worst["marker Jacobians"] = max(worst["marker Jacobians"], _rel(m.sign * g, tau))
        # power of the wrenches with Exudyn's link velocities = tau . qd
        e = tree.exudyn_link_states()
        power = float(np.sum(f * e[:, 12:15]) + np.sum(t * e[:, 15:18]))
        worst["power"] = max(worst["power"], abs(power - tau @ qd) / max(abs(power), float(np.abs(tau).max())))
    assert max(worst.values()) < RTOL, f"worst relative errors {worst}"


def test_marker_jacobians_are_in_tree_coordinates(tree):
    """The comparison above maps the marker Jacobians' columns to joints one to one: the tree's ODE2 coordinates
    are the first nine of the system, in link order."""
    assert list(tree.m.ltg_kt) == list(range(tree.n))
    rng = np.random.default_rng(4)
    tree.random_state(rng)
    for mk in tree.markers:
        assert np.asarray(tree.m.mbs.ComputeItem(mk, exu.ComputeItemType.PositionJacobian)).shape == (3, tree.n)
