"""Penalty contact of the log (and the jaw tines) and of the grapple against the scene, once per coupling step: the
numpy reference here, its C twins in ``_compiled/contact.c`` (``fwd_contact``, ``fwd_obstacle``).

One job: given the world poses/velocities of the log and of the grapple/jaw links, return the contact forces and
torques on the log and on those links. The Exudyn model applies them as loads held over the next implicit step
(explicit co-simulation, like the hydraulics). Exudyn's own GeneralContact is not used: its discontinuous
(PostNewton) iteration failed when the jaws closed on the log (``docs/exudyn.md``).

Geometry (world frame, m)
-------------------------
* Log: a capsule of radius r whose axis segment lies along the log's local x; it is sampled by ``n`` axis points
  (spacing ≤ ``point_spacing_m``), each the centre of a sphere of radius r (exact towards a plane, scallop
  r − sqrt(r² − (s/2)²) ≈ 34 mm between two points at 0.2 m spacing against an edge narrower than s).
* Obstacles: oriented boxes — the ground (a 200 m × 200 m slab whose top is z = 0), chassis, bunk floor and
  stakes (static), the grapple body and the two boxes (arm, tip) of each jaw (moving with their tree links, the
  same boxes as ``fidelity.lowfi.mjcf._jaw``).
* Jaw tines vs ground/bunk floor: the 4 end corners of each jaw tip box are contact points (radius 0) against the
  ground and the bunk floor (MuJoCo collides the jaw boxes with the static geoms).

Force law per (point, box) pair with penetration δ = r − dist > 0, unit normal n (box → point), contact point
p_c (middle of the overlap) and relative velocity v_rel = v_point(p_c) − v_box(p_c):

* normal: f_n = max(k·δ − c·(v_rel·n), 0)  (compressive only; N);
* friction: elastic–plastic "stick spring" per pair (tangential displacement u, tangent plane of n):
  u ← P_t(u) + v_t·h, trial f_t = −k_t·u − c_t·v_t; if |f_t| > μ·f_n the pair slips: f_t is scaled to μ·f_n and
  u is reset to −f_t/k_t. A log at rest therefore sticks (no creep), as with Coulomb's law.
* the force +F acts on the log at p_c and −F on the box's link at p_c (none for static boxes).

Stability at the coupling step h (forces from the state at the start of the step, held over it): ω·h and
c·h/m_eff must stay well below 1. Log vs static boxes: a log lying on the ground (20 points, k = 2e5 N/m) has
δ_static = m·g/(20·k) ≈ 0.6 mm and ω·h = sqrt(20·k/250 kg)·h = 0.25 at h = 2 ms. Log vs jaws (stiffer, k = 1e6
N/m, c = 2e3 N·s/m, so that the slewing log stays within a few cm of the cage; jaw inertia about its pivot
≈ 22.5 kg·m² with the armature, ≈ 90 kg at the tine): ≈ 3 points per jaw box give ω·h = sqrt(3e6/90)·h = 0.37,
c·h/m = 0.13.

Everything is vectorized over (boxes × points).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass

import numpy as np

from fidelity.exudyn._compiled import build
from fidelity.spec import DEFAULT_SPEC, ForwarderSpec


class ContactModelError(ValueError):
    """A penalty-contact configuration or input that cannot be used."""


@dataclass(frozen=True)
class PenaltyContactConfig:
    """Penalty contact parameters (per contact point; SI units).

    stiffness_n_m / damping_n_s_m: normal spring and damper; tangential_stiffness_n_m / tangential_damping_n_s_m:
    the friction stick spring and its damper; point_spacing_m: max spacing of the log's axis points;
    jaw_margin_m: jaw-contact flag distance (the MuJoCo backends use 5 mm); near_distance_m: the grapple/jaw
    boxes are only tested when the log axis is within this distance of the grapple origin (cheap broad phase).
    """

    stiffness_n_m: float = 2.0e5
    damping_n_s_m: float = 1.0e3
    grapple_stiffness_n_m: float = 1.0e6  # log vs jaw/grapple boxes; jaw/grapple boxes vs floor, ground, stakes
    grapple_damping_n_s_m: float = 2.0e3
    tangential_stiffness_n_m: float = 1.0e5
    tangential_damping_n_s_m: float = 5.0e2
    point_spacing_m: float = 0.2
    jaw_margin_m: float = 0.005
    near_distance_m: float = 1.6
    obstacle_point_spacing_m: float = 0.1  # surface points of the grapple/jaw boxes
    obstacle_edge_spacing_m: float = 0.05  # edge points of the stakes (0.12 m wide)
    obstacle_slip_velocity_m_s: float = 0.01  # regularization of the obstacle pairs' Coulomb friction

    def __post_init__(self) -> None:
        if min(self.stiffness_n_m, self.grapple_stiffness_n_m, self.tangential_stiffness_n_m, self.point_spacing_m,
               self.near_distance_m, self.obstacle_point_spacing_m,
               self.obstacle_edge_spacing_m, self.obstacle_slip_velocity_m_s) <= 0:
            raise ContactModelError(f"contact stiffnesses, point spacings, near distance and slip velocity must be "
                                    f"> 0: {self}")
        if min(self.damping_n_s_m, self.grapple_damping_n_s_m, self.tangential_damping_n_s_m, self.jaw_margin_m) < 0:
            raise ContactModelError(f"contact dampings and jaw margin must be >= 0: {self}")


@dataclass(frozen=True)
class ContactBox:
    """An oriented box obstacle: ``link`` −1 = static (world frame), else the tree link whose frame holds
    ``center_m``/``rotation`` (box→link); ``friction`` is the pair's μ with the log; ``jaw`` (0/1) marks the
    jaw boxes (−1 otherwise) for the contact flags."""

    name: str
    link: int
    center_m: np.ndarray
    rotation: np.ndarray
    half_m: np.ndarray
    friction: float
    jaw: int = -1
    floor: bool = False  # the jaw tines' corner points collide with this box (ground, bunk floor)


@dataclass
class ContactResult:
    """Forces of one evaluation: on the log (world force at its centre, N; world torque about its centre, N·m),
    per moving link (dict link → (force, torque about the link origin), world) and the jaw flags."""

    log_force: np.ndarray
    log_torque: np.ndarray
    link_wrench: dict[int, tuple[np.ndarray, np.ndarray]]
    jaw_contact: np.ndarray
    max_penetration_m: float
    n_active: int


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (k, 3) arrays (broadcasting; cheaper than ``np.cross`` for small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


_EPS = np.zeros((3, 3, 3))
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0


def _moment_sum(r: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Σ_k r_k × f_k of (k, 3) arrays (one einsum)."""
    return np.einsum("ijk,nj,nk->i", _EPS, r, f)


