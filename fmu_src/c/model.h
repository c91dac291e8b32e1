/* RV-M1 plant model: the model-specific half of the native FMU.
 *
 * The FMI glue (fmu_core.c, fmi2_glue.c, fmi3_glue.c) knows nothing about the arm: it
 * keeps one value per variable of the table in rvm1_variables.h (generated from
 * rvm1.fmu_interface.VARIABLES) and calls the hooks below (model.c). The parameters are
 * model_params.c's, the dynamics model_dynamics.c's, the directional derivatives
 * model_deriv.c's. All quantities are SI (m, kg, kg.m2, s, rad); the model mirrors
 * rvm1.dynamics / rvm1.integrate.
 */
#ifndef RVM1_MODEL_H
#define RVM1_MODEL_H

#include <stddef.h>

/* Internal linkage across the C files of one FMU. RVM1_NAME gives every non-static name
 * the importer's FMI2_FUNCTION_PREFIX (or FMI3_FUNCTION_PREFIX), as fmi2Functions.h does
 * for the FMI functions, so source FMUs compiled with different prefixes (cad and solid,
 * FMI 2 and 3) link into one binary; RVM1_INTERNAL keeps them out of a shared library's
 * exports even when the importer compiles without -fvisibility=hidden. */
#if defined FMI2_FUNCTION_PREFIX
#define RVM1_PREFIX FMI2_FUNCTION_PREFIX
#elif defined FMI3_FUNCTION_PREFIX
#define RVM1_PREFIX FMI3_FUNCTION_PREFIX
#endif
#ifdef RVM1_PREFIX
#define RVM1_PASTE_(a, b) a##b
#define RVM1_PASTE(a, b) RVM1_PASTE_(a, b)
#define RVM1_NAME(name) RVM1_PASTE(RVM1_PREFIX, name)
#else
#define RVM1_NAME(name) name
#endif
#if defined __GNUC__ && !defined _WIN32 && !defined __CYGWIN__
#define RVM1_INTERNAL __attribute__((visibility("hidden")))
#else
#define RVM1_INTERNAL
#endif

#define model_setup RVM1_NAME(model_setup)
#define model_outputs RVM1_NAME(model_outputs)
#define model_step RVM1_NAME(model_step)
#define model_lazy_outputs RVM1_NAME(model_lazy_outputs)
#define model_set_states RVM1_NAME(model_set_states)
#define model_params RVM1_NAME(model_params)
#define model_gravity RVM1_NAME(model_gravity)
#define model_mass_matrix RVM1_NAME(model_mass_matrix)
#define model_inverse_dynamics RVM1_NAME(model_inverse_dynamics)
#define model_terms_at RVM1_NAME(model_terms_at)
#define model_forward RVM1_NAME(model_forward)
#define model_rk4 RVM1_NAME(model_rk4)
#define model_solve_terms RVM1_NAME(model_solve_terms)
#define model_directional RVM1_NAME(model_directional)

#define RVM1_NJ 5
/* Continuous states of model exchange: x = (q, qd). */
#define RVM1_NX (2 * RVM1_NJ)

/* Link twist alpha_ij of Table I (0, 90, 0, 0, 90 deg) as exact cosines and sines, for the
 * kinematics of model.c and the dual-number kinematics of model_deriv.c. */
static const double RVM1_CA[RVM1_NJ] = {1.0, 0.0, 1.0, 1.0, 0.0};
static const double RVM1_SA[RVM1_NJ] = {0.0, 1.0, 0.0, 0.0, 1.0};

/* Parameters as the dynamics use them: payload already merged into link 5. */
typedef struct {
    double a23, a34, S5, p_z;        /* Table I lengths [m] */
    double g[3];                     /* gravity in F [m/s2] */
    double mass[RVM1_NJ];            /* effective link masses [kg] */
    double com[RVM1_NJ][3];          /* effective CoMs in the link frames [m] */
    double inertia[RVM1_NJ][3][3];   /* effective centroidal link-frame tensors [kg.m2] */
    double fv[RVM1_NJ], fc[RVM1_NJ]; /* viscous [N.m.s/rad], Coulomb [N.m] friction */
    double v_coulomb;                /* Coulomb smoothing velocity [rad/s] */
    int has_friction;
    double h_max;                    /* longest RK4 substep [s] */
} Rvm1Params;

/* The link frames at q, in the fixed frame F. */
typedef struct {
    double R[RVM1_NJ][3][3]; /* link rotations */
    double o[RVM1_NJ][3];    /* link frame origins [m] */
    double c[RVM1_NJ][3];    /* link CoMs [m] */
} Rvm1Frames;

/* What the dynamics know at a state (q, qd) before a torque enters: computed once per
 * state (model_terms_at) and read by the outputs, qdd, RK4's first stage and the
 * derivatives, instead of each computing the kinematics again. */
typedef struct {
    Rvm1Frames f;
    double M[RVM1_NJ][RVM1_NJ]; /* M(q) [kg.m2] */
    double Cqd[RVM1_NJ];        /* C(q, qd) qd [N.m] */
    double G[RVM1_NJ];          /* G(q) [N.m] */
} Rvm1Terms;

