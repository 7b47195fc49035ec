/* Compiled penalty contact of the log (and the jaw tines): the same geometry, force law and friction state as
 * fidelity/exudyn/contact.py (LogContactModel.compute, the numpy reference).  Units: SI (m, N, N m, s).
 */
#include "forwarder_compiled.h"

#include <math.h>
#include <string.h>

static void cross3(const double *a, const double *b, double *o) {
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

/* Sphere of radius r at p vs box (centre bc, rotation box->world br (row-major) or NULL = world-aligned, half bh):
 * penetration, unit normal (world, box -> sphere) and contact point (middle of the overlap); _sphere_box. */
static double sphere_box(const double *p, double r, const double *bc, const double *br, const double *bh,
                         double *normal, double *point) {
    double rel[3] = {p[0] - bc[0], p[1] - bc[1], p[2] - bc[2]}, loc[3], d[3], nl[3];
    if (br) {
        for (int j = 0; j < 3; ++j) loc[j] = rel[0] * br[j] + rel[1] * br[3 + j] + rel[2] * br[6 + j];
    } else {
        loc[0] = rel[0]; loc[1] = rel[1]; loc[2] = rel[2];
    }
    for (int j = 0; j < 3; ++j) {
        double cl = loc[j] > bh[j] ? bh[j] : (loc[j] < -bh[j] ? -bh[j] : loc[j]);
        d[j] = loc[j] - cl;
    }
    double dist = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]), pen;
    if (dist > 1e-12) {
        pen = r - dist;
        for (int j = 0; j < 3; ++j) nl[j] = d[j] / dist;
    } else { /* centre inside the box: push out through the nearest face */
        double gap[3];
        int ax = 0;
        for (int j = 0; j < 3; ++j) gap[j] = bh[j] - fabs(loc[j]);
        if (gap[1] < gap[ax]) ax = 1;
        if (gap[2] < gap[ax]) ax = 2;
        nl[0] = nl[1] = nl[2] = 0.0;
        nl[ax] = loc[ax] >= 0.0 ? 1.0 : -1.0;
        pen = r + gap[ax];
    }
    if (br) {
        for (int i = 0; i < 3; ++i) normal[i] = br[3 * i] * nl[0] + br[3 * i + 1] * nl[1] + br[3 * i + 2] * nl[2];
    } else {
        normal[0] = nl[0]; normal[1] = nl[1]; normal[2] = nl[2];
    }
    const double back = r - 0.5 * pen;
    for (int j = 0; j < 3; ++j) point[j] = p[j] - normal[j] * back;
    return pen;
}

/* Force on the point side of one active pair (normal spring-damper + elastic-plastic stick spring); updates the
 * pair's stick displacement u (3). _pair_forces. */
static void pair_force(const FwdContact *m, double pen, const double *n, const double *v, double mu, double *u,
                       double dt, int grapple, double *f) {
    const double k = grapple ? m->k_grapple : m->k, c = grapple ? m->c_grapple : m->c;
    const double vn = v[0] * n[0] + v[1] * n[1] + v[2] * n[2];
    double fn = k * pen - c * vn;
    if (fn < 0.0) fn = 0.0;
    double vt[3], ft[3];
    const double un = u[0] * n[0] + u[1] * n[1] + u[2] * n[2];
    for (int j = 0; j < 3; ++j) {
        vt[j] = v[j] - vn * n[j];
        u[j] = u[j] - un * n[j] + vt[j] * dt;
        ft[j] = -m->k_t * u[j] - m->c_t * vt[j];
    }
    const double ft_abs = sqrt(ft[0] * ft[0] + ft[1] * ft[1] + ft[2] * ft[2]), lim = mu * fn;
    if (ft_abs > lim) { /* slip: cap at mu f_n and move the stick anchor */
        const double scale = lim / (ft_abs > 1e-12 ? ft_abs : 1e-12);
        for (int j = 0; j < 3; ++j) {
            ft[j] *= scale;
            u[j] = -ft[j] / m->k_t;
        }
    }
    for (int j = 0; j < 3; ++j) f[j] = fn * n[j] + ft[j];
}

/* Adds force f at point p to a wrench (force, torque about origin) in out (6). */
static void add_wrench(double *out, const double *origin, const double *p, const double *f) {
    double r[3] = {p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]}, t[3];
    cross3(r, f, t);
    for (int j = 0; j < 3; ++j) {
        out[j] += f[j];
        out[3 + j] += t[j];
    }
}

