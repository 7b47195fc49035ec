"""Test oracle: an independent pure-Python implementation of the hydraulic core (``hydraulics/_core/core.c``).

The core is the only implementation the package runs; this module re-implements the same equations and the
same time discretization in scalar Python so tests can check the C core against it step by step (same inputs
→ same pressures, forces and energies to round-off), and integrate its right-hand side with scipy.

One step of one function: the state ``(p_A, p_B, x_v, ẋ_v)`` over a co-simulation step of length dt with the
actuator velocity v held constant (explicit co-simulation: position/velocity in, force out) and the position
moving as ``s(t) = s_0 + v·t``.

Pressure ODEs (lumped fluid volumes, LUT ``Deri_pressure_calculation_*.m``,
Exudyn ``HydraulicActuatorSimple``, Jelali & Kroll 2003 ch. 3)::

    ṗ_A = β_A(p_A, V_A)/V_A · (Q_vA − a_A·v − k_i·(p_A − p_B) − k_sA·(p_A − p_T))
    ṗ_B = β_B(p_B, V_B)/V_B · (Q_vB + a_B·v + k_i·(p_A − p_B) − k_sB·(p_B − p_T))

Valve flows for effective opening x > 0 (P→A, B→T; mirrored for x < 0)::

    Δp_in = smin(s²·Δp_margin, p_relief − p_A)         (LS compensator / pump cut-off)
    Q_vA  = C_in·x·q(Δp_in)   if Δp_in > 0 else 0     (load-check valve: no back flow)
    Q_vB  = −C_out·x·q(p_B − p_T)

Time discretization: n = ceil(dt/h_max) equal sub-steps; per sub-step the
spool is advanced by backward Euler (closed form), then the pressures by
backward Euler on the oil volume balance of each chamber,
``∫_{p0}^{p} dp'/β(p') = h·net/V`` (the stored volume per chamber volume; here by
adaptive quadrature, in the core in closed form), solved with
``newton_iterations`` Newton iterations on the 2×2 system (the first iteration
is the linearly-implicit Euler step), with an analytic Jacobian.  Pressures are clipped to the cavitation floor after
each sub-step, and to the relief setting (ideal port relief valves; the spilled
volume is booked as a throttling loss at p_relief).

Energy bookkeeping per sub-step (pressures relative to tank)::

    E_pump     += (p_P − p_T)·Q_in·h            p_P = p_fed + Δp_in
    E_throttle += Δp_in·Q_in·h + (p_out − p_T)·Q_out·h
    E_leak     += k_i(p_A−p_B)²h + k_sA(p_A−p_T)²h + k_sB(p_B−p_T)²h
    W_hyd      += ((p_A−p_T)a_A − (p_B−p_T)a_B)·v·h
    E_comp     += Σ_k (p_k − p_T)·V_k·∫_{p0}^{p_k} dp/β

The circuit (:func:`reference_circuit_step`): flow demand at the end-of-step opening, one sharing scale
s = min(1, Q_max/ΣQ_demand), pump pressure max_i p_req,i within [standby, relief], compensator throttling
(p_P − p_req,i)·Q_in,i·dt booked per function; forces with Stribeck friction and cushioned end stops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.integrate import quad
from scipy.optimize import brentq

from hydraulics.components import CylinderConfig, MotorConfig, SupplyConfig

__all__ = ["ChamberParams", "StepResult", "integrate_step", "predict_opening", "chamber_params_from_cylinder",
           "chamber_params_from_motor", "pressure_rates", "flow_demand", "output_force", "params_for",
           "reference_circuit_step"]


@dataclass(slots=True)
class ChamberParams:
    """Flat float parameters of the two-chamber model in the actuator coordinate
    (cylinder: stroke m, areas m²; motor: motor angle rad, displacement m³/rad)."""

    a_a: float
    a_b: float
    vh_a: float
    vh_b: float
    body_a0: float
    body_a_slope: float
    body_b0: float
    body_b_slope: float
    beta_oil: float
    beta_cyl: float
    beta_hose: float
    p_floor: float
    p_transition: float
    phi_min: float
    c_in: float
    c_out: float
    dp_tr: float
    k_spool_a: float
    k_spool_b: float
    k_int: float
    deadband: float
    omega: float
    zeta: float
    p_tank: float
    p_relief: float
    dp_margin: float
    max_substep: float
    newton_iterations: int


@dataclass(slots=True)
class StepResult:
    """Results of one step (flows are step means, pressures end-of-step)."""

    p_a: float
    p_b: float
    xv: float
    xv_dot: float
    flow_a_m3_s: float
    flow_b_m3_s: float
    pump_pressure_pa: float
    pump_flow_m3_s: float
    pump_energy_j: float
    throttling_loss_j: float
    leakage_loss_j: float
    hydraulic_work_j: float
    compression_energy_j: float
    opening: float
    required_supply_pa: float


def _common(valve, supply: SupplyConfig, fluid, max_substep: float, newton: int) -> dict:
    return dict(
        beta_oil=fluid.oil_bulk_modulus_pa, beta_cyl=fluid.cylinder_bulk_modulus_pa,
        beta_hose=fluid.hose_bulk_modulus_pa, p_floor=fluid.cavitation_floor_pa,
        p_transition=fluid.cavitation_transition_pa, phi_min=fluid.min_modulus_fraction,
        c_in=valve.meter_in_coefficient, c_out=valve.meter_out_coefficient, dp_tr=valve.laminar_transition_pa,
        deadband=valve.deadband, omega=2.0 * math.pi * valve.spool_bandwidth_hz, zeta=valve.spool_damping,
        p_tank=supply.tank_pressure_pa, p_relief=supply.relief_pressure_pa, dp_margin=supply.margin_pressure_pa,
        max_substep=max_substep, newton_iterations=int(newton),
    )


def chamber_params_from_cylinder(cfg: CylinderConfig, supply: SupplyConfig) -> ChamberParams:
    """Map a cylinder to the generic model: V_A = V_hA + A_A·s, V_B = V_hB + A_B·(L − s)."""
    ks = cfg.valve.spool_leakage_m3_s_pa
    return ChamberParams(
        a_a=cfg.area_a_m2, a_b=cfg.area_b_m2, vh_a=cfg.hose_volume_a_m3, vh_b=cfg.hose_volume_b_m3,
        body_a0=0.0, body_a_slope=cfg.area_a_m2, body_b0=cfg.area_b_m2 * cfg.stroke_m, body_b_slope=-cfg.area_b_m2,
        k_spool_a=0.0 if cfg.load_holding_a else ks, k_spool_b=0.0 if cfg.load_holding_b else ks,
        k_int=cfg.internal_leakage_m3_s_pa,
        **_common(cfg.valve, supply, cfg.fluid, cfg.max_substep_s, cfg.newton_iterations),
    )


def chamber_params_from_motor(cfg: MotorConfig, supply: SupplyConfig) -> ChamberParams:
    """Map a motor to the generic model: a_A = a_B = D, constant volumes V_h + V_motor/2."""
    ks = cfg.valve.spool_leakage_m3_s_pa
    half = 0.5 * cfg.motor_volume_m3
    return ChamberParams(
        a_a=cfg.displacement_m3_rad, a_b=cfg.displacement_m3_rad, vh_a=cfg.hose_volume_a_m3,
        vh_b=cfg.hose_volume_b_m3, body_a0=half, body_a_slope=0.0, body_b0=half, body_b_slope=0.0,
        k_spool_a=0.0 if cfg.load_holding_a else ks, k_spool_b=0.0 if cfg.load_holding_b else ks,
        k_int=cfg.leakage_m3_s_pa,
        **_common(cfg.valve, supply, cfg.fluid, cfg.max_substep_s, cfg.newton_iterations),
    )


def _substeps(prm: ChamberParams, dt: float) -> tuple[int, float]:
    n = max(1, int(math.ceil(dt / prm.max_substep - 1e-9)))
    return n, dt / n


def _opening(xv: float, deadband: float) -> float:
    if xv > 1.0:
        xv = 1.0
    elif xv < -1.0:
        xv = -1.0
    ax = abs(xv) - deadband
    if ax <= 0.0:
        return 0.0
    return math.copysign(ax / (1.0 - deadband), xv)


def predict_opening(prm: ChamberParams, xv: float, xv_dot: float, u: float, dt: float) -> float:
    """Effective valve opening at the end of a step (spool only; used for flow-demand sharing)."""
    n, h = _substeps(prm, dt)
    w2 = prm.omega * prm.omega
    den = 1.0 + 2.0 * prm.zeta * prm.omega * h + h * h * w2
    for _ in range(n):
        xv_dot = (xv_dot + h * w2 * (u - xv)) / den
        xv = xv + h * xv_dot
    return _opening(xv, prm.deadband)


def _beta(p: float, vol: float, body: float, vh: float, prm: ChamberParams) -> tuple[float, float]:
    """β_e and dβ_e/dp of one chamber."""
    span = prm.p_transition - prm.p_floor
    u = (p - prm.p_floor) / span
    if u >= 1.0:
        phi, dphi = 1.0, 0.0
    elif u <= 0.0:
        phi, dphi = prm.phi_min, 0.0
    else:
        k = 1.0 - prm.phi_min
        phi = prm.phi_min + k * u * u * (3.0 - 2.0 * u)
        dphi = k * 6.0 * u * (1.0 - u) / span
    inv = 1.0 / (prm.beta_oil * phi) + body / (vol * prm.beta_cyl) + vh / (vol * prm.beta_hose)
    beta = 1.0 / inv
    return beta, beta * beta * dphi / (prm.beta_oil * phi * phi)


def _phi(p: float, prm: ChamberParams) -> float:
    u = min(max((p - prm.p_floor) / (prm.p_transition - prm.p_floor), 0.0), 1.0)
    return prm.phi_min + (1.0 - prm.phi_min) * u * u * (3.0 - 2.0 * u)


def _strain(p0: float, p: float, vol: float, body: float, vh: float, prm: ChamberParams) -> float:
    """∫_{p0}^{p} dp'/β(p') of one chamber (stored oil volume per chamber volume), the cavitation part by
    adaptive quadrature."""
    c = 1.0 / prm.beta_oil + body / (vol * prm.beta_cyl) + vh / (vol * prm.beta_hose)
    lo, hi = min(p0, p), max(p0, p)
    extra = 0.0
    if lo < prm.p_transition:
        a, b = lo, min(hi, prm.p_transition)
        for x0, x1 in ((a, min(b, prm.p_floor)), (max(a, prm.p_floor), b)):  # kink of φ at the floor
            if x1 > x0:
                extra += quad(lambda x: 1.0 / _phi(x, prm) - 1.0, x0, x1, epsabs=1e-13 * (x1 - x0), epsrel=1e-13,
                              limit=200)[0]
        extra = extra if p >= p0 else -extra
    return c * (p - p0) + extra / prm.beta_oil


def _q(dp: float, tr: float) -> float:
    return dp / math.sqrt(math.sqrt(dp * dp + tr * tr))


def _dq(dp: float, tr: float) -> float:
    r = dp * dp + tr * tr
    return (0.5 * dp * dp + tr * tr) / (r * math.sqrt(math.sqrt(r)))



def _metering(prm, ax: float, p_fed: float, p_drained: float, dp_c: float):
    """Meter-in (P -> fed chamber, compensated Δp capped by the relief) and meter-out (drained chamber -> T) flows
    for an opening ``ax`` > 0. Returns (q_in, dq_in/dp_fed, Δp_in, q_out, dq_out/dp_drained)."""
    tr = prm.dp_tr
    b = prm.p_relief - p_fed
    d = dp_c - b
    sq = math.sqrt(d * d + tr * tr)
    dpin = 0.5 * (dp_c + b - sq)  # smooth min(dp_c, p_relief - p_fed)
    if dpin > 0.0:
        qin = prm.c_in * ax * _q(dpin, tr)
        dqin = -prm.c_in * ax * _dq(dpin, tr) * 0.5 * (1.0 + d / sq)
    else:
        qin = dqin = 0.0
    qout = prm.c_out * ax * _q(p_drained - prm.p_tank, tr)
    dqout = prm.c_out * ax * _dq(p_drained - prm.p_tank, tr)
    return qin, dqin, dpin, qout, dqout

def _valve(prm: ChamberParams, x: float, pa: float, pb: float, dp_c: float):
    """Valve flows into A and B, their self-derivatives, and edge data.

    Returns (QvA, dQvA/dpA, QvB, dQvB/dpB, q_in, dp_in, p_fed, q_out, p_out)."""
    pt = prm.p_tank
    if x > 0.0:  # P -> A, B -> T
        qin, dqin, dpin, qout, dqout = _metering(prm, x, pa, pb, dp_c)
        return qin, dqin, -qout, -dqout, qin, dpin, pa, qout, pb
    if x < 0.0:  # P -> B, A -> T
        qin, dqin, dpin, qout, dqout = _metering(prm, -x, pb, pa, dp_c)
        return -qout, -dqout, qin, dqin, qin, dpin, pb, qout, pa
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, pt, 0.0, pt


def pressure_rates(prm: ChamberParams, pa: float, pb: float, x: float, s: float, v: float,
                   flow_scale: float = 1.0) -> tuple[float, float]:
    """Right-hand side (ṗ_A, ṗ_B) in Pa/s for opening x, position s and velocity v.

    Exposed so tests can integrate the same ODE with a reference stiff solver."""
    dp_c = flow_scale * flow_scale * prm.dp_margin
    body_a = max(prm.body_a0 + prm.body_a_slope * s, 0.0)
    body_b = max(prm.body_b0 + prm.body_b_slope * s, 0.0)
    va, vb = prm.vh_a + body_a, prm.vh_b + body_b
    qva, _, qvb, _, *_ = _valve(prm, x, pa, pb, dp_c)
    qint = prm.k_int * (pa - pb)
    net_a = qva - prm.a_a * v - qint - prm.k_spool_a * (pa - prm.p_tank)
    net_b = qvb + prm.a_b * v + qint - prm.k_spool_b * (pb - prm.p_tank)
    ba, _ = _beta(pa, va, body_a, prm.vh_a, prm)
    bb, _ = _beta(pb, vb, body_b, prm.vh_b, prm)
    return ba / va * net_a, bb / vb * net_b


def integrate_step(prm: ChamberParams, pa: float, pb: float, xv: float, xv_dot: float, u: float,
                   s0: float, v: float, dt: float, flow_scale: float = 1.0) -> StepResult:
    """Advance one co-simulation step (see module docstring for the scheme)."""
    n, h = _substeps(prm, dt)
    dp_c = flow_scale * flow_scale * prm.dp_margin
    w2 = prm.omega * prm.omega
    den_sp = 1.0 + 2.0 * prm.zeta * prm.omega * h + h * h * w2
    pt = prm.p_tank
    kint, ksa, ksb = prm.k_int, prm.k_spool_a, prm.k_spool_b
    aa, ab = prm.a_a, prm.a_b
    vol_a = vol_b = vol_p = 0.0
    e_pump = e_thr = e_leak = w_hyd = e_comp = 0.0
    p_pump = pt + prm.dp_margin
    req = pt + prm.dp_margin
    x = 0.0
    for i in range(n):
        xv_dot = (xv_dot + h * w2 * (u - xv)) / den_sp
        xv = xv + h * xv_dot
        x = _opening(xv, prm.deadband)
        s = s0 + v * (i + 1) * h
        body_a = prm.body_a0 + prm.body_a_slope * s
        if body_a < 0.0:
            body_a = 0.0
        body_b = prm.body_b0 + prm.body_b_slope * s
        if body_b < 0.0:
            body_b = 0.0
        va = prm.vh_a + body_a
        vb = prm.vh_b + body_b
        pa0, pb0 = pa, pb
        for _ in range(prm.newton_iterations):
            qva, dqva, qvb, dqvb, _, _, _, _, _ = _valve(prm, x, pa, pb, dp_c)
            qint = kint * (pa - pb)
            net_a = qva - aa * v - qint - ksa * (pa - pt)
            net_b = qvb + ab * v + qint - ksb * (pb - pt)
            ba, _ = _beta(pa, va, body_a, prm.vh_a, prm)
            bb, _ = _beta(pb, vb, body_b, prm.vh_b, prm)
            ga = _strain(pa0, pa, va, body_a, prm.vh_a, prm) - h * net_a / va
            gb = _strain(pb0, pb, vb, body_b, prm.vh_b, prm) - h * net_b / vb
            j11 = 1.0 / ba - h * (dqva - kint - ksa) / va
            j12 = -h * kint / va
            j21 = -h * kint / vb
            j22 = 1.0 / bb - h * (dqvb - kint - ksb) / vb
            det = j11 * j22 - j12 * j21
            pa = pa - (j22 * ga - j12 * gb) / det
            pb = pb - (j11 * gb - j21 * ga) / det
        if pa < prm.p_floor:
            pa = prm.p_floor
        if pb < prm.p_floor:
            pb = prm.p_floor
        # ideal port relief (shock) valves: spill the excess volume to tank at p_relief
        spill_a = spill_b = 0.0
        if pa > prm.p_relief:
            spill_a = _strain(prm.p_relief, pa, va, body_a, prm.vh_a, prm) * va
            pa = prm.p_relief
        if pb > prm.p_relief:
            spill_b = _strain(prm.p_relief, pb, vb, body_b, prm.vh_b, prm) * vb
            pb = prm.p_relief
        # bookkeeping at the accepted pressures
        qva, _, qvb, _, qin, dpin, pfed, qout, pout = _valve(prm, x, pa, pb, dp_c)
        qint = kint * (pa - pb)
        vol_a += qva * h - spill_a
        vol_b += qvb * h - spill_b
        e_thr += (prm.p_relief - pt) * (spill_a + spill_b)
        vol_p += qin * h
        if x != 0.0:
            req = pfed + dpin
            p_pump = req if qin > 0.0 else min(req, prm.p_relief)
        else:
            req = pt + prm.dp_margin
            p_pump = req
        e_pump += (pfed + dpin - pt) * qin * h
        e_thr += (dpin * qin + (pout - pt) * qout) * h
        e_leak += (qint * (pa - pb) + ksa * (pa - pt) ** 2 + ksb * (pb - pt) ** 2) * h
        w_hyd += ((pa - pt) * aa - (pb - pt) * ab) * v * h
        e_comp += ((pa - pt) * va * _strain(pa0, pa, va, body_a, prm.vh_a, prm)
                   + (pb - pt) * vb * _strain(pb0, pb, vb, body_b, prm.vh_b, prm))
    return StepResult(pa, pb, xv, xv_dot, vol_a / dt, vol_b / dt, p_pump, vol_p / dt, e_pump, e_thr, e_leak,
                      w_hyd, e_comp, x, req)


# ---------------------------------------------------------------------------- forces, demand, circuit


def _stribeck(v: float, fr) -> float:
    r = v / fr.stribeck_velocity
    return (fr.coulomb + (fr.static - fr.coulomb) * math.exp(-r * r)) * math.tanh(v / fr.tanh_velocity) \
        + fr.viscous * v


def _end_stop(pos: float, v: float, lower: float, upper: float, stop) -> float:
    if pos > upper:
        d = pos - upper
        return min(-(stop.stiffness * d + stop.damping * v * min(d / stop.cushion_length, 1.0)), 0.0)
    if pos < lower:
        d = lower - pos
        return max(stop.stiffness * d - stop.damping * v * min(d / stop.cushion_length, 1.0), 0.0)
    return 0.0


def _stribeck_slope(v: float, fr) -> float:
    """d friction / d v."""
    r = v / fr.stribeck_velocity
    e, th = math.exp(-r * r), math.tanh(v / fr.tanh_velocity)
    g = fr.coulomb + (fr.static - fr.coulomb) * e
    return -(fr.static - fr.coulomb) * e * 2.0 * r / fr.stribeck_velocity * th \
        + g * (1.0 - th * th) / fr.tanh_velocity + fr.viscous


def _end_stop_slopes(pos: float, v: float, lower: float, upper: float, stop) -> tuple[float, float]:
    """(d stop / d position, d stop / d velocity); zero where the stop is not engaged or clipped to zero."""
    if _end_stop(pos, v, lower, upper, stop) == 0.0:
        return 0.0, 0.0
    d = pos - upper if pos > upper else lower - pos
    dd_dpos = 1.0 if pos > upper else -1.0
    inside = d < stop.cushion_length
    w = min(d / stop.cushion_length, 1.0)
    dw_dpos = dd_dpos / stop.cushion_length if inside else 0.0
    return -stop.stiffness - stop.damping * v * dw_dpos, -stop.damping * w


def output_slopes(cfg: CylinderConfig | MotorConfig, position: float, velocity: float,
                  dt: float) -> tuple[float, float]:
    """(force_position_slope, force_velocity_slope): derivatives of end stop − friction at the point
    :func:`output_force` evaluates them."""
    lo, hi = (cfg.angle_min_rad, cfg.angle_max_rad) if isinstance(cfg, MotorConfig) else (0.0, cfg.stroke_m)
    kp, kv = _end_stop_slopes(position + velocity * dt, velocity, lo, hi, cfg.end_stop)
    return kp, kv - _stribeck_slope(velocity, cfg.friction)


def output_force(cfg: CylinderConfig | MotorConfig, pa: float, pb: float, position: float, velocity: float,
                 dt: float) -> tuple[float, float, float]:
    """(force or joint torque, friction, end-stop force) at joint position/velocity from end-of-step pressures."""
    fric = _stribeck(velocity, cfg.friction)
    if isinstance(cfg, MotorConfig):
        n, d = cfg.gear_ratio, cfg.displacement_m3_rad
        dp = pa - pb
        t_motor = d * dp - (1.0 - cfg.mechanical_efficiency) * d * abs(dp) * math.tanh(n * velocity /
                                                                                      cfg.loss_tanh_speed_rad_s)
        stop = _end_stop(position + velocity * dt, velocity, cfg.angle_min_rad, cfg.angle_max_rad, cfg.end_stop)
        return n * t_motor - fric + stop, fric, stop
    stop = _end_stop(position + velocity * dt, velocity, 0.0, cfg.stroke_m, cfg.end_stop)
    return pa * cfg.area_a_m2 - pb * cfg.area_b_m2 - fric + stop, fric, stop


def flow_demand(prm: ChamberParams, xv: float, xv_dot: float, u: float, dt: float) -> float:
    """Meter-in flow at the end-of-step opening, unsaturated: C_in·|x|·q(Δp_margin) (m³/s)."""
    x = predict_opening(prm, xv, xv_dot, u, dt)
    return prm.c_in * abs(x) * _q(prm.dp_margin, prm.dp_tr)


def _volumes(prm: ChamberParams, s: float) -> tuple[float, float, float, float]:
    """(V_A, body_A, V_B, body_B) at actuator coordinate s."""
    body_a = max(prm.body_a0 + prm.body_a_slope * s, 0.0)
    body_b = max(prm.body_b0 + prm.body_b_slope * s, 0.0)
    return prm.vh_a + body_a, body_a, prm.vh_b + body_b, body_b


def displacement_correction(prm: ChamberParams, pa: float, pb: float, s_predicted: float,
                            s_actual: float) -> tuple[float, float]:
    """Chamber pressures after an actuator displacement the last step did not predict (mass conservation at the
    actual volumes through ∫dp/β, within the cavitation floor and the relief)."""
    ds = s_actual - s_predicted
    if ds == 0.0:
        return pa, pb
    va, body_a, vb, body_b = _volumes(prm, s_actual)

    def solve(p0: float, strain: float, vol: float, body: float, vh: float) -> float:
        f = lambda p: _strain(p0, p, vol, body, vh, prm) - strain  # noqa: E731 - increasing in p
        lo, hi = p0 - 1e5, p0 + 1e5
        while f(lo) > 0.0:
            lo -= 10.0 * (p0 - lo)
        while f(hi) < 0.0:
            hi += 10.0 * (hi - p0)
        return brentq(f, lo, hi, xtol=1e-12, rtol=1e-15)

    return (min(max(solve(pa, -prm.a_a * ds / va, va, body_a, prm.vh_a), prm.p_floor), prm.p_relief),
            min(max(solve(pb, prm.a_b * ds / vb, vb, body_b, prm.vh_b), prm.p_floor), prm.p_relief))


def oil_stiffness(prm: ChamberParams, pa: float, pb: float, s: float) -> float:
    """β_A·a_A²/V_A + β_B·a_B²/V_B (N/m | N·m/rad of the actuator coordinate)."""
    va, body_a, vb, body_b = _volumes(prm, s)
    ba, _ = _beta(pa, va, body_a, prm.vh_a, prm)
    bb, _ = _beta(pb, vb, body_b, prm.vh_b, prm)
    return ba * prm.a_a ** 2 / va + bb * prm.a_b ** 2 / vb


def params_for(cfg: CylinderConfig | MotorConfig, supply: SupplyConfig) -> ChamberParams:
    return (chamber_params_from_motor if isinstance(cfg, MotorConfig) else chamber_params_from_cylinder)(cfg, supply)


def reference_circuit_step(cfgs, supply: SupplyConfig, states: list[list[float]], u, position, velocity,
                           dt: float) -> tuple[dict, dict]:
    """One circuit step of functions ``cfgs`` on pump ``supply``; ``states`` [p_A, p_B, x_v, ẋ_v(, predicted
    actuator position)] per function are advanced in place (the fifth entry is appended: the chambers are
    corrected for the difference between it and the next step's start position). Positions/velocities at the joint
    (motors: joint angle, the gear applied here).
    Returns ``(functions, totals)``: per-function lists and the pump totals, named as the core's output and
    total tables."""
    prms = [params_for(c, supply) for c in cfgs]
    demand = [flow_demand(p, st[2], st[3], float(ui), dt) for p, st, ui in zip(prms, states, u)]
    total = sum(demand)
    s = 1.0 if total <= supply.max_flow_m3_s else supply.max_flow_m3_s / total
    rows = []
    for cfg, prm, st, ui, pos, vel in zip(cfgs, prms, states, u, position, velocity):
        r = cfg.gear_ratio if isinstance(cfg, MotorConfig) else 1.0
        pa, pb = st[0], st[1]
        if len(st) > 4 and math.isfinite(st[4]):
            pa, pb = displacement_correction(prm, pa, pb, st[4], r * pos)
        res = integrate_step(prm, pa, pb, st[2], st[3], float(ui), r * pos, r * vel, dt, s)
        predicted = r * pos + r * vel * dt  # the core's expression, to round-off
        st[:] = [res.p_a, res.p_b, res.xv, res.xv_dot, predicted]
        force, fric, stop = output_force(cfg, res.p_a, res.p_b, pos, vel, dt)
        slope_pos, slope_vel = output_slopes(cfg, pos, vel, dt)
        slope_pos -= r * r * oil_stiffness(prm, res.p_a, res.p_b, predicted)
        rows.append(dict(force=force, force_position_slope=slope_pos, force_velocity_slope=slope_vel,
                         pressure_a_pa=res.p_a, pressure_b_pa=res.p_b, flow_a_m3_s=res.flow_a_m3_s,
                         flow_b_m3_s=res.flow_b_m3_s, meter_in_flow_m3_s=res.pump_flow_m3_s,
                         required_supply_pa=res.required_supply_pa, friction=fric, end_stop=stop,
                         spool_position=res.xv, valve_opening=res.opening, pump_energy_j=res.pump_energy_j,
                         throttling_loss_j=res.throttling_loss_j, leakage_loss_j=res.leakage_loss_j,
                         hydraulic_work_j=res.hydraulic_work_j, compression_energy_j=res.compression_energy_j))
    standby = supply.tank_pressure_pa + supply.margin_pressure_pa
    p_pump = min(max(max(r["required_supply_pa"] for r in rows), standby), supply.relief_pressure_pa)
    for row, d in zip(rows, demand):
        row["flow_demand_m3_s"] = d
        q_in = row["meter_in_flow_m3_s"]
        extra = max(p_pump - row["required_supply_pa"], 0.0) * q_in * dt if q_in > 0.0 else 0.0
        row["throttling_loss_j"] += extra
        row["pump_energy_j"] += extra
    functions = {k: [r[k] for r in rows] for k in rows[0]}
    e_pump = sum(functions["pump_energy_j"])
    totals = dict(flow_scale=s, pump_pressure_pa=p_pump, pump_flow_m3_s=sum(functions["meter_in_flow_m3_s"]),
                  pump_energy_j=e_pump, pump_power_w=e_pump / dt)
    return functions, totals
