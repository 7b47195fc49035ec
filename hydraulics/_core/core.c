/* The hydraulic core (declarations, layouts and the list of the physics in core.h).
 *
 * Time discretization of one step: n = ceil(dt / max_substep) equal sub-steps per function.  Per sub-step the
 * spool is advanced by backward Euler (closed form), then the two chamber pressures by backward Euler on the oil
 * volume balance: the stored volume change V * int_{p0}^{p} dp' / beta(p') (hc_cavitation_excess) equals the net
 * inflow over the sub-step, solved with newton_iterations Newton iterations on the 2x2 system
 * (analytic Jacobian; the first iteration is the linearly-implicit Euler step).  Integrating the compliance
 * instead of holding beta at the end point keeps a chamber on one pressure-volume curve in both directions (to the
 * quadrature's and Newton's tolerance), so a chamber ringing through the cavitation transition (beta falling to
 * min_modulus_fraction of the oil's) loses no energy to a sub-step-dependent hysteresis.  Pressures are then
 * clipped to the cavitation floor and
 * to the relief setting (ideal port relief valves; the spilled volume is booked as throttling at the relief
 * pressure).
 *
 * Flow sharing is explicit between functions and implicit within each: the demand of every function is taken at
 * its end-of-step spool opening, the scale s = min(1, Q_max / sum demand) sets the compensated spool pressure drop
 * s^2 dp_margin of every meter-in edge for the whole step.
 *
 * Energy bookkeeping per sub-step, pressures relative to tank:
 *   E_pump     += (p_fed + dp_in - p_T) Q_in h     (+ compensator share (p_P - p_req) Q_in dt per step)
 *   E_throttle += dp_in Q_in h + (p_out - p_T) Q_out h + (p_relief - p_T) V_spill
 *   E_leak     += k_i (p_A - p_B)^2 h + k_sA (p_A - p_T)^2 h + k_sB (p_B - p_T)^2 h
 *   W_hyd      += ((p_A - p_T) a_A - (p_B - p_T) a_B) v h
 *   E_comp     += sum_k (p_k - p_T) V_k int_{p0}^{p_k} dp / beta
 */
#include "core.h"

#include <math.h>

/* ------------------------------------------------------------------ elementary laws */

double hc_orifice_flow(double cv, double opening, double dp_pa, double transition_pa) {
    return cv * opening * dp_pa / sqrt(sqrt(dp_pa * dp_pa + transition_pa * transition_pa));
}

double hc_orifice_flow_derivative(double cv, double opening, double dp_pa, double transition_pa) {
    const double r = dp_pa * dp_pa + transition_pa * transition_pa;
    return cv * opening * (0.5 * dp_pa * dp_pa + transition_pa * transition_pa) / (r * sqrt(sqrt(r)));
}

double hc_smooth_min(double a, double b, double eps) {
    const double d = a - b;
    return 0.5 * (a + b - sqrt(d * d + eps * eps));
}

double hc_valve_opening(double spool_position, double deadband) {
    double xv = spool_position;
    if (xv > 1.0) xv = 1.0;
    else if (xv < -1.0) xv = -1.0;
    const double ax = fabs(xv) - deadband;
    if (ax <= 0.0) return 0.0;
    return copysign(ax / (1.0 - deadband), xv);
}

void hc_spool_step(double *x, double *xdot, double command, double h, double omega, double zeta) {
    const double w2 = omega * omega;
    *xdot = (*xdot + h * w2 * (command - *x)) / (1.0 + 2.0 * zeta * omega * h + h * h * w2);
    *x = *x + h * *xdot;
}

double hc_cavitation_factor(double p_pa, double floor_pa, double transition_pa, double phi_min, double *dphi_dp) {
    const double span = transition_pa - floor_pa, u = (p_pa - floor_pa) / span;
    if (u >= 1.0) {
        *dphi_dp = 0.0;
        return 1.0;
    }
    if (u <= 0.0) {
        *dphi_dp = 0.0;
        return phi_min;
    }
    const double k = 1.0 - phi_min;
    *dphi_dp = k * 6.0 * u * (1.0 - u) / span;
    return phi_min + k * u * u * (3.0 - 2.0 * u);
}

