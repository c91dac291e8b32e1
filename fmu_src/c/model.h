/* RV-M1 plant model: the model-specific half of the native FMU.
 *
 * The FMI glue (fmu_core.c, fmi2_glue.c, fmi3_glue.c) knows nothing about the arm: it
 * keeps one value per variable of the table in rvm1_variables.h (generated from
 * rvm1.fmu_interface.VARIABLES) and calls the four hooks below. All quantities are SI
 * (m, kg, kg.m2, s, rad); the model mirrors rvm1.dynamics / rvm1.integrate.
 */
#ifndef RVM1_MODEL_H
#define RVM1_MODEL_H

#include <stddef.h>

#define RVM1_NJ 5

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

/* Everything the model owns of an instance; plain data, so an FMU state is a copy. */
typedef struct {
    Rvm1Params p;
    double q[RVM1_NJ];   /* joint angles [rad] */
    double qd[RVM1_NJ];  /* joint velocities [rad/s] */
} ModelData;

/* Hooks used by the FMI glue. Each returns MODEL_OK on success; on failure it writes a
 * message naming the offending FMU variable into msg (size len) and leaves *m unchanged. */
#define MODEL_OK 0
#define MODEL_BAD_INPUT (-1) /* invalid parameter, input or step size: nothing was done */
#define MODEL_DIVERGED (-2)  /* the state would have become non-finite: step not taken */

/* Validate the parameter values, build the effective parameters, set q = q0, qd = qd0. */
int model_setup(ModelData *m, const double *values, char *msg, size_t len);

/* Write the outputs q, qd, p, rpy, G into values, from the state. */
int model_outputs(const ModelData *m, double *values, char *msg, size_t len);
/* Write the output qdd into values, from the state and the inputs (a forward dynamics). */
int model_qdd(const ModelData *m, double *values, char *msg, size_t len);

/* Advance the state over one communication step h [s] with the inputs held. */
int model_step(ModelData *m, const double *values, double h, char *msg, size_t len);

/* Model terms of a parameter set, for controllers and the native API (control.h,
 * native_api.c). model_params validates values (indexed by value reference; only the
 * parameters are read) and builds p; returns MODEL_OK or MODEL_BAD_INPUT with msg. */
int model_params(Rvm1Params *p, const double *values, char *msg, size_t len);
/* G(q) [N.m]. */
void model_gravity(const Rvm1Params *p, const double q[RVM1_NJ], double G[RVM1_NJ]);
/* M(q) [kg.m2], row-major RVM1_NJ x RVM1_NJ. */
void model_mass_matrix(const Rvm1Params *p, const double q[RVM1_NJ], double M[RVM1_NJ * RVM1_NJ]);
/* tau = M(q) qdd + C(q, qd) qd + G(q) + friction(qd) [N.m]. */
void model_inverse_dynamics(const Rvm1Params *p, const double q[RVM1_NJ], const double qd[RVM1_NJ],
                            const double qdd[RVM1_NJ], double tau[RVM1_NJ]);

#endif
