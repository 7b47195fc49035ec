/* Compiled per-step hot path of the Exudyn forwarder: hydraulic circuit step + joint servo layer.
 *
 * Same equations, integrator and state layout as fidelity/exudyn/hydraulics_fast.py (FastCircuit.step, the
 * Python reference) and fidelity/exudyn/actuation.py (HydraulicActuation.kinematics / valve_commands /
 * _to_joint).  Units: SI (Pa, m, m^3/s, N, N m, rad, s).  Built by fidelity/exudyn/_compiled/build.py.
 */
#include "forwarder_native.h"

#include <math.h>

#define MAX_SUBSTEPS 64

static double clampd(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* Valve flows of one chamber pair at pressures pa, pb (integrator._valve): meter-in through the pressure
 * compensator (limited by the port relief), meter-out to tank; derivatives w.r.t. the own chamber pressure. */
static void valve(double x, double pa, double pb, double dp_c, double prel, double pt, double tr2, double cinx,
                  double coutx, double *qva, double *dqva, double *qvb, double *dqvb) {
    if (x == 0.0) {
        *qva = *dqva = *qvb = *dqvb = 0.0;
        return;
    }
    double p_in = x > 0.0 ? pa : pb, p_out = x > 0.0 ? pb : pa;
    double b = prel - p_in, d = dp_c - b;
    double sq = sqrt(d * d + tr2);
    double dpin = 0.5 * (dp_c + b - sq);
    double qin = 0.0, dqin = 0.0;
    if (dpin > 0.0) {
        double rr = dpin * dpin + tr2, r4 = sqrt(sqrt(rr));
        qin = cinx * dpin / r4;
        dqin = -cinx * (0.5 * dpin * dpin + tr2) / (rr * r4) * 0.5 * (1.0 + d / sq);
    }
    double dpo = p_out - pt, rr = dpo * dpo + tr2, r4 = sqrt(sqrt(rr));
    double qout = coutx * dpo / r4, dqout = coutx * (0.5 * dpo * dpo + tr2) / (rr * r4);
    if (x > 0.0) {
        *qva = qin; *dqva = dqin; *qvb = -qout; *dqvb = -dqout;
    } else {
        *qva = -qout; *dqva = -dqout; *qvb = qin; *dqvb = dqin;
    }
}

/* Effective bulk modulus of a chamber (integrator._beta) and d(beta)/dp, with the cavitation fraction phi. */
static void beta_eff(double p, double pfl, double ispan, double phimin, double boil, double s_over_v, double *beta,
                     double *dbeta) {
    double kphi = 1.0 - phimin, uu = (p - pfl) * ispan, phi, dphi;
    if (uu >= 1.0) {
        phi = 1.0; dphi = 0.0;
    } else if (uu <= 0.0) {
        phi = phimin; dphi = 0.0;
    } else {
        phi = phimin + kphi * uu * uu * (3.0 - 2.0 * uu);
        dphi = kphi * 6.0 * uu * (1.0 - uu) * ispan;
    }
    double bphi = boil * phi;
    *beta = 1.0 / (1.0 / bphi + s_over_v);
    *dbeta = (*beta) * (*beta) * dphi / (bphi * phi);
}

int fwd_circuit_step(const FwdCircuit *c, double *state, const double *u, const double *position,
                     const double *velocity, double dt, double *out) {
    const int nf = c->n;
    int n = (int)ceil(dt / c->max_substep - 1e-9);
    if (n < 1) n = 1;
    if (n > MAX_SUBSTEPS || nf > FWD_MAX_FUNCTIONS) return -1;
    const double h = dt / n;
    double xs[FWD_MAX_FUNCTIONS][MAX_SUBSTEPS];
    double total = 0.0;
    /* spool trajectories (backward Euler) and flow demand: shared by the sharing factor and the integration */
    for (int k = 0; k < nf; ++k) {
        const double *r = c->params + k * FWD_NP;
        double *st = state + 4 * k;
        double w2 = r[P_OMEGA] * r[P_OMEGA], hw2 = h * w2;
        double iden = 1.0 / (1.0 + 2.0 * r[P_ZETA] * r[P_OMEGA] * h + h * h * w2);
        double db = r[P_DB], xv = st[2], xvd = st[3], uk = u[k];
        for (int i = 0; i < n; ++i) {
            xvd = (xvd + hw2 * (uk - xv)) * iden;
            xv = xv + h * xvd;
            double cl = clampd(xv, -1.0, 1.0), ax = fabs(cl) - db;
            xs[k][i] = ax <= 0.0 ? 0.0 : copysign(ax / (1.0 - db), xv);
        }
        st[2] = xv;
        st[3] = xvd;
        total += r[P_DEMAND] * fabs(xs[k][n - 1]);
    }
    const double s = total <= c->max_flow ? 1.0 : c->max_flow / total, s2 = s * s;
    double e_pump_sum = 0.0, q_in_l[FWD_MAX_FUNCTIONS], req_l[FWD_MAX_FUNCTIONS];
    double *force = out, *pa_out = out + nf, *pb_out = out + 2 * nf;
    for (int k = 0; k < nf; ++k) {
        const double *r = c->params + k * FWD_NP;
        double *st = state + 4 * k;
        const double aa = r[P_AA], ab = r[P_AB], pfl = r[P_PFL], ispan = r[P_ISPAN], phimin = r[P_PHIMIN];
        const double tr2 = r[P_TR2], ksa = r[P_KSA], ksb = r[P_KSB], kint = r[P_KINT], pt = r[P_PT];
        const double prel = r[P_PREL], dpm = r[P_DPM], boil = r[P_BOIL];
        const double dp_c = s2 * dpm;
        double pa = st[0], pb = st[1];
        const double s0 = r[P_RATIO] * position[k], v = r[P_RATIO] * velocity[k];
        const double av = aa * v, bv = ab * v;
        double vol_p = 0.0, e_pump = 0.0, req = pt + dpm;
        for (int i = 0; i < n; ++i) {
            const double x = xs[k][i], sp = s0 + v * (i + 1) * h;
            double body_a = r[P_BA0] + r[P_BAS] * sp, body_b = r[P_BB0] + r[P_BBS] * sp;
            if (body_a < 0.0) body_a = 0.0;
            if (body_b < 0.0) body_b = 0.0;
            const double va = r[P_VHA] + body_a, vb = r[P_VHB] + body_b;
            const double sa = body_a * r[P_IBCYL] + r[P_VHHA], sb = body_b * r[P_IBCYL] + r[P_VHHB];
            const double pa0 = pa, pb0 = pb, ax = x > 0.0 ? x : -x;
            const double cinx = r[P_CIN] * ax, coutx = r[P_COUT] * ax;
            for (int it = 0; it < c->newton; ++it) {
                double qva, dqva, qvb, dqvb, beta_a, dba, beta_b, dbb;
                valve(x, pa, pb, dp_c, prel, pt, tr2, cinx, coutx, &qva, &dqva, &qvb, &dqvb);
                const double qint = kint * (pa - pb);
                const double net_a = qva - av - qint - ksa * (pa - pt);
                const double net_b = qvb + bv + qint - ksb * (pb - pt);
                beta_eff(pa, pfl, ispan, phimin, boil, sa / va, &beta_a, &dba);
                beta_eff(pb, pfl, ispan, phimin, boil, sb / vb, &beta_b, &dbb);
                const double ca = beta_a / va, cb = beta_b / vb;
                const double ga = pa - pa0 - h * ca * net_a, gb = pb - pb0 - h * cb * net_b;
                const double j11 = 1.0 - h * (ca * (dqva - kint - ksa) + dba / va * net_a);
                const double j12 = -h * ca * kint, j21 = -h * cb * kint;
                const double j22 = 1.0 - h * (cb * (dqvb - kint - ksb) + dbb / vb * net_b);
                const double det = j11 * j22 - j12 * j21;
                const double npa = pa - (j22 * ga - j12 * gb) / det;
                pb = pb - (j11 * gb - j21 * ga) / det;
                pa = npa;
            }
            /* cavitation floor, then ideal port relief */
            if (pa < pfl) pa = pfl;
            if (pb < pfl) pb = pfl;
            if (pa > prel) pa = prel;
            if (pb > prel) pb = prel;
            /* pump-side bookkeeping at the accepted pressures (meter-in flow, required supply pressure) */
            if (x != 0.0) {
                const double p_in = x > 0.0 ? pa : pb, b = prel - p_in, d = dp_c - b;
                const double dpin = 0.5 * (dp_c + b - sqrt(d * d + tr2));
                const double qin = dpin > 0.0 ? cinx * dpin / sqrt(sqrt(dpin * dpin + tr2)) : 0.0;
                req = p_in + dpin;
                vol_p += qin * h;
                e_pump += (req - pt) * qin * h;
            } else {
                req = pt + dpm;
            }
        }
        st[0] = pa;
        st[1] = pb;
        e_pump_sum += e_pump;
        q_in_l[k] = vol_p / dt;
        req_l[k] = req;
        /* output force (actuator._output_force): pressure force, friction, cushioned end stop */
        const double vel = velocity[k];
        double fp;
        if (r[P_MOTOR] != 0.0) {
            const double dp = pa - pb, gear = r[P_GEAR], disp = r[P_DISP];
            fp = gear * (disp * dp - r[P_ETA_LOSS] * disp * fabs(dp) * tanh(gear * vel * r[P_ITSP]));
        } else {
            fp = pa * aa - pb * ab;
        }
        const double rv = vel * r[P_ISTR];
        const double fric = (r[P_FC] + r[P_FSC] * exp(-rv * rv)) * tanh(vel * r[P_ITANH]) + r[P_FVISC] * vel;
        const double pe = position[k] + vel * dt;
        double stop = 0.0;
        if (pe > r[P_UPPER]) {
            const double dd = pe - r[P_UPPER];
            stop = -(r[P_SK] * dd + r[P_SC] * vel * fmin(dd * r[P_SIC], 1.0));
            if (stop > 0.0) stop = 0.0;
        } else if (pe < r[P_LOWER]) {
            const double dd = r[P_LOWER] - pe;
            stop = r[P_SK] * dd - r[P_SC] * vel * fmin(dd * r[P_SIC], 1.0);
            if (stop < 0.0) stop = 0.0;
        }
        force[k] = fp - fric + stop;
        pa_out[k] = pa;
        pb_out[k] = pb;
    }
    /* circuit: pump pressure and compensator throttling (only the pump energy is needed) */
    double p_pump = req_l[0];
    for (int k = 1; k < nf; ++k) p_pump = fmax(p_pump, req_l[k]);
    p_pump = fmin(fmax(p_pump, c->standby), c->relief);
    double extra = 0.0;
    for (int k = 0; k < nf; ++k)
        if (q_in_l[k] > 0.0 && p_pump > req_l[k]) extra += (p_pump - req_l[k]) * q_in_l[k] * dt;
    out[3 * nf] = (e_pump_sum + extra) / dt;
    return 0;
}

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

int fwd_actuation_step(const FwdActuation *a, double *state, const double *goal, const double *goal_rate,
                       const double *q, const double *qd, const double *valve_override, double dt, double *out) {
    /* out: tau (9), force (6), p_A (6), p_B (6), pump power, valve (6), max pressure */
    double pos[6], vel[6], arm[6] = {1, 1, 1, 1, 1, 1}, u[6], L;
    pos[0] = q[0]; vel[0] = qd[0];
    cylinder_length(a->lift, q[1], &L, &arm[1]);
    pos[1] = L - a->lift_dead; vel[1] = arm[1] * qd[1];
    cylinder_length(a->tilt, q[2], &L, &arm[2]);
    pos[2] = L - a->tilt_dead; vel[2] = arm[2] * qd[2];
    pos[3] = q[3]; vel[3] = qd[3];
    pos[4] = q[6]; vel[4] = qd[6];
    pos[5] = a->lever * ((q[7] - a->jaw_lower[0]) + (q[8] - a->jaw_lower[1]));
    vel[5] = a->lever * (qd[7] + qd[8]);
    arm[5] = a->lever;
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
    double res[3 * 6 + 1];
    int rc = fwd_circuit_step(&a->circuit, state, u, pos, vel, dt, res);
    if (rc) return rc;
    double *tau = out;
    for (int i = 0; i < 9; ++i) tau[i] = 0.0;
    static const int joint[5] = {0, 1, 2, 3, 6};
    for (int k = 0; k < 5; ++k) tau[joint[k]] = res[k] * arm[k];
    tau[7] = tau[8] = res[5] * arm[5];
    double pmax = res[6];
    for (int k = 0; k < 18; ++k) out[9 + k] = res[k];
    for (int k = 6; k < 18; ++k) pmax = fmax(pmax, res[k]);
    out[27] = res[18];
    for (int k = 0; k < 6; ++k) out[28 + k] = u[k];
    out[34] = pmax;
    return 0;
}
