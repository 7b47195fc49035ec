/* Compiled co-simulation glue of one Exudyn coupling step: joint/log state from the ODE2 coordinates, link
 * states, penalty contact (the log's, and the grapple's with the scene), the contacts' generalized joint forces,
 * the log's rolling resistance, the passive joint stops and the jaw synchronization targets.  Same formulas as
 * ExudynForwarderModel.log_state / apply_contact_and_damping / apply_obstacle_contact / contact_joint_forces /
 * passive_limit_torque / set_joint_pd and ExudynWorld._prestep / _postnewton (the reference).
 */
#include "forwarder_compiled.h"

#include <math.h>
#include <string.h>

void fwd_coupling(const FwdCoupling *k, const double *c, const double *v, double dt, double *ls, double *out) {
    double *q = out, *qd = out + 9, *lf = out + 18, *lt = out + 21, *ctau = out + 24, *ptau = out + 33;
    double *flags = out + 60, *cres = out + 64;
    const int n = k->tree->n;
    for (int i = 0; i < n; ++i) {
        q[i] = k->sign[i] * c[k->ltg[i]];
        qd[i] = k->sign[i] * v[k->ltg[i]];
    }
    /* log: centre, rotation from the Euler parameters, omega_world = 2 G(e) e' (log_state) */
    const double *lc = c + k->ode2_log, *lv = v + k->ode2_log;
    const double e0 = lc[3] + 1.0, e1 = lc[4], e2 = lc[5], e3 = lc[6];
    const double nrm = sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3);
    const double w = e0 / nrm, x = e1 / nrm, y = e2 / nrm, z = e3 / nrm;
    double in[21];
    const double rot[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                           2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                           2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)};
    const double d0 = lv[3], d1 = lv[4], d2 = lv[5], d3 = lv[6];
    const double om[3] = {2.0 * (-e1 * d0 + e0 * d1 - e3 * d2 + e2 * d3), 2.0 * (-e2 * d0 + e3 * d1 + e0 * d2 - e1 * d3),
                          2.0 * (-e3 * d0 - e2 * d1 + e1 * d2 + e0 * d3)};
    for (int j = 0; j < 3; ++j) {
        in[j] = lc[j];
        in[12 + j] = lv[j];
        in[15 + j] = om[j];
        lf[j] = -k->log_damping * lv[j];
        lt[j] = -k->log_damping * om[j];
    }
    memcpy(in + 3, rot, sizeof rot);
    double *otau = out + 42, *ostats = out + 51;
    for (int i = 0; i < 9; ++i) ctau[i] = otau[i] = 0.0;
    ostats[0] = ostats[1] = ostats[2] = 0.0;
    flags[0] = flags[1] = 0.0;
    if (k->contact) {
        FwdContact *m = k->contact;
        fwd_link_states(k->tree, q, qd, ls);
        const double *gp = ls + 18 * k->grapple_link + 9;
        for (int j = 0; j < 3; ++j) in[18 + j] = gp[j];
        /* broad phase of apply_contact_and_damping: links only when the log axis is near the grapple, or the
         * grapple is low (jaw tines may reach the ground or the bunk floor) */
        double a[3] = {rot[0], rot[3], rot[6]}, dg[3] = {gp[0] - lc[0], gp[1] - lc[1], gp[2] - lc[2]};
        double s = dg[0] * a[0] + dg[1] * a[1] + dg[2] * a[2];
        s = s < -m->half_axis ? -m->half_axis : (s > m->half_axis ? m->half_axis : s);
        const double f0 = dg[0] - s * a[0], f1 = dg[1] - s * a[1], f2 = dg[2] - s * a[2];
        const int near = sqrt(f0 * f0 + f1 * f1 + f2 * f2) < m->near_distance, low = gp[2] < k->low_z;
        const int with_links = near || low;
        double links[18 * 8];
        for (int i = 0; i < k->n_contact_links; ++i) memcpy(links + 18 * i, ls + 18 * k->contact_links[i], 18 * sizeof(double));
        fwd_contact(m, in, with_links ? links : 0, 1, dt, cres);
        for (int j = 0; j < 3; ++j) {
            lf[j] += cres[j];
            lt[j] += cres[3 + j];
        }
        if (with_links) fwd_joint_forces(k->tree, ls, k->n_contact_links, k->contact_links, cres + 10, ctau);
        flags[0] = 1.0;
        flags[1] = with_links;
        /* the grapple and jaws against the stakes, chassis, bunk floor and ground (apply_obstacle_contact) */
        if (k->n_obstacles > 0 && n <= 16) { /* CompiledCoupling refuses a larger tree */
            double wrench[6 * 16];
            memset(wrench, 0, sizeof(double) * 6 * n);
            int pairs = 0;
            for (int b = 0; b < k->n_obstacles; ++b) pairs += fwd_obstacle(k->obstacles + b, ls, wrench, ostats);
            ostats[2] = (double)pairs;
            if (pairs) fwd_joint_forces(k->tree, ls, n, k->all_links, wrench, otau);
        }
    }
    /* passive joints beyond their limits: one-sided penalty stop */
    for (int i = 0; i < n; ++i) {
        double t = 0.0;
        if (k->passive[i]) {
            if (q[i] > k->upper[i]) {
                t = -k->k_limit * (q[i] - k->upper[i]) - k->d_limit * qd[i];
                if (t > 0.0) t = 0.0;
            } else if (q[i] < k->lower[i]) {
                t = k->k_limit * (k->lower[i] - q[i]) - k->d_limit * qd[i];
                if (t < 0.0) t = 0.0;
            }
        }
        ptau[i] = t;
    }
}