def _point_velocity(v: np.ndarray, w: np.ndarray, r: np.ndarray) -> np.ndarray:
    """v + w × r_k for (k, 3) lever arms r (one matrix product: w × r = r @ skew(w)ᵀ)."""
    w0, w1, w2 = float(w[0]), float(w[1]), float(w[2])
    return v + r @ np.array([[0.0, w2, -w1], [-w2, 0.0, w0], [w1, -w0, 0.0]])


def _sphere_box(centers: np.ndarray, radius: float, bc: np.ndarray, br: np.ndarray | None, bh: np.ndarray):
    """Penetration (B, N), unit normal (B, N, 3, world, box→sphere) and contact point (B, N, 3) of spheres of
    ``radius`` at ``centers`` (N, 3) against boxes (centre (B, 3), rotation box→world (B, 3, 3) or None for
    world-aligned boxes, half (B, 3))."""
    local = centers[None, :, :] - bc[:, None, :]
    if br is not None:
        local = np.einsum("bnk,bkj->bnj", local, br)  # (B, N, 3) in box axes
    hb = bh[:, None, :]
    d = local - np.minimum(np.maximum(local, -hb), hb)
    dist = np.sqrt((d * d).sum(-1))
    outside = dist > 1e-12
    pen = radius - dist
    if outside.all():
        n_loc = d / dist[..., None]
    else:  # centre inside the box: push out through the nearest face
        n_loc = np.where(outside[..., None], d / np.maximum(dist, 1e-12)[..., None], 0.0)
        inside = ~outside
        gap = hb - np.abs(local)  # (B, N, 3) ≥ 0 inside
        ax = np.argmin(gap, axis=-1)
        sgn = np.where(np.take_along_axis(local, ax[..., None], -1)[..., 0] >= 0, 1.0, -1.0)
        n_in = np.zeros_like(local)
        np.put_along_axis(n_in, ax[..., None], sgn[..., None], -1)
        n_loc = np.where(inside[..., None], n_in, n_loc)
        pen = np.where(inside, radius + np.take_along_axis(gap, ax[..., None], -1)[..., 0], pen)
    normal = n_loc if br is None else np.einsum("bij,bnj->bni", br, n_loc)
    point = centers[None, :, :] - normal * (radius - 0.5 * pen)[..., None]
    return pen, normal, point


