/*
 * Vendor-style hydraulic motor with gearbox (test stand-in): the same valve law as the vendor cylinder
 * (vendor_cylinder.h) driving a constant-displacement motor through two port lines, constant supply pressure,
 * port relief, viscous loss. Its interface is in the vendor's units: command current in mA (±20 mA = full
 * opening), joint angle in rad, joint speed in rpm, joint torque in N·m, pressures in bar, displacement in
 * cm³/rev, flows in l/min, power in kW.
 *
 *   omega_m = N·omega (motor shaft),  Q_m = D·omega_m
 *   pA' = beta/V·(Q_A - Q_m - Q_reliefA),  pB' = beta/V·(Q_B + Q_m - Q_reliefB)
 *   T = N·D·(pA - pB) - c·omega     (at the joint),   P = (p_S - p_T)·Q_P
 */
#ifndef VENDOR_MOTOR_H
#define VENDOR_MOTOR_H
#include "vendor_common.h"

typedef struct {
    double r[NV];
    double x, pa, pb;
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

static double displacement(const Model *m) { return 1e-6 * m->r[VR_MOTOR_DISPLACEMENT_CM3_REV] / (2.0 * M_PI); }

static void model_outputs(Model *m) {
    double w = m->r[VR_SHAFT_SPEED_RPM] * 2.0 * M_PI / 60.0, n = m->r[VR_MOTOR_GEAR_RATIO];
    double ps = BAR * m->r[VR_SUPPLY_PRESSURE_BAR], pt = BAR * m->r[VR_PORT_T_PRESSURE_BAR];
    double k = L_MIN * m->r[VR_VALVE_NOMINAL_FLOW_L_MIN] / sqrt(BAR * m->r[VR_VALVE_NOMINAL_DP_BAR]);
    double dpl = BAR * m->r[VR_VALVE_LAMINAR_DP_BAR], x = m->x;
    double qp = x >= 0.0 ? k * x * orifice(ps - m->pa, dpl) : -k * x * orifice(ps - m->pb, dpl);
    m->r[VR_SHAFT_TORQUE_NM] = n * displacement(m) * (m->pa - m->pb) - m->r[VR_MOTOR_VISCOUS_NM_S_RAD] * w;
    m->r[VR_PORT_A_PRESSURE_BAR] = m->pa / BAR;
    m->r[VR_PORT_B_PRESSURE_BAR] = m->pb / BAR;
    m->r[VR_SUPPLY_FLOW_L_MIN] = qp / L_MIN;
    m->r[VR_SUPPLY_POWER_KW] = 1e-3 * (ps - pt) * qp;
}

static const char *model_init(Model *m) {
    const double *r = m->r;
    if (!(r[VR_MOTOR_DISPLACEMENT_CM3_REV] > 0 && r[VR_MOTOR_GEAR_RATIO] > 0 && r[VR_MOTOR_LINE_VOLUME_L] > 0))
        return "motor parameters must be > 0";
    if (!(r[VR_VALVE_NOMINAL_FLOW_L_MIN] > 0 && r[VR_VALVE_NOMINAL_DP_BAR] > 0 && r[VR_VALVE_TIME_CONSTANT_MS] > 0 &&
          r[VR_VALVE_LAMINAR_DP_BAR] > 0))
        return "valve parameters must be > 0";
    if (!(r[VR_INIT_PRESSURE_A_BAR] > 0 && r[VR_INIT_PRESSURE_B_BAR] > 0)) return "start pressures must be > 0 bar";
    m->pa = BAR * r[VR_INIT_PRESSURE_A_BAR];
    m->pb = BAR * r[VR_INIT_PRESSURE_B_BAR];
    m->x = 0.0;
    model_outputs(m);
    return NULL;
}

static int model_step(Model *m, double t, double h, char *msg, size_t nmsg) {
    const double *r = m->r;
    double u = clamp(r[VR_CMD_CURRENT_MA] / 20.0, -1.0, 1.0), tau = 1e-3 * r[VR_VALVE_TIME_CONSTANT_MS];
    double w = r[VR_SHAFT_SPEED_RPM] * 2.0 * M_PI / 60.0, qm = displacement(m) * r[VR_MOTOR_GEAR_RATIO] * w;
    double ps = BAR * r[VR_SUPPLY_PRESSURE_BAR], pt = BAR * r[VR_PORT_T_PRESSURE_BAR];
    double k = L_MIN * r[VR_VALVE_NOMINAL_FLOW_L_MIN] / sqrt(BAR * r[VR_VALVE_NOMINAL_DP_BAR]);
    double dpl = BAR * r[VR_VALVE_LAMINAR_DP_BAR], beta = BAR * r[VR_OIL_BULK_MODULUS_BAR];
    double prel = BAR * r[VR_RELIEF_PORT_PRESSURE_BAR], kr = L_MIN / BAR * r[VR_RELIEF_FLOW_GAIN];
    double vol = 1e-3 * r[VR_MOTOR_LINE_VOLUME_L], hs;
    int i, nsub = (int)ceil(h / 1e-4 - 1e-9);
    if (r[VR_TEST_FAIL_AT_S] >= 0.0 && t + h > r[VR_TEST_FAIL_AT_S] + 1e-12) {
        snprintf(msg, nmsg, "motor model failure at t = %.6g s (test.fail_at_s = %g)", t, r[VR_TEST_FAIL_AT_S]);
        return 1;
    }
    if (!(isfinite(u) && isfinite(w) && h > 0)) {
        snprintf(msg, nmsg, "non-finite input at t = %.6g s", t);
        return 1;
    }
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
        fa = qa - qm; fb = qb + qm;
        if (m->pa > prel) { fa -= kr * (m->pa - prel); dqa -= kr; }
        if (m->pb > prel) { fb -= kr * (m->pb - prel); dqb -= kr; }
        m->pa = fmax(implicit_step(m->pa, beta / vol * fa, beta / vol * dqa, hs), 1e3);
        m->pb = fmax(implicit_step(m->pb, beta / vol * fb, beta / vol * dqb, hs), 1e3);
    }
    m->time = t + h;
    model_outputs(m);
    return 0;
}
#endif