void fwd_joint_pd(int n, const double *d0, const double *sign, const double *stiffness, const double *damping,
                  const double *q_ref, const double *qd_ref, double *out) {
    /* out: P (n), D (n), position offsets (n), velocity offsets (n) of the tree's joint P/D control (Exudyn sign):
     * the permanent joint damping plus the linearized actuators (oil column, friction, end stops), pulling towards
     * their evaluation point (q_ref, qd_ref), as ExudynForwarderModel.set_joint_pd */
    double *p = out, *d = out + n, *off = out + 2 * n, *voff = out + 3 * n;
    for (int i = 0; i < n; ++i) {
        p[i] = stiffness[i];
        d[i] = d0[i] + damping[i];
        off[i] = stiffness[i] > 0.0 ? sign[i] * q_ref[i] : 0.0;
        voff[i] = damping[i] > 0.0 ? damping[i] * sign[i] * qd_ref[i] / d[i] : 0.0;
    }
}

void fwd_prestep_begin(FwdPrestep *s, const double *c, const double *v, double t_start, double h,
                       double *link_states, double *cpl_out) {
    fwd_coupling(s->coupling, c, v, h, link_states, cpl_out);
    double *qd = cpl_out + 9;
    /* ExudynWorld.predicted_rate: qd* = qd + (qd - qd_prev) h / h_prev; a retried step sees the same */
    if (!isnan(s->start_t) && t_start > s->start_t) {
        s->prev_t = s->start_t;
        memcpy(s->prev_qd, s->start_qd, sizeof s->prev_qd);
    }
    if (!(s->start_t == t_start)) {
        s->start_t = t_start;
        memcpy(s->start_qd, qd, sizeof s->start_qd);
    }
    memcpy(s->act->qd_start, qd, 9 * sizeof(double));
    /* the corrector's restart point */
    if (s->act->states)
        for (int k = 0; k < 6; ++k) memcpy(s->snap_states + k * HC_NSTATE, s->act->states[k], HC_NSTATE * sizeof(double));
    s->snap_energy_j = s->energy_j;
    s->snap_max_pressure_pa = s->max_pressure_pa;
    if (!isnan(s->prev_t) && t_start > s->prev_t) {
        const double r = h / (t_start - s->prev_t);
        for (int i = 0; i < 9; ++i) qd[i] = (qd[i] - s->prev_qd[i]) * r + qd[i];
    }
    /* goal ramp over the control period (ExudynWorld._prestep) */
    double frac = (t_start - s->t0) / s->control_dt;
    frac = frac < 0.0 ? 0.0 : (frac > 1.0 ? 1.0 : frac);
    for (int i = 0; i < 7; ++i) {
        s->goal_now[i] = s->goal_prev[i] + frac * (s->goal[i] - s->goal_prev[i]);
        s->goal_rate[i] = (s->goal[i] - s->goal_prev[i]) / s->control_dt;
    }
}

