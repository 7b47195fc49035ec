/* Compiled per-step actuation of the Exudyn forwarder: joint-side kinematics of the six hydraulic functions, the
 * joint servo layer and the joint torques around one step of the hydraulic core's circuit (hc_circuit_step,
 * hydraulics/_core/core.c).  Same equations as fidelity/exudyn/actuation.py (HydraulicActuation.kinematics /
 * valve_commands / _to_joint, the Python reference).  Units: SI (Pa, m, N, N m, rad, s).  Built by
 * fidelity/exudyn/_compiled/build.py.
 */
#include "forwarder_compiled.h"

#include <math.h>

static double clampd(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* Bushing distance L and dL/dq of a lift/tilt cylinder (CylinderKinematics.length). */
static void cylinder_length(const double *g, double q, double *length, double *arm) {
    /* g: rotation parent->joint (9, row-major), axis index, axis sign, rod (3), offset - base (3), axis_parent (3) */
    const int ax = (int)g[9];
    const double a = q * g[10], cs = cos(a), sn = sin(a);
    double ra[9];
    /* rot_x / rot_y / rot_z of fidelity.exudyn.model */
    if (ax == 0) {
        const double m[9] = {1, 0, 0, 0, cs, -sn, 0, sn, cs};
        for (int i = 0; i < 9; ++i) ra[i] = m[i];
    } else if (ax == 1) {
        const double m[9] = {cs, 0, sn, 0, 1, 0, -sn, 0, cs};
        for (int i = 0; i < 9; ++i) ra[i] = m[i];
    } else {
        const double m[9] = {cs, -sn, 0, sn, cs, 0, 0, 0, 1};
        for (int i = 0; i < 9; ++i) ra[i] = m[i];
    }
    double rv[3];
    for (int i = 0; i < 3; ++i) {
        double acc = 0.0;
        for (int j = 0; j < 3; ++j) {
            double rij = 0.0;
            for (int l = 0; l < 3; ++l) rij += g[3 * i + l] * ra[3 * l + j];
            acc += rij * g[11 + j];
        }
        rv[i] = acc;
    }
    const double dx = g[14] + rv[0], dy = g[15] + rv[1], dz = g[16] + rv[2];
    const double axx = g[17], ay = g[18], az = g[19];
    *length = sqrt(dx * dx + dy * dy + dz * dz);
    *arm = (dx * (ay * rv[2] - az * rv[1]) + dy * (az * rv[0] - axx * rv[2]) + dz * (axx * rv[1] - ay * rv[0])) /
           *length;
}

void fwd_actuation_inputs(const FwdActuation *a, const double *goal, const double *goal_rate, const double *q,
                          const double *qd, const double *valve_override, double dt, double *u, double *pos,
                          double *vel, double *arm) {
    double L, qe[9];
    /* the actuators start where moving at qd ends the step at the trapezoidal point (HydraulicActuation.step) */
    for (int i = 0; i < 9; ++i) qe[i] = q[i] + 0.5 * (a->qd_start[i] - qd[i]) * dt;
    for (int k = 0; k < 6; ++k) arm[k] = 1.0;
    pos[0] = qe[0]; vel[0] = qd[0];
    cylinder_length(a->lift, qe[1], &L, &arm[1]);
    pos[1] = L - a->lift_dead; vel[1] = arm[1] * qd[1];
    cylinder_length(a->tilt, qe[2], &L, &arm[2]);
    pos[2] = L - a->tilt_dead; vel[2] = arm[2] * qd[2];
    pos[3] = qe[3]; vel[3] = qd[3];
    pos[4] = qe[6]; vel[4] = qd[6];
    pos[5] = a->lever * ((qe[7] - a->jaw_lower[0]) + (qe[8] - a->jaw_lower[1]));
    vel[5] = a->lever * (qd[7] + qd[8]);
    arm[5] = a->lever;
    const double *qs = a->qd_start;
    double *vs = a->vel_start;
    vs[0] = qs[0]; vs[1] = arm[1] * qs[1]; vs[2] = arm[2] * qs[2]; vs[3] = qs[3]; vs[4] = qs[6];
    vs[5] = a->lever * (qs[7] + qs[8]);
    if (valve_override) {
        for (int k = 0; k < 6; ++k) u[k] = valve_override[k];
    } else {
        /* servo layer: u = clip((K_ff g' + (g - q)/tau_servo) / qdot_max, -1, 1) */
        static const int act[7] = {0, 1, 2, 3, 6, 7, 8};
        double jr[7], want[6];
        for (int i = 0; i < 7; ++i) jr[i] = a->ff_gain * goal_rate[i] + (goal[i] - q[act[i]]) / a->tau_servo[i];
        want[0] = jr[0]; want[1] = jr[1] * arm[1]; want[2] = jr[2] * arm[2]; want[3] = jr[3]; want[4] = jr[4];
        want[5] = 0.5 * (jr[5] + jr[6]) * 2.0 * arm[5];
        for (int k = 0; k < 6; ++k) u[k] = clampd(want[k] / (want[k] >= 0.0 ? a->speed_ext[k] : a->speed_ret[k]),
                                                  -1.0, 1.0);
    }
}

/* dF/dv of the seal friction the coupling treats implicitly (HydraulicActuation.friction_secant_slope): the
 * secant of the friction law between the start-of-step rate v0 and the rate v1 the core evaluated it at, instead
 * of its tangent at v1 (the core's slope) */
static double secant_correction(const double *fr, double v0, double v1) {
    const double tangent = hc_stribeck_friction_slope(v1, fr[0], fr[1], fr[2], fr[3], fr[4]);
    const double dv = v1 - v0;
    if (fabs(dv) <= 1e-9) return 0.0;
    const double secant = (hc_stribeck_friction(v1, fr[0], fr[1], fr[2], fr[3], fr[4]) -
                           hc_stribeck_friction(v0, fr[0], fr[1], fr[2], fr[3], fr[4])) / dv;
    return tangent - secant;
}

void fwd_actuation_outputs(FwdActuation *a, const double *res, const double *u, const double *arm,
                           const double *vel, double *out) {
    double *tau = out;
    for (int k = 0; k < 6; ++k) {
        a->arm_last[k] = arm[k];
        a->vel_last[k] = vel[k];
    }
    for (int i = 0; i < 9; ++i) tau[i] = 0.0;
    static const int joint[5] = {0, 1, 2, 3, 6};
    for (int k = 0; k < 5; ++k) tau[joint[k]] = res[k * HC_NOUT + HC_OUT_force] * arm[k];
    tau[7] = tau[8] = res[5 * HC_NOUT + HC_OUT_force] * arm[5];
    double pmax = 0.0;
    for (int k = 0; k < 6; ++k) {
        const double *o = res + k * HC_NOUT;
        out[9 + k] = o[HC_OUT_force];
        out[15 + k] = o[HC_OUT_pressure_a_pa];
        out[21 + k] = o[HC_OUT_pressure_b_pa];
        pmax = fmax(pmax, fmax(o[HC_OUT_pressure_a_pa], o[HC_OUT_pressure_b_pa]));
    }
    out[27] = res[6 * HC_NOUT + HC_TOTAL_pump_power_w];
    for (int k = 0; k < 6; ++k) out[28 + k] = u[k];
    out[34] = pmax;
    /* implicit part of friction + end stops at the joints (HydraulicActuation.joint_linearization):
     * K = -arm^2 dF/ds, D = -arm^2 dF/dv (friction: the secant slope), >= 0; the grapple cylinder's common mode
     * moves both jaws (2 arm^2) */
    double *kj = out + 35, *dj = out + 44;
    for (int i = 0; i < 9; ++i) kj[i] = dj[i] = 0.0;
    for (int k = 0; k < 6; ++k) {
        const double *o = res + k * HC_NOUT, a2 = (k == 5 ? 2.0 : 1.0) * arm[k] * arm[k];
        const double kk = fmax(-a2 * o[HC_OUT_force_position_slope], 0.0);
        double slope = o[HC_OUT_force_velocity_slope];
        if (a->secant[k] != 0.0) slope += secant_correction(a->friction + 5 * k, a->vel_start[k], vel[k]);
        const double dd = fmax(-a2 * slope, 0.0);
        if (k < 5) {
            kj[joint[k]] = kk;
            dj[joint[k]] = dd;
        } else {
            kj[7] = kj[8] = kk;
            dj[7] = dj[8] = dd;
        }
    }
}

int fwd_actuation_step(FwdActuation *a, const double *goal, const double *goal_rate, const double *q,
                       const double *qd, const double *valve_override, double dt, double *out) {
    /* out: tau (9), force (6), p_A (6), p_B (6), pump power, valve (6), max pressure, joint stiffness (9), joint
     * damping (9) */
    double u[6], pos[6], vel[6], arm[6];
    fwd_actuation_inputs(a, goal, goal_rate, q, qd, valve_override, dt, u, pos, vel, arm);
    const int rc = hc_circuit_step(a->circuit, a->states, u, pos, vel, dt, a->circuit_out);
    if (rc != HC_OK) return rc;
    fwd_actuation_outputs(a, a->circuit_out, u, arm, vel, out);
    return HC_OK;
}