void fwd_contact(FwdContact *m, const double *in, const double *links, int have_gp, double dt, double *out) {
    const double *lp = in, *lr = in + 3, *lv = in + 12, *lw = in + 15, *gp = in + 18;
    const double r = m->radius;
    const int np = m->n_pts;
    double pts[64][3];
    int n_act = 0;
    double max_pen = 0.0;
    memset(out, 0, sizeof(double) * (10 + 6 * m->n_links));
    for (int i = 0; i < np; ++i)
        for (int j = 0; j < 3; ++j) pts[i][j] = lp[j] + m->axis_x[i] * lr[3 * j];
    /* ---- static boxes (log side only), exact broad phase on the log centre */
    const double reach = m->half_axis + r + 1e-6;
    int hit = 0;
    for (int b = 0; b < m->nb; ++b) {
        const double *bc = m->s_c + 3 * b, *bh = m->s_h + 3 * b, *br = m->aligned ? 0 : m->s_r + 9 * b;
        double rel[3] = {lp[0] - bc[0], lp[1] - bc[1], lp[2] - bc[2]}, loc[3], dd = 0.0;
        for (int j = 0; j < 3; ++j) loc[j] = br ? rel[0] * br[j] + rel[1] * br[3 + j] + rel[2] * br[6 + j] : rel[j];
        for (int j = 0; j < 3; ++j) {
            double cl = loc[j] > bh[j] ? bh[j] : (loc[j] < -bh[j] ? -bh[j] : loc[j]), e = loc[j] - cl;
            dd += e * e;
        }
        double *ub = m->u_static + (size_t)3 * np * b;
        if (!(dd < reach * reach)) {
            memset(ub, 0, sizeof(double) * 3 * np);
            continue;
        }
        for (int i = 0; i < np; ++i) {
            double nrm[3], pc[3], f[3], v[3], w_r[3];
            const double pen = sphere_box(pts[i], r, bc, br, bh, nrm, pc);
            double *u = ub + 3 * i;
            if (!(pen > 0.0)) {
                u[0] = u[1] = u[2] = 0.0;
                continue;
            }
            hit = 1;
            double rel_p[3] = {pc[0] - lp[0], pc[1] - lp[1], pc[2] - lp[2]};
            cross3(lw, rel_p, w_r);
            for (int j = 0; j < 3; ++j) v[j] = lv[j] + w_r[j];
            pair_force(m, pen, nrm, v, m->s_mu[b], u, dt, 0, f);
            add_wrench(out, lp, pc, f);
            if (pen > max_pen) max_pen = pen;
            ++n_act;
        }
    }
    (void)hit;
    /* ---- grapple and jaw boxes (moving), broad phase on the grapple origin */
    int near = links != 0;
    if (near && have_gp) {
        double a[3] = {lr[0], lr[3], lr[6]}, dg[3] = {gp[0] - lp[0], gp[1] - lp[1], gp[2] - lp[2]};
        double s = dg[0] * a[0] + dg[1] * a[1] + dg[2] * a[2];
        s = s < -m->half_axis ? -m->half_axis : (s > m->half_axis ? m->half_axis : s);
        double e0 = dg[0] - s * a[0], e1 = dg[1] - s * a[1], e2 = dg[2] - s * a[2];
        near = sqrt(e0 * e0 + e1 * e1 + e2 * e2) < m->near_distance;
    }
    double *wr = out + 10;
    if (near && m->nm) {
        for (int b = 0; b < m->nm; ++b) {
            const int slot = m->m_slot[b];
            const double *L = links + 18 * slot, *rl = L, *ol = L + 9, *vl = L + 12, *wl = L + 15;
            const double *mc = m->m_c + 3 * b, *mr = m->m_r + 9 * b;
            double bc[3], br[9];
            for (int i = 0; i < 3; ++i) {
                bc[i] = ol[i] + rl[3 * i] * mc[0] + rl[3 * i + 1] * mc[1] + rl[3 * i + 2] * mc[2];
                for (int j = 0; j < 3; ++j)
                    br[3 * i + j] = rl[3 * i] * mr[j] + rl[3 * i + 1] * mr[3 + j] + rl[3 * i + 2] * mr[6 + j];
            }
            double *ub = m->u_moving + (size_t)3 * np * b;
            for (int i = 0; i < np; ++i) {
                double nrm[3], pc[3], f[3], v[3], w_r[3], wb_r[3];
                const double pen = sphere_box(pts[i], r, bc, br, m->m_h + 3 * b, nrm, pc);
                double *u = ub + 3 * i;
                if (m->m_jaw[b] >= 0 && -pen <= m->jaw_margin) out[6 + m->m_jaw[b]] = 1.0;
                if (!(pen > 0.0)) {
                    u[0] = u[1] = u[2] = 0.0;
                    continue;
                }
                double rel_p[3] = {pc[0] - lp[0], pc[1] - lp[1], pc[2] - lp[2]};
                double rel_b[3] = {pc[0] - ol[0], pc[1] - ol[1], pc[2] - ol[2]};
                cross3(lw, rel_p, w_r);
                cross3(wl, rel_b, wb_r);
                for (int j = 0; j < 3; ++j) v[j] = (lv[j] + w_r[j]) - (vl[j] + wb_r[j]);
                pair_force(m, pen, nrm, v, m->m_mu[b], u, dt, 1, f);
                add_wrench(out, lp, pc, f);
                double t[3];
                cross3(rel_b, f, t);
                for (int j = 0; j < 3; ++j) {
                    wr[6 * slot + j] -= f[j];
                    wr[6 * slot + 3 + j] -= t[j];
                }
                if (pen > max_pen) max_pen = pen;
                ++n_act;
            }
        }
    } else {
        memset(m->u_moving, 0, sizeof(double) * 3 * np * m->nm);
    }
    /* ---- jaw tine corners vs ground / bunk floor (tine side only) */
    if (links && m->nf) {
        int start = 0;
        for (int j = 0; j < m->nt; ++j) {
            const int slot = m->t_slot[j], cnt = m->t_count[j];
            const double *L = links + 18 * slot, *rk = L, *ok = L + 9, *vk = L + 12, *wk = L + 15;
            double *ut = m->u_tine + (size_t)3 * m->nf * start;
            for (int fb = 0; fb < m->nf; ++fb) {
                const int b = m->floor_idx[fb];
                const double *bc = m->s_c + 3 * b, *bh = m->s_h + 3 * b, *br = m->aligned ? 0 : m->s_r + 9 * b;
                for (int i = 0; i < cnt; ++i) {
                    const double *loc = m->t_loc + 3 * (start + i);
                    double tp[3], nrm[3], pc[3], f[3], v[3], w_r[3], t[3];
                    for (int a = 0; a < 3; ++a) tp[a] = ok[a] + rk[3 * a] * loc[0] + rk[3 * a + 1] * loc[1] + rk[3 * a + 2] * loc[2];
                    const double pen = sphere_box(tp, 0.0, bc, br, bh, nrm, pc);
                    double *u = ut + 3 * (fb * cnt + i);
                    if (!(pen > 0.0)) {
                        u[0] = u[1] = u[2] = 0.0;
                        continue;
                    }
                    double rel_b[3] = {pc[0] - ok[0], pc[1] - ok[1], pc[2] - ok[2]};
                    cross3(wk, rel_b, w_r);
                    for (int a = 0; a < 3; ++a) v[a] = vk[a] + w_r[a];
                    pair_force(m, pen, nrm, v, m->tine_mu, u, dt, 1, f);
                    cross3(rel_b, f, t);
                    for (int a = 0; a < 3; ++a) {
                        wr[6 * slot + a] += f[a];
                        wr[6 * slot + 3 + a] += t[a];
                    }
                    ++n_act;
                }
            }
            start += cnt;
        }
    }
    out[8] = max_pen;
    out[9] = (double)n_act;
}

