/* The hydraulic core: valve-controlled cylinders and motors on one load-sensing pump (C99, SI units, absolute
 * pressures).  Every user of the hydraulic model calls this code: the Python actuators and circuit of the
 * hydraulics package (ctypes, hydraulics/_core/binding.py), the compiled Exudyn hot path
 * (fidelity/exudyn/_compiled/hydraulics.c) and the reference FMU (hydraulics/fmus/hydraulic_cylinder).
 *
 * Physics (equations in docs/hydraulics.md):
 *   valve     4/3 closed-centre LS valve, second-order spool (backward Euler), deadband, compensated meter-in
 *             orifice q(dp) = dp / (dp^2 + dp_tr^2)^(1/4) capped by the relief, load-check valve, meter-out
 *             orifice, spool leakage to tank (none on a side with a load-holding valve)
 *   chambers  effective bulk modulus of oil, wall and hose with air release phi(p), cavitation floor, ideal port
 *             relief valves; pressures by backward Euler with Newton on the 2x2 system per sub-step
 *   pump      load-sensing pump shared by all functions: flow demand, flow-sharing scale
 *             s = min(1, Q_max / sum demand), pump pressure max_i(p_fed,i + dp_in,i) within [standby, relief],
 *             compensator throttling of every function fed below the pump pressure
 *   output    cylinder force p_A A_A - p_B A_B, motor torque N (D dp - (1 - eta_m) D |dp| tanh(w_m / w_t)),
 *             Stribeck seal friction, cushioned end stops
 *
 * Layouts are X-macros (one list each) so that the bindings read the field names from the library
 * (hc_layout) instead of repeating them.
 */
#ifndef HYDRAULICS_CORE_H
#define HYDRAULICS_CORE_H

/* Per-function parameters (all double; a row of the circuit's parameter table).  Cylinders: coordinate =
 * stroke s (m), area_* in m^2.  Motors: coordinate = motor angle (rad) = gear_ratio x joint angle, area_* =
 * displacement in m^3/rad, constant chamber volumes.  Forces, friction and end stops are at the joint (N or N m). */
#define HC_FUNCTION_FIELDS(X)                                                                                   \
    X(rotary)                 /* 1 = motor torque law, 0 = cylinder force law */                             \
    X(area_a)                 /* m^2 | m^3/rad: flow per unit actuator speed, chamber A */                    \
    X(area_b)                 /* m^2 | m^3/rad, chamber B */                                                    \
    X(hose_volume_a_m3)                                                                                         \
    X(hose_volume_b_m3)                                                                                         \
    X(body_volume_a0_m3)      /* chamber-body volume V_bodyA = a0 + slope s (>= 0) */                           \
    X(body_volume_a_slope)    /* m^3 per unit coordinate */                                                     \
    X(body_volume_b0_m3)                                                                                        \
    X(body_volume_b_slope)                                                                                      \
    X(gear_ratio)             /* actuator coordinate per joint coordinate (1 for cylinders) */                 \
    X(oil_bulk_modulus_pa)                                                                                      \
    X(wall_bulk_modulus_pa)                                                                                     \
    X(hose_bulk_modulus_pa)                                                                                     \
    X(cavitation_floor_pa)                                                                                      \
    X(cavitation_transition_pa)                                                                                 \
    X(min_modulus_fraction)                                                                                     \
    X(meter_in_coefficient)   /* C_in, m^3/(s sqrt(Pa)) */                                                      \
    X(meter_out_coefficient)  /* C_out, m^3/(s sqrt(Pa)) */                                                     \
    X(laminar_transition_pa)                                                                                    \
    X(deadband)               /* spool overlap, fraction of the spool travel */                                 \
    X(spool_omega_rad_s)      /* 2 pi f_bandwidth */                                                            \
    X(spool_damping)                                                                                            \
    X(spool_leakage_a_m3_s_pa)                                                                                  \
    X(spool_leakage_b_m3_s_pa)                                                                                  \
    X(internal_leakage_m3_s_pa)                                                                                 \
    X(motor_loss_fraction)    /* 1 - mechanical efficiency (motors) */                                          \
    X(motor_loss_tanh_speed_rad_s)                                                                              \
    X(friction_coulomb)       /* N | N m */                                                                     \
    X(friction_static)                                                                                          \
    X(friction_stribeck_velocity)                                                                               \
    X(friction_tanh_velocity)                                                                                   \
    X(friction_viscous)                                                                                         \
    X(stop_lower)             /* joint coordinate of the lower end stop (may be -inf) */                       \
    X(stop_upper)                                                                                               \
    X(stop_stiffness)                                                                                           \
    X(stop_damping)                                                                                             \
    X(stop_cushion_length)                                                                                      \
    X(max_substep_s)                                                                                            \
    X(newton_iterations)

