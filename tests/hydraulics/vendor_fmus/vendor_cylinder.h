/*
 * Vendor-style double-acting cylinder (test stand-in): a symmetric critical-centre 4/3 proportional valve with a
 * first-order spool, two chambers with constant bulk modulus, port relief valves to tank, viscous friction, no end
 * stops. Its interface is in the vendor's units: command in %, stroke in mm, speed in mm/s, force in kN, pressures
 * in bar (absolute), flows in l/min, the spool time constant in ms; the supply pressure is an input.
 *
 *   valve  x' = (u - x)/T,  u = command/100;   Q = K·x·q(dp), K = Q_nom/sqrt(dp_nom)   (per metering edge)
 *          x > 0: P->A and B->T;  x < 0: P->B and A->T
 *   A      pA' = beta/V_A·(Q_A - A_A·v - Q_reliefA),  V_A = V0 + A_A·s
 *   B      pB' = beta/V_B·(Q_B + A_B·v - Q_reliefB),  V_B = V0 + A_B·(L - s)
 *   relief Q_relief = k_r·max(p - p_relief, 0)
 *   force  F = pA·A_A - pB·A_B - c·v
 */
#ifndef VENDOR_CYLINDER_H
#define VENDOR_CYLINDER_H
#include "vendor_common.h"

typedef struct {
    double r[NV];
    double x, pa, pb; /* spool position (-1..1), chamber pressures (Pa, absolute) */
    double time;
    int state;
} Model;

static void model_defaults(Model *m) {
    memcpy(m->r, START, sizeof m->r);
    m->x = 0.0;
    m->pa = m->pb = 0.0;
    m->time = 0.0;
    m->state = ST_INSTANTIATED;
}

static double area_a(const Model *m) { double d = 1e-3 * m->r[VR_GEOMETRY_BORE_MM]; return 0.25 * M_PI * d * d; }
static double area_b(const Model *m) {
    double d = 1e-3 * m->r[VR_GEOMETRY_BORE_MM], e = 1e-3 * m->r[VR_GEOMETRY_ROD_MM];
    return 0.25 * M_PI * (d * d - e * e);
}

/* The outputs (FMU units) from the state; flows of the valve at the current state. */
static void model_outputs(Model *m) {
    double s = 1e-3 * m->r[VR_ROD_POSITION_MM], v = 1e-3 * m->r[VR_ROD_VELOCITY_MM_S];
    double ps = BAR * m->r[VR_PORT_P_PRESSURE_BAR], pt = BAR * m->r[VR_PORT_T_PRESSURE_BAR];
    double k = L_MIN * m->r[VR_VALVE_NOMINAL_FLOW_L_MIN] / sqrt(BAR * m->r[VR_VALVE_NOMINAL_DP_BAR]);
    double dpl = BAR * m->r[VR_VALVE_LAMINAR_DP_BAR], x = m->x, qa, qp;
    double force = m->pa * area_a(m) - m->pb * area_b(m) - 1e3 * m->r[VR_FRICTION_VISCOUS_KNS_M] * v;
    (void)s;
    if (x >= 0.0) { qp = k * x * orifice(ps - m->pa, dpl); qa = qp; }
    else { qp = -k * x * orifice(ps - m->pb, dpl); qa = k * x * orifice(m->pa - pt, dpl); }
    m->r[VR_ROD_FORCE_KN] = 1e-3 * force;
    m->r[VR_CHAMBER_A_PRESSURE_BAR] = m->pa / BAR;
    m->r[VR_CHAMBER_B_PRESSURE_BAR] = m->pb / BAR;
    m->r[VR_PORT_P_FLOW_L_MIN] = qp / L_MIN;
    m->r[VR_PORT_A_FLOW_L_MIN] = qa / L_MIN;
    m->r[VR_SPOOL_POSITION_PERCENT] = 100.0 * x;
    if (m->r[VR_TEST_NAN_AT_S] >= 0.0 && m->time >= m->r[VR_TEST_NAN_AT_S] - 1e-12) m->r[VR_ROD_FORCE_KN] = NAN;
}

static const char *model_init(Model *m) {
    static char msg[200];
    const double *r = m->r;
    if (!(r[VR_GEOMETRY_BORE_MM] > 0 && r[VR_GEOMETRY_ROD_MM] > 0 && r[VR_GEOMETRY_ROD_MM] < r[VR_GEOMETRY_BORE_MM]))
        return "geometry.rod_mm must be in (0, geometry.bore_mm)";
    if (!(r[VR_GEOMETRY_STROKE_MM] > 0 && r[VR_GEOMETRY_DEAD_VOLUME_L] > 0))
        return "stroke and dead volume must be > 0";
    if (!(r[VR_VALVE_NOMINAL_FLOW_L_MIN] > 0 && r[VR_VALVE_NOMINAL_DP_BAR] > 0 && r[VR_VALVE_TIME_CONSTANT_MS] > 0 &&
          r[VR_VALVE_LAMINAR_DP_BAR] > 0))
        return "valve parameters must be > 0";
    if (!(r[VR_OIL_BULK_MODULUS_BAR] > 0 && r[VR_RELIEF_PORT_PRESSURE_BAR] > 0 && r[VR_RELIEF_FLOW_GAIN] >= 0))
        return "oil and relief parameters must be > 0";
    if (!(r[VR_INIT_PRESSURE_A_BAR] > 0 && r[VR_INIT_PRESSURE_B_BAR] > 0)) {
        snprintf(msg, sizeof msg, "start pressures must be > 0 bar (absolute), got %g and %g",
                 r[VR_INIT_PRESSURE_A_BAR], r[VR_INIT_PRESSURE_B_BAR]);
        return msg;
    }
    m->pa = BAR * r[VR_INIT_PRESSURE_A_BAR];
    m->pb = BAR * r[VR_INIT_PRESSURE_B_BAR];
    m->x = 0.0;
    model_outputs(m);
    return NULL;
}

