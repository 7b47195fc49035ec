/* Compiled hot path of the Exudyn forwarder (fidelity/exudyn/_compiled): shared declarations.
 *
 * The structs hold pointers into numpy arrays owned by the Python wrappers (fidelity/exudyn/_compiled/build.py mirrors
 * them as ctypes Structures field by field: keep both in the same order).  All arrays are C-contiguous float64
 * (int32 for the index arrays).  Units: SI.  The hydraulic physics is the hydraulics package's core
 * (hydraulics/_core/core.c), compiled into this library from its one source.
 */
#ifndef FORWARDER_COMPILED_H
#define FORWARDER_COMPILED_H

#include "core.h" /* the hydraulic core (hydraulics/_core), compiled into this library */

/* The crane's six hydraulic functions (slew, boom_lift, jib_tilt, telescope, rotator, grapple) on the core's
 * circuit, with the joint-side kinematics and the servo layer. */
typedef struct {
    const HcCircuit *circuit; /* six functions on one pump (hydraulics.circuit.HydraulicCircuit.core) */
    double *const *states;    /* (6) the functions' core state blocks, advanced in place */
    double *circuit_out;      /* (6 HC_NOUT + HC_NTOTAL) core outputs of the last step */
    const double *lift;      /* cylinder geometry (20): R (9), axis index, axis sign, rod (3), off-base (3), axis (3) */
    const double *tilt;
    double lift_dead, tilt_dead, lever, ff_gain;
    const double *jaw_lower; /* (2) rad */
    const double *tau_servo; /* (7) s */
    const double *speed_ext; /* (6) full-opening actuator speeds */
    const double *speed_ret;
    double *qd_start;        /* (9) joint rates at the start of the step (the rates in are the predicted end) */
    double *vel_start;       /* (6) actuator rates at the start of the step (written by fwd_actuation_inputs) */
    const double *friction;  /* (6, 5) seal friction per function: coulomb, static, Stribeck and tanh velocity,
                              * viscous (the core's hc_stribeck_friction) */
    const double *secant;    /* (6) 1 = the function's friction is known here (secant damping), 0 = an FMU's */
    double arm_last[6];      /* lever arms d actuator / d joint of the last step (fwd_actuation_outputs) */
    double vel_last[6];      /* actuator rates the last step moved the actuators at (fwd_actuation_outputs) */
} FwdActuation;

/* kinematics + servo + hydraulic circuit step (hc_circuit_step) + joint torques; out (53): tau (9), force (6),
 * p_A (6), p_B (6), pump power, valve (6), max chamber pressure, joint stiffness (9), joint damping (9).  qd: the
 * joint rates the actuators move at and are linearized about (the predicted end-of-step rates); the actuators
 * start from q + (qd_start - qd) dt / 2, so that they end the step where the trapezoidal rule puts the joints,
 * q + (qd_start + qd) dt / 2 (the servo layer reads q); valve_override NULL = servo layer.  Returns the core's
 * code (HC_OK = 0). */
int fwd_actuation_step(FwdActuation *a, const double *goal, const double *goal_rate, const double *q,
                       const double *qd, const double *valve_override, double dt, double *out);
/* the two halves of fwd_actuation_step around the circuit step, for a circuit stepped elsewhere (the circuit
 * FMU): kinematics + servo layer -> u, pos, vel, arm (6 each; and a->vel_start); the circuit's outputs res (the
 * core's layout: per function HC_NOUT, then HC_NTOTAL) at the rates vel -> out (as fwd_actuation_step's) */
void fwd_actuation_inputs(const FwdActuation *a, const double *goal, const double *goal_rate, const double *q,
                          const double *qd, const double *valve_override, double dt, double *u, double *pos,
                          double *vel, double *arm);
void fwd_actuation_outputs(FwdActuation *a, const double *res, const double *u, const double *arm,
                           const double *vel, double *out);

typedef struct {
    /* force law */
    double k, c, k_grapple, c_grapple, k_t, c_t, radius, half_axis, near_distance, jaw_margin, tine_mu;
    int n_pts;               /* log axis points */
    const double *axis_x;    /* (n_pts) m */
    int nb, aligned;         /* static boxes; 1 = all world-aligned */
    const double *s_c, *s_r, *s_h, *s_mu; /* (nb,3) (nb,3,3) (nb,3) (nb) */
    int nm;                  /* moving boxes */
    const int *m_slot;       /* (nm) link slot (index into the links input) */
    const int *m_jaw;        /* (nm) 0/1 jaw, -1 none */
    const double *m_c, *m_r, *m_h, *m_mu;
    int nf;                  /* floor boxes (tines collide with them) */
    const int *floor_idx;    /* (nf) */
    int nt;                  /* links carrying tine points */
    const int *t_slot;       /* (nt) link slot */
    const int *t_count;      /* (nt) points per link */
    const double *t_loc;     /* (sum t_count, 3) in the link frame */
    int n_links;             /* link slots (the ContactResult link_wrench keys, sorted) */
    /* friction stick displacements (state) */
    double *u_static;        /* (nb, n_pts, 3) */
    double *u_moving;        /* (nm, n_pts, 3) */
    double *u_tine;          /* (nf, sum t_count, 3) per tine link block: link j at offset nf*start_j*3 */
} FwdContact;

