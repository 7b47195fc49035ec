/*
 * Model core of the reference hydraulic-cylinder FMU, shared by the FMI 2.0
 * (hydraulic_cylinder.c) and FMI 3.0 (hydraulic_cylinder_fmi3.c) entry points.
 * Valve-controlled double-acting cylinder with its own load-sensing pump.  Same
 * equations and the same integrator as the native Python model
 * (hydraulics/integrator.py, hydraulics/actuator.py): backward-Euler sub-steps
 * with Newton on the two chamber pressures, backward-Euler spool, cavitation
 * floor, ideal port relief, Stribeck friction, cushioned end stops.  See
 * hydraulics/README.md for the equations.  Included once by each wrapper (all
 * functions are static); no FMI types are used here.
 */
#ifndef HC_MODEL_H
#define HC_MODEL_H
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "variables.h"

#define PI 3.14159265358979323846

typedef enum { ST_INSTANTIATED, ST_INIT, ST_STEP, ST_TERMINATED, ST_ERROR } ModelState;

typedef struct {
    double r[HC_NVARS];
    double pa, pb, xv, xvd, time;
    ModelState state;
    /* derived parameters */
    double aa, ab, c_in, c_out, omega;
    int newton;
} Model;

#define P(name) (m->r[VR_##name])

/* ------------------------------------------------------------------ model */

static double q_orifice(double dp, double tr) { return dp / sqrt(sqrt(dp * dp + tr * tr)); }

static double dq_orifice(double dp, double tr) {
    double r = dp * dp + tr * tr;
    return (0.5 * dp * dp + tr * tr) / (r * sqrt(sqrt(r)));
}

static double opening(double xv, double db) {
    double ax;
    if (xv > 1.0) xv = 1.0;
    else if (xv < -1.0) xv = -1.0;
    ax = fabs(xv) - db;
    if (ax <= 0.0) return 0.0;
    return copysign(ax / (1.0 - db), xv);
}

static void beta_of(const Model *m, double p, double vol, double body, double vh, double *beta, double *dbeta) {
    double span = P(CAVITATION_TRANSITION_PA) - P(CAVITATION_FLOOR_PA);
    double u = (p - P(CAVITATION_FLOOR_PA)) / span;
    double phi, dphi, inv, phimin = P(MIN_MODULUS_FRACTION);
    if (u >= 1.0) { phi = 1.0; dphi = 0.0; }
    else if (u <= 0.0) { phi = phimin; dphi = 0.0; }
    else {
        double k = 1.0 - phimin;
        phi = phimin + k * u * u * (3.0 - 2.0 * u);
        dphi = k * 6.0 * u * (1.0 - u) / span;
    }
    inv = 1.0 / (P(OIL_BULK_MODULUS_PA) * phi) + body / (vol * P(CYLINDER_BULK_MODULUS_PA)) +
          vh / (vol * P(HOSE_BULK_MODULUS_PA));
    *beta = 1.0 / inv;
    *dbeta = (*beta) * (*beta) * dphi / (P(OIL_BULK_MODULUS_PA) * phi * phi);
}

typedef struct { double qva, dqva, qvb, dqvb, qin, dpin, pfed, qout, pout; } ValveFlows;

