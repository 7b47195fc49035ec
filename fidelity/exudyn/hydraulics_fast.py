"""One-pass step of the forwarder's six hydraulic functions (flat, specialized scalar code).

One job: the same physics as :meth:`hydraulics.circuit.HydraulicCircuit.step` over native actuators
(:mod:`hydraulics.integrator`: spool by backward Euler, chamber pressures by backward Euler with ``newton_iterations``
Newton iterations on the 2×2 system per sub-step, cavitation floor, ideal port relief, load-check valves, load-holding
valves = no spool leakage, LS flow sharing ``s = min(1, Q_max/ΣQ_demand)``, pump pressure ``max_i p_req,i``;
:mod:`hydraulics.actuator`: Stribeck friction, cushioned end stops, motor torque losses), but evaluated for all
functions in one call on flat per-function parameter tuples, without the library's dataclasses, validation and
per-step result objects (a numpy version over the six functions was measured 2× slower than the library: tiny
arrays). 73 µs vs 185 µs per 2 ms step (library) on the benchmark CPU. Only what the
co-simulation uses is computed: forces, end-of-step pressures, pump power (no flow/energy bookkeeping beyond that).

The state stays in the library's actuator objects (``_pa, _pb, _xv, _xvd, _t`` of each
:class:`hydraulics.actuator._ModelActuatorBase`): it is read before and written back after every step, so ``reset``,
``get_state``/``set_state`` and equilibrium initialization of the library keep working unchanged, and the fast and
the library path can be swapped at any step. ``tests/exudyn/test_exudyn_hydraulics_fast.py`` checks it against the
library step by step (incl. flow saturation, relief, end stops).
"""

from __future__ import annotations

import ctypes
import math

import numpy as np

from fidelity.exudyn._compiled import build
from hydraulics.actuator import ModelMotorActuator, _ModelActuatorBase
from hydraulics.components import SupplyConfig


class FastCircuitError(ValueError):
    """Actuators the vectorized step cannot represent (e.g. different sub-step counts)."""