#ifdef VENDOR_FAIL_ONCE_MARKER
/* Build with -DVENDOR_FAIL_ONCE_MARKER="path": the test.fail_at_s switch fires once for all instances together, in
 * the first instance to reach it, which leaves the marker file (every later instance, and every instance once the
 * file exists, runs on). Each instance loads its own copy of the library, so the static flag is per instance. */
static int fail_claimed(void) {
    static int done = 0;
    FILE *f;
    if (done) return 0;
    done = 1;
    f = fopen(VENDOR_FAIL_ONCE_MARKER, "r");
    if (f) { fclose(f); return 0; }
    f = fopen(VENDOR_FAIL_ONCE_MARKER, "w");
    if (f) fclose(f);
    return 1;
}
#else
/* Without VENDOR_FAIL_ONCE_MARKER the test.fail_at_s switch fires in every step past it. */
static int fail_claimed(void) { return 1; }
#endif

/* Advance [t, t + h] with the inputs held; 0 on success, else a message in msg. */
static int model_step(Model *m, double t, double h, char *msg, size_t n) {
    const double *r = m->r;
    double aa = area_a(m), ab = area_b(m), len = 1e-3 * r[VR_GEOMETRY_STROKE_MM];
    double v0 = 1e-3 * r[VR_GEOMETRY_DEAD_VOLUME_L];
    double s = 1e-3 * r[VR_ROD_POSITION_MM], v = 1e-3 * r[VR_ROD_VELOCITY_MM_S];
    double u = r[VR_CMD_VALVE_PERCENT] / 100.0, tau = 1e-3 * r[VR_VALVE_TIME_CONSTANT_MS];
    double ps = BAR * r[VR_PORT_P_PRESSURE_BAR], pt = BAR * r[VR_PORT_T_PRESSURE_BAR];
    double k = L_MIN * r[VR_VALVE_NOMINAL_FLOW_L_MIN] / sqrt(BAR * r[VR_VALVE_NOMINAL_DP_BAR]);
    double dpl = BAR * r[VR_VALVE_LAMINAR_DP_BAR], beta = BAR * r[VR_OIL_BULK_MODULUS_BAR];
    double prel = BAR * r[VR_RELIEF_PORT_PRESSURE_BAR], kr = L_MIN / BAR * r[VR_RELIEF_FLOW_GAIN];
    double va = fmax(v0 + aa * s, 0.1 * v0), vb = fmax(v0 + ab * (len - s), 0.1 * v0);
    int i, nsub = (int)ceil(h / 1e-4 - 1e-9);
    double hs;
    if (r[VR_TEST_FAIL_AT_S] >= 0.0 && t + h > r[VR_TEST_FAIL_AT_S] + 1e-12 && fail_claimed()) {
        snprintf(msg, n, "solver failure in chamber A at t = %.6g s (test.fail_at_s = %g): pressure diverged",
                 t, r[VR_TEST_FAIL_AT_S]);
        return 1;
    }
    if (!(isfinite(u) && isfinite(s) && isfinite(v) && isfinite(ps) && h > 0)) {
        snprintf(msg, n, "non-finite input at t = %.6g s", t);
        return 1;
    }
    u = clamp(u, -1.0, 1.0);
    if (nsub < 1) nsub = 1;
    hs = h / nsub;
    for (i = 0; i < nsub; i++) {
        double x, qa, dqa, qb, dqb, fa, fb;
        m->x += (u - m->x) * (1.0 - exp(-hs / tau));
        x = m->x;
        if (x >= 0.0) {
            qa = k * x * orifice(ps - m->pa, dpl);   dqa = -k * x * orifice_slope(ps - m->pa, dpl);
            qb = -k * x * orifice(m->pb - pt, dpl);  dqb = -k * x * orifice_slope(m->pb - pt, dpl);
        } else {
            qa = k * x * orifice(m->pa - pt, dpl);   dqa = k * x * orifice_slope(m->pa - pt, dpl);
            qb = -k * x * orifice(ps - m->pb, dpl);  dqb = k * x * orifice_slope(ps - m->pb, dpl);
        }
        fa = qa - aa * v; fb = qb + ab * v;
        if (m->pa > prel) { fa -= kr * (m->pa - prel); dqa -= kr; }
        if (m->pb > prel) { fb -= kr * (m->pb - prel); dqb -= kr; }
        m->pa = fmax(implicit_step(m->pa, beta / va * fa, beta / va * dqa, hs), 1e3);
        m->pb = fmax(implicit_step(m->pb, beta / vb * fb, beta / vb * dqb, hs), 1e3);
    }
    m->time = t + h;
    model_outputs(m);
    return 0;
}
#endif