static ValveFlows valve(const Model *m, double x, double pa, double pb, double dp_c) {
    ValveFlows f;
    double tr = P(LAMINAR_TRANSITION_PA), pt = P(TANK_PRESSURE_PA);
    memset(&f, 0, sizeof f);
    if (x > 0.0) {
        double b = P(RELIEF_PRESSURE_PA) - pa, d = dp_c - b, sq = sqrt(d * d + tr * tr);
        double dpin = 0.5 * (dp_c + b - sq), qin = 0.0, dqin = 0.0, qout, dqout;
        if (dpin > 0.0) {
            qin = m->c_in * x * q_orifice(dpin, tr);
            dqin = -m->c_in * x * dq_orifice(dpin, tr) * 0.5 * (1.0 + d / sq);
        }
        qout = m->c_out * x * q_orifice(pb - pt, tr);
        dqout = m->c_out * x * dq_orifice(pb - pt, tr);
        f.qva = qin; f.dqva = dqin; f.qvb = -qout; f.dqvb = -dqout;
        f.qin = qin; f.dpin = dpin; f.pfed = pa; f.qout = qout; f.pout = pb;
    } else if (x < 0.0) {
        double ax = -x;
        double b = P(RELIEF_PRESSURE_PA) - pb, d = dp_c - b, sq = sqrt(d * d + tr * tr);
        double dpin = 0.5 * (dp_c + b - sq), qin = 0.0, dqin = 0.0, qout, dqout;
        if (dpin > 0.0) {
            qin = m->c_in * ax * q_orifice(dpin, tr);
            dqin = -m->c_in * ax * dq_orifice(dpin, tr) * 0.5 * (1.0 + d / sq);
        }
        qout = m->c_out * ax * q_orifice(pa - pt, tr);
        dqout = m->c_out * ax * dq_orifice(pa - pt, tr);
        f.qva = -qout; f.dqva = -dqout; f.qvb = qin; f.dqvb = dqin;
        f.qin = qin; f.dpin = dpin; f.pfed = pb; f.qout = qout; f.pout = pa;
    } else {
        f.pfed = pt; f.pout = pt;
    }
    return f;
}

static int substeps(const Model *m, double dt, double *h) {
    int n = (int)ceil(dt / P(MAX_SUBSTEP_S) - 1e-9);
    if (n < 1) n = 1;
    *h = dt / n;
    return n;
}

static double flow_demand(const Model *m, double u, double dt) {
    double h, xv = m->xv, xvd = m->xvd, w2 = m->omega * m->omega, den, x, dp = P(MARGIN_PRESSURE_PA);
    double tr = P(LAMINAR_TRANSITION_PA);
    int n = substeps(m, dt, &h), i;
    den = 1.0 + 2.0 * P(SPOOL_DAMPING) * m->omega * h + h * h * w2;
    for (i = 0; i < n; i++) {
        xvd = (xvd + h * w2 * (u - xv)) / den;
        xv = xv + h * xvd;
    }
    x = opening(xv, P(DEADBAND));
    return m->c_in * fabs(x) * dp / sqrt(sqrt(dp * dp + tr * tr));
}

static double stribeck(const Model *m, double v) {
    double r = v / P(FRICTION_STRIBECK_VELOCITY_M_S);
    return (P(FRICTION_COULOMB_N) + (P(FRICTION_STATIC_N) - P(FRICTION_COULOMB_N)) * exp(-r * r)) *
               tanh(v / P(FRICTION_TANH_VELOCITY_M_S)) + P(FRICTION_VISCOUS_N_S_M) * v;
}

static double end_stop(const Model *m, double pos, double v) {
    double k = P(END_STOP_STIFFNESS_N_M), c = P(END_STOP_DAMPING_N_S_M), dc = P(END_STOP_CUSHION_M), f, d;
    if (pos > P(STROKE_M)) {
        d = pos - P(STROKE_M);
        f = -(k * d + c * v * fmin(d / dc, 1.0));
        return fmin(f, 0.0);
    }
    if (pos < 0.0) {
        d = -pos;
        f = k * d - c * v * fmin(d / dc, 1.0);
        return fmax(f, 0.0);
    }
    return 0.0;
}