double hc_bulk_modulus(double phi, double dphi_dp, double body_volume_m3, double hose_volume_m3, double oil_pa,
                       double wall_pa, double hose_pa, double *dbeta_dp) {
    const double vol = body_volume_m3 + hose_volume_m3;
    const double beta =
        1.0 / (1.0 / (oil_pa * phi) + body_volume_m3 / (vol * wall_pa) + hose_volume_m3 / (vol * hose_pa));
    *dbeta_dp = beta * beta * dphi_dp / (oil_pa * phi * phi);
    return beta;
}

double hc_cavitation_excess(double p0_pa, double p_pa, double floor_pa, double transition_pa, double phi_min) {
    /* 1/phi - 1 is (1/m - 1) below the floor, 0 above the transition and smooth (C1 at both ends) between: there
     * 3-point Gauss-Legendre on panels of at most 1/64 of the transition span (exact to degree 5 per panel) */
    static const double gx[3] = {-0.7745966692414834, 0.0, 0.7745966692414834};
    static const double gw[3] = {0.5555555555555556, 0.8888888888888888, 0.5555555555555556};
    const double sign = p_pa >= p0_pa ? 1.0 : -1.0, lo = fmin(p0_pa, p_pa), hi = fmax(p0_pa, p_pa);
    const double span = transition_pa - floor_pa, k = 1.0 - phi_min;
    double sum = 0.0;
    if (lo < floor_pa) sum += (fmin(hi, floor_pa) - lo) * (1.0 / phi_min - 1.0);
    const double a = fmax(lo, floor_pa), b = fmin(hi, transition_pa);
    if (b > a && k > 0.0) {
        int n = (int)ceil(64.0 * (b - a) / span);
        if (n < 1) n = 1;
        const double w = (b - a) / n;
        for (int i = 0; i < n; ++i) {
            const double mid = a + (i + 0.5) * w;
            for (int j = 0; j < 3; ++j) {
                const double u = (mid + 0.5 * w * gx[j] - floor_pa) / span;
                sum += 0.5 * w * gw[j] * (1.0 / (phi_min + k * u * u * (3.0 - 2.0 * u)) - 1.0);
            }
        }
    }
    return sign * sum;
}

double hc_stribeck_friction(double velocity, double coulomb, double stat, double stribeck_velocity,
                            double tanh_velocity, double viscous) {
    const double r = velocity / stribeck_velocity;
    return (coulomb + (stat - coulomb) * exp(-r * r)) * tanh(velocity / tanh_velocity) + viscous * velocity;
}

double hc_end_stop_force(double position, double velocity, double lower, double upper, double stiffness,
                         double damping, double cushion_length) {
    if (position > upper) {
        const double d = position - upper;
        const double f = -(stiffness * d + damping * velocity * fmin(d / cushion_length, 1.0));
        return fmin(f, 0.0);
    }
    if (position < lower) {
        const double d = lower - position;
        const double f = stiffness * d - damping * velocity * fmin(d / cushion_length, 1.0);
        return fmax(f, 0.0);
    }
    return 0.0;
}

double hc_stribeck_friction_slope(double velocity, double coulomb, double stat, double stribeck_velocity,
                                  double tanh_velocity, double viscous) {
    const double r = velocity / stribeck_velocity, e = exp(-r * r), th = tanh(velocity / tanh_velocity);
    const double g = coulomb + (stat - coulomb) * e, dg = -(stat - coulomb) * e * 2.0 * r / stribeck_velocity;
    return dg * th + g * (1.0 - th * th) / tanh_velocity + viscous;
}

void hc_end_stop_slopes(double position, double velocity, double lower, double upper, double stiffness,
                        double damping, double cushion_length, double *dposition, double *dvelocity) {
    *dposition = *dvelocity = 0.0;
    if (hc_end_stop_force(position, velocity, lower, upper, stiffness, damping, cushion_length) == 0.0) return;
    /* engaged (not clipped): f = -/+ stiffness d - damping v min(d / cushion, 1), d = penetration */
    const double d = position > upper ? position - upper : lower - position, sd = position > upper ? 1.0 : -1.0;
    const double w = fmin(d / cushion_length, 1.0), dw = d < cushion_length ? sd / cushion_length : 0.0;
    *dposition = -stiffness - damping * velocity * dw;
    *dvelocity = -damping * w;
}