class FastCircuit:
    """All functions of one :class:`~hydraulics.circuit.HydraulicCircuit` (same actuator objects) in one pass."""

    def __init__(self, actuators: list[_ModelActuatorBase], supply: SupplyConfig) -> None:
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
        self.motor = np.array([isinstance(a, ModelMotorActuator) for a in self.actuators])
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

    def step(self, u, position, velocity, dt: float):
        """Advance all functions by dt. Returns (force (n), p_A (n), p_B (n), pump power W).

        Scalar Python per function on precomputed parameter tuples: for six functions this is faster than numpy
        over the functions (measured 2× slower: tens of tiny-array calls per Newton iteration)."""
        if dt != self._dt:
            self._prepare(dt)
            self._rows = list(zip(*[a.tolist() for a in (
                self.a_a, self.a_b, self.vh[:len(self.actuators)], self.vh[len(self.actuators):],
                self.body0[:len(self.actuators)], self.body_slope[:len(self.actuators)],
                self.body0[len(self.actuators):], self.body_slope[len(self.actuators):],
                self.beta_oil[:len(self.actuators)], self.inv_beta_cyl[:len(self.actuators)],
                self.vh_over_beta_hose[:len(self.actuators)], self.vh_over_beta_hose[len(self.actuators):],
                self.p_floor, self.inv_span2[:len(self.actuators)], self.phi_min2[:len(self.actuators)],
                self.c_in, self.c_out, self.tr2, self.ks_a, self.ks_b, self.k_int, self.deadband,
                self._hw2, self._inv_den_sp, self.pt, self.p_relief, self.dp_margin, self.ratio, self.demand_coef)]))
            self._out_rows = list(zip(*[a.tolist() for a in (
                self.motor.astype(float), self.gear, self.disp, self.eta_loss, self.inv_tanh_speed, self.lower,
                self.upper, self.f_coulomb, self.f_static_minus_coulomb, self.inv_stribeck, self.inv_tanh,
                self.f_viscous, self.stop_k, self.stop_c, self.stop_inv_cushion)]))
        n, h, newton = self._n, self._h, self.newton
        sqrt, tanh, exp = math.sqrt, math.tanh, math.exp
        acts = self.actuators
        u = [float(x) for x in u]
        position = [float(x) for x in position]
        velocity = [float(x) for x in velocity]
        # spool trajectories and flow demand (shared by the sharing prediction and the integration)
        spool = []
        total = 0.0
        for k, a in enumerate(acts):
            r = self._rows[k]
            db, hw2, iden = r[21], r[22], r[23]
            xv, xvd, uk = a._xv, a._xvd, u[k]
            xs = []
            for _ in range(n):
                xvd = (xvd + hw2 * (uk - xv)) * iden
                xv = xv + h * xvd
                c = 1.0 if xv > 1.0 else (-1.0 if xv < -1.0 else xv)
                ax = abs(c) - db
                xs.append(0.0 if ax <= 0.0 else math.copysign(ax / (1.0 - db), xv))
            spool.append((xv, xvd, xs))
            total += r[28] * abs(xs[-1])
        qmax = self.supply.max_flow_m3_s
        s = 1.0 if total <= qmax else qmax / total
        s2 = s * s
        force, pa_out, pb_out = [], [], []
        e_pump_sum = 0.0
        q_in_l, req_l = [], []
        for k, a in enumerate(acts):
            (aa, ab, vha, vhb, ba0, bas, bb0, bbs, boil, ibcyl, vhha, vhhb, pfl, ispan, phimin, cin, cout, tr2, ksa,
             ksb, kint, _, _, _, pt, prel, dpm, ratio, _) = self._rows[k]
            kphi = 1.0 - phimin
            xv, xvd, xs = spool[k]
            dp_c = s2 * dpm
            pa, pb = a._pa, a._pb
            s0, v = ratio * position[k], ratio * velocity[k]
            av, bv = aa * v, ab * v
            vol_p = e_pump = 0.0
            req = pt + dpm
            for i in range(n):
                x = xs[i]
                sp = s0 + v * (i + 1) * h
                body_a = ba0 + bas * sp
                if body_a < 0.0:
                    body_a = 0.0
                body_b = bb0 + bbs * sp
                if body_b < 0.0:
                    body_b = 0.0
                va, vb = vha + body_a, vhb + body_b
                sa = body_a * ibcyl + vhha
                sb = body_b * ibcyl + vhhb
                pa0, pb0 = pa, pb
                ax = x if x > 0.0 else -x
                cinx, coutx = cin * ax, cout * ax
                for _ in range(newton):
                    # valve (integrator._valve)
                    if x != 0.0:
                        if x > 0.0:
                            p_in, p_out = pa, pb
                        else:
                            p_in, p_out = pb, pa
                        b = prel - p_in
                        d = dp_c - b
                        sq = sqrt(d * d + tr2)
                        dpin = 0.5 * (dp_c + b - sq)
                        if dpin > 0.0:
                            rr = dpin * dpin + tr2
                            r4 = sqrt(sqrt(rr))
                            qin = cinx * dpin / r4
                            dqin = -cinx * (0.5 * dpin * dpin + tr2) / (rr * r4) * 0.5 * (1.0 + d / sq)
                        else:
                            qin = dqin = 0.0
                        dpo = p_out - pt
                        rr = dpo * dpo + tr2
                        r4 = sqrt(sqrt(rr))
                        qout = coutx * dpo / r4
                        dqout = coutx * (0.5 * dpo * dpo + tr2) / (rr * r4)
                        if x > 0.0:
                            qva, dqva, qvb, dqvb = qin, dqin, -qout, -dqout
                        else:
                            qva, dqva, qvb, dqvb = -qout, -dqout, qin, dqin
                    else:
                        qva = dqva = qvb = dqvb = 0.0
                    qint = kint * (pa - pb)
                    net_a = qva - av - qint - ksa * (pa - pt)
                    net_b = qvb + bv + qint - ksb * (pb - pt)
                    # effective bulk moduli (integrator._beta)
                    uu = (pa - pfl) * ispan
                    if uu >= 1.0:
                        phi, dphi = 1.0, 0.0
                    elif uu <= 0.0:
                        phi, dphi = phimin, 0.0
                    else:
                        phi = phimin + kphi * uu * uu * (3.0 - 2.0 * uu)
                        dphi = kphi * 6.0 * uu * (1.0 - uu) * ispan
                    bphi = boil * phi
                    beta_a = 1.0 / (1.0 / bphi + sa / va)
                    dba = beta_a * beta_a * dphi / (bphi * phi)
                    uu = (pb - pfl) * ispan
                    if uu >= 1.0:
                        phi, dphi = 1.0, 0.0
                    elif uu <= 0.0:
                        phi, dphi = phimin, 0.0
                    else:
                        phi = phimin + kphi * uu * uu * (3.0 - 2.0 * uu)
                        dphi = kphi * 6.0 * uu * (1.0 - uu) * ispan
                    bphi = boil * phi
                    beta_b = 1.0 / (1.0 / bphi + sb / vb)
                    dbb = beta_b * beta_b * dphi / (bphi * phi)
                    ca, cb = beta_a / va, beta_b / vb
                    ga = pa - pa0 - h * ca * net_a
                    gb = pb - pb0 - h * cb * net_b
                    j11 = 1.0 - h * (ca * (dqva - kint - ksa) + dba / va * net_a)
                    j12 = -h * ca * kint
                    j21 = -h * cb * kint
                    j22 = 1.0 - h * (cb * (dqvb - kint - ksb) + dbb / vb * net_b)
                    det = j11 * j22 - j12 * j21
                    pa = pa - (j22 * ga - j12 * gb) / det
                    pb = pb - (j11 * gb - j21 * ga) / det
                # cavitation floor, then ideal port relief
                if pa < pfl:
                    pa = pfl
                if pb < pfl:
                    pb = pfl
                if pa > prel:
                    pa = prel
                if pb > prel:
                    pb = prel
                # pump-side bookkeeping at the accepted pressures (meter-in flow, required supply pressure)
                if x != 0.0:
                    p_in = pa if x > 0.0 else pb
                    b = prel - p_in
                    d = dp_c - b
                    dpin = 0.5 * (dp_c + b - sqrt(d * d + tr2))
                    qin = cinx * dpin / sqrt(sqrt(dpin * dpin + tr2)) if dpin > 0.0 else 0.0
                    req = p_in + dpin
                    vol_p += qin * h
                    e_pump += (req - pt) * qin * h
                else:
                    req = pt + dpm
            a._pa, a._pb, a._xv, a._xvd = pa, pb, xv, xvd
            a._t += dt
            e_pump_sum += e_pump
            q_in_l.append(vol_p / dt)
            req_l.append(req)
            # output force (actuator._output_force)
            (motor, gear, disp, eta_loss, itsp, lower, upper, fc, fsc, istr, itanh, fvisc, sk, sc,
             sic) = self._out_rows[k]
            vel = velocity[k]
            if motor:
                dp = pa - pb
                fp = gear * (disp * dp - eta_loss * disp * abs(dp) * tanh(gear * vel * itsp))
            else:
                fp = pa * aa - pb * ab
            rv = vel * istr
            fric = (fc + fsc * exp(-rv * rv)) * tanh(vel * itanh) + fvisc * vel
            pe = position[k] + vel * dt
            if pe > upper:
                dd = pe - upper
                stop = min(-(sk * dd + sc * vel * min(dd * sic, 1.0)), 0.0)
            elif pe < lower:
                dd = lower - pe
                stop = max(sk * dd - sc * vel * min(dd * sic, 1.0), 0.0)
            else:
                stop = 0.0
            force.append(fp - fric + stop)
            pa_out.append(pa)
            pb_out.append(pb)
        # circuit: pump pressure and compensator throttling (only the pump energy is needed)
        p_pump = min(max(max(req_l), self.standby), self.supply.relief_pressure_pa)
        extra = 0.0
        for q_in, req in zip(q_in_l, req_l):
            if q_in > 0.0 and p_pump > req:
                extra += (p_pump - req) * q_in * dt
        return np.array(force), np.array(pa_out), np.array(pb_out), (e_pump_sum + extra) / dt