class LogContactModel:
    """Penalty contact of the spec's log with the ground, bunk, grapple and jaws (and jaw tines vs floor)."""

    def __init__(self, spec: ForwarderSpec, static_boxes: list[ContactBox], moving_boxes: list[ContactBox],
                 tine_points: dict[int, np.ndarray], config: PenaltyContactConfig = PenaltyContactConfig(),
                 grapple_link: int = 6, compiled: bool = True) -> None:
        """``compiled``: evaluate in C (``_compiled/contact.c``, same model and friction state); False = the numpy
        reference. Falls back to numpy (one warning) when no C compiler is found."""
        self.spec, self.cfg = spec, config
        self.radius_m = spec.log.radius_m
        half = spec.log.length_m / 2 - spec.log.radius_m
        n = max(2, int(math.ceil(2 * half / config.point_spacing_m)) + 1)
        self.axis_x_m = np.linspace(-half, half, n)
        self.half_axis_m = half
        self.static = static_boxes
        self.moving = moving_boxes
        self.grapple_link = grapple_link
        self.links = sorted({b.link for b in moving_boxes} | set(tine_points))
        if any(b.link < 0 for b in moving_boxes) or any(b.link >= 0 for b in static_boxes):
            raise ContactModelError("static boxes need link −1 and moving boxes a tree link")
        st = static_boxes
        self.s_c = np.array([b.center_m for b in st], dtype=float).reshape(-1, 3)
        self.s_r = np.array([b.rotation for b in st], dtype=float).reshape(-1, 3, 3)
        self.s_h = np.array([b.half_m for b in st], dtype=float).reshape(-1, 3)
        self.s_mu = np.array([b.friction for b in st], dtype=float)
        # static boxes are world-aligned in practice (identity rotation): skip the rotations in the narrow phase
        self.s_aligned = bool(np.allclose(self.s_r, np.eye(3)[None], rtol=0.0, atol=0.0))
        self.m_link = np.array([b.link for b in moving_boxes], dtype=int)
        self.m_c = np.array([b.center_m for b in moving_boxes], dtype=float).reshape(-1, 3)
        self.m_r = np.array([b.rotation for b in moving_boxes], dtype=float).reshape(-1, 3, 3)
        self.m_h = np.array([b.half_m for b in moving_boxes], dtype=float).reshape(-1, 3)
        self.m_mu = np.array([b.friction for b in moving_boxes], dtype=float)
        self.m_jaw = np.array([b.jaw for b in moving_boxes], dtype=int)
        self.floor_idx = [i for i, b in enumerate(st) if b.floor]
        self.tine_points = {k: np.asarray(v, dtype=float).reshape(-1, 3) for k, v in tine_points.items()}
        self.tine_mu = float(max(spec.jaw_friction, spec.ground_friction))
        nb, nm = len(st), len(moving_boxes)
        self._u_static = np.zeros((nb, n, 3))
        self._u_moving = np.zeros((nm, n, 3))
        # one buffer for all tine stick displacements (the compiled path reads it), a (floor, point, 3) view per link
        nf, counts = len(self.floor_idx), [len(v) for v in self.tine_points.values()]
        self._u_tine_buf = np.zeros(nf * sum(counts) * 3)
        starts = np.cumsum([0, *counts])
        self._u_tine = {k: self._u_tine_buf[nf * 3 * s0:nf * 3 * s1].reshape(nf, s1 - s0, 3)
                        for k, s0, s1 in zip(self.tine_points, starts[:-1], starts[1:])}
        self.compiled_step = _CompiledContact(self) if compiled else None
        if self.compiled_step is not None and self.compiled_step.lib is None:
            self.compiled_step = None

    def reset(self) -> None:
        """Forget the friction stick displacements (call on a state reset)."""
        self._u_static[:] = 0.0
        self._u_moving[:] = 0.0
        for u in self._u_tine.values():
            u[:] = 0.0

    def log_points(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """World positions (n, 3) of the log's axis points."""
        return pos[None, :] + self.axis_x_m[:, None] * rot[:, 0][None, :]

    # ------------------------------------------------------------------ force law
    def _pair_forces(self, pen, normal, point, v_rel, mu, u, dt, grapple: bool = False):
        """Forces (k, 3) on the point side of the active pairs, updating the stick displacements ``u`` (k, 3)."""
        c = self.cfg
        k, d = (c.grapple_stiffness_n_m, c.grapple_damping_n_s_m) if grapple else (c.stiffness_n_m, c.damping_n_s_m)
        vn = (v_rel * normal).sum(-1)
        fn = np.maximum(k * pen - d * vn, 0.0)
        vt = v_rel - vn[:, None] * normal
        u = u - (u * normal).sum(-1)[:, None] * normal + vt * dt
        ft = -c.tangential_stiffness_n_m * u - c.tangential_damping_n_s_m * vt
        ft_abs = np.sqrt((ft * ft).sum(-1))
        lim = mu * fn
        slip = ft_abs > lim
        if slip.any():
            scale = np.where(slip, lim / np.maximum(ft_abs, 1e-12), 1.0)
            ft = ft * scale[:, None]
            u = np.where(slip[:, None], -ft / c.tangential_stiffness_n_m, u)
        return fn[:, None] * normal + ft, u

    def compute(self, log_pos: np.ndarray, log_rot: np.ndarray, log_vel: np.ndarray, log_omega: np.ndarray,
                links: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] | None, dt: float,
                grapple_pos: np.ndarray | None = None) -> ContactResult:
        """Contact forces for the state at the start of a step of ``dt`` s.

        log_pos (3), log_rot (3, 3, body→world), log_vel (3, world), log_omega (3, world); ``links``: link →
        (R body→world, origin (3), velocity of the origin (3), angular velocity (3)), all world, for
        :attr:`links` — or None when the log is known to be far from the grapple (then only static boxes).
        """
        if self.compiled_step is not None:
            return self.compiled_step.compute(log_pos, log_rot, log_vel, log_omega, links, dt, grapple_pos)
        r = self.radius_m
        pts = self.log_points(log_pos, log_rot)
        f_log = np.zeros(3)
        t_log = np.zeros(3)
        wrench = {k: (np.zeros(3), np.zeros(3)) for k in self.links}
        jaw_flag = np.zeros(2, dtype=bool)
        max_pen, n_act = 0.0, 0

        def log_point_velocity(p):
            return _point_velocity(log_vel, log_omega, p - log_pos)

        def apply_log(forces, p):
            nonlocal f_log, t_log
            f_log = f_log + forces.sum(0)
            t_log = t_log + _moment_sum(p - log_pos, forces)

        # ---- static boxes (ground, chassis, bunk): log side only. Broad phase (exact, conservative): every axis
        # point lies within half_axis of the log centre, so a box farther than half_axis + r from the centre
        # cannot touch the log (its pairs stay inactive, as the narrow phase would find).
        d = log_pos[None, :] - self.s_c
        if not self.s_aligned:
            d = np.einsum("bk,bkj->bj", d, self.s_r)
        d -= np.minimum(np.maximum(d, -self.s_h), self.s_h)
        cand = np.flatnonzero((d * d).sum(-1) < (self.half_axis_m + r + 1e-6) ** 2)
        hit = False
        if cand.size:
            pen, nrm, pc = _sphere_box(pts, r, self.s_c[cand], None if self.s_aligned else self.s_r[cand],
                                       self.s_h[cand])
            act = pen > 0.0
            if act.any():
                hit = True
                ci, pi = np.nonzero(act)
                bi = cand[ci]
                p = pc[ci, pi]
                f, u = self._pair_forces(pen[ci, pi], nrm[ci, pi], p, log_point_velocity(p), self.s_mu[bi],
                                         self._u_static[bi, pi], dt)
                self._u_static[:] = 0.0
                self._u_static[bi, pi] = u
                apply_log(f, p)
                max_pen, n_act = max(max_pen, float(pen[ci, pi].max())), n_act + len(bi)
        if not hit:
            self._u_static[:] = 0.0
        # ---- grapple and jaw boxes (moving), broad phase on the grapple origin
        near = links is not None
        if near and grapple_pos is not None:
            a = log_rot[:, 0]
            s = float(np.clip((grapple_pos - log_pos) @ a, -self.half_axis_m, self.half_axis_m))
            near = float(np.linalg.norm(grapple_pos - log_pos - s * a)) < self.cfg.near_distance_m
        if near and len(self.moving):
            rl = np.array([links[k][0] for k in self.m_link])
            ol = np.array([links[k][1] for k in self.m_link])
            bc = ol + np.einsum("bij,bj->bi", rl, self.m_c)
            br = np.einsum("bij,bjk->bik", rl, self.m_r)
            pen, nrm, pc = _sphere_box(pts, r, bc, br, self.m_h)
            gap = -pen  # distance of the log surface from the box (m)
            for jaw in (0, 1):
                sel = self.m_jaw == jaw
                jaw_flag[jaw] = bool((gap[sel] <= self.cfg.jaw_margin_m).any())
            act = pen > 0.0
            if act.any():
                bi, pi = np.nonzero(act)
                p = pc[bi, pi]
                lk = self.m_link[bi]
                v_box = np.array([links[k][2] for k in lk]) + _cross(
                    np.array([links[k][3] for k in lk]), p - np.array([links[k][1] for k in lk]))
                f, u = self._pair_forces(pen[bi, pi], nrm[bi, pi], p, log_point_velocity(p) - v_box, self.m_mu[bi],
                                         self._u_moving[bi, pi], dt, grapple=True)
                self._u_moving[:] = 0.0
                self._u_moving[bi, pi] = u
                apply_log(f, p)
                for k in np.unique(lk):
                    sel = lk == k
                    o = links[int(k)][1]
                    fk, tk = wrench[int(k)]
                    wrench[int(k)] = (fk - f[sel].sum(0), tk - _cross(p[sel] - o[None, :], f[sel]).sum(0))
                max_pen, n_act = max(max_pen, float(pen[bi, pi].max())), n_act + len(bi)
            else:
                self._u_moving[:] = 0.0
        else:
            self._u_moving[:] = 0.0
        # ---- jaw tine corners vs ground / bunk floor (tine side only)
        if links is not None and self.floor_idx:
            fi = self.floor_idx
            for k, loc in self.tine_points.items():
                rk, ok, vk, wk = links[k]
                tp = ok[None, :] + loc @ rk.T
                pen, nrm, pc = _sphere_box(tp, 0.0, self.s_c[fi], None if self.s_aligned else self.s_r[fi],
                                           self.s_h[fi])
                act = pen > 0.0
                if not act.any():
                    self._u_tine[k][:] = 0.0
                    continue
                bi, pi = np.nonzero(act)
                p = pc[bi, pi]
                v = vk[None, :] + _cross(wk[None, :], p - ok[None, :])
                f, u = self._pair_forces(pen[bi, pi], nrm[bi, pi], p, v, self.tine_mu, self._u_tine[k][bi, pi], dt,
                                         grapple=True)
                self._u_tine[k][:] = 0.0
                self._u_tine[k][bi, pi] = u
                fk, tk = wrench[k]
                wrench[k] = (fk + f.sum(0), tk + _cross(p - ok[None, :], f).sum(0))
                n_act += len(bi)
        return ContactResult(f_log, t_log, wrench, jaw_flag, max_pen, n_act)