/* in: log pos (3), rot (9, body->world row-major), vel (3), omega (3), grapple origin (3);
 * links: (n_links, 18) = R (9), origin (3), v (3), w (3) or NULL (far: static boxes only).
 * out (10 + 6 n_links): log force (3), log torque (3), jaw flags (2), max penetration, n_active, then per link
 * force (3) and torque about its origin (3).  have_gp = 0: no grapple broad phase. */
void fwd_contact(FwdContact *m, const double *in, const double *links, int have_gp, double dt, double *out);

/* The crane's colliding boxes (grapple body, jaw arms and tips) against the static scene (stakes, chassis, bunk
 * floor, ground), box against box by points: CraneObstacleContact.compute (fidelity/exudyn/contact.py). */
typedef struct {
    double k, c, slip_v;     /* normal stiffness N/m and damping N s/m per point, friction slip velocity m/s */
    int reach_link;          /* tree link whose origin is the broad-phase point */
    int nm;                  /* moving boxes */
    const int *m_link;       /* (nm) tree link of each */
    const double *m_c, *m_r, *m_h, *m_mu; /* (nm,3) (nm,9) (nm,3) (nm), link frame */
    const int *m_off;        /* (nm + 1) offsets into m_pts */
    const double *m_pts;     /* surface points of the moving boxes, link frame */
    int ns;                  /* static boxes */
    const double *s_c, *s_r, *s_h, *s_mu, *s_ext; /* world; s_ext: bounding-box half sizes */
    const double *reach_lo, *reach_hi; /* (ns,3) bounding boxes grown by the reach */
    const int *s_off;        /* (ns + 1) offsets into s_pts */
    const double *s_pts;     /* edge points of the static boxes, world */
} FwdObstacle;

/* Adds the contact wrenches (force, torque about the link origin; world) to wrench (n tree links, 6) for the
 * link states ls of fwd_link_states; stats[0] += active points, stats[1] = max(stats[1], penetration m).
 * Returns the number of (moving, static) box pairs whose bounding boxes overlap (0: no narrow phase ran). */
int fwd_obstacle(const FwdObstacle *o, const double *ls, double *wrench, double *stats);

typedef struct {
    int n;                   /* links (9) */
    const int *parent;       /* (n) */
    const int *prismatic;    /* (n) */
    const int *axis_index;   /* (n) index of the rotation axis (0 x, 1 y, 2 z) */
    const double *axis_sign; /* (n) */
    const double *axis;      /* (n, 3) local unit axis (spec convention) */
    const double *rot;       /* (n, 9) fixed rotation parent->joint frame */
    const double *offset;    /* (n, 3) */
} FwdTree;

/* World (R, origin, origin velocity, angular velocity) of every link: out (n, 18), same layout as the links
 * input of fwd_contact. */
void fwd_link_states(const FwdTree *t, const double *q, const double *qd, double *out);

/* Generalized joint forces of world wrenches (force at the link origin, torque) on tree links (J^T (F, T)):
 * link_states from fwd_link_states; links (nw) link index per wrench; wrench (nw, 6); tau (n) is overwritten. */
void fwd_joint_forces(const FwdTree *t, const double *link_states, int nw, const int *links, const double *wrench,
                      double *tau);

typedef struct {
    const FwdTree *tree;
    FwdContact *contact;     /* NULL: contact disabled (only the log damping) */
    const int *ltg;          /* (9) ODE2 index of each tree coordinate */
    const double *sign;      /* (9) q_exudyn = sign q_spec */
    int ode2_log;            /* first ODE2 index of the log node (x y z, Euler parameters - reference) */
    int grapple_link;        /* link whose origin is the grapple broad-phase point */
    int n_contact_links;
    const int *contact_links; /* (n_contact_links) tree link of each contact link slot */
    double log_damping;      /* N s/m, N m s/rad */
    double low_z;            /* grapple origin below this z: the tines are tested even when the log is far */
    const int *passive;      /* (9) 1 = passive joint with a penalty stop */
    const double *lower, *upper; /* (9) rad */
    double k_limit, d_limit; /* penalty stop, N m/rad, N m s/rad */
    int n_obstacles;         /* grapple/jaw boxes vs the static scene (0: none) */
    const FwdObstacle *obstacles; /* (n_obstacles) */
    const int *all_links;    /* (n) 0 .. n - 1 (fwd_joint_forces of a wrench on every link) */
} FwdCoupling;