# per-function parameter row of the compiled step (enum P_* in fidelity/exudyn/_compiled/forwarder_native.h, same order)
NATIVE_PARAMS = ("a_a", "a_b", "vh_a", "vh_b", "body_a0", "body_a_slope", "body_b0", "body_b_slope", "beta_oil",
                 "inv_beta_cyl", "vh_over_beta_hose_a", "vh_over_beta_hose_b", "p_floor", "inv_span", "phi_min",
                 "c_in", "c_out", "tr2", "ks_a", "ks_b", "k_int", "deadband", "omega", "zeta", "pt", "p_relief",
                 "dp_margin", "ratio", "demand_coef", "motor", "gear", "disp", "eta_loss", "inv_tanh_speed", "lower",
                 "upper", "f_coulomb", "f_static_minus_coulomb", "inv_stribeck", "inv_tanh", "f_viscous", "stop_k",
                 "stop_c", "stop_inv_cushion")


def compiled_param_table(fc: FastCircuit) -> np.ndarray:
    """(n, len(NATIVE_PARAMS)) C-contiguous parameter rows of the compiled step, from the reference's arrays."""
    n = len(fc.actuators)
    cols = {"vh_a": fc.vh[:n], "vh_b": fc.vh[n:], "body_a0": fc.body0[:n], "body_b0": fc.body0[n:],
            "body_a_slope": fc.body_slope[:n], "body_b_slope": fc.body_slope[n:], "beta_oil": fc.beta_oil[:n],
            "inv_beta_cyl": fc.inv_beta_cyl[:n], "vh_over_beta_hose_a": fc.vh_over_beta_hose[:n],
            "vh_over_beta_hose_b": fc.vh_over_beta_hose[n:], "inv_span": fc.inv_span2[:n], "phi_min": fc.phi_min2[:n],
            "pt": fc.pt, "motor": fc.motor.astype(float)}
    return np.ascontiguousarray(np.stack([np.asarray(cols[k] if k in cols else getattr(fc, k), dtype=float)
                                          for k in NATIVE_PARAMS], axis=1))


