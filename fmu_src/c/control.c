/* Native twins of the rvm1 joint controllers (see control.h).
 *
 * The expressions follow the numpy ones of rvm1.controllers.library term by term and in
 * the same order (numpy evaluates a + b + c as (a + b) + c), and the PID state update
 * is the classical RK4 step of rvm1.controllers.sampled.Sampled, so both sides round
 * alike. Compiled without floating-point contraction (C99 mode, no FMA).
 */
#include "control.h"

#include <string.h>

/* ------------------------------------------------------------------ state space */

void rvm1_lti_output(const Rvm1Lti *c, const double *u, double *tau)
{
    double y[RVM1_CTRL_NU];
    int i, k;
    for (i = 0; i < c->ny && i < RVM1_CTRL_NU; i++) {
        double cx = 0.0, dv = 0.0;
        for (k = 0; k < c->nx; k++) cx += c->C[i * c->nx + k] * c->x[k];
        for (k = 0; k < c->nv; k++) dv += c->D[i * c->nv + k] * u[c->in_index[k]];
        y[i] = c->nx ? cx + dv : dv;
    }
    for (i = 0; i < RVM1_NJ; i++) tau[i] = y[c->out_index[i]];
}

void rvm1_lti_update(Rvm1Lti *c, const double *u)
{
    int i, k;
    if (c->nx == 0) return;
    for (i = 0; i < c->nx; i++) {
        double ax = 0.0, bv = 0.0;
        for (k = 0; k < c->nx; k++) ax += c->A[i * c->nx + k] * c->x[k];
        for (k = 0; k < c->nv; k++) bv += c->B[i * c->nv + k] * u[c->in_index[k]];
        c->work[i] = ax + bv;
    }
    memcpy(c->x, c->work, (size_t)c->nx * sizeof *c->x);
}

/* ---------------------------------------------------------------- PD / PID + G */

static void gravity_term(Rvm1GravitySource source, const Rvm1Params *model, const double *u,
                         double G[RVM1_NJ])
{
    int i;
    switch (source) {
    case RVM1_GRAVITY_INPUT:
        for (i = 0; i < RVM1_NJ; i++) G[i] = u[RVM1_IN_G + i];
        break;
    case RVM1_GRAVITY_MODEL:
        model_gravity(model, u + RVM1_IN_Q, G);
        break;
    default:
        for (i = 0; i < RVM1_NJ; i++) G[i] = 0.0;
    }
}

void rvm1_pid_output(const Rvm1PidGravity *c, const double *u, double *tau)
{
    double G[RVM1_NJ];
    int i;
    gravity_term(c->gravity, c->model, u, G);
    for (i = 0; i < RVM1_NJ; i++) {
        double e = u[RVM1_IN_Q_REF + i] - u[RVM1_IN_Q + i];
        double edot = u[RVM1_IN_QD_REF + i] - u[RVM1_IN_QD + i];
        if (c->integral) {
            double integral = c->Ki[i] * c->z[i];
            /* np.clip(a, lo, hi) = minimum(maximum(a, lo), hi) */
            if (integral < -c->limit[i]) integral = -c->limit[i];
            if (integral > c->limit[i]) integral = c->limit[i];
            tau[i] = c->Kp[i] * e + integral + c->Kd[i] * edot + G[i];
        } else {
            tau[i] = c->Kp[i] * e + c->Kd[i] * edot + G[i];
        }
    }
}

/* dz/dt with the anti-windup hold (library.pid_gravity's upd). */
static void pid_rate(const Rvm1PidGravity *c, const double e[RVM1_NJ], const double z[RVM1_NJ],
                     double dz[RVM1_NJ])
{
    int i;
    for (i = 0; i < RVM1_NJ; i++) {
        double kz = c->Ki[i] * z[i];
        int held = (kz < 0 ? -kz : kz) >= c->limit[i] && e[i] * z[i] * c->Ki[i] > 0;
        dz[i] = held ? 0.0 : e[i];
    }
}