/* Force on the side the normal points to of one active crane-obstacle pair: normal spring-damper and regularized
 * Coulomb friction (CraneObstacleContact._forces). */
static void obstacle_force(const FwdObstacle *o, double pen, const double *n, const double *v, double mu,
                           double *f) {
    const double vn = v[0] * n[0] + v[1] * n[1] + v[2] * n[2];
    double fn = o->k * pen - o->c * vn;
    if (fn < 0.0) fn = 0.0;
    double vt[3];
    for (int j = 0; j < 3; ++j) vt[j] = v[j] - vn * n[j];
    const double scale = mu * fn / sqrt(vt[0] * vt[0] + vt[1] * vt[1] + vt[2] * vt[2] + o->slip_v * o->slip_v);
    for (int j = 0; j < 3; ++j) f[j] = fn * n[j] - scale * vt[j];
}

int fwd_obstacle(const FwdObstacle *o, const double *ls, double *wrench, double *stats) {
    /* broad phase: static boxes whose reach-grown bounding box holds the reach link's origin */
    const double *org = ls + 18 * o->reach_link + 9;
    int pairs = 0;
    for (int s = 0; s < o->ns; ++s) {
        const double *lo = o->reach_lo + 3 * s, *hi = o->reach_hi + 3 * s;
        if (!(lo[0] < org[0] && org[0] < hi[0] && lo[1] < org[1] && org[1] < hi[1] && lo[2] < org[2] &&
              org[2] < hi[2]))
            continue;
        const double *sc = o->s_c + 3 * s, *sr = o->s_r + 9 * s, *sh = o->s_h + 3 * s, *se = o->s_ext + 3 * s;
        for (int b = 0; b < o->nm; ++b) {
            const int k = o->m_link[b];
            const double *L = ls + 18 * k, *rl = L, *ol = L + 9, *vl = L + 12, *wl = L + 15;
            const double *mc = o->m_c + 3 * b, *mr = o->m_r + 9 * b, *mh = o->m_h + 3 * b;
            double bc[3], br[9];
            for (int i = 0; i < 3; ++i) {
                bc[i] = ol[i] + rl[3 * i] * mc[0] + rl[3 * i + 1] * mc[1] + rl[3 * i + 2] * mc[2];
                for (int j = 0; j < 3; ++j)
                    br[3 * i + j] = rl[3 * i] * mr[j] + rl[3 * i + 1] * mr[3 + j] + rl[3 * i + 2] * mr[6 + j];
            }
            int overlap = 1; /* world bounding boxes */
            for (int i = 0; i < 3 && overlap; ++i) {
                const double be = fabs(br[3 * i]) * mh[0] + fabs(br[3 * i + 1]) * mh[1] + fabs(br[3 * i + 2]) * mh[2];
                overlap = fabs(bc[i] - sc[i]) <= be + se[i];
            }
            if (!overlap) continue;
            ++pairs;
            const double mu = o->m_mu[b] > o->s_mu[s] ? o->m_mu[b] : o->s_mu[s];
            double *w = wrench + 6 * k;
            /* the moving box's surface points inside the static box */
            for (int i = o->m_off[b]; i < o->m_off[b + 1]; ++i) {
                const double *pl = o->m_pts + 3 * i;
                double p[3], nrm[3], pc[3], v[3], w_r[3], rel[3], f[3];
                for (int a = 0; a < 3; ++a) p[a] = ol[a] + rl[3 * a] * pl[0] + rl[3 * a + 1] * pl[1] + rl[3 * a + 2] * pl[2];
                const double pen = sphere_box(p, 0.0, sc, sr, sh, nrm, pc);
                if (!(pen > 0.0)) continue;
                for (int a = 0; a < 3; ++a) rel[a] = p[a] - ol[a];
                cross3(wl, rel, w_r);
                for (int a = 0; a < 3; ++a) v[a] = vl[a] + w_r[a];
                obstacle_force(o, pen, nrm, v, mu, f);
                add_wrench(w, ol, p, f);
                stats[0] += 1.0;
                if (pen > stats[1]) stats[1] = pen;
            }
            /* the static box's edge points inside the moving box: force on the fixed point for the normal from the
             * box to the point and the point's velocity relative to the box; the box gets -F */
            for (int i = o->s_off[s]; i < o->s_off[s + 1]; ++i) {
                const double *p = o->s_pts + 3 * i;
                double nrm[3], pc[3], v[3], w_r[3], rel[3], f[3];
                const double pen = sphere_box(p, 0.0, bc, br, mh, nrm, pc);
                if (!(pen > 0.0)) continue;
                for (int a = 0; a < 3; ++a) rel[a] = p[a] - ol[a];
                cross3(wl, rel, w_r);
                for (int a = 0; a < 3; ++a) v[a] = -(vl[a] + w_r[a]);
                obstacle_force(o, pen, nrm, v, mu, f);
                for (int a = 0; a < 3; ++a) f[a] = -f[a];
                add_wrench(w, ol, p, f);
                stats[0] += 1.0;
                if (pen > stats[1]) stats[1] = pen;
            }
        }
    }
    return pairs;
}