/* ------------------------------------------------------------------ one function */

/* supply seen by every function */
typedef struct {
    double pt, prel, dpm;
} Supply;

/* Valve flows for an opening x at chamber pressures pa, pb with compensated spool drop dp_c: flows into A and B,
 * their derivatives w.r.t. the own chamber pressure, and the edge data of the bookkeeping (meter-in flow and
 * drop, fed pressure, meter-out flow, drained pressure). */
typedef struct {
    double qva, dqva, qvb, dqvb, qin, dpin, pfed, qout, pout;
} ValveFlows;

static void valve(const HcFunction *f, const Supply *sp, double x, double pa, double pb, double dp_c,
                  ValveFlows *v) {
    const double tr = f->laminar_transition_pa;
    if (x == 0.0) {
        v->qva = v->dqva = v->qvb = v->dqvb = v->qin = v->dpin = v->qout = 0.0;
        v->pfed = v->pout = sp->pt;
        return;
    }
    const double ax = fabs(x), p_fed = x > 0.0 ? pa : pb, p_drained = x > 0.0 ? pb : pa;
    /* meter-in P -> fed chamber: compensated drop, smoothly capped by the relief; load-check valve (no back flow) */
    const double b = sp->prel - p_fed, d = dp_c - b, sq = sqrt(d * d + tr * tr);
    const double dpin = 0.5 * (dp_c + b - sq);
    double qin = 0.0, dqin = 0.0;
    if (dpin > 0.0) {
        qin = hc_orifice_flow(f->meter_in_coefficient, ax, dpin, tr);
        dqin = -hc_orifice_flow_derivative(f->meter_in_coefficient, ax, dpin, tr) * 0.5 * (1.0 + d / sq);
    }
    /* meter-out drained chamber -> T */
    const double qout = hc_orifice_flow(f->meter_out_coefficient, ax, p_drained - sp->pt, tr);
    const double dqout = hc_orifice_flow_derivative(f->meter_out_coefficient, ax, p_drained - sp->pt, tr);
    if (x > 0.0) {
        v->qva = qin; v->dqva = dqin; v->qvb = -qout; v->dqvb = -dqout;
    } else {
        v->qva = -qout; v->dqva = -dqout; v->qvb = qin; v->dqvb = dqin;
    }
    v->qin = qin; v->dpin = dpin; v->pfed = p_fed; v->qout = qout; v->pout = p_drained;
}

/* effective bulk modulus of one chamber at pressure p and its derivative */
static double chamber_beta(const HcFunction *f, double p, double body, double hose, double *dbeta) {
    double dphi;
    const double phi = hc_cavitation_factor(p, f->cavitation_floor_pa, f->cavitation_transition_pa,
                                            f->min_modulus_fraction, &dphi);
    return hc_bulk_modulus(phi, dphi, body, hose, f->oil_bulk_modulus_pa, f->wall_bulk_modulus_pa,
                           f->hose_bulk_modulus_pa, dbeta);
}

/* oil volume stored per chamber volume between pressures p0 and p, int_{p0}^{p} dp' / beta(p') (d/dp = 1 / beta(p),
 * the chamber_beta law; exact in the linear range above the cavitation transition) */
static double chamber_strain(const HcFunction *f, double p0, double p, double body, double hose) {
    if (p == p0) return 0.0; /* the first Newton iterate of a sub-step */
    const double vol = body + hose, e = f->oil_bulk_modulus_pa;
    const double c = 1.0 / e + body / (vol * f->wall_bulk_modulus_pa) + hose / (vol * f->hose_bulk_modulus_pa);
    double strain = c * (p - p0);
    if (p < f->cavitation_transition_pa || p0 < f->cavitation_transition_pa)
        strain += hc_cavitation_excess(p0, p, f->cavitation_floor_pa, f->cavitation_transition_pa,
                                       f->min_modulus_fraction) / e;
    return strain;
}