/* One coupling step's state-dependent loads from the ODE2 coordinates c / velocities v (Exudyn layout):
 * out (CPL_OUT = 64 + 10 + 6 n_contact_links): q (9), qd (9), log force (3), log torque (3), contact joint forces
 * (9), passive stop torques (9), the grapple-scene contact's joint forces (9; fwd_obstacle), its active points,
 * deepest penetration (m) and overlapping box pairs, spare (6), flags (2: contact evaluated, links tested),
 * spare (2), then the fwd_contact output. */
void fwd_coupling(const FwdCoupling *k, const double *c, const double *v, double dt, double *link_states,
                  double *out);
/* The kinematic tree's joint P/D control vectors for the next step (coupling.c): out = P (n), D (n), position
 * offsets (n), velocity offsets (n), Exudyn sign; d0 the permanent joint damping (zero velocity offset). */
void fwd_joint_pd(int n, const double *d0, const double *sign, const double *stiffness, const double *damping,
                  const double *q_ref, const double *qd_ref, double *out);
/* One pre-step hook of a world on a hydraulic back-end (the compiled ExudynWorld._prestep): the coupling glue,
 * the end-of-step joint rates predicted from the last accepted step (ExudynWorld.predicted_rate), the goal ramp,
 * the actuation and the tree's joint inputs, in one call around the core's circuit step (fwd_prestep) or in two
 * around a circuit stepped elsewhere (fwd_prestep_begin / fwd_prestep_end: the circuit FMU, FMU functions). */
typedef struct {
    const FwdCoupling *coupling;
    FwdActuation *act;       /* fwd_prestep_begin writes the actual start-of-step rates to act->qd_start */
    const double *d0;        /* (9) permanent joint damping (N m s/rad, N s/m) */
    double control_dt;       /* s, the goal ramp's period */
    double rate_tolerance;   /* corrector: re-evaluate a step whose solved actuator rates miss the predicted ones
                              * by more than this (m/s | rad/s; INFINITY: never) */
    double t0;               /* s, start of the current control period */
    double goal_prev[7], goal[7];
    /* state of the rate prediction: start time / rates of the pending and of the last accepted step (NAN: none) */
    double start_t, prev_t;
    double start_qd[9], prev_qd[9];
    double goal_now[7], goal_rate[7];
    double energy_j;         /* pump energy since the last reset of this field (J) */
    double max_pressure_pa;  /* highest chamber pressure seen (Pa) */
    /* start of the pending step, for the corrector: the actuators' core states (act->states, when not NULL),
     * energy and peak pressure */
    double snap_states[6 * HC_NSTATE];
    double snap_energy_j, snap_max_pressure_pa;
} FwdPrestep;

/* before the actuators: fwd_coupling into cpl_out, then cpl_out's qd replaced by the predicted end-of-step rates,
 * the actual ones copied to s->act->qd_start, and the ramped goal / goal rate in s->goal_now / s->goal_rate */
void fwd_prestep_begin(FwdPrestep *s, const double *c, const double *v, double t_start, double h,
                       double *link_states, double *cpl_out);
/* after the actuators (act_out as fwd_actuation_step's): energy and peak pressure, and out (45): the tree's joint
 * force vector (9, Exudyn sign: actuators + passive stops + contact), then fwd_joint_pd's P, D, offsets (36) */
void fwd_prestep_end(FwdPrestep *s, const double *cpl_out, const double *act_out, double h, double *out);
/* begin + fwd_actuation_step (servo layer, or valve_override when not NULL) + end; the core's code */
int fwd_prestep(FwdPrestep *s, const double *c, const double *v, double t_start, double h,
                const double *valve_override, double *link_states, double *cpl_out, double *act_out, double *out);
/* The corrector (ExudynWorld._postnewton): the largest miss |v_solved - v_moved| / rate_tolerance over the six
 * actuators, v_solved from the solver's ODE2 velocities v (Exudyn layout) at the arms of the step; 0 when the
 * tolerance is INFINITY. */
double fwd_prestep_defect(const FwdPrestep *s, const double *v);
/* back to the start of the pending step (core states, energy, peak pressure) with cpl_out's rates set to the
 * solved ones (from v), for the actuators to be evaluated again (fwd_prestep_redo, or an FMU between this and
 * fwd_prestep_end) */
void fwd_prestep_restart(FwdPrestep *s, const double *v, double *cpl_out);
/* restart + fwd_actuation_step + end; the core's code */
int fwd_prestep_redo(FwdPrestep *s, const double *v, double h, const double *valve_override, double *cpl_out,
                     double *act_out, double *out);
#endif
