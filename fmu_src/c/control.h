/* Native twins of the rvm1 joint controllers (C99, libm only; no global state).
 *
 * Each controller is a plain struct the caller owns (stack, heap or an FMU instance);
 * nothing here allocates. A controller is driven like rvm1.controllers.Sampled at the
 * communication step h:
 *     rvm1_ctrl_output(c, u, tau);   tau_k from the inputs u_k and the state x_k
 *     rvm1_ctrl_update(c, u);        x_{k+1} with u_k held over [t_k, t_k + h]
 * and evaluates the same float operations in the same order as the Python controllers
 * (rvm1.controllers.library, rvm1.controllers.sampled), so the two agree to rounding.
 *
 * Inputs: one vector of RVM1_CTRL_NU doubles laid out as the runner's controller input
 * rvm1.controllers.signals.INPUTS, the groups q_ref, qd_ref, q, qd, qdd_ref, G of
 * RVM1_NJ entries each (SI: rad, rad/s, rad/s2, N.m). Outputs: tau[RVM1_NJ] [N.m].
 */
#ifndef RVM1_CONTROL_H
#define RVM1_CONTROL_H

#include "model.h"

/* Input offsets (RVM1_IN_*), the law codes (Rvm1CtrlKind), the gravity sources and each
 * law's gain layout, generated from rvm1.controllers.c_forms. */
#include "rvm1_controllers.h"

/* compile-time check (C99 has no static_assert): the header's joint count is model.h's */
typedef char rvm1_controllers_h_matches_model_h[RVM1_CTRL_NU == 6 * RVM1_NJ ? 1 : -1];

/* Discrete linear state space, python-control's `ss` after ZOH discretisation:
 *     y = C x + D v,   x <- A x + B v,   v[i] = u[in_index[i]],   tau[i] = y[out_index[i]]
 * Matrices row-major (A nx*nx, B nx*nv, C ny*nx, D ny*nv); every array caller-owned and
 * alive as long as the struct. x (nx) is the state; work (nx) is scratch for the update.
 * Sums run left to right over the column index. */
typedef struct {
    int nx, nv, ny;
    const double *A, *B, *C, *D;
    const int *in_index;  /* nv entries in 0 .. RVM1_CTRL_NU-1 */
    const int *out_index; /* RVM1_NJ entries in 0 .. ny-1 */
    double *x;
    double *work;
} Rvm1Lti;

/* pd_gravity and pid_gravity (rvm1.controllers.library):
 *     e = q_ref - q, edot = qd_ref - qd
 *     PD:  tau = Kp e + Kd edot + G
 *     PID: tau = Kp e + clip(Ki z, -limit, limit) + Kd edot + G
 *          dz/dt = e, except 0 while |Ki z| >= limit and e z Ki > 0 (anti-windup),
 *          integrated over h by one classical RK4 step with u held (as Sampled does).
 * integral = 0 gives the PD law (Ki, limit and z unused). model is read only for
 * gravity == RVM1_GRAVITY_MODEL and must then stay alive as long as the struct. */
typedef struct {
    double Kp[RVM1_NJ], Ki[RVM1_NJ], Kd[RVM1_NJ], limit[RVM1_NJ];
    int integral;
    Rvm1GravitySource gravity;
    const Rvm1Params *model;
    double h;           /* communication step [s] (PID state update) */
    double z[RVM1_NJ];  /* integral of e [rad.s] */
} Rvm1PidGravity;

/* computed_torque (rvm1.controllers.library):
 *     v = qdd_ref + Kp e + Kd edot,   tau = M(q) v + C(q, qd) qd + G(q) + friction(qd)
 * of the controller's parameter set model (caller-owned). No state. */
typedef struct {
    double Kp[RVM1_NJ], Kd[RVM1_NJ];
    const Rvm1Params *model;
} Rvm1ComputedTorque;

/* lqr (rvm1.controllers.library): state feedback on the tracking error plus G,
 *     tau_i = sum_k K[i][k] e_k + sum_k K[i][5+k] edot_k + G_i
 * K is the 5 x 10 gain of x = (q, qd); gravity and model as for Rvm1PidGravity. No state. */
typedef struct {
    double K[RVM1_NJ][2 * RVM1_NJ];
    Rvm1GravitySource gravity;
    const Rvm1Params *model;
} Rvm1StateFeedback;

/* Any of the above behind one interface (what a closed loop or a controller FMU holds). */
typedef struct {
    Rvm1CtrlKind kind;
    union {
        Rvm1Lti lti;
        Rvm1PidGravity pid;
        Rvm1ComputedTorque ct;
        Rvm1StateFeedback sf;
    } c;
} Rvm1Controller;

/* The per-kind laws. u has RVM1_CTRL_NU entries, tau RVM1_NJ. */
RVM1_INTERNAL void rvm1_lti_output(const Rvm1Lti *c, const double *u, double *tau);
RVM1_INTERNAL void rvm1_lti_update(Rvm1Lti *c, const double *u);
RVM1_INTERNAL void rvm1_pid_output(const Rvm1PidGravity *c, const double *u, double *tau);
RVM1_INTERNAL void rvm1_pid_update(Rvm1PidGravity *c, const double *u);
RVM1_INTERNAL void rvm1_ct_output(const Rvm1ComputedTorque *c, const double *u, double *tau);
RVM1_INTERNAL void rvm1_sf_output(const Rvm1StateFeedback *c, const double *u, double *tau);

/* Dispatch on c->kind: 0, or -1 for a kind that is none of the above (nothing done).
 * output never changes the state; update is a no-op for stateless controllers. */
RVM1_INTERNAL int rvm1_ctrl_output(const Rvm1Controller *c, const double *u, double *tau);
RVM1_INTERNAL int rvm1_ctrl_update(Rvm1Controller *c, const double *u);

#endif