/* the pressure p at which chamber_strain(p0, p) = strain (Newton from the tangent step at p0) */
static double chamber_pressure(const HcFunction *f, double p0, double strain, double body, double hose) {
    double d, p = p0 + chamber_beta(f, p0, body, hose, &d) * strain;
    for (int it = 0; it < 8; ++it) {
        const double step = (chamber_strain(f, p0, p, body, hose) - strain) * chamber_beta(f, p, body, hose, &d);
        p -= step;
        if (fabs(step) <= 1e-12 * fabs(p) + 1e-9) break;
    }
    return p;
}

static int substeps(const HcFunction *f, double dt, double *h) {
    int n = (int)ceil(dt / f->max_substep_s - 1e-9);
    if (n < 1) n = 1;
    *h = dt / n;
    return n;
}

/* meter-in flow the function would take unsaturated at its end-of-step opening */
static double flow_demand(const HcFunction *f, const Supply *sp, const double *st, double u, double dt) {
    double h, xv = st[HC_STATE_spool_position], xvd = st[HC_STATE_spool_velocity_1_s];
    const int n = substeps(f, dt, &h);
    for (int i = 0; i < n; ++i) hc_spool_step(&xv, &xvd, u, h, f->spool_omega_rad_s, f->spool_damping);
    const double x = hc_valve_opening(xv, f->deadband);
    return hc_orifice_flow(f->meter_in_coefficient, fabs(x), sp->dpm, f->laminar_transition_pa);
}

/* Integrate one function over dt at flow scale s (chamber coordinate s0 + v t); writes the new state to `next`
 * and the outputs (except force, friction, end stop and the pump share) to `o`. */
