/*
 * Shared pieces of the vendor-style test FMUs (stand-ins for third-party hydraulic models, not part of the
 * product): instance states, the regularised orifice law and the linearly implicit chamber update.
 * Every model keeps its FMU variables in r[] (value references from the generated vendor_vars.h, values in the
 * FMU's own units) and its physics state in SI.
 */
#ifndef VENDOR_COMMON_H
#define VENDOR_COMMON_H
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "vendor_vars.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

enum { ST_INSTANTIATED, ST_INIT, ST_STEP, ST_ERROR, ST_TERMINATED };

#define BAR 1.0e5
#define L_MIN (1.0e-3 / 60.0)

/* Orifice law with a laminar region: q(dp) = dp / (dp^2 + dp_l^2)^(1/4), -> sign(dp)*sqrt(|dp|) for |dp| >> dp_l */
static double orifice(double dp, double dp_l) { return dp / pow(dp * dp + dp_l * dp_l, 0.25); }

/* dq/d(dp) of orifice() */
static double orifice_slope(double dp, double dp_l) {
    double s = dp * dp + dp_l * dp_l;
    return (0.5 * dp * dp + dp_l * dp_l) / pow(s, 1.25);
}

/* One linearly implicit Euler step of dp/dt = f(p) with slope df/dp <= 0 (stable for any step). */
static double implicit_step(double p, double f, double dfdp, double h) { return p + h * f / (1.0 - h * dfdp); }

static double clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* A parameter may be set before initialisation only; inputs at any time. */
static int is_input(unsigned vr) { return vr < NV && CAUSALITY[vr] == 0; }
static int is_parameter(unsigned vr) { return vr < NV && CAUSALITY[vr] == 2; }
#endif