class CompiledContactResult:
    """A :class:`ContactResult` read lazily from one output buffer of the compiled contact (a copy of it): the
    per-step hot path stores this instead of building the arrays and the dict."""

    __slots__ = ("_o", "_links")

    def __init__(self, out: np.ndarray, links: list[int]) -> None:
        self._o, self._links = out, links

    @property
    def log_force(self) -> np.ndarray:
        return self._o[0:3].copy()

    @property
    def log_torque(self) -> np.ndarray:
        return self._o[3:6].copy()

    @property
    def link_wrench(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        o = self._o
        return {k: (o[10 + 6 * i:13 + 6 * i].copy(), o[13 + 6 * i:16 + 6 * i].copy())
                for i, k in enumerate(self._links)}

    @property
    def jaw_contact(self) -> np.ndarray:
        return self._o[6:8] > 0.5

    @property
    def max_penetration_m(self) -> float:
        return float(self._o[8])

    @property
    def n_active(self) -> int:
        return int(self._o[9])


class _CompiledContact:
    """:meth:`LogContactModel.compute` in compiled C (``fwd_contact`` in ``fidelity/exudyn/_compiled/contact.c``), on
    the model's own friction-state arrays (the two paths can be swapped at any step). ``lib`` is None when the library
    cannot be built (the model then keeps numpy)."""

    def __init__(self, model: LogContactModel) -> None:
        self.lib = build.load() if len(model.axis_x_m) <= 64 else None
        if self.lib is None:
            return
        m, c = model, model.cfg
        i32 = np.int32
        slot = {k: i for i, k in enumerate(m.links)}
        self.n_links = len(m.links)
        self._keep = keep = dict(
            axis_x=np.ascontiguousarray(m.axis_x_m, dtype=float), s_c=np.ascontiguousarray(m.s_c),
            s_r=np.ascontiguousarray(m.s_r), s_h=np.ascontiguousarray(m.s_h), s_mu=np.ascontiguousarray(m.s_mu),
            m_slot=np.array([slot[k] for k in m.m_link], dtype=i32), m_jaw=np.ascontiguousarray(m.m_jaw, dtype=i32),
            m_c=np.ascontiguousarray(m.m_c), m_r=np.ascontiguousarray(m.m_r), m_h=np.ascontiguousarray(m.m_h),
            m_mu=np.ascontiguousarray(m.m_mu), floor_idx=np.array(m.floor_idx, dtype=i32),
            t_slot=np.array([slot[k] for k in m.tine_points], dtype=i32),
            t_count=np.array([len(v) for v in m.tine_points.values()], dtype=i32),
            t_loc=np.ascontiguousarray(np.concatenate([*m.tine_points.values(), np.zeros((0, 3))]), dtype=float))
        dp, ip = build._dp, build._ip

        def p(name, kind=dp):
            return keep[name].ctypes.data_as(kind)

        self.s = build.FwdContact(
            c.stiffness_n_m, c.damping_n_s_m, c.grapple_stiffness_n_m, c.grapple_damping_n_s_m,
            c.tangential_stiffness_n_m, c.tangential_damping_n_s_m, m.radius_m, m.half_axis_m, c.near_distance_m,
            c.jaw_margin_m, m.tine_mu, len(m.axis_x_m), p("axis_x"), len(m.static), int(m.s_aligned), p("s_c"),
            p("s_r"), p("s_h"), p("s_mu"), len(m.moving), p("m_slot", ip), p("m_jaw", ip), p("m_c"), p("m_r"),
            p("m_h"), p("m_mu"), len(m.floor_idx), p("floor_idx", ip), len(m.tine_points), p("t_slot", ip),
            p("t_count", ip), p("t_loc"), self.n_links, m._u_static.ctypes.data_as(dp),
            m._u_moving.ctypes.data_as(dp), m._u_tine_buf.ctypes.data_as(dp))
        self.links = m.links
        #: inputs: log pos (3), rot (9), vel (3), omega (3), grapple origin (3); links (n_links, 18)
        self.inp = np.zeros(21)
        self.link_buf = np.zeros((self.n_links, 18))
        self.out = np.zeros(10 + 6 * self.n_links)
        self._p = (ctypes.byref(self.s), self.inp.ctypes.data, self.link_buf.ctypes.data, self.out.ctypes.data)

    def run(self, with_links: bool, have_gp: bool, dt: float) -> np.ndarray:
        """Evaluate on :attr:`inp` / :attr:`link_buf` (filled by the caller); returns :attr:`out` (overwritten by
        the next call): log force (3), torque (3), jaw flags (2), max penetration, n active, link wrenches."""
        s, pi, pl, po = self._p
        self.lib.fwd_contact(s, pi, pl if with_links else None, int(have_gp), dt, po)
        return self.out

    def compute(self, log_pos, log_rot, log_vel, log_omega, links, dt, grapple_pos) -> ContactResult:
        inp = self.inp
        inp[0:3], inp[3:12], inp[12:15], inp[15:18] = log_pos, np.asarray(log_rot).reshape(9), log_vel, log_omega
        if grapple_pos is not None:
            inp[18:21] = grapple_pos
        if links is not None:
            for i, k in enumerate(self.links):
                r, o, v, w = links[k]
                lb = self.link_buf[i]
                lb[0:9], lb[9:12], lb[12:15], lb[15:18] = np.asarray(r).reshape(9), o, v, w
        o = self.run(links is not None, grapple_pos is not None, dt)
        return self.result(o)

    def result(self, o: np.ndarray) -> ContactResult:
        """A :class:`ContactResult` (copies) of an output buffer of :meth:`run`."""
        wrench = {k: (o[10 + 6 * i:13 + 6 * i].copy(), o[13 + 6 * i:16 + 6 * i].copy())
                  for i, k in enumerate(self.links)}
        return ContactResult(o[0:3].copy(), o[3:6].copy(), wrench, o[6:8] > 0.5, float(o[8]), int(o[9]))


def box_surface_points(half_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points (k, 3, box frame) on the surface of a box of half extents ``half_m``: a grid of at most ``spacing_m``
    per axis (corners, edges and faces included), the interior left out."""
    axes = [np.linspace(-h, h, max(2, int(math.ceil(2 * h / spacing_m)) + 1)) for h in half_m]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    on_face = (np.abs(np.abs(g) - np.asarray(half_m)) < 1e-12).any(axis=1)
    return g[on_face]


def box_edge_points(half_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points (k, 3, box frame) on the 12 edges of a box of half extents ``half_m``, at most ``spacing_m`` apart."""
    axes = [np.linspace(-h, h, max(2, int(math.ceil(2 * h / spacing_m)) + 1)) for h in half_m]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    n_extreme = (np.abs(np.abs(g) - np.asarray(half_m)) < 1e-12).sum(axis=1)
    return g[n_extreme >= 2]


@dataclass
class ObstacleContactResult:
    """Forces of one :meth:`CraneObstacleContact.compute`: per moving link (force, torque about the link origin;
    world, N and N·m), the number of active point pairs and the deepest penetration (m)."""

    link_wrench: dict[int, tuple[np.ndarray, np.ndarray]]
    n_active: int
    max_penetration_m: float


class CraneObstacleContact:
    """Penalty contact of the crane's colliding boxes (grapple body, jaw arms and tips: MuJoCo's contype-2 geoms)
    with the static scene (bunk stakes, chassis, bunk floor, ground: MuJoCo's contype-1 geoms), box against box.

    Geometry: each moving box carries a grid of surface points (spacing ≤ ``obstacle_point_spacing_m``) tested
    against the static boxes, and each static box may carry its edge points (the stakes: their 12 edges, spacing ≤
    ``obstacle_edge_spacing_m``) tested against the moving boxes — a stake edge pressing into a jaw's broad face
    has no jaw point inside the stake. A point inside a box is pushed out through the nearest face (penetration =
    depth below that face).

    Force law per active (point, box) pair: f_n = max(k·δ − c·v_n, 0) along the face normal (compressive), and
    Coulomb friction regularized by ``obstacle_slip_velocity_m_s`` v_ε, f_t = −μ·f_n·v_t/sqrt(|v_t|² + v_ε²) (no
    stick state: the crane does not rest its weight on a stake, it pushes against it); μ = max of the pair's
    frictions (MuJoCo's rule). Forces act on the moving link at the contact point (the opposite one on the static
    side, which is fixed). Evaluated once per coupling step at the state of its start, like the log's contact.

    Stiffness: the grapple's steel contact of the log model, ``grapple_stiffness_n_m`` k = 1e6 N/m and
    ``grapple_damping_n_s_m`` c = 2e3 N·s/m per point. At the coupling step h = 2 ms a jaw (≈ 60 kg reflected at its
    tine, pivot inertia 22.5 kg·m² with the armature) against a stake edge with n ≈ 3–6 active points has
    ω·h = sqrt(n·k/60)·h ≤ 0.63 and c·h/m ≤ 0.4. MuJoCo's contacts are soft constraints, not springs: ``solref``
    (time constant τ = max(0.02 s, 2·dt), damping ratio 1) and ``solimp`` (impedance d = 0.95…0.99 over 1 mm,
    :class:`fidelity.lowfi.mjcf.SimOptions`) hold a pushed contact with a quasi-static stiffness of about
    d/(1 − d)·m_eff/τ² — for m_eff ≈ 60 kg 1.6e6 N/m at the servo env's dt = 0.03 s, 6.6e6 N/m at the hydraulic
    env's 0.015 s, the order of the penalty's n·k. Measured with the grapple body pushed into a stake by the slew
    servo at its 40 kN·m limit (``tests/exudyn/test_exudyn_stake_contact.py``): 1.0 mm penetration in mujoco-warp,
    6.3 mm in Exudyn, the slew stalled at the same angle (0.447 rad) in both."""

    def __init__(self, moving: list[ContactBox], static: list[ContactBox], static_edges: list[bool],
                 config: PenaltyContactConfig = PenaltyContactConfig(), reach_m: float = 1.2,
                 reach_origin_link: int = 6, compiled: bool = True) -> None:
        """``moving``: boxes on tree links; ``static``: world boxes (link −1); ``static_edges[i]``: static box i
        carries edge points; ``reach_m``: every moving box lies within this distance of the origin of link
        ``reach_origin_link`` at every joint angle (the broad phase: static boxes farther away are skipped);
        ``compiled``: also set up the C twin of :meth:`compute` (:attr:`compiled_step`, ``fwd_obstacle`` in
        ``_compiled/contact.c``; None when no C compiler is found)."""
        if any(b.link < 0 for b in moving) or any(b.link >= 0 for b in static) or len(static_edges) != len(static):
            raise ContactModelError("obstacle contact needs moving boxes on tree links, static boxes with link −1 and "
                                    "one edge flag per static box")
        c = config
        self.cfg, self.reach_m, self.reach_link = c, reach_m, reach_origin_link
        self.m_link = np.array([b.link for b in moving], dtype=int)
        self.m_c = np.array([b.center_m for b in moving], dtype=float).reshape(-1, 3)
        self.m_r = np.array([b.rotation for b in moving], dtype=float).reshape(-1, 3, 3)
        self.m_h = np.array([b.half_m for b in moving], dtype=float).reshape(-1, 3)
        self.m_mu = np.array([b.friction for b in moving], dtype=float)
        # moving boxes' surface points in their link frames, and the box each belongs to
        pts, owner = [], []
        for i, b in enumerate(moving):
            p = box_surface_points(self.m_h[i], c.obstacle_point_spacing_m)
            pts.append(self.m_c[i] + p @ self.m_r[i].T)
            owner.append(np.full(len(p), i))
        self.m_pts = np.concatenate(pts)
        self.m_owner = np.concatenate(owner)
        self.s_c = np.array([b.center_m for b in static], dtype=float).reshape(-1, 3)
        self.s_r = np.array([b.rotation for b in static], dtype=float).reshape(-1, 3, 3)
        self.s_h = np.array([b.half_m for b in static], dtype=float).reshape(-1, 3)
        self.s_mu = np.array([b.friction for b in static], dtype=float)
        self.s_names = [b.name for b in static]
        edges, e_owner = [np.zeros((0, 3))], [np.zeros(0, dtype=int)]
        for i, flag in enumerate(static_edges):
            if flag:
                p = box_edge_points(self.s_h[i], c.obstacle_edge_spacing_m)
                edges.append(self.s_c[i] + p @ self.s_r[i].T)
                e_owner.append(np.full(len(p), i))
        self.s_pts = np.concatenate(edges)
        self.s_owner = np.concatenate(e_owner)
        self.links = sorted(set(self.m_link.tolist()))

        # broad phase: each static box's world bounding box grown by the reach, as plain floats (a handful of boxes)
        ext = np.einsum("bij,bj->bi", np.abs(self.s_r), self.s_h) + reach_m
        self._reach_boxes = [(tuple((c - e).tolist()), tuple((c + e).tolist())) for c, e in zip(self.s_c, ext)]
        self.s_ext = ext - reach_m  # static boxes' world bounding-box half sizes
        self.compiled_step = _CompiledObstacle(self) if compiled else None
        if self.compiled_step is not None and self.compiled_step.lib is None:
            self.compiled_step = None

    def near_static(self, origin) -> list[int]:
        """Indices of the static boxes whose bounding box, grown by :attr:`reach_m`, holds ``origin`` (3, world, m):
        the only ones a moving box can touch."""
        x, y, z = (float(v) for v in origin)
        return [i for i, (lo, hi) in enumerate(self._reach_boxes)
                if lo[0] < x < hi[0] and lo[1] < y < hi[1] and lo[2] < z < hi[2]]

    def overlapping(self, poses: dict[int, tuple[np.ndarray, np.ndarray]], near: list[int]) -> bool:
        """Whether a moving box's world bounding box overlaps one of the static boxes ``near``, for the link poses
        ``poses`` (link → (R body→world, origin), world)."""
        if not near:
            return False
        rl = np.array([poses[k][0] for k in self.m_link])
        ol = np.array([poses[k][1] for k in self.m_link])
        bc = ol + np.einsum("bij,bj->bi", rl, self.m_c)
        be = np.einsum("bij,bjk,bk->bi", np.abs(rl), np.abs(self.m_r), self.m_h)
        sc, se = self.s_c[near], self.s_ext[near]
        return bool((np.abs(bc[:, None, :] - sc[None, :, :]) <= (be[:, None, :] + se[None, :, :])).all(-1).any())

    def _forces(self, pen, normal, v_rel, mu):
        """Forces (k, 3) on the side the normal points to, for penetrations ``pen`` (k), normals (k, 3) and the
        relative velocities (k, 3) of that side."""
        c = self.cfg
        vn = (v_rel * normal).sum(-1)
        fn = np.maximum(c.grapple_stiffness_n_m * pen - c.grapple_damping_n_s_m * vn, 0.0)
        vt = v_rel - vn[:, None] * normal
        scale = mu * fn / np.sqrt((vt * vt).sum(-1) + c.obstacle_slip_velocity_m_s ** 2)
        return fn[:, None] * normal - scale[:, None] * vt

    def compute(self, links: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                near: list[int] | None = None) -> ObstacleContactResult:
        """Contact forces for the link states ``links`` (link → (R body→world, origin, origin velocity, angular
        velocity), world; at least :attr:`links` and the reach link); ``near``: :meth:`near_static` of the reach
        link's origin (computed when None). Narrow phase only for the (moving box, static box) pairs whose world
        bounding boxes overlap."""
        wrench = {k: (np.zeros(3), np.zeros(3)) for k in self.links}
        near = np.array(self.near_static(links[self.reach_link][1]) if near is None else near, dtype=int)
        if near.size == 0:
            return ObstacleContactResult(wrench, 0, 0.0)
        rl = np.array([links[k][0] for k in self.m_link])
        ol = np.array([links[k][1] for k in self.m_link])
        bc = ol + np.einsum("bij,bj->bi", rl, self.m_c)  # moving boxes: world centres, rotations, AABB half sizes
        br = np.einsum("bij,bjk->bik", rl, self.m_r)
        be = np.einsum("bij,bj->bi", np.abs(br), self.m_h)
        sc, se = self.s_c[near], self.s_ext[near]
        overlap = (np.abs(bc[:, None, :] - sc[None, :, :]) <= (be[:, None, :] + se[None, :, :])).all(-1)
        mi, si = np.nonzero(overlap)
        if mi.size == 0:
            return ObstacleContactResult(wrench, 0, 0.0)
        forces, points, owners, n_act, max_pen = [], [], [], 0, 0.0
        for b, j in zip(mi.tolist(), si.tolist()):
            s_box = int(near[j])
            k = int(self.m_link[b])
            _, o, v, w = links[k]
            mu = max(float(self.m_mu[b]), float(self.s_mu[s_box]))
            # the moving box's points inside the static box
            pw = ol[b] + self.m_pts[self.m_owner == b] @ rl[b].T
            pen, nrm, _ = _sphere_box(pw, 0.0, self.s_c[s_box:s_box + 1], self.s_r[s_box:s_box + 1],
                                      self.s_h[s_box:s_box + 1])
            act = pen[0] > 0.0
            if act.any():
                p = pw[act]
                forces.append(self._forces(pen[0, act], nrm[0, act], v + _cross(w[None, :], p - o), mu))
                points.append(p)
                owners.append(np.full(len(p), b))
                n_act, max_pen = n_act + len(p), max(max_pen, float(pen[0, act].max()))
            # the static box's edge points inside the moving box: the force on the (fixed) edge point for the
            # normal from the box to the point and the point's velocity relative to the box; the box gets −F
            sp = self.s_pts[self.s_owner == s_box]
            if len(sp):
                pen, nrm, _ = _sphere_box(sp, 0.0, bc[b:b + 1], br[b:b + 1], self.m_h[b:b + 1])
                act = pen[0] > 0.0
                if act.any():
                    p = sp[act]
                    v_box = v + _cross(w[None, :], p - o)
                    forces.append(-self._forces(pen[0, act], nrm[0, act], -v_box, mu))
                    points.append(p)
                    owners.append(np.full(len(p), b))
                    n_act, max_pen = n_act + len(p), max(max_pen, float(pen[0, act].max()))
        if n_act:
            f, p, b = np.concatenate(forces), np.concatenate(points), np.concatenate(owners)
            lk = self.m_link[b]
            for k in np.unique(lk):
                s = lk == k
                o = links[int(k)][1]
                wrench[int(k)] = (f[s].sum(0), _cross(p[s] - o[None, :], f[s]).sum(0))
        return ObstacleContactResult(wrench, n_act, max_pen)


class _CompiledObstacle:
    """:meth:`CraneObstacleContact.compute` in compiled C (``fwd_obstacle``) on the link states of the whole tree
    (``fwd_link_states`` layout, (n, 18)): the same broad phase, points, force law and friction. ``lib`` is None
    when the library cannot be built (the caller then keeps numpy)."""

    def __init__(self, contact: CraneObstacleContact) -> None:
        self.lib = build.load()
        if self.lib is None:
            return
        o, c = contact, contact.cfg
        i32 = np.int32
        m_counts = np.bincount(o.m_owner, minlength=len(o.m_link))
        s_counts = np.bincount(o.s_owner, minlength=len(o.s_c))
        lo = np.array([b[0] for b in o._reach_boxes], dtype=float).reshape(-1, 3)
        hi = np.array([b[1] for b in o._reach_boxes], dtype=float).reshape(-1, 3)
        self._keep = keep = dict(
            m_link=np.ascontiguousarray(o.m_link, dtype=i32), m_c=np.ascontiguousarray(o.m_c),
            m_r=np.ascontiguousarray(o.m_r), m_h=np.ascontiguousarray(o.m_h), m_mu=np.ascontiguousarray(o.m_mu),
            m_off=np.concatenate([[0], np.cumsum(m_counts)]).astype(i32), m_pts=np.ascontiguousarray(o.m_pts),
            s_c=np.ascontiguousarray(o.s_c), s_r=np.ascontiguousarray(o.s_r), s_h=np.ascontiguousarray(o.s_h),
            s_mu=np.ascontiguousarray(o.s_mu), s_ext=np.ascontiguousarray(o.s_ext), reach_lo=lo, reach_hi=hi,
            s_off=np.concatenate([[0], np.cumsum(s_counts)]).astype(i32),
            s_pts=np.ascontiguousarray(o.s_pts, dtype=float).reshape(-1, 3))
        if not (np.all(np.diff(o.m_owner) >= 0) and np.all(np.diff(o.s_owner) >= 0)):
            raise ContactModelError("obstacle points must be grouped by their box")
        dp, ip = build._dp, build._ip

        def p(name, kind=dp):
            return keep[name].ctypes.data_as(kind)

        self.s = build.FwdObstacle(
            c.grapple_stiffness_n_m, c.grapple_damping_n_s_m, c.obstacle_slip_velocity_m_s, o.reach_link,
            len(o.m_link), p("m_link", ip), p("m_c"), p("m_r"), p("m_h"), p("m_mu"), p("m_off", ip), p("m_pts"),
            len(o.s_c), p("s_c"), p("s_r"), p("s_h"), p("s_mu"), p("s_ext"), p("reach_lo"), p("reach_hi"),
            p("s_off", ip), p("s_pts"))
        self._ref = ctypes.byref(self.s)
        self.links = o.links
        self.stats = np.zeros(2)  # active points, deepest penetration (m)

    def run(self, link_states: np.ndarray, wrench: np.ndarray) -> int:
        """Add the contact wrenches (force, torque about the link origin; world) at the tree's ``link_states``
        (n, 18) to ``wrench`` (n, 6) (C-contiguous float64); :attr:`stats` holds this call's active points and
        deepest penetration. Returns the number of box pairs whose bounding boxes overlap. (The compiled coupling
        calls ``fwd_obstacle`` on :attr:`s` itself.)"""
        self.stats[:] = 0.0
        return self.lib.fwd_obstacle(self._ref, link_states.ctypes.data, wrench.ctypes.data, self.stats.ctypes.data)

    def result(self, wrench: np.ndarray) -> ObstacleContactResult:
        """An :class:`ObstacleContactResult` (copies) of this contact's own wrenches ``wrench`` (n, 6)."""
        return ObstacleContactResult({k: (wrench[k, :3].copy(), wrench[k, 3:].copy()) for k in self.links},
                                     int(self.stats[0]), float(self.stats[1]))


def ground_box(spec: ForwarderSpec = DEFAULT_SPEC) -> ContactBox:
    """The ground as a 200 m × 200 m × 10 m slab whose top face is z = 0."""
    return ContactBox("ground", -1, np.array([0.0, 0.0, -5.0]), np.eye(3), np.array([100.0, 100.0, 5.0]),
                      max(spec.ground_friction, spec.log.friction), floor=True)
