"""Stiff integrator for the two chamber pressures of a valve-controlled actuator.

One job: advance the state ``(p_A, p_B, x_v, ẋ_v)`` over one co-simulation
step of length dt with the actuator velocity v held constant (explicit
co-simulation: position/velocity in, force out) and the position moving as
``s(t) = s_0 + v·t``.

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
backward Euler solved with ``newton_iterations`` Newton iterations on the 2×2
system (the first iteration is the linearly-implicit Euler step), with an
analytic Jacobian.  Backward Euler is L-stable, so hydraulic time constants of
1e-5 s do not limit h.  Pressures are clipped to the cavitation floor after
each sub-step, and to the relief setting (ideal port relief valves; the spilled
volume is booked as a throttling loss at p_relief).  The C reference FMU implements exactly this algorithm.

Energy bookkeeping per sub-step (pressures relative to tank)::

    E_pump     += (p_P − p_T)·Q_in·h            p_P = p_fed + Δp_in
    E_throttle += Δp_in·Q_in·h + (p_out − p_T)·Q_out·h
    E_leak     += k_i(p_A−p_B)²h + k_sA(p_A−p_T)²h + k_sB(p_B−p_T)²h
    W_hyd      += ((p_A−p_T)a_A − (p_B−p_T)a_B)·v·h
    E_comp     += Σ_k (p_k − p_T)·(V_k/β_k)·Δp_k
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .components import CylinderConfig, MotorConfig, SupplyConfig

__all__ = ["ChamberParams", "StepResult", "integrate_step", "predict_opening", "chamber_params_from_cylinder",
           "chamber_params_from_motor"]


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
    tr = prm.dp_tr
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
            ba, dba = _beta(pa, va, body_a, prm.vh_a, prm)
            bb, dbb = _beta(pb, vb, body_b, prm.vh_b, prm)
            ca, cb = ba / va, bb / vb
            ga = pa - pa0 - h * ca * net_a
            gb = pb - pb0 - h * cb * net_b
            j11 = 1.0 - h * (ca * (dqva - kint - ksa) + dba / va * net_a)
            j12 = -h * ca * kint
            j21 = -h * cb * kint
            j22 = 1.0 - h * (cb * (dqvb - kint - ksb) + dbb / vb * net_b)
            det = j11 * j22 - j12 * j21
            pa = pa - (j22 * ga - j12 * gb) / det
            pb = pb - (j11 * gb - j21 * ga) / det
        if pa < prm.p_floor:
            pa = prm.p_floor
        if pb < prm.p_floor:
            pb = prm.p_floor
        ba, _ = _beta(pa, va, body_a, prm.vh_a, prm)
        bb, _ = _beta(pb, vb, body_b, prm.vh_b, prm)
        # ideal port relief (shock) valves: spill the excess volume to tank at p_relief
        spill_a = spill_b = 0.0
        if pa > prm.p_relief:
            spill_a = (pa - prm.p_relief) * va / ba
            pa = prm.p_relief
        if pb > prm.p_relief:
            spill_b = (pb - prm.p_relief) * vb / bb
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
        e_comp += (pa - pt) * va / ba * (pa - pa0) + (pb - pt) * vb / bb * (pb - pb0)
    return StepResult(pa, pb, xv, xv_dot, vol_a / dt, vol_b / dt, p_pump, vol_p / dt, e_pump, e_thr, e_leak,
                      w_hyd, e_comp, x, req)