static void integrate(const HcFunction *f, const Supply *sp, const double *st, double u, double s0, double v,
                      double dt, double scale, double *next, double *o) {
    double h;
    const int n = substeps(f, dt, &h), newton = (int)f->newton_iterations;
    const double dp_c = scale * scale * sp->dpm, pt = sp->pt, prel = sp->prel;
    const double kint = f->internal_leakage_m3_s_pa, ksa = f->spool_leakage_a_m3_s_pa, ksb = f->spool_leakage_b_m3_s_pa;
    const double aa = f->area_a, ab = f->area_b, pfl = f->cavitation_floor_pa;
    double pa = st[HC_STATE_pressure_a_pa], pb = st[HC_STATE_pressure_b_pa];
    double xv = st[HC_STATE_spool_position], xvd = st[HC_STATE_spool_velocity_1_s];
    double vol_a = 0.0, vol_b = 0.0, vol_p = 0.0, e_pump = 0.0, e_thr = 0.0, e_leak = 0.0, w_hyd = 0.0, e_comp = 0.0;
    double req = pt + sp->dpm, x = 0.0;
    ValveFlows vf;
    for (int i = 0; i < n; ++i) {
        hc_spool_step(&xv, &xvd, u, h, f->spool_omega_rad_s, f->spool_damping);
        x = hc_valve_opening(xv, f->deadband);
        const double s = s0 + v * (i + 1) * h;
        double body_a = f->body_volume_a0_m3 + f->body_volume_a_slope * s;
        double body_b = f->body_volume_b0_m3 + f->body_volume_b_slope * s;
        if (body_a < 0.0) body_a = 0.0;
        if (body_b < 0.0) body_b = 0.0;
        const double va = f->hose_volume_a_m3 + body_a, vb = f->hose_volume_b_m3 + body_b;
        const double pa0 = pa, pb0 = pb;
        double ba, bb, dba, dbb;
        for (int it = 0; it < newton; ++it) {
            valve(f, sp, x, pa, pb, dp_c, &vf);
            const double qint = kint * (pa - pb);
            const double net_a = vf.qva - aa * v - qint - ksa * (pa - pt);
            const double net_b = vf.qvb + ab * v + qint - ksb * (pb - pt);
            /* volume balance per chamber volume: strain(p0, p) - h net / V = 0, d strain / dp = 1 / beta(p) */
            ba = chamber_beta(f, pa, body_a, f->hose_volume_a_m3, &dba);
            bb = chamber_beta(f, pb, body_b, f->hose_volume_b_m3, &dbb);
            const double ga = chamber_strain(f, pa0, pa, body_a, f->hose_volume_a_m3) - h * net_a / va;
            const double gb = chamber_strain(f, pb0, pb, body_b, f->hose_volume_b_m3) - h * net_b / vb;
            const double j11 = 1.0 / ba - h * (vf.dqva - kint - ksa) / va;
            const double j12 = -h * kint / va, j21 = -h * kint / vb;
            const double j22 = 1.0 / bb - h * (vf.dqvb - kint - ksb) / vb;
            const double det = j11 * j22 - j12 * j21;
            const double pa_new = pa - (j22 * ga - j12 * gb) / det;
            pb = pb - (j11 * gb - j21 * ga) / det;
            pa = pa_new;
        }
        /* cavitation floor, then ideal port relief (spill the excess volume to tank at the relief pressure) */
        if (pa < pfl) pa = pfl;
        if (pb < pfl) pb = pfl;
        double spill_a = 0.0, spill_b = 0.0;
        if (pa > prel) {
            spill_a = chamber_strain(f, prel, pa, body_a, f->hose_volume_a_m3) * va;
            pa = prel;
        }
        if (pb > prel) {
            spill_b = chamber_strain(f, prel, pb, body_b, f->hose_volume_b_m3) * vb;
            pb = prel;
        }
        /* bookkeeping at the accepted pressures */
        valve(f, sp, x, pa, pb, dp_c, &vf);
        const double qint = kint * (pa - pb);
        vol_a += vf.qva * h - spill_a;
        vol_b += vf.qvb * h - spill_b;
        e_thr += (prel - pt) * (spill_a + spill_b);
        vol_p += vf.qin * h;
        req = x != 0.0 ? vf.pfed + vf.dpin : pt + sp->dpm;
        e_pump += (vf.pfed + vf.dpin - pt) * vf.qin * h;
        e_thr += (vf.dpin * vf.qin + (vf.pout - pt) * vf.qout) * h;
        e_leak += (qint * (pa - pb) + ksa * (pa - pt) * (pa - pt) + ksb * (pb - pt) * (pb - pt)) * h;
        w_hyd += ((pa - pt) * aa - (pb - pt) * ab) * v * h;
        e_comp += (pa - pt) * va * chamber_strain(f, pa0, pa, body_a, f->hose_volume_a_m3) +
                  (pb - pt) * vb * chamber_strain(f, pb0, pb, body_b, f->hose_volume_b_m3);
    }
    next[HC_STATE_pressure_a_pa] = pa;
    next[HC_STATE_pressure_b_pa] = pb;
    next[HC_STATE_spool_position] = xv;
    next[HC_STATE_spool_velocity_1_s] = xvd;
    next[HC_STATE_time_s] = st[HC_STATE_time_s] + dt;
    o[HC_OUT_pressure_a_pa] = pa;
    o[HC_OUT_pressure_b_pa] = pb;
    o[HC_OUT_flow_a_m3_s] = vol_a / dt;
    o[HC_OUT_flow_b_m3_s] = vol_b / dt;
    o[HC_OUT_meter_in_flow_m3_s] = vol_p / dt;
    o[HC_OUT_required_supply_pa] = req;
    o[HC_OUT_spool_position] = xv;
    o[HC_OUT_valve_opening] = x;
    o[HC_OUT_pump_energy_j] = e_pump;
    o[HC_OUT_throttling_loss_j] = e_thr;
    o[HC_OUT_leakage_loss_j] = e_leak;
    o[HC_OUT_hydraulic_work_j] = w_hyd;
    o[HC_OUT_compression_energy_j] = e_comp;
}

static void chamber_volumes(const HcFunction *f, double s, double *body_a, double *body_b) {
    *body_a = fmax(f->body_volume_a0_m3 + f->body_volume_a_slope * s, 0.0);
    *body_b = fmax(f->body_volume_b0_m3 + f->body_volume_b_slope * s, 0.0);
}

/* Compress the chambers of state st by an actuator displacement ds the last step did not predict (mass
 * conservation: dV_A = +a_A ds, dV_B = -a_B ds at the actual volumes, through chamber_strain), within the
 * cavitation floor and relief. */