/* one co-simulation step; returns 0 on success */
static int model_step(Model *m, double dt) {
    double u = P(VALVE_COMMAND), s0 = P(POSITION_M), v = P(VELOCITY_M_S);
    double demand, scale, dp_c, h, w2, den_sp, pt = P(TANK_PRESSURE_PA);
    double kint = P(INTERNAL_LEAKAGE_M3_S_PA);
    double ksa = P(LOAD_HOLDING_A) != 0.0 ? 0.0 : P(SPOOL_LEAKAGE_M3_S_PA);
    double ksb = P(LOAD_HOLDING_B) != 0.0 ? 0.0 : P(SPOOL_LEAKAGE_M3_S_PA);
    double aa = m->aa, ab = m->ab, prel = P(RELIEF_PRESSURE_PA), pfloor = P(CAVITATION_FLOOR_PA);
    double vol_a = 0, vol_b = 0, vol_p = 0, e_pump = 0, p_pump = pt + P(MARGIN_PRESSURE_PA);
    double pa = m->pa, pb = m->pb, xv = m->xv, xvd = m->xvd, x = 0.0;
    double body_b0 = ab * P(STROKE_M);
    int n, i, it;

    demand = flow_demand(m, u, dt);
    scale = demand <= P(PUMP_MAX_FLOW_M3_S) ? 1.0 : P(PUMP_MAX_FLOW_M3_S) / demand;
    dp_c = scale * scale * P(MARGIN_PRESSURE_PA);
    n = substeps(m, dt, &h);
    w2 = m->omega * m->omega;
    den_sp = 1.0 + 2.0 * P(SPOOL_DAMPING) * m->omega * h + h * h * w2;
    for (i = 0; i < n; i++) {
        double s, body_a, body_b, va, vb, pa0, pb0, ba, bb, dba, dbb, spill_a = 0.0, spill_b = 0.0;
        ValveFlows f;
        xvd = (xvd + h * w2 * (u - xv)) / den_sp;
        xv = xv + h * xvd;
        x = opening(xv, P(DEADBAND));
        s = s0 + v * (i + 1) * h;
        body_a = aa * s;
        if (body_a < 0.0) body_a = 0.0;
        body_b = body_b0 - ab * s;
        if (body_b < 0.0) body_b = 0.0;
        va = P(HOSE_VOLUME_A_M3) + body_a;
        vb = P(HOSE_VOLUME_B_M3) + body_b;
        pa0 = pa; pb0 = pb;
        for (it = 0; it < m->newton; it++) {
            double qint, net_a, net_b, ca, cb, ga, gb, j11, j12, j21, j22, det;
            f = valve(m, x, pa, pb, dp_c);
            qint = kint * (pa - pb);
            net_a = f.qva - aa * v - qint - ksa * (pa - pt);
            net_b = f.qvb + ab * v + qint - ksb * (pb - pt);
            beta_of(m, pa, va, body_a, P(HOSE_VOLUME_A_M3), &ba, &dba);
            beta_of(m, pb, vb, body_b, P(HOSE_VOLUME_B_M3), &bb, &dbb);
            ca = ba / va; cb = bb / vb;
            ga = pa - pa0 - h * ca * net_a;
            gb = pb - pb0 - h * cb * net_b;
            j11 = 1.0 - h * (ca * (f.dqva - kint - ksa) + dba / va * net_a);
            j12 = -h * ca * kint;
            j21 = -h * cb * kint;
            j22 = 1.0 - h * (cb * (f.dqvb - kint - ksb) + dbb / vb * net_b);
            det = j11 * j22 - j12 * j21;
            pa = pa - (j22 * ga - j12 * gb) / det;
            pb = pb - (j11 * gb - j21 * ga) / det;
        }
        if (pa < pfloor) pa = pfloor;
        if (pb < pfloor) pb = pfloor;
        beta_of(m, pa, va, body_a, P(HOSE_VOLUME_A_M3), &ba, &dba);
        beta_of(m, pb, vb, body_b, P(HOSE_VOLUME_B_M3), &bb, &dbb);
        if (pa > prel) { spill_a = (pa - prel) * va / ba; pa = prel; }
        if (pb > prel) { spill_b = (pb - prel) * vb / bb; pb = prel; }
        f = valve(m, x, pa, pb, dp_c);
        vol_a += f.qva * h - spill_a;
        vol_b += f.qvb * h - spill_b;
        vol_p += f.qin * h;
        if (x != 0.0) {
            double req = f.pfed + f.dpin;
            p_pump = f.qin > 0.0 ? req : fmin(req, prel);
        } else {
            p_pump = pt + P(MARGIN_PRESSURE_PA);
        }
        e_pump += (f.pfed + f.dpin - pt) * f.qin * h;
    }
    if (!(isfinite(pa) && isfinite(pb) && isfinite(xv))) return 1;
    m->pa = pa; m->pb = pb; m->xv = xv; m->xvd = xvd;
    P(PRESSURE_A_PA) = pa;
    P(PRESSURE_B_PA) = pb;
    P(FLOW_A_M3_S) = vol_a / dt;
    P(FLOW_B_M3_S) = vol_b / dt;
    P(PUMP_PRESSURE_PA) = p_pump;
    P(PUMP_FLOW_M3_S) = vol_p / dt;
    P(PUMP_POWER_W) = e_pump / dt;
    P(SPOOL_POSITION) = xv;
    P(SPOOL_VELOCITY_1_S) = xvd;
    P(FORCE_N) = pa * aa - pb * ab - stribeck(m, v) + end_stop(m, s0 + v * dt, v);
    return 0;
}

