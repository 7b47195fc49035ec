/* Compiled forward kinematics of the crane's kinematic tree (link poses and velocities) and the generalized joint
 * forces of link wrenches: the same frames as fidelity.exudyn.model.forward_kinematics and
 * ExudynForwarderModel.contact_joint_forces (spec convention: q_spec, spec axes).  Units: m, rad, s, N, N m.
 */
#include "forwarder_compiled.h"

#include <math.h>

static void matmul3(const double *a, const double *b, double *o) {
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) o[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
}

static void matvec3(const double *a, const double *v, double *o) {
    for (int i = 0; i < 3; ++i) o[i] = a[3 * i] * v[0] + a[3 * i + 1] * v[1] + a[3 * i + 2] * v[2];
}

static void cross3(const double *a, const double *b, double *o) {
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

/* rot_x / rot_y / rot_z of fidelity.exudyn.model */
static void axis_rotation(int ax, double a, double *m) {
    const double c = cos(a), s = sin(a);
    for (int i = 0; i < 9; ++i) m[i] = 0.0;
    if (ax == 0) {
        m[0] = 1; m[4] = c; m[5] = -s; m[7] = s; m[8] = c;
    } else if (ax == 1) {
        m[0] = c; m[2] = s; m[4] = 1; m[6] = -s; m[8] = c;
    } else {
        m[0] = c; m[1] = -s; m[3] = s; m[4] = c; m[8] = 1;
    }
}

void fwd_link_states(const FwdTree *t, const double *q, const double *qd, double *out) {
    static const double eye[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, zero[3] = {0, 0, 0};
    for (int i = 0; i < t->n; ++i) {
        const int par = t->parent[i];
        const double *rp = par < 0 ? eye : out + 18 * par, *pp = par < 0 ? zero : rp + 9;
        const double *vp = par < 0 ? zero : rp + 12, *wp = par < 0 ? zero : rp + 15;
        double *r = out + 18 * i, *p = r + 9, *v = r + 12, *w = r + 15, off[3], rj[9], a_w[3], dp[3], wxd[3];
        matmul3(rp, t->rot + 9 * i, rj);
        matvec3(rp, t->offset + 3 * i, off);
        matvec3(rj, t->axis + 3 * i, a_w); /* world joint axis (invariant under the joint's own rotation) */
        for (int j = 0; j < 3; ++j) p[j] = pp[j] + off[j];
        if (t->prismatic[i]) {
            for (int j = 0; j < 9; ++j) r[j] = rj[j];
            for (int j = 0; j < 3; ++j) p[j] += a_w[j] * q[i];
        } else {
            double ra[9];
            axis_rotation(t->axis_index[i], q[i] * t->axis_sign[i], ra);
            matmul3(rj, ra, r);
        }
        /* rigid-body velocity propagation: v = v_p + w_p x (p - p_p) (+ a qd slide), w = w_p (+ a qd hinge) */
        for (int j = 0; j < 3; ++j) dp[j] = p[j] - pp[j];
        cross3(wp, dp, wxd);
        for (int j = 0; j < 3; ++j) {
            v[j] = vp[j] + wxd[j] + (t->prismatic[i] ? a_w[j] * qd[i] : 0.0);
            w[j] = wp[j] + (t->prismatic[i] ? 0.0 : a_w[j] * qd[i]);
        }
    }
}

void fwd_joint_forces(const FwdTree *t, const double *ls, int nw, const int *links, const double *wrench,
                      double *tau) {
    for (int i = 0; i < t->n; ++i) tau[i] = 0.0;
    for (int w = 0; w < nw; ++w) {
        const double *f = wrench + 6 * w, *tq = f + 3;
        if (f[0] == 0.0 && f[1] == 0.0 && f[2] == 0.0 && tq[0] == 0.0 && tq[1] == 0.0 && tq[2] == 0.0) continue;
        const int k = links[w];
        const double *ok = ls + 18 * k + 9;
        for (int i = k; i >= 0; i = t->parent[i]) { /* every joint that moves link k */
            double a[3], d[3], m[3];
            matvec3(ls + 18 * i, t->axis + 3 * i, a);
            if (t->prismatic[i]) {
                tau[i] += a[0] * f[0] + a[1] * f[1] + a[2] * f[2];
            } else {
                const double *pi = ls + 18 * i + 9;
                for (int j = 0; j < 3; ++j) d[j] = ok[j] - pi[j];
                cross3(d, f, m);
                tau[i] += a[0] * (tq[0] + m[0]) + a[1] * (tq[1] + m[1]) + a[2] * (tq[2] + m[2]);
            }
        }
    }
}