void fwd_prestep_end(FwdPrestep *s, const double *cpl_out, const double *act_out, double h, double *out) {
    const FwdCoupling *k = s->coupling;
    const double *q = cpl_out, *qd = cpl_out + 9, *ctau = cpl_out + 24, *ptau = cpl_out + 33, *otau = cpl_out + 42;
    s->energy_j += act_out[27] * h;
    if (act_out[34] > s->max_pressure_pa) s->max_pressure_pa = act_out[34];
    double q_ref[9];
    for (int i = 0; i < 9; ++i) {
        out[i] = k->sign[i] * (act_out[i] + ptau[i] + ctau[i] + otau[i]);
        q_ref[i] = q[i] + 0.5 * (s->act->qd_start[i] + qd[i]) * h; /* where the actuators ended the step */
    }
    fwd_joint_pd(9, s->d0, k->sign, act_out + 35, act_out + 44, q_ref, qd, out + 9);
}

int fwd_prestep(FwdPrestep *s, const double *c, const double *v, double t_start, double h,
                const double *valve_override, double *link_states, double *cpl_out, double *act_out, double *out) {
    fwd_prestep_begin(s, c, v, t_start, h, link_states, cpl_out);
    const int rc = fwd_actuation_step(s->act, s->goal_now, s->goal_rate, cpl_out, cpl_out + 9, valve_override, h,
                                      act_out);
    if (rc != HC_OK) return rc;
    fwd_prestep_end(s, cpl_out, act_out, h, out);
    return HC_OK;
}

double fwd_prestep_defect(const FwdPrestep *s, const double *v) {
    if (!(s->rate_tolerance < INFINITY)) return 0.0;
    const FwdCoupling *k = s->coupling;
    const FwdActuation *a = s->act;
    double qd[9], miss = 0.0;
    for (int i = 0; i < 9; ++i) qd[i] = k->sign[i] * v[k->ltg[i]];
    static const int joint[5] = {0, 1, 2, 3, 6};
    for (int f = 0; f < 6; ++f) {
        const double solved = f < 5 ? a->arm_last[f] * qd[joint[f]] : a->arm_last[5] * (qd[7] + qd[8]);
        miss = fmax(miss, fabs(solved - a->vel_last[f]));
    }
    return miss / s->rate_tolerance;
}

void fwd_prestep_restart(FwdPrestep *s, const double *v, double *cpl_out) {
    const FwdCoupling *k = s->coupling;
    if (s->act->states)
        for (int f = 0; f < 6; ++f) memcpy(s->act->states[f], s->snap_states + f * HC_NSTATE, HC_NSTATE * sizeof(double));
    s->energy_j = s->snap_energy_j;
    s->max_pressure_pa = s->snap_max_pressure_pa;
    for (int i = 0; i < 9; ++i) cpl_out[9 + i] = k->sign[i] * v[k->ltg[i]];
}

int fwd_prestep_redo(FwdPrestep *s, const double *v, double h, const double *valve_override, double *cpl_out,
                     double *act_out, double *out) {
    fwd_prestep_restart(s, v, cpl_out);
    const int rc = fwd_actuation_step(s->act, s->goal_now, s->goal_rate, cpl_out, cpl_out + 9, valve_override, h,
                                      act_out);
    if (rc != HC_OK) return rc;
    fwd_prestep_end(s, cpl_out, act_out, h, out);
    return HC_OK;
}