/* validate parameters and initialize; returns NULL or an error message */
static const char *model_init(Model *m) {
    static char buf[256];
    const char *pos_names[] = {"bore_m", "stroke_m", "hose_volume_a_m3", "hose_volume_b_m3", "oil_bulk_modulus_pa",
                               "cylinder_bulk_modulus_pa", "hose_bulk_modulus_pa", "rated_flow_m3_s",
                               "rated_pressure_drop_pa", "meter_out_factor", "spool_bandwidth_hz", "spool_damping",
                               "laminar_transition_pa", "friction_stribeck_velocity_m_s",
                               "friction_tanh_velocity_m_s", "end_stop_stiffness_n_m", "end_stop_cushion_m",
                               "system_pressure_pa", "relief_pressure_pa", "margin_pressure_pa",
                               "pump_max_flow_m3_s", "tank_pressure_pa", "max_substep_s", "cavitation_floor_pa",
                               "initial_pressure_a_pa", "initial_pressure_b_pa"};
    const int pos_vrs[] = {VR_BORE_M, VR_STROKE_M, VR_HOSE_VOLUME_A_M3, VR_HOSE_VOLUME_B_M3, VR_OIL_BULK_MODULUS_PA,
                           VR_CYLINDER_BULK_MODULUS_PA, VR_HOSE_BULK_MODULUS_PA, VR_RATED_FLOW_M3_S,
                           VR_RATED_PRESSURE_DROP_PA, VR_METER_OUT_FACTOR, VR_SPOOL_BANDWIDTH_HZ, VR_SPOOL_DAMPING,
                           VR_LAMINAR_TRANSITION_PA, VR_FRICTION_STRIBECK_VELOCITY_M_S,
                           VR_FRICTION_TANH_VELOCITY_M_S, VR_END_STOP_STIFFNESS_N_M, VR_END_STOP_CUSHION_M,
                           VR_SYSTEM_PRESSURE_PA, VR_RELIEF_PRESSURE_PA, VR_MARGIN_PRESSURE_PA,
                           VR_PUMP_MAX_FLOW_M3_S, VR_TANK_PRESSURE_PA, VR_MAX_SUBSTEP_S, VR_CAVITATION_FLOOR_PA,
                           VR_INITIAL_PRESSURE_A_PA, VR_INITIAL_PRESSURE_B_PA};
    size_t i;
    for (i = 0; i < HC_NVARS; i++)
        if (HC_IS_PARAM[i] && !isfinite(m->r[i])) {
            snprintf(buf, sizeof buf, "parameter with value reference %u is not finite", (unsigned)i);
            return buf;
        }
    for (i = 0; i < sizeof pos_vrs / sizeof pos_vrs[0]; i++)
        if (!(m->r[pos_vrs[i]] > 0.0)) {
            snprintf(buf, sizeof buf, "parameter %s must be > 0, got %g", pos_names[i], m->r[pos_vrs[i]]);
            return buf;
        }
    if (!(P(ROD_M) >= 0.0 && P(ROD_M) < P(BORE_M))) return "parameter rod_m must be in [0, bore_m)";
    if (P(RELIEF_PRESSURE_PA) < P(SYSTEM_PRESSURE_PA)) return "relief_pressure_pa must be >= system_pressure_pa";
    if (!(P(DEADBAND) >= 0.0 && P(DEADBAND) < 1.0)) return "deadband must be in [0, 1)";
    if (!(P(CAVITATION_TRANSITION_PA) > P(CAVITATION_FLOOR_PA)))
        return "cavitation_transition_pa must be > cavitation_floor_pa";
    if (!(P(MIN_MODULUS_FRACTION) > 0.0 && P(MIN_MODULUS_FRACTION) <= 1.0)) return "min_modulus_fraction in (0,1]";
    if (!(P(NEWTON_ITERATIONS) >= 1.0 && P(NEWTON_ITERATIONS) <= 20.0)) return "newton_iterations in 1..20";
    if (P(INTERNAL_LEAKAGE_M3_S_PA) < 0.0 || P(SPOOL_LEAKAGE_M3_S_PA) < 0.0) return "leakage must be >= 0";
    if (P(FRICTION_COULOMB_N) < 0.0 || P(FRICTION_STATIC_N) < 0.0 || P(FRICTION_VISCOUS_N_S_M) < 0.0 ||
        P(END_STOP_DAMPING_N_S_M) < 0.0)
        return "friction and damping coefficients must be >= 0";
    m->aa = PI / 4.0 * P(BORE_M) * P(BORE_M);
    m->ab = PI / 4.0 * (P(BORE_M) * P(BORE_M) - P(ROD_M) * P(ROD_M));
    m->c_in = P(RATED_FLOW_M3_S) / (1.0 * sqrt(P(RATED_PRESSURE_DROP_PA)));
    m->c_out = P(METER_OUT_FACTOR) * m->c_in;
    m->omega = 2.0 * PI * P(SPOOL_BANDWIDTH_HZ);
    m->newton = (int)P(NEWTON_ITERATIONS);
    m->pa = P(INITIAL_PRESSURE_A_PA);
    m->pb = P(INITIAL_PRESSURE_B_PA);
    m->xv = P(INITIAL_SPOOL_POSITION);
    m->xvd = P(INITIAL_SPOOL_VELOCITY);
    P(PRESSURE_A_PA) = m->pa;
    P(PRESSURE_B_PA) = m->pb;
    P(FLOW_A_M3_S) = P(FLOW_B_M3_S) = P(PUMP_FLOW_M3_S) = P(PUMP_POWER_W) = 0.0;
    P(PUMP_PRESSURE_PA) = P(TANK_PRESSURE_PA) + P(MARGIN_PRESSURE_PA);
    P(SPOOL_POSITION) = m->xv;
    P(SPOOL_VELOCITY_1_S) = m->xvd;
    P(FORCE_N) = m->pa * m->aa - m->pb * m->ab - stribeck(m, P(VELOCITY_M_S)) + end_stop(m, P(POSITION_M), 0.0);
    return NULL;
}