void rvm1_pid_update(Rvm1PidGravity *c, const double *u)
{
    double e[RVM1_NJ], k1[RVM1_NJ], k2[RVM1_NJ], k3[RVM1_NJ], k4[RVM1_NJ], za[RVM1_NJ];
    double h = c->h, hh = c->h / 2, h6 = c->h / 6;
    int i;
    if (!c->integral) return;
    for (i = 0; i < RVM1_NJ; i++) e[i] = u[RVM1_IN_Q_REF + i] - u[RVM1_IN_Q + i];
    pid_rate(c, e, c->z, k1);
    for (i = 0; i < RVM1_NJ; i++) za[i] = c->z[i] + hh * k1[i];
    pid_rate(c, e, za, k2);
    for (i = 0; i < RVM1_NJ; i++) za[i] = c->z[i] + hh * k2[i];
    pid_rate(c, e, za, k3);
    for (i = 0; i < RVM1_NJ; i++) za[i] = c->z[i] + h * k3[i];
    pid_rate(c, e, za, k4);
    for (i = 0; i < RVM1_NJ; i++) c->z[i] = c->z[i] + h6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
}

/* ------------------------------------------------------------ computed torque */

void rvm1_ct_output(const Rvm1ComputedTorque *c, const double *u, double *tau)
{
    double v[RVM1_NJ];
    int i;
    for (i = 0; i < RVM1_NJ; i++)
        v[i] = u[RVM1_IN_QDD_REF + i] + c->Kp[i] * (u[RVM1_IN_Q_REF + i] - u[RVM1_IN_Q + i])
               + c->Kd[i] * (u[RVM1_IN_QD_REF + i] - u[RVM1_IN_QD + i]);
    model_inverse_dynamics(c->model, u + RVM1_IN_Q, u + RVM1_IN_QD, v, tau);
}

/* ------------------------------------------------------------- state feedback */

void rvm1_sf_output(const Rvm1StateFeedback *c, const double *u, double *tau)
{
    double G[RVM1_NJ], e[RVM1_NJ], edot[RVM1_NJ];
    int i, k;
    gravity_term(c->gravity, c->model, u, G);
    for (k = 0; k < RVM1_NJ; k++) {
        e[k] = u[RVM1_IN_Q_REF + k] - u[RVM1_IN_Q + k];
        edot[k] = u[RVM1_IN_QD_REF + k] - u[RVM1_IN_QD + k];
    }
    for (i = 0; i < RVM1_NJ; i++) {
        double ke = 0.0, kedot = 0.0;
        for (k = 0; k < RVM1_NJ; k++) {
            ke += c->K[i][k] * e[k];
            kedot += c->K[i][RVM1_NJ + k] * edot[k];
        }
        tau[i] = ke + kedot + G[i];
    }
}

/* -------------------------------------------------------------------- dispatch */

int rvm1_ctrl_output(const Rvm1Controller *c, const double *u, double *tau)
{
    switch (c->kind) {
    case RVM1_CTRL_LTI: rvm1_lti_output(&c->c.lti, u, tau); return 0;
    case RVM1_CTRL_PID_GRAVITY: rvm1_pid_output(&c->c.pid, u, tau); return 0;
    case RVM1_CTRL_COMPUTED_TORQUE: rvm1_ct_output(&c->c.ct, u, tau); return 0;
    case RVM1_CTRL_STATE_FEEDBACK: rvm1_sf_output(&c->c.sf, u, tau); return 0;
    }
    return -1;
}

int rvm1_ctrl_update(Rvm1Controller *c, const double *u)
{
    switch (c->kind) {
    case RVM1_CTRL_LTI: rvm1_lti_update(&c->c.lti, u); return 0;
    case RVM1_CTRL_PID_GRAVITY: rvm1_pid_update(&c->c.pid, u); return 0;
    case RVM1_CTRL_COMPUTED_TORQUE:
    case RVM1_CTRL_STATE_FEEDBACK: return 0;
    }
    return -1;
}
