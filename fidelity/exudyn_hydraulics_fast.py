"""Vectorized one-pass step of the forwarder's six hydraulic functions (numpy over the functions).

One job: the same physics as :meth:`hydraulics.circuit.HydraulicCircuit.step` over native actuators
(:mod:`hydraulics.integrator`: spool by backward Euler, chamber pressures by backward Euler with ``newton_iterations``
Newton iterations on the 2×2 system per sub-step, cavitation floor, ideal port relief, load-check valves, load-holding
valves = no spool leakage, LS flow sharing ``s = min(1, Q_max/ΣQ_demand)``, pump pressure ``max_i p_req,i``;
:mod:`hydraulics.actuator`: Stribeck friction, cushioned end stops, motor torque losses), but evaluated for all
functions at once with arrays of their parameters instead of six Python calls through dataclasses. Only what the
co-simulation uses is computed: forces, end-of-step pressures, pump power (no flow/energy bookkeeping beyond that).

The state stays in the library's actuator objects (``_pa, _pb, _xv, _xvd, _t`` of each
:class:`hydraulics.actuator._NativeBase`): it is read before and written back after every step, so ``reset``,
``get_state``/``set_state`` and equilibrium initialization of the library keep working unchanged, and the fast and
the library path can be swapped at any step. ``tests/exudyn/test_exudyn_hydraulics_fast.py`` checks it against the
library step by step (incl. flow saturation, relief, end stops).
"""

from __future__ import annotations

import math

import numpy as np

from hydraulics.actuator import NativeMotorActuator, _NativeBase
from hydraulics.components import SupplyConfig


class FastCircuitError(ValueError):
    """Actuators the vectorized step cannot represent (e.g. different sub-step counts)."""