static void model_defaults(Model *m) {
    memset(m, 0, sizeof *m);
    memcpy(m->r, HC_START, sizeof m->r);
    m->state = ST_INSTANTIATED;
}

/* one communication step [t, t+h] with input checks; returns 0 on success,
 * 1 for a rejected call (state unchanged), 2 for a non-finite state (the
 * instance goes to ST_ERROR); err receives the message */
static int model_do_step(Model *m, double t, double h, char *err, size_t n) {
    if (m->state != ST_STEP) {
        snprintf(err, n, "doStep called outside step mode");
        return 1;
    }
    if (!(h > 0.0 && h <= 1.0)) {
        snprintf(err, n, "communication step size must be in (0, 1] s, got %g", h);
        return 1;
    }
    if (!isfinite(P(VALVE_COMMAND)) || fabs(P(VALVE_COMMAND)) > 1.0 + 1e-9 || !isfinite(P(POSITION_M)) ||
        !isfinite(P(VELOCITY_M_S))) {
        snprintf(err, n, "invalid input at t=%g: u=%g s=%g v=%g", t, P(VALVE_COMMAND), P(POSITION_M),
                 P(VELOCITY_M_S));
        return 1;
    }
    if (model_step(m, h) != 0) {
        snprintf(err, n, "non-finite state at t=%g", t + h);
        m->state = ST_ERROR;
        return 2;
    }
    m->time = t + h;
    return 0;
}

/* parameters may be set only before initialization ends; outputs never */
static const char *model_check_set(const Model *m, unsigned vr) {
    if (vr >= HC_NVARS) return "value reference out of range";
    if (!HC_IS_INPUT[vr] && !HC_IS_PARAM[vr]) return "cannot set an output variable";
    if (HC_IS_PARAM[vr] && m->state != ST_INSTANTIATED && m->state != ST_INIT)
        return "fixed parameters can only be set before initialization ends";
    return NULL;
}

#endif
