"""The hydraulic core's circuit step as Warp kernels over (worlds × functions), for the batched GPU env.

Reference: ``hydraulics/_core/core.c`` (``hc_circuit_step`` and the laws it is made of). This file is the second
implementation of that model, forced by the hardware (the C core runs on the host, the batched env on the GPU): the
same equations in the same order and the same discretization (spool backward Euler, chambers by backward Euler on the
oil volume balance in ∫dp/β with Newton on the 2×2 system per sub-step, cavitation floor, ideal port relief, flow
sharing from the end-of-step demands, pump pressure = highest requirement, compensator throttling, Stribeck friction,
cushioned end stops, the mass-conserving displacement correction and the force slopes). Every function below is
named after its C counterpart. ``tests/fidelity/test_hydraulics_warp.py`` binds the two: same inputs → same
pressures, forces, slopes and pump totals within 1e-5 relative in float64 (and a stated tolerance in float32).

Tables are the core's own: the parameter rows (``Layout.function``), state blocks (``Layout.state``), output rows
(``Layout.output``) and circuit totals (``Layout.total``), with the column order read from the library
(:func:`hydraulics._core.binding.layout`), never repeated here. One circuit per world: ``state`` (worlds, n, state),
``out`` (worlds, n, output), ``totals`` (worlds, total); the parameter rows (n, function) are shared by all worlds or
(``per_world``) one block per world, the supply one row per world.

Differences in form, not in arithmetic: the C step returns a code per call, here ``status`` holds one per world
(0 ok, -2 non-finite input, -3 non-finite result); a rejected world keeps its state (as in C) but its output rows
hold the rejected step's values.
"""

# no `from __future__ import annotations`: Warp reads the kernels' annotations, which name the closure `scalar`

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import warp as wp

from hydraulics._core.binding import layout
from hydraulics.circuit import HydraulicCircuit

__all__ = ["PRECISIONS", "SUPPLY_COLUMNS", "WarpCircuit", "kernels"]

#: floating-point types the kernels are built for
PRECISIONS = {"float64": wp.float64, "float32": wp.float32}

_KERNELS: dict[str, SimpleNamespace] = {}

#: Columns of a supply row (:attr:`WarpCircuit.supply_rows`, one per world): tank, relief and margin pressure (Pa),
#: the pump's flow limit (m³/s).
SUPPLY_COLUMNS = ("tank_pressure_pa", "relief_pressure_pa", "margin_pressure_pa", "max_flow_m3_s")


def kernels(precision: str = "float64") -> SimpleNamespace:
    """The three kernels of one circuit step (``flow_demand``, ``integrate``, ``pump``) and the whole step with
    the velocity probe for one world as a function (``circuit_step``, for kernels that loop over the sub-steps in
    one thread) in ``precision``, built once per process (Warp caches the compiled module on disk)."""
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}; choose one of {tuple(PRECISIONS)}")
    if precision not in _KERNELS:
        _KERNELS[precision] = _build(PRECISIONS[precision], f"fidelity_lowfi_hydraulics_core_{precision}")
    return _KERNELS[precision]