/* Per-function results of one step (a row of the output table).  Flows are step means, pressures end of step,
 * energies integrated over the step (J). */
#define HC_OUTPUT_FIELDS(X)                                                                                     \
    X(force)                  /* N along +stroke | N m about the joint axis */                                  \
    X(pressure_a_pa)                                                                                            \
    X(pressure_b_pa)                                                                                            \
    X(flow_a_m3_s)            /* valve flow into chamber A, minus the relief spill */                           \
    X(flow_b_m3_s)                                                                                              \
    X(meter_in_flow_m3_s)     /* flow drawn from the pump */                                                    \
    X(flow_demand_m3_s)       /* unsaturated meter-in flow at the end-of-step opening */                        \
    X(required_supply_pa)     /* p_fed + dp_in: the pump pressure this function needs */                        \
    X(friction)                                                                                                 \
    X(end_stop)                                                                                                 \
    X(force_position_slope)   /* dF/d position at the end-of-step prediction: oil columns + end stop,          \
                                 N/m | N m/rad (the coupling's implicit part, see hc_circuit_step) */           \
    X(force_velocity_slope)   /* dF/d velocity of end stop - friction, N s/m | N m s/rad */                     \
    X(spool_position)                                                                                           \
    X(valve_opening)                                                                                            \
    X(pump_energy_j)          /* this function's share of the pump energy */                                    \
    X(throttling_loss_j)      /* metering edges, compensator, relief spill */                                   \
    X(leakage_loss_j)                                                                                           \
    X(hydraulic_work_j)                                                                                         \
    X(compression_energy_j)

/* Circuit totals of one step. */
#define HC_TOTAL_FIELDS(X)                                                                                      \
    X(flow_scale)             /* flow-sharing factor s in (0, 1] */                                             \
    X(pump_pressure_pa)                                                                                         \
    X(pump_flow_m3_s)                                                                                           \
    X(pump_energy_j)                                                                                            \
    X(pump_power_w)

/* Per-function state (a block of HC_NSTATE doubles). */
#define HC_STATE_FIELDS(X)                                                                                      \
    X(pressure_a_pa)                                                                                            \
    X(pressure_b_pa)                                                                                            \
    X(spool_position)                                                                                           \
    X(spool_velocity_1_s)                                                                                       \
    X(time_s)                                                                                                   \
    X(predicted_position)     /* actuator coordinate the last step assumed at its end (NaN: none) */

#define HC_DECLARE_FIELD(name) double name;
#define HC_ENUM_OUT(name) HC_OUT_##name,
#define HC_ENUM_TOTAL(name) HC_TOTAL_##name,
#define HC_ENUM_STATE(name) HC_STATE_##name,

typedef struct {
    HC_FUNCTION_FIELDS(HC_DECLARE_FIELD)
} HcFunction;

enum { HC_OUTPUT_FIELDS(HC_ENUM_OUT) HC_NOUT };
enum { HC_TOTAL_FIELDS(HC_ENUM_TOTAL) HC_NTOTAL };
enum { HC_STATE_FIELDS(HC_ENUM_STATE) HC_NSTATE };