class FastCircuit:
    """All functions of one :class:`~hydraulics.circuit.HydraulicCircuit` (same actuator objects) in one pass."""

    def __init__(self, actuators: list[_NativeBase], supply: SupplyConfig) -> None:
        self.actuators = list(actuators)
        self.supply = supply
        prms = [a.chamber_params for a in self.actuators]
        self.newton = prms[0].newton_iterations
        self.max_substep = prms[0].max_substep
        if any(p.newton_iterations != self.newton or p.max_substep != self.max_substep for p in prms):
            raise FastCircuitError("all actuators need the same max_substep and newton_iterations")

        def arr(name):
            return np.array([getattr(p, name) for p in prms], dtype=float)

        self.a_a, self.a_b = arr("a_a"), arr("a_b")
        vh = np.concatenate([arr("vh_a"), arr("vh_b")])
        self.vh = vh
        self.body0 = np.concatenate([arr("body_a0"), arr("body_b0")])
        self.body_slope = np.concatenate([arr("body_a_slope"), arr("body_b_slope")])
        beta_oil = np.tile(arr("beta_oil"), 2)
        self.beta_oil = beta_oil
        self.inv_beta_cyl = 1.0 / np.tile(arr("beta_cyl"), 2)
        self.vh_over_beta_hose = vh / np.tile(arr("beta_hose"), 2)
        self.p_floor = arr("p_floor")
        self.p_floor2 = np.tile(self.p_floor, 2)
        self.inv_span2 = 1.0 / (np.tile(arr("p_transition"), 2) - self.p_floor2)
        self.phi_min2 = np.tile(arr("phi_min"), 2)
        self.k_phi2 = 1.0 - self.phi_min2
        self.c_in, self.c_out, self.tr = arr("c_in"), arr("c_out"), arr("dp_tr")
        self.tr2 = self.tr * self.tr
        self.ks_a, self.ks_b, self.k_int = arr("k_spool_a"), arr("k_spool_b"), arr("k_int")
        self.deadband = arr("deadband")
        self.omega, self.zeta = arr("omega"), arr("zeta")
        self.pt, self.p_relief, self.dp_margin = arr("p_tank"), arr("p_relief"), arr("dp_margin")
        self.ratio = np.array([a._ratio for a in self.actuators], dtype=float)
        dm = self.dp_margin
        self.demand_coef = self.c_in * dm / np.sqrt(np.sqrt(dm * dm + self.tr2))
        # output force
        n = len(self.actuators)
        self.motor = np.array([isinstance(a, NativeMotorActuator) for a in self.actuators])
        self.gear = np.ones(n)
        self.disp = np.zeros(n)
        self.eta_loss = np.zeros(n)
        self.inv_tanh_speed = np.zeros(n)
        self.lower, self.upper = np.zeros(n), np.zeros(n)
        fr = []
        es = []
        for k, a in enumerate(self.actuators):
            c = a.config
            fr.append(c.friction)
            es.append(c.end_stop)
            if self.motor[k]:
                self.gear[k], self.disp[k] = c.gear_ratio, c.displacement_m3_rad
                self.eta_loss[k] = 1.0 - c.mechanical_efficiency
                self.inv_tanh_speed[k] = 1.0 / c.loss_tanh_speed_rad_s
                # ±1e30 for "no stop": keeps the unused np.where branches finite (no inf·0 warnings)
                self.lower[k] = max(c.angle_min_rad, -1e30)
                self.upper[k] = min(c.angle_max_rad, 1e30)
            else:
                self.lower[k], self.upper[k] = 0.0, c.stroke_m
        self.f_coulomb = np.array([f.coulomb for f in fr])
        self.f_static_minus_coulomb = np.array([f.static - f.coulomb for f in fr])
        self.inv_stribeck = 1.0 / np.array([f.stribeck_velocity for f in fr])
        self.inv_tanh = 1.0 / np.array([f.tanh_velocity for f in fr])
        self.f_viscous = np.array([f.viscous for f in fr])
        self.stop_k = np.array([e.stiffness for e in es])
        self.stop_c = np.array([e.damping for e in es])
        self.stop_inv_cushion = 1.0 / np.array([e.cushion_length for e in es])
        self.standby = supply.tank_pressure_pa + supply.margin_pressure_pa
        self._dt = None

    def _prepare(self, dt: float) -> None:
        n = max(1, int(math.ceil(dt / self.max_substep - 1e-9)))
        h = dt / n
        self._dt, self._n, self._h = dt, n, h
        w2 = self.omega * self.omega
        self._hw2 = h * w2
        self._inv_den_sp = 1.0 / (1.0 + 2.0 * self.zeta * self.omega * h + h * h * w2)
        self._inv_deadband = 1.0 / (1.0 - self.deadband)

    def _opening(self, xv: np.ndarray) -> np.ndarray:
        ax = np.abs(np.clip(xv, -1.0, 1.0)) - self.deadband
        return np.where(ax > 0.0, np.copysign(ax * self._inv_deadband, xv), 0.0)

    def _valve(self, x, pa, pb, dp_c):
        """(QvA, dQvA/dpA, QvB, dQvB/dpB, q_in, dp_in, p_fed) for all functions (see integrator._valve)."""
        pos = x > 0.0
        ax = np.abs(x)
        p_in = np.where(pos, pa, pb)
        p_out = np.where(pos, pb, pa)
        tr2 = self.tr2
        b = self.p_relief - p_in
        d = dp_c - b
        sq = np.sqrt(d * d + tr2)
        dpin = 0.5 * (dp_c + b - sq)
        r_in = dpin * dpin + tr2
        rr_in = np.sqrt(np.sqrt(r_in))
        open_in = dpin > 0.0
        cin = np.where(open_in, self.c_in * ax, 0.0)
        qin = cin * dpin / rr_in
        dqin = -cin * (0.5 * dpin * dpin + tr2) / (r_in * rr_in) * 0.5 * (1.0 + d / sq)
        dpo = p_out - self.pt
        r_out = dpo * dpo + tr2
        rr_out = np.sqrt(np.sqrt(r_out))
        cout = self.c_out * ax
        qout = cout * dpo / rr_out
        dqout = cout * (0.5 * dpo * dpo + tr2) / (r_out * rr_out)
        qva = np.where(pos, qin, -qout)
        dqva = np.where(pos, dqin, -dqout)
        qvb = np.where(pos, -qout, qin)
        dqvb = np.where(pos, -dqout, dqin)
        return qva, dqva, qvb, dqvb, qin, dpin, p_in

    def _beta(self, p2, vol2, body2):
        """β_e and dβ_e/dp of the 2n chambers (A then B)."""
        u = (p2 - self.p_floor2) * self.inv_span2
        uc = np.clip(u, 0.0, 1.0)
        phi = self.phi_min2 + self.k_phi2 * uc * uc * (3.0 - 2.0 * uc)
        mid = (u > 0.0) & (u < 1.0)
        dphi = np.where(mid, self.k_phi2 * 6.0 * uc * (1.0 - uc) * self.inv_span2, 0.0)
        bphi = self.beta_oil * phi
        beta = 1.0 / (1.0 / bphi + (body2 * self.inv_beta_cyl + self.vh_over_beta_hose) / vol2)
        return beta, beta * beta * dphi / (bphi * phi)

    def step(self, u: np.ndarray, position: np.ndarray, velocity: np.ndarray, dt: float):
        """Advance all functions by dt. Returns (force (n), p_A (n), p_B (n), pump power W)."""
        if dt != self._dt:
            self._prepare(dt)
        acts = self.actuators
        nf = len(acts)
        pa = np.array([a._pa for a in acts])
        pb = np.array([a._pb for a in acts])
        xv = np.array([a._xv for a in acts])
        xvd = np.array([a._xvd for a in acts])
        u = np.asarray(u, dtype=float)
        position = np.asarray(position, dtype=float)
        velocity = np.asarray(velocity, dtype=float)
        n, h = self._n, self._h
        # spool trajectory (shared by the demand prediction and the integration)
        xs = []
        for _ in range(n):
            xvd = (xvd + self._hw2 * (u - xv)) * self._inv_den_sp
            xv = xv + h * xvd
            xs.append(self._opening(xv))
        total = float((self.demand_coef * np.abs(xs[-1])).sum())
        qmax = self.supply.max_flow_m3_s
        s = 1.0 if total <= qmax else qmax / total
        dp_c = s * s * self.dp_margin
        s0 = self.ratio * position
        v = self.ratio * velocity
        pt, kint, ksa, ksb, aa, ab = self.pt, self.k_int, self.ks_a, self.ks_b, self.a_a, self.a_b
        av, bv = aa * v, ab * v
        vol_p = np.zeros(nf)
        e_pump = np.zeros(nf)
        req = None
        for i in range(n):
            x = xs[i]
            body2 = np.maximum(self.body0 + self.body_slope * np.tile(s0 + v * ((i + 1) * h), 2), 0.0)
            vol2 = self.vh + body2
            va, vb = vol2[:nf], vol2[nf:]
            pa0, pb0 = pa, pb
            for _ in range(self.newton):
                qva, dqva, qvb, dqvb, _, _, _ = self._valve(x, pa, pb, dp_c)
                qint = kint * (pa - pb)
                net_a = qva - av - qint - ksa * (pa - pt)
                net_b = qvb + bv + qint - ksb * (pb - pt)
                beta, dbeta = self._beta(np.concatenate([pa, pb]), vol2, body2)
                c2 = beta / vol2
                ca, cb = c2[:nf], c2[nf:]
                ga = pa - pa0 - h * ca * net_a
                gb = pb - pb0 - h * cb * net_b
                j11 = 1.0 - h * (ca * (dqva - kint - ksa) + dbeta[:nf] / va * net_a)
                j12 = -h * ca * kint
                j21 = -h * cb * kint
                j22 = 1.0 - h * (cb * (dqvb - kint - ksb) + dbeta[nf:] / vb * net_b)
                det = j11 * j22 - j12 * j21
                pa = pa - (j22 * ga - j12 * gb) / det
                pb = pb - (j11 * gb - j21 * ga) / det
            pa = np.minimum(np.maximum(pa, self.p_floor), self.p_relief)  # floor, then ideal port relief
            pb = np.minimum(np.maximum(pb, self.p_floor), self.p_relief)
            _, _, _, _, qin, dpin, pfed = self._valve(x, pa, pb, dp_c)
            vol_p += qin * h
            req = pfed + dpin
            e_pump += (req - pt) * qin * h
            req = np.where(x != 0.0, req, pt + self.dp_margin)
        for k, a in enumerate(acts):
            a._pa, a._pb, a._xv, a._xvd = float(pa[k]), float(pb[k]), float(xv[k]), float(xvd[k])
            a._t += dt
        # circuit: pump pressure and compensator throttling (only the pump energy is needed)
        q_in = vol_p / dt
        p_pump = min(max(float(req.max()), self.standby), self.supply.relief_pressure_pa)
        extra = np.where(q_in > 0.0, np.maximum(p_pump - req, 0.0) * q_in * dt, 0.0)
        power = float(e_pump.sum() + extra.sum()) / dt
        # output force: pressure force (cylinder) or motor torque with losses, friction, end stop
        vel = velocity
        dp = pa - pb
        f_cyl = pa * aa - pb * ab
        t_motor = self.disp * dp - self.eta_loss * self.disp * np.abs(dp) * np.tanh(self.gear * vel * self.inv_tanh_speed)
        f_p = np.where(self.motor, self.gear * t_motor, f_cyl)
        r = vel * self.inv_stribeck
        fric = ((self.f_coulomb + self.f_static_minus_coulomb * np.exp(-r * r)) * np.tanh(vel * self.inv_tanh)
                + self.f_viscous * vel)
        pe = position + vel * dt
        d_up = pe - self.upper
        d_lo = self.lower - pe
        stop = np.where(d_up > 0.0,
                        np.minimum(-(self.stop_k * d_up + self.stop_c * vel * np.minimum(d_up * self.stop_inv_cushion, 1.0)), 0.0),
                        np.where(d_lo > 0.0,
                                 np.maximum(self.stop_k * d_lo - self.stop_c * vel
                                            * np.minimum(d_lo * self.stop_inv_cushion, 1.0), 0.0), 0.0))
        return f_p - fric + stop, pa, pb, power