def _build(scalar, module: str) -> SimpleNamespace:
    lay = layout()
    F = {n: i for i, n in enumerate(lay.function)}
    S = {n: i for i, n in enumerate(lay.state)}
    O = {n: i for i, n in enumerate(lay.output)}  # noqa: E741
    T = {n: i for i, n in enumerate(lay.total)}
    NS = len(lay.state)
    # parameter columns
    ROTARY, AREA_A, AREA_B = F["rotary"], F["area_a"], F["area_b"]
    HOSE_A, HOSE_B = F["hose_volume_a_m3"], F["hose_volume_b_m3"]
    BODY_A0, BODY_AS, BODY_B0, BODY_BS = (F["body_volume_a0_m3"], F["body_volume_a_slope"], F["body_volume_b0_m3"],
                                          F["body_volume_b_slope"])
    GEAR, OIL, WALL, HOSE_MOD = F["gear_ratio"], F["oil_bulk_modulus_pa"], F["wall_bulk_modulus_pa"], \
        F["hose_bulk_modulus_pa"]
    CAV_FLOOR, CAV_TR, PHI_MIN = F["cavitation_floor_pa"], F["cavitation_transition_pa"], F["min_modulus_fraction"]
    C_IN, C_OUT, LAM_TR, DEADBAND = F["meter_in_coefficient"], F["meter_out_coefficient"], \
        F["laminar_transition_pa"], F["deadband"]
    SPOOL_W, SPOOL_Z = F["spool_omega_rad_s"], F["spool_damping"]
    K_SA, K_SB, K_INT = F["spool_leakage_a_m3_s_pa"], F["spool_leakage_b_m3_s_pa"], F["internal_leakage_m3_s_pa"]
    M_LOSS, M_TANH = F["motor_loss_fraction"], F["motor_loss_tanh_speed_rad_s"]
    FR_C, FR_S, FR_SV, FR_TV, FR_V = (F["friction_coulomb"], F["friction_static"], F["friction_stribeck_velocity"],
                                      F["friction_tanh_velocity"], F["friction_viscous"])
    ST_LO, ST_HI, ST_K, ST_D, ST_L = (F["stop_lower"], F["stop_upper"], F["stop_stiffness"], F["stop_damping"],
                                      F["stop_cushion_length"])
    MAX_SUB, NEWTON = F["max_substep_s"], F["newton_iterations"]
    SP_TANK, SP_RELIEF, SP_MARGIN, SP_FLOW = range(len(SUPPLY_COLUMNS))  # in SUPPLY_COLUMNS order
    # state, output and total columns
    S_PA, S_PB, S_XV, S_XVD, S_T, S_PRED = (S["pressure_a_pa"], S["pressure_b_pa"], S["spool_position"],
                                            S["spool_velocity_1_s"], S["time_s"], S["predicted_position"])
    (O_FORCE, O_PA, O_PB, O_QA, O_QB, O_QIN, O_DEMAND, O_REQ, O_FRIC, O_STOP, O_KPOS, O_KVEL, O_XV, O_X, O_EPUMP,
     O_ETHR, O_ELEAK, O_WHYD, O_ECOMP) = (O[n] for n in (
        "force", "pressure_a_pa", "pressure_b_pa", "flow_a_m3_s", "flow_b_m3_s", "meter_in_flow_m3_s",
        "flow_demand_m3_s", "required_supply_pa", "friction", "end_stop", "force_position_slope",
        "force_velocity_slope", "spool_position", "valve_opening", "pump_energy_j", "throttling_loss_j",
        "leakage_loss_j", "hydraulic_work_j", "compression_energy_j"))
    T_SCALE, T_PP, T_QP, T_EP, T_PW = (T[n] for n in ("flow_scale", "pump_pressure_pa", "pump_flow_m3_s",
                                                      "pump_energy_j", "pump_power_w"))
    ZERO, HALF, ONE, TWO, THREE, SIX = (scalar(v) for v in (0.0, 0.5, 1.0, 2.0, 3.0, 6.0))
    PANELS, GX0, GW0, GW1 = scalar(64.0), scalar(0.7745966692414834), scalar(0.5555555555555556), \
        scalar(0.8888888888888888)  # hc_cavitation_excess: 3-point Gauss-Legendre panels per transition span
    TOL_REL, TOL_ABS = scalar(1e-12), scalar(1e-9)  # chamber_pressure's Newton
    EPS_SUB = scalar(1e-9)
    wp.get_module(module).options["enable_backward"] = False

    def func(f):
        return wp.func(f, module=module)

    def kernel(f):
        return wp.kernel(f, module=module)

    # ------------------------------------------------------------------ elementary laws
    @func
    def hc_orifice_flow(cv: scalar, opening: scalar, dp_pa: scalar, transition_pa: scalar):
        return cv * opening * dp_pa / wp.sqrt(wp.sqrt(dp_pa * dp_pa + transition_pa * transition_pa))

    @func
    def hc_orifice_flow_derivative(cv: scalar, opening: scalar, dp_pa: scalar, transition_pa: scalar):
        r = dp_pa * dp_pa + transition_pa * transition_pa
        return cv * opening * (HALF * dp_pa * dp_pa + transition_pa * transition_pa) / (r * wp.sqrt(wp.sqrt(r)))

    @func
    def hc_valve_opening(spool_position: scalar, deadband: scalar):
        xv = spool_position
        if xv > ONE:
            xv = ONE
        elif xv < -ONE:
            xv = -ONE
        ax = wp.abs(xv) - deadband
        if ax <= ZERO:
            return ZERO
        mag = ax / (ONE - deadband)
        if xv < ZERO:
            return -mag
        return mag

    @func
    def hc_spool_step(x: scalar, xdot: scalar, command: scalar, h: scalar, omega: scalar, zeta: scalar):
        w2 = omega * omega
        xd = (xdot + h * w2 * (command - x)) / (ONE + TWO * zeta * omega * h + h * h * w2)
        return x + h * xd, xd

    @func
    def hc_cavitation_factor(p_pa: scalar, floor_pa: scalar, transition_pa: scalar, phi_min: scalar):
        span = transition_pa - floor_pa
        u = (p_pa - floor_pa) / span
        if u >= ONE:
            return ONE, ZERO
        if u <= ZERO:
            return phi_min, ZERO
        k = ONE - phi_min
        return phi_min + k * u * u * (THREE - TWO * u), k * SIX * u * (ONE - u) / span

    @func
    def hc_cavitation_excess(p0_pa: scalar, p_pa: scalar, floor_pa: scalar, transition_pa: scalar, phi_min: scalar):
        sign = ONE
        if p_pa < p0_pa:
            sign = -ONE
        lo = wp.min(p0_pa, p_pa)
        hi = wp.max(p0_pa, p_pa)
        span = transition_pa - floor_pa
        k = ONE - phi_min
        total = ZERO
        if lo < floor_pa:
            total += (wp.min(hi, floor_pa) - lo) * (ONE / phi_min - ONE)
        a = wp.max(lo, floor_pa)
        b = wp.min(hi, transition_pa)
        if b > a and k > ZERO:
            n = int(wp.ceil(PANELS * (b - a) / span))
            if n < 1:
                n = 1
            w = (b - a) / scalar(n)
            for i in range(n):
                mid = a + (scalar(i) + HALF) * w
                for j in range(3):
                    x = GX0
                    gw = GW0
                    if j == 1:
                        x = ZERO
                        gw = GW1
                    if j == 2:
                        x = -GX0
                    u = (mid + HALF * w * x - floor_pa) / span
                    total += HALF * w * gw * (ONE / (phi_min + k * u * u * (THREE - TWO * u)) - ONE)
        return sign * total

    @func
    def hc_bulk_modulus(phi: scalar, dphi_dp: scalar, body_volume_m3: scalar, hose_volume_m3: scalar, oil_pa: scalar,
                        wall_pa: scalar, hose_pa: scalar):
        vol = body_volume_m3 + hose_volume_m3
        beta = ONE / (ONE / (oil_pa * phi) + body_volume_m3 / (vol * wall_pa) + hose_volume_m3 / (vol * hose_pa))
        return beta, beta * beta * dphi_dp / (oil_pa * phi * phi)

    @func
    def hc_stribeck_friction(velocity: scalar, coulomb: scalar, stat: scalar, stribeck_velocity: scalar,
                             tanh_velocity: scalar, viscous: scalar):
        r = velocity / stribeck_velocity
        return (coulomb + (stat - coulomb) * wp.exp(-r * r)) * wp.tanh(velocity / tanh_velocity) + viscous * velocity

    @func
    def hc_end_stop_force(position: scalar, velocity: scalar, lower: scalar, upper: scalar, stiffness: scalar,
                          damping: scalar, cushion_length: scalar):
        if position > upper:
            d = position - upper
            f = -(stiffness * d + damping * velocity * wp.min(d / cushion_length, ONE))
            return wp.min(f, ZERO)
        if position < lower:
            d = lower - position
            f = stiffness * d - damping * velocity * wp.min(d / cushion_length, ONE)
            return wp.max(f, ZERO)
        return ZERO

    @func
    def hc_stribeck_friction_slope(velocity: scalar, coulomb: scalar, stat: scalar, stribeck_velocity: scalar,
                                   tanh_velocity: scalar, viscous: scalar):
        r = velocity / stribeck_velocity
        e = wp.exp(-r * r)
        th = wp.tanh(velocity / tanh_velocity)
        g = coulomb + (stat - coulomb) * e
        dg = -(stat - coulomb) * e * TWO * r / stribeck_velocity
        return dg * th + g * (ONE - th * th) / tanh_velocity + viscous

    @func
    def hc_end_stop_slopes(position: scalar, velocity: scalar, lower: scalar, upper: scalar, stiffness: scalar,
                           damping: scalar, cushion_length: scalar):
        if hc_end_stop_force(position, velocity, lower, upper, stiffness, damping, cushion_length) == ZERO:
            return ZERO, ZERO
        d = lower - position
        sd = -ONE
        if position > upper:
            d = position - upper
            sd = ONE
        w = wp.min(d / cushion_length, ONE)
        dw = ZERO
        if d < cushion_length:
            dw = sd / cushion_length
        return -stiffness - damping * velocity * dw, -damping * w

    # ------------------------------------------------------------------ one function (row k of P)
    @func
    def valve(P: wp.array2d(dtype=scalar), k: int, pt: scalar, prel: scalar, x: scalar, pa: scalar, pb: scalar,
              dp_c: scalar):
        """(qva, dqva, qvb, dqvb, qin, dpin, pfed, qout, pout) of core.c's ValveFlows."""
        tr = P[k, LAM_TR]
        if x == ZERO:
            return ZERO, ZERO, ZERO, ZERO, ZERO, ZERO, pt, ZERO, pt
        ax = wp.abs(x)
        p_fed = pb
        p_drained = pa
        if x > ZERO:
            p_fed = pa
            p_drained = pb
        b = prel - p_fed
        d = dp_c - b
        sq = wp.sqrt(d * d + tr * tr)
        dpin = HALF * (dp_c + b - sq)
        qin = ZERO
        dqin = ZERO
        if dpin > ZERO:
            qin = hc_orifice_flow(P[k, C_IN], ax, dpin, tr)
            dqin = -hc_orifice_flow_derivative(P[k, C_IN], ax, dpin, tr) * HALF * (ONE + d / sq)
        qout = hc_orifice_flow(P[k, C_OUT], ax, p_drained - pt, tr)
        dqout = hc_orifice_flow_derivative(P[k, C_OUT], ax, p_drained - pt, tr)
        if x > ZERO:
            return qin, dqin, -qout, -dqout, qin, dpin, p_fed, qout, p_drained
        return -qout, -dqout, qin, dqin, qin, dpin, p_fed, qout, p_drained

    @func
    def chamber_beta(P: wp.array2d(dtype=scalar), k: int, p: scalar, body: scalar, hose: scalar):
        phi, dphi = hc_cavitation_factor(p, P[k, CAV_FLOOR], P[k, CAV_TR], P[k, PHI_MIN])
        return hc_bulk_modulus(phi, dphi, body, hose, P[k, OIL], P[k, WALL], P[k, HOSE_MOD])

    @func
    def chamber_strain(P: wp.array2d(dtype=scalar), k: int, p0: scalar, p: scalar, body: scalar, hose: scalar):
        if p == p0:
            return ZERO
        vol = body + hose
        e = P[k, OIL]
        c = ONE / e + body / (vol * P[k, WALL]) + hose / (vol * P[k, HOSE_MOD])
        strain = c * (p - p0)
        if p < P[k, CAV_TR] or p0 < P[k, CAV_TR]:
            strain += hc_cavitation_excess(p0, p, P[k, CAV_FLOOR], P[k, CAV_TR], P[k, PHI_MIN]) / e
        return strain

    @func
    def chamber_pressure(P: wp.array2d(dtype=scalar), k: int, p0: scalar, strain: scalar, body: scalar,
                         hose: scalar):
        b0, d0 = chamber_beta(P, k, p0, body, hose)
        p = p0 + b0 * strain
        for it in range(8):
            bp, dp = chamber_beta(P, k, p, body, hose)
            step = (chamber_strain(P, k, p0, p, body, hose) - strain) * bp
            p = p - step
            if wp.abs(step) <= TOL_REL * wp.abs(p) + TOL_ABS:
                break
        return p

    @func
    def substeps(P: wp.array2d(dtype=scalar), k: int, dt: scalar):
        n = int(wp.ceil(dt / P[k, MAX_SUB] - EPS_SUB))
        if n < 1:
            n = 1
        return n, dt / scalar(n)

    @func
    def chamber_volumes(P: wp.array2d(dtype=scalar), k: int, s: scalar):
        return (wp.max(P[k, BODY_A0] + P[k, BODY_AS] * s, ZERO), wp.max(P[k, BODY_B0] + P[k, BODY_BS] * s, ZERO))

    @func
    def oil_stiffness(P: wp.array2d(dtype=scalar), k: int, pa: scalar, pb: scalar, s: scalar):
        body_a, body_b = chamber_volumes(P, k, s)
        va = P[k, HOSE_A] + body_a
        vb = P[k, HOSE_B] + body_b
        ba, dba = chamber_beta(P, k, pa, body_a, P[k, HOSE_A])
        bb, dbb = chamber_beta(P, k, pb, body_b, P[k, HOSE_B])
        return ba * P[k, AREA_A] * P[k, AREA_A] / va + bb * P[k, AREA_B] * P[k, AREA_B] / vb

    # ------------------------------------------------------------------ kernels
    @func
    def flow_demand_one(P: wp.array2d(dtype=scalar), state: wp.array3d(dtype=scalar), u: wp.array2d(dtype=scalar),
                        dt: scalar, dpm: scalar, out: wp.array3d(dtype=scalar), w: int, k: int, r: int):
        """Meter-in flow function k of world w (parameter row r) would take unsaturated at its end-of-step opening
        (core.c flow_demand)."""
        n, h = substeps(P, r, dt)
        xv = state[w, k, S_XV]
        xvd = state[w, k, S_XVD]
        for i in range(n):
            xv, xvd = hc_spool_step(xv, xvd, u[w, k], h, P[r, SPOOL_W], P[r, SPOOL_Z])
        x = hc_valve_opening(xv, P[r, DEADBAND])
        out[w, k, O_DEMAND] = hc_orifice_flow(P[r, C_IN], wp.abs(x), dpm, P[r, LAM_TR])

    @func
    def integrate_one(P: wp.array2d(dtype=scalar), state: wp.array3d(dtype=scalar), u: wp.array2d(dtype=scalar),
                      position: wp.array2d(dtype=scalar), velocity: wp.array2d(dtype=scalar), dt: scalar, pt: scalar,
                      prel: scalar, dpm: scalar, max_flow: scalar, next_state: wp.array3d(dtype=scalar),
                      out: wp.array3d(dtype=scalar), w: int, k: int, r: int):
        """Function k of world w (parameter row r) over dt at the circuit's flow scale: displacement correction,
        sub-steps, force and slopes (the body of core.c's per-function loop in hc_circuit_step, with integrate and
        output_force)."""
        nf = out.shape[1]
        total = ZERO
        for j in range(nf):
            total += out[w, j, O_DEMAND]
        scale = ONE
        if total > max_flow:
            scale = max_flow / total
        gear = P[r, GEAR]
        s0 = gear * position[w, k]
        v = gear * velocity[w, k]
        pa = state[w, k, S_PA]
        pb = state[w, k, S_PB]
        pred = state[w, k, S_PRED]
        # correct_displacement: compress the chambers by the displacement the last step did not predict
        if wp.isfinite(pred):
            ds = s0 - pred
            if ds != ZERO:
                cba, cbb = chamber_volumes(P, r, pred + ds)
                cva = P[r, HOSE_A] + cba
                cvb = P[r, HOSE_B] + cbb
                pa_c = chamber_pressure(P, r, pa, -P[r, AREA_A] * ds / cva, cba, P[r, HOSE_A])
                pb_c = chamber_pressure(P, r, pb, P[r, AREA_B] * ds / cvb, cbb, P[r, HOSE_B])
                pa_c = wp.min(wp.max(pa_c, P[r, CAV_FLOOR]), prel)
                pb = wp.min(wp.max(pb_c, P[r, CAV_FLOOR]), prel)
                pa = pa_c
        # integrate
        n, h = substeps(P, r, dt)
        newton = int(P[r, NEWTON])
        dp_c = scale * scale * dpm
        kint = P[r, K_INT]
        ksa = P[r, K_SA]
        ksb = P[r, K_SB]
        aa = P[r, AREA_A]
        ab = P[r, AREA_B]
        pfl = P[r, CAV_FLOOR]
        hose_a = P[r, HOSE_A]
        hose_b = P[r, HOSE_B]
        xv = state[w, k, S_XV]
        xvd = state[w, k, S_XVD]
        vol_a = ZERO
        vol_b = ZERO
        vol_p = ZERO
        e_pump = ZERO
        e_thr = ZERO
        e_leak = ZERO
        w_hyd = ZERO
        e_comp = ZERO
        req = pt + dpm
        x = ZERO
        for i in range(n):
            xv, xvd = hc_spool_step(xv, xvd, u[w, k], h, P[r, SPOOL_W], P[r, SPOOL_Z])
            x = hc_valve_opening(xv, P[r, DEADBAND])
            s = s0 + v * scalar(i + 1) * h
            body_a = P[r, BODY_A0] + P[r, BODY_AS] * s
            body_b = P[r, BODY_B0] + P[r, BODY_BS] * s
            if body_a < ZERO:
                body_a = ZERO
            if body_b < ZERO:
                body_b = ZERO
            va = hose_a + body_a
            vb = hose_b + body_b
            pa0 = pa
            pb0 = pb
            for it in range(newton):
                qva, dqva, qvb, dqvb, qin, dpin, pfed, qout, pout = valve(P, r, pt, prel, x, pa, pb, dp_c)
                qint = kint * (pa - pb)
                net_a = qva - aa * v - qint - ksa * (pa - pt)
                net_b = qvb + ab * v + qint - ksb * (pb - pt)
                ba, dba = chamber_beta(P, r, pa, body_a, hose_a)
                bb, dbb = chamber_beta(P, r, pb, body_b, hose_b)
                ga = chamber_strain(P, r, pa0, pa, body_a, hose_a) - h * net_a / va
                gb = chamber_strain(P, r, pb0, pb, body_b, hose_b) - h * net_b / vb
                j11 = ONE / ba - h * (dqva - kint - ksa) / va
                j12 = -h * kint / va
                j21 = -h * kint / vb
                j22 = ONE / bb - h * (dqvb - kint - ksb) / vb
                det = j11 * j22 - j12 * j21
                pa_new = pa - (j22 * ga - j12 * gb) / det
                pb = pb - (j11 * gb - j21 * ga) / det
                pa = pa_new
            # cavitation floor, then ideal port relief (spill the excess volume to tank at the relief pressure)
            if pa < pfl:
                pa = pfl
            if pb < pfl:
                pb = pfl
            spill_a = ZERO
            spill_b = ZERO
            if pa > prel:
                spill_a = chamber_strain(P, r, prel, pa, body_a, hose_a) * va
                pa = prel
            if pb > prel:
                spill_b = chamber_strain(P, r, prel, pb, body_b, hose_b) * vb
                pb = prel
            # bookkeeping at the accepted pressures
            qva, dqva, qvb, dqvb, qin, dpin, pfed, qout, pout = valve(P, r, pt, prel, x, pa, pb, dp_c)
            qint = kint * (pa - pb)
            vol_a += qva * h - spill_a
            vol_b += qvb * h - spill_b
            e_thr += (prel - pt) * (spill_a + spill_b)
            vol_p += qin * h
            if x != ZERO:
                req = pfed + dpin
            else:
                req = pt + dpm
            e_pump += (pfed + dpin - pt) * qin * h
            e_thr += (dpin * qin + (pout - pt) * qout) * h
            e_leak += (qint * (pa - pb) + ksa * (pa - pt) * (pa - pt) + ksb * (pb - pt) * (pb - pt)) * h
            w_hyd += ((pa - pt) * aa - (pb - pt) * ab) * v * h
            e_comp += ((pa - pt) * va * chamber_strain(P, r, pa0, pa, body_a, hose_a)
                       + (pb - pt) * vb * chamber_strain(P, r, pb0, pb, body_b, hose_b))
        pred_end = s0 + v * dt
        next_state[w, k, S_PA] = pa
        next_state[w, k, S_PB] = pb
        next_state[w, k, S_XV] = xv
        next_state[w, k, S_XVD] = xvd
        next_state[w, k, S_T] = state[w, k, S_T] + dt
        next_state[w, k, S_PRED] = pred_end
        out[w, k, O_PA] = pa
        out[w, k, O_PB] = pb
        out[w, k, O_QA] = vol_a / dt
        out[w, k, O_QB] = vol_b / dt
        out[w, k, O_QIN] = vol_p / dt
        out[w, k, O_REQ] = req
        out[w, k, O_XV] = xv
        out[w, k, O_X] = x
        out[w, k, O_EPUMP] = e_pump
        out[w, k, O_ETHR] = e_thr
        out[w, k, O_ELEAK] = e_leak
        out[w, k, O_WHYD] = w_hyd
        out[w, k, O_ECOMP] = e_comp
        # output_force: joint force (torque) from the end-of-step pressures, friction, end stop at the prediction
        jp = position[w, k]
        jv = velocity[w, k]
        fp = pa * aa - pb * ab
        if P[r, ROTARY] != ZERO:
            dp = pa - pb
            fp = gear * (aa * dp - P[r, M_LOSS] * aa * wp.abs(dp) * wp.tanh(gear * jv / P[r, M_TANH]))
        fric = hc_stribeck_friction(jv, P[r, FR_C], P[r, FR_S], P[r, FR_SV], P[r, FR_TV], P[r, FR_V])
        stop = hc_end_stop_force(jp + jv * dt, jv, P[r, ST_LO], P[r, ST_HI], P[r, ST_K], P[r, ST_D], P[r, ST_L])
        stop_dpos, stop_dvel = hc_end_stop_slopes(jp + jv * dt, jv, P[r, ST_LO], P[r, ST_HI], P[r, ST_K], P[r, ST_D],
                                                  P[r, ST_L])
        out[w, k, O_FORCE] = fp - fric + stop
        out[w, k, O_FRIC] = fric
        out[w, k, O_STOP] = stop
        out[w, k, O_KPOS] = stop_dpos - gear * gear * oil_stiffness(P, r, pa, pb, pred_end)
        out[w, k, O_KVEL] = stop_dvel - hc_stribeck_friction_slope(jv, P[r, FR_C], P[r, FR_S], P[r, FR_SV],
                                                                   P[r, FR_TV], P[r, FR_V])

    @func
    def pump_one(state: wp.array3d(dtype=scalar), next_state: wp.array3d(dtype=scalar), u: wp.array2d(dtype=scalar),
                 position: wp.array2d(dtype=scalar), velocity: wp.array2d(dtype=scalar), dt: scalar, pt: scalar,
                 prel: scalar, dpm: scalar, max_flow: scalar, out: wp.array3d(dtype=scalar),
                 totals: wp.array2d(dtype=scalar), status: wp.array(dtype=int), w: int):
        """The circuit part of hc_circuit_step for world w: input and result checks, pump pressure = highest
        requirement, compensator throttling, totals, and the state commit."""
        nf = out.shape[1]
        for k in range(nf):
            if not (wp.isfinite(u[w, k]) and wp.isfinite(position[w, k]) and wp.isfinite(velocity[w, k])):
                status[w] = -2
                return
        total = ZERO
        for k in range(nf):
            total += out[w, k, O_DEMAND]
        scale = ONE
        if total > max_flow:
            scale = max_flow / total
        finite = int(1)  # noqa: UP018 - declared dynamic: a Warp kernel variable the loop below assigns
        p_pump = pt + dpm  # standby
        for k in range(nf):
            for j in range(NS):
                if not wp.isfinite(next_state[w, k, j]):
                    finite = 0
            if not wp.isfinite(out[w, k, O_FORCE]):
                finite = 0
            p_pump = wp.max(p_pump, out[w, k, O_REQ])
        if finite == 0:
            status[w] = -3
            return
        p_pump = wp.min(p_pump, prel)
        q_pump = ZERO
        e_pump = ZERO
        for k in range(nf):
            q_in = out[w, k, O_QIN]
            if q_in > ZERO and p_pump > out[w, k, O_REQ]:
                extra = (p_pump - out[w, k, O_REQ]) * q_in * dt
                out[w, k, O_ETHR] = out[w, k, O_ETHR] + extra
                out[w, k, O_EPUMP] = out[w, k, O_EPUMP] + extra
            q_pump += q_in
            e_pump += out[w, k, O_EPUMP]
            for j in range(NS):
                state[w, k, j] = next_state[w, k, j]
        totals[w, T_SCALE] = scale
        totals[w, T_PP] = p_pump
        totals[w, T_QP] = q_pump
        totals[w, T_EP] = e_pump
        totals[w, T_PW] = e_pump / dt
        status[w] = 0

    @func
    def circuit_step(P: wp.array2d(dtype=scalar), state: wp.array3d(dtype=scalar),
                     next_state: wp.array3d(dtype=scalar), u: wp.array2d(dtype=scalar),
                     position: wp.array2d(dtype=scalar), velocity: wp.array2d(dtype=scalar),
                     probe_velocity: wp.array2d(dtype=scalar), probe_state: wp.array3d(dtype=scalar),
                     probe_out: wp.array3d(dtype=scalar), out: wp.array3d(dtype=scalar),
                     totals: wp.array2d(dtype=scalar), status: wp.array(dtype=int), dt: scalar, pt: scalar,
                     prel: scalar, dpm: scalar, max_flow: scalar, w: int, pw: int):
        """One circuit step of world w with the velocity probe, in one thread: the same functions in the same
        order as :meth:`WarpCircuit.step` with ``velocity_probe`` (all demands, then every function, the probe
        from the same demands, then the pump and the commit), so the results are the same to the last bit. World w's
        parameter rows start at row w · pw (pw = n: a block per world; 0: one block shared by every world)."""
        nf = out.shape[1]
        for k in range(nf):
            flow_demand_one(P, state, u, dt, dpm, out, w, k, w * pw + k)
        for k in range(nf):
            integrate_one(P, state, u, position, velocity, dt, pt, prel, dpm, max_flow, next_state, out, w, k,
                          w * pw + k)
        for k in range(nf):
            for c in range(out.shape[2]):
                probe_out[w, k, c] = out[w, k, c]
        for k in range(nf):
            integrate_one(P, state, u, position, probe_velocity, dt, pt, prel, dpm, max_flow, probe_state,
                          probe_out, w, k, w * pw + k)
        pump_one(state, next_state, u, position, velocity, dt, pt, prel, dpm, max_flow, out, totals, status, w)

    # The kernels read world w's supply from row w of Sp (tank, relief, margin pressure, flow limit) and its
    # parameter rows from row w · pw on (see circuit_step).
    @kernel
    def flow_demand(P: wp.array2d(dtype=scalar), pw: int, state: wp.array3d(dtype=scalar),
                    u: wp.array2d(dtype=scalar), dt: scalar, Sp: wp.array2d(dtype=scalar),
                    out: wp.array3d(dtype=scalar)):
        w, k = wp.tid()
        flow_demand_one(P, state, u, dt, Sp[w, SP_MARGIN], out, w, k, w * pw + k)

    @kernel
    def integrate(P: wp.array2d(dtype=scalar), pw: int, state: wp.array3d(dtype=scalar),
                  u: wp.array2d(dtype=scalar), position: wp.array2d(dtype=scalar),
                  velocity: wp.array2d(dtype=scalar), dt: scalar, Sp: wp.array2d(dtype=scalar),
                  next_state: wp.array3d(dtype=scalar), out: wp.array3d(dtype=scalar)):
        w, k = wp.tid()
        integrate_one(P, state, u, position, velocity, dt, Sp[w, SP_TANK], Sp[w, SP_RELIEF], Sp[w, SP_MARGIN],
                      Sp[w, SP_FLOW], next_state, out, w, k, w * pw + k)

    @kernel
    def pump(state: wp.array3d(dtype=scalar), next_state: wp.array3d(dtype=scalar), u: wp.array2d(dtype=scalar),
             position: wp.array2d(dtype=scalar), velocity: wp.array2d(dtype=scalar), dt: scalar,
             Sp: wp.array2d(dtype=scalar), out: wp.array3d(dtype=scalar), totals: wp.array2d(dtype=scalar),
             status: wp.array(dtype=int)):
        w = wp.tid()
        pump_one(state, next_state, u, position, velocity, dt, Sp[w, SP_TANK], Sp[w, SP_RELIEF], Sp[w, SP_MARGIN],
                 Sp[w, SP_FLOW], out, totals, status, w)

    return SimpleNamespace(flow_demand=flow_demand, integrate=integrate, pump=pump, circuit_step=circuit_step,
                           scalar=scalar)