static void correct_displacement(const HcFunction *f, const Supply *sp, double *st, double ds) {
    if (ds == 0.0) return;
    const double s = st[HC_STATE_predicted_position] + ds;
    double body_a, body_b;
    chamber_volumes(f, s, &body_a, &body_b);
    const double va = f->hose_volume_a_m3 + body_a, vb = f->hose_volume_b_m3 + body_b;
    const double pa = chamber_pressure(f, st[HC_STATE_pressure_a_pa], -f->area_a * ds / va, body_a,
                                       f->hose_volume_a_m3);
    const double pb = chamber_pressure(f, st[HC_STATE_pressure_b_pa], f->area_b * ds / vb, body_b,
                                       f->hose_volume_b_m3);
    st[HC_STATE_pressure_a_pa] = fmin(fmax(pa, f->cavitation_floor_pa), sp->prel);
    st[HC_STATE_pressure_b_pa] = fmin(fmax(pb, f->cavitation_floor_pa), sp->prel);
}

/* oil-column stiffness beta_A a_A^2 / V_A + beta_B a_B^2 / V_B at state st and actuator coordinate s (N/m |
 * N m/rad of the actuator coordinate) */
static double oil_stiffness(const HcFunction *f, const double *st, double s) {
    double body_a, body_b, d;
    chamber_volumes(f, s, &body_a, &body_b);
    const double va = f->hose_volume_a_m3 + body_a, vb = f->hose_volume_b_m3 + body_b;
    const double ba = chamber_beta(f, st[HC_STATE_pressure_a_pa], body_a, f->hose_volume_a_m3, &d);
    const double bb = chamber_beta(f, st[HC_STATE_pressure_b_pa], body_b, f->hose_volume_b_m3, &d);
    return ba * f->area_a * f->area_a / va + bb * f->area_b * f->area_b / vb;
}

/* force (or joint torque) from the end-of-step pressures, with seal friction and the end stop at the joint
 * position predicted for the end of the step; the slopes of friction + end stop at that point let a coupling
 * treat them implicitly (their value stays the explicit part) */
static void output_force(const HcFunction *f, double pa, double pb, double position, double velocity, double dt,
                         double *o) {
    double fp;
    if (f->rotary != 0.0) {
        const double n = f->gear_ratio, dp = pa - pb;
        fp = n * (f->area_a * dp - f->motor_loss_fraction * f->area_a * fabs(dp) *
                                      tanh(n * velocity / f->motor_loss_tanh_speed_rad_s));
    } else {
        fp = pa * f->area_a - pb * f->area_b;
    }
    const double fric = hc_stribeck_friction(velocity, f->friction_coulomb, f->friction_static,
                                             f->friction_stribeck_velocity, f->friction_tanh_velocity,
                                             f->friction_viscous);
    const double stop = hc_end_stop_force(position + velocity * dt, velocity, f->stop_lower, f->stop_upper,
                                          f->stop_stiffness, f->stop_damping, f->stop_cushion_length);
    double stop_dpos, stop_dvel;
    hc_end_stop_slopes(position + velocity * dt, velocity, f->stop_lower, f->stop_upper, f->stop_stiffness,
                       f->stop_damping, f->stop_cushion_length, &stop_dpos, &stop_dvel);
    o[HC_OUT_force] = fp - fric + stop;
    o[HC_OUT_friction] = fric;
    o[HC_OUT_end_stop] = stop;
    o[HC_OUT_force_position_slope] = stop_dpos;
    o[HC_OUT_force_velocity_slope] = stop_dvel - hc_stribeck_friction_slope(velocity, f->friction_coulomb,
                                                                            f->friction_static,
                                                                            f->friction_stribeck_velocity,
                                                                            f->friction_tanh_velocity,
                                                                            f->friction_viscous);
}

/* ------------------------------------------------------------------ the circuit */