class CompiledCircuit:
    """:class:`FastCircuit` in compiled C (``fidelity/exudyn/_compiled/hydraulics.c``): same equations, same state.

    Drop-in for :meth:`FastCircuit.step`: the state is read from the library's actuator objects into
    :attr:`state` ((n, 4): p_A, p_B, x_v, x_v' per function) and written back on every call (:meth:`pull`,
    :meth:`push`; ``HydraulicActuation``'s compiled step does the same around ``fwd_actuation_step``). Raises :class:`FastCircuitError` when the library cannot be loaded."""

    def __init__(self, actuators: list[_ModelActuatorBase], supply: SupplyConfig, lib=None) -> None:
        self.lib = lib or build.load()
        if self.lib is None:
            raise FastCircuitError("the compiled hydraulics step is unavailable (no C compiler)")
        self.reference = FastCircuit(actuators, supply)
        self.actuators = self.reference.actuators
        n = len(self.actuators)
        self.params = compiled_param_table(self.reference)
        self.c = build.FwdCircuit(n, self.reference.newton, self.reference.max_substep, supply.max_flow_m3_s,
                                  self.reference.standby, supply.relief_pressure_pa,
                                  self.params.ctypes.data_as(build._dp))
        self.state = np.zeros((n, 4))
        self._in = np.zeros((3, n))
        self._out = np.zeros(3 * n + 1)
        self._t_run = 0.0  # time advanced since the last pull (added to each actuator's clock on push)
        self._p = (ctypes.byref(self.c), self.state.ctypes.data, self._in[0].ctypes.data, self._in[1].ctypes.data,
                   self._in[2].ctypes.data, self._out.ctypes.data)

    def pull(self) -> None:
        """Load the state from the actuator objects."""
        self.state[:] = [(a._pa, a._pb, a._xv, a._xvd) for a in self.actuators]
        self._t_run = 0.0

    def push(self) -> None:
        """Write the state back into the actuator objects (their clocks advanced by the time stepped since pull)."""
        for a, (pa, pb, xv, xvd) in zip(self.actuators, self.state.tolist()):
            a._pa, a._pb, a._xv, a._xvd = pa, pb, xv, xvd
            a._t += self._t_run
        self._t_run = 0.0

    def step(self, u, position, velocity, dt: float):
        """Advance all functions by dt (s). Returns (force (n), p_A (n), p_B (n), pump power W), as FastCircuit."""
        self.pull()
        self._in[0], self._in[1], self._in[2] = u, position, velocity
        cs, st, pu, pp, pv, po = self._p
        if self.lib.fwd_circuit_step(cs, st, pu, pp, pv, dt, po):
            raise FastCircuitError(f"dt = {dt} s needs more than the compiled sub-step limit")
        self._t_run = dt
        self.push()
        n = len(self.actuators)
        o = self._out
        return o[:n].copy(), o[n:2 * n].copy(), o[2 * n:3 * n].copy(), float(o[3 * n])