@dataclass(frozen=True)
class Supply:
    """The pump every function of a circuit shares (Pa, m³/s): core.h's HcCircuit scalars."""

    tank_pressure_pa: float
    relief_pressure_pa: float
    margin_pressure_pa: float
    max_flow_m3_s: float


class WarpCircuit:
    """``num_worlds`` copies of one circuit (the core's parameter rows and supply) stepped together on ``device``.

    Arrays (Warp, ``precision``): :attr:`params` (n, function) shared by every world, or with ``per_world`` one
    block per world ((worlds · n, function), world w's rows from w · n; see :meth:`set_world_rows`);
    :attr:`supply_rows` (worlds, :data:`SUPPLY_COLUMNS`), the pump of each world; :attr:`state` (worlds, n, state),
    the inputs :attr:`u` (valve commands in [−1, 1]), :attr:`position`, :attr:`velocity` (worlds, n; m | rad and
    their rates, the joint coordinates the C core takes), the outputs :attr:`out` (worlds, n, output),
    :attr:`totals` (worlds, total) and :attr:`status` (worlds,: 0, or the C step's code of a rejected world).
    :meth:`step` launches the three kernels and can be captured in a graph; with ``velocity_probe`` it also
    integrates the step at :attr:`probe_velocity` into :attr:`probe_out` / :attr:`probe_state` (not committed).
    """

    def __init__(self, params: np.ndarray, supply: Supply, num_worlds: int, device="cpu",
                 precision: str = "float64", per_world: bool = False) -> None:
        lay = layout()
        params = np.asarray(params, dtype=float)
        if params.ndim != 2 or params.shape[1] != len(lay.function) or params.shape[0] < 1:
            raise ValueError(f"WarpCircuit needs (n, {len(lay.function)}) core parameter rows, got {params.shape}")
        if num_worlds <= 0:
            raise ValueError(f"num_worlds must be positive, got {num_worlds}")
        self.k = kernels(precision)
        self.precision, self.num_worlds, self.n = precision, num_worlds, params.shape[0]
        self.supply, self.per_world = supply, per_world
        #: the parameter rows every world starts from (n, function)
        self.nominal_params = params.copy()
        #: world w's parameter rows start at row w × this (0: every world reads the one shared block)
        self.world_row_stride = self.n if per_world else 0
        self.device = wp.get_device(device)
        sc = self.k.scalar
        nw, n = num_worlds, self.n
        sup = np.array([getattr(supply, c) for c in SUPPLY_COLUMNS], dtype=float)
        with wp.ScopedDevice(self.device):
            self.params = wp.array(np.tile(params, (nw, 1)) if per_world else params, dtype=sc)
            self.supply_rows = wp.array(np.tile(sup, (nw, 1)), dtype=sc)
            self.state = wp.zeros((nw, n, len(lay.state)), dtype=sc)
            self.next_state = wp.zeros((nw, n, len(lay.state)), dtype=sc)
            self.u, self.position, self.velocity = (wp.zeros((nw, n), dtype=sc) for _ in range(3))
            self.out = wp.zeros((nw, n, len(lay.output)), dtype=sc)
            self.totals = wp.zeros((nw, len(lay.total)), dtype=sc)
            self.status = wp.zeros(nw, dtype=int)
            self.probe_velocity = wp.zeros((nw, n), dtype=sc)
            self.probe_state = wp.zeros_like(self.next_state)
            self.probe_out = wp.zeros_like(self.out)

    @staticmethod
    def from_circuit(circuit: HydraulicCircuit, num_worlds: int, device="cpu",
                     precision: str = "float64", per_world: bool = False) -> "WarpCircuit":
        """The parameter rows and supply of a C-core :class:`~hydraulics.circuit.HydraulicCircuit`."""
        sp = circuit.supply
        return WarpCircuit(circuit.core.params, Supply(sp.tank_pressure_pa, sp.relief_pressure_pa,
                                                       sp.margin_pressure_pa, sp.max_flow_m3_s),
                           num_worlds, device, precision, per_world)

    def set_world_rows(self, worlds, params: np.ndarray | None = None, supply: np.ndarray | None = None) -> None:
        """Give the worlds ``worlds`` (index array) their own parameter rows ``params`` (len(worlds), n, function)
        and/or supply rows ``supply`` (len(worlds), :data:`SUPPLY_COLUMNS`); parameter rows need ``per_world``.
        Host arrays, copied to the device (a synchronizing copy: at resets, never inside a captured graph)."""
        worlds = np.asarray(worlds, dtype=np.int64)
        if params is not None:
            if not self.per_world:
                raise ValueError("set_world_rows(params=...) needs a WarpCircuit built with per_world=True")
            params = np.asarray(params, dtype=float)
            if params.shape != (len(worlds), self.n, self.nominal_params.shape[1]):
                raise ValueError(f"params must be ({len(worlds)}, {self.n}, {self.nominal_params.shape[1]}), "
                                 f"got {params.shape}")
            rows = self.params.numpy().reshape(self.num_worlds, self.n, -1)
            rows[worlds] = params
            self.params.assign(rows.reshape(self.num_worlds * self.n, -1))
        if supply is not None:
            supply = np.asarray(supply, dtype=float)
            if supply.shape != (len(worlds), len(SUPPLY_COLUMNS)):
                raise ValueError(f"supply must be ({len(worlds)}, {len(SUPPLY_COLUMNS)}), got {supply.shape}")
            rows = self.supply_rows.numpy()
            rows[worlds] = supply
            self.supply_rows.assign(rows)

    def step(self, dt_s: float, velocity_probe: bool = False) -> None:
        """One circuit step of ``dt_s`` (s) for every world (graph-capturable; no host synchronisation).

        ``velocity_probe``: also integrate the same step from the same state at the velocities
        :attr:`probe_velocity` (filled by the caller) into :attr:`probe_out`, without committing it — the response
        of the end-of-step forces to the held joint velocity, for an implicit coupling. The flows of a function do
        not depend on the other functions' velocities (the flow-sharing scale comes from the spool openings, the
        pump pressure follows the flows), so one probe gives every function's own response."""
        k, sc = self.k, self.k.scalar
        dt = sc(dt_s)
        shape = (self.num_worlds, self.n)
        P, pw, Sp = self.params, self.world_row_stride, self.supply_rows
        with wp.ScopedDevice(self.device):
            wp.launch(k.flow_demand, dim=shape, inputs=[P, pw, self.state, self.u, dt, Sp], outputs=[self.out])
            wp.launch(k.integrate, dim=shape,
                      inputs=[P, pw, self.state, self.u, self.position, self.velocity, dt, Sp],
                      outputs=[self.next_state, self.out])
            if velocity_probe:
                wp.copy(self.probe_out, self.out)  # the demands the probe's flow sharing reads
                wp.launch(k.integrate, dim=shape,
                          inputs=[P, pw, self.state, self.u, self.position, self.probe_velocity, dt, Sp],
                          outputs=[self.probe_state, self.probe_out])
            wp.launch(k.pump, dim=self.num_worlds,
                      inputs=[self.state, self.next_state, self.u, self.position, self.velocity, dt, Sp],
                      outputs=[self.out, self.totals, self.status])