int hc_circuit_step(const HcCircuit *c, double *const *state, const double *u, const double *position,
                    const double *velocity, double dt, double *out) {
    const int nf = c->n;
    if (nf < 1 || nf > HC_MAX_FUNCTIONS) return HC_ERR_SIZE;
    if (!(isfinite(dt) && dt > 0.0)) return HC_ERR_INPUT;
    for (int k = 0; k < nf; ++k)
        if (!(isfinite(u[k]) && isfinite(position[k]) && isfinite(velocity[k]))) return HC_ERR_INPUT;
    const Supply sp = {c->tank_pressure_pa, c->relief_pressure_pa, c->margin_pressure_pa};
    double *tot = out + nf * HC_NOUT;
    /* flow sharing: one scale for all functions from the end-of-step demands */
    double total = 0.0;
    for (int k = 0; k < nf; ++k) {
        const double dk = flow_demand(c->functions + k, &sp, state[k], u[k], dt);
        out[k * HC_NOUT + HC_OUT_flow_demand_m3_s] = dk;
        total += dk;
    }
    const double scale = total <= c->max_flow_m3_s ? 1.0 : c->max_flow_m3_s / total;
    double next[HC_MAX_FUNCTIONS][HC_NSTATE];
    int finite = 1;
    double p_pump = sp.pt + sp.dpm; /* standby */
    for (int k = 0; k < nf; ++k) {
        const HcFunction *f = c->functions + k;
        double *o = out + k * HC_NOUT, start[HC_NSTATE];
        const double r = f->gear_ratio, s0 = r * position[k];
        for (int j = 0; j < HC_NSTATE; ++j) start[j] = state[k][j];
        if (isfinite(start[HC_STATE_predicted_position]))
            correct_displacement(f, &sp, start, s0 - start[HC_STATE_predicted_position]);
        integrate(f, &sp, start, u[k], s0, r * velocity[k], dt, scale, next[k], o);
        next[k][HC_STATE_predicted_position] = s0 + r * velocity[k] * dt;
        output_force(f, next[k][HC_STATE_pressure_a_pa], next[k][HC_STATE_pressure_b_pa], position[k], velocity[k],
                     dt, o);
        o[HC_OUT_force_position_slope] -= r * r * oil_stiffness(f, next[k], next[k][HC_STATE_predicted_position]);
        for (int j = 0; j < HC_NSTATE; ++j) finite &= isfinite(next[k][j]) != 0;
        finite &= isfinite(o[HC_OUT_force]) != 0;
        p_pump = fmax(p_pump, o[HC_OUT_required_supply_pa]);
    }
    if (!finite) return HC_ERR_NONFINITE;
    /* pump pressure follows the highest requirement; functions fed below it throttle the difference in their
     * compensators (booked as their throttling and their share of the pump energy) */
    p_pump = fmin(p_pump, sp.prel);
    double q_pump = 0.0, e_pump = 0.0;
    for (int k = 0; k < nf; ++k) {
        double *o = out + k * HC_NOUT;
        const double q_in = o[HC_OUT_meter_in_flow_m3_s];
        if (q_in > 0.0 && p_pump > o[HC_OUT_required_supply_pa]) {
            const double extra = (p_pump - o[HC_OUT_required_supply_pa]) * q_in * dt;
            o[HC_OUT_throttling_loss_j] += extra;
            o[HC_OUT_pump_energy_j] += extra;
        }
        q_pump += q_in;
        e_pump += o[HC_OUT_pump_energy_j];
        for (int j = 0; j < HC_NSTATE; ++j) state[k][j] = next[k][j];
    }
    tot[HC_TOTAL_flow_scale] = scale;
    tot[HC_TOTAL_pump_pressure_pa] = p_pump;
    tot[HC_TOTAL_pump_flow_m3_s] = q_pump;
    tot[HC_TOTAL_pump_energy_j] = e_pump;
    tot[HC_TOTAL_pump_power_w] = e_pump / dt;
    return HC_OK;
}

/* ------------------------------------------------------------------ layout for the bindings */

#define HC_NAME(name) " " #name

const char *hc_layout(void) {
    return "function:" HC_FUNCTION_FIELDS(HC_NAME) ";output:" HC_OUTPUT_FIELDS(HC_NAME)
           ";total:" HC_TOTAL_FIELDS(HC_NAME) ";state:" HC_STATE_FIELDS(HC_NAME);
}

int hc_sizeof_circuit(void) { return (int)sizeof(HcCircuit); }