/* Everything the model owns of an instance; plain data, so an FMU state is a copy. */
typedef struct {
    Rvm1Params p;
    double q[RVM1_NJ];   /* joint angles [rad] */
    double qd[RVM1_NJ];  /* joint velocities [rad/s] */
    Rvm1Terms at;        /* the terms at (q, qd): every hook that changes q or qd renews them */
} ModelData;

/* Hooks used by the FMI glue. Each returns MODEL_OK on success; on failure it writes a
 * message naming the offending FMU variable into msg (size len) and leaves *m unchanged. */
#define MODEL_OK 0
#define MODEL_BAD_INPUT (-1) /* invalid parameter, input or step size: nothing was done */
#define MODEL_DIVERGED (-2)  /* the state would have become non-finite: step not taken */

/* Validate the parameter values, build the effective parameters, set q = q0, qd = qd0. */
RVM1_INTERNAL int model_setup(ModelData *m, const double *values, char *msg, size_t len);

/* Write the outputs q, qd, p, rpy, G into values, from the state. */
RVM1_INTERNAL int model_outputs(const ModelData *m, double *values, char *msg, size_t len);
/* Write the outputs computed only when one of them is read (RVM1_LAZY of the table) into
 * values: qdd, from the state and the inputs (a forward dynamics). */
RVM1_INTERNAL int model_lazy_outputs(const ModelData *m, double *values, char *msg, size_t len);
/* Model exchange: set the continuous states x = (q [rad], qd [rad/s]) (finite). */
RVM1_INTERNAL void model_set_states(ModelData *m, const double x[RVM1_NX]);

/* Advance the state over one communication step h [s] from the host's time t [s] with the
 * inputs held (the arm does not depend on t; a closed loop checks its sample counter by it). */
RVM1_INTERNAL int model_step(ModelData *m, const double *values, double t, double h, char *msg,
                             size_t len);

/* Model terms of a parameter set, for controllers and the native API (control.h,
 * native_api.c). model_params validates values (indexed by value reference; only the
 * parameters are read) and builds p; returns MODEL_OK or MODEL_BAD_INPUT with msg. */
RVM1_INTERNAL int model_params(Rvm1Params *p, const double *values, char *msg, size_t len);
/* G(q) [N.m]. */
RVM1_INTERNAL void model_gravity(const Rvm1Params *p, const double q[RVM1_NJ], double G[RVM1_NJ]);
/* M(q) [kg.m2], row-major RVM1_NJ x RVM1_NJ. */
RVM1_INTERNAL void model_mass_matrix(const Rvm1Params *p, const double q[RVM1_NJ], double M[RVM1_NJ * RVM1_NJ]);
/* tau = M(q) qdd + C(q, qd) qd + G(q) + friction(qd) [N.m]. */
RVM1_INTERNAL void model_inverse_dynamics(const Rvm1Params *p, const double q[RVM1_NJ], const double qd[RVM1_NJ],
                            const double qdd[RVM1_NJ], double tau[RVM1_NJ]);

/* The dynamics on the terms of a state (model_dynamics.c). */
/* *at = the frames, M, C qd and G at (q, qd). */
RVM1_INTERNAL void model_terms_at(const Rvm1Params *p, const double q[RVM1_NJ], const double qd[RVM1_NJ],
                                  Rvm1Terms *at);
/* qdd [rad/s2] = M^-1 (tau - C qd - G - friction(qd)) at the state of at; MODEL_BAD_INPUT
 * if M is not positive definite. */
RVM1_INTERNAL int model_forward(const Rvm1Params *p, const Rvm1Terms *at, const double qd[RVM1_NJ],
                                const double tau[RVM1_NJ], double qdd[RVM1_NJ]);
/* One RK4 step of length h [s] with tau held, from (q, qd) whose terms are *at: on return
 * q, qd and *at are those of the new state. MODEL_DIVERGED if a stage's M is not
 * positive definite (q, qd and *at are then partly updated: work on copies). */
RVM1_INTERNAL int model_rk4(const Rvm1Params *p, double q[RVM1_NJ], double qd[RVM1_NJ], Rvm1Terms *at,
                            const double tau[RVM1_NJ], double h);
/* x = M^-1 b [rad/s2 for b in N.m] at the state of at, by the Cholesky factor of the
 * forward dynamics; MODEL_BAD_INPUT if M is not positive definite. */
RVM1_INTERNAL int model_solve_terms(const Rvm1Terms *at, const double b[RVM1_NJ], double x[RVM1_NJ]);

/* Directional derivative of every output at the state of m and the inputs in values
 * (model_deriv.c): dvalues[vr] = sum_k d(output vr)/d(known k) seed_k for the seed over
 * the states and then the inputs, (dq, dqd, dtau) (3 RVM1_NJ entries), for every output
 * vr (other entries untouched; non-finite where the derivative is undefined: roll and yaw
 * at pitch +-90 deg). Exact to rounding: forward-mode dual numbers through the
 * kinematics and a Newton-Euler inverse dynamics ID, and dqdd = M^-1 (dtau - dID) with
 * qdd held at the forward dynamics' value. Returns MODEL_OK, or MODEL_BAD_INPUT with msg
 * (non-finite input or seed, M not positive definite). */
RVM1_INTERNAL int model_directional(const ModelData *m, const double *values, const double *seed,
                                    double *dvalues, char *msg, size_t len);

#endif