/* n functions on one pump. */
typedef struct {
    int n;
    double tank_pressure_pa;
    double relief_pressure_pa;
    double margin_pressure_pa;  /* LS margin; standby pressure = tank + margin */
    double max_flow_m3_s;       /* pump Q_max */
    const HcFunction *functions; /* (n) */
} HcCircuit;

/* most functions one circuit step handles */
#define HC_MAX_FUNCTIONS 64

/* hc_circuit_step return codes */
#define HC_OK 0
#define HC_ERR_SIZE (-1)      /* n outside 1..HC_MAX_FUNCTIONS */
#define HC_ERR_INPUT (-2)     /* dt not finite and > 0, or a non-finite command, position or velocity */
#define HC_ERR_NONFINITE (-3) /* the step produced a non-finite state: nothing was written */

/* One co-simulation step of length dt (s): valve commands u (n, in [-1, 1]), joint positions and velocities
 * (n; m | rad; the velocity is held over the step, the position moving as s0 + v t).  state: n pointers to
 * HC_NSTATE doubles, advanced in place.  out: n x HC_NOUT outputs, then HC_NTOTAL circuit totals.
 * Mass-conserving coupling: where the state holds the position the previous step predicted for its end, the
 * chambers are first compressed by the difference to the actual start position (oil volume -/+ A ds through the
 * chambers' pressure-volume law, the integral of dp / beta), so a
 * host that moves the actuator differently from the prediction (an implicit solver applying
 * force_position_slope) keeps the oil volumes consistent with the motion. */
int hc_circuit_step(const HcCircuit *c, double *const *state, const double *u, const double *position,
                    const double *velocity, double dt, double *out);

/* The elementary laws the step is made of (exported for the Python formulas in hydraulics/components.py). */
double hc_orifice_flow(double cv, double opening, double dp_pa, double transition_pa);
double hc_orifice_flow_derivative(double cv, double opening, double dp_pa, double transition_pa);
double hc_smooth_min(double a, double b, double eps);
double hc_valve_opening(double spool_position, double deadband);
void hc_spool_step(double *x, double *xdot, double command, double h, double omega, double zeta);
double hc_cavitation_factor(double p_pa, double floor_pa, double transition_pa, double phi_min, double *dphi_dp);
double hc_bulk_modulus(double phi, double dphi_dp, double body_volume_m3, double hose_volume_m3,
                       double oil_pa, double wall_pa, double hose_pa, double *dbeta_dp);
/* int_{p0}^{p} (1 / phi(p') - 1) dp' (Pa) of hc_cavitation_factor: the oil's extra compliance (times 1 / oil
 * modulus) of the air release between two pressures; by 3-point Gauss-Legendre on panels of 1/64 of the transition
 * span (relative error below 1e-8) */
double hc_cavitation_excess(double p0_pa, double p_pa, double floor_pa, double transition_pa, double phi_min);
double hc_stribeck_friction(double velocity, double coulomb, double stat, double stribeck_velocity,
                            double tanh_velocity, double viscous);
double hc_end_stop_force(double position, double velocity, double lower, double upper, double stiffness,
                         double damping, double cushion_length);
/* d friction / d velocity of hc_stribeck_friction */
double hc_stribeck_friction_slope(double velocity, double coulomb, double stat, double stribeck_velocity,
                                  double tanh_velocity, double viscous);
/* d stop / d position and d stop / d velocity of hc_end_stop_force (0 where the stop is not engaged) */
void hc_end_stop_slopes(double position, double velocity, double lower, double upper, double stiffness,
                        double damping, double cushion_length, double *dposition, double *dvelocity);

/* "function:<names>;output:<names>;total:<names>;state:<names>" (space-separated, in layout order) */
const char *hc_layout(void);
/* sizeof(HcCircuit), for the bindings' check of their mirror */
int hc_sizeof_circuit(void);

#endif
