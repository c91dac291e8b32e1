/* The rvm1_* API of the native library loaded by rvm1.native (ctypes): model terms of a
 * parameter set, vectorised over samples, and the fast closed loop. Built from the same
 * model.c and control.c as the FMUs; only the functions below are exported (the library
 * is compiled -fvisibility=hidden).
 *
 * The fast loop is the sampled loop of loop.h with a controller of control.h, closed on
 * a plant FMU through the FMU's own FMI functions (fmi_exchange.h): the FMU an importer
 * loaded is the plant that runs. The divergence check runs on the same blocks of samples
 * as the Python loop (rvm1.scenarios.loop), so both stop at the same sample.
 */
#include "fmi_exchange.h"
#include "loop.h"
#include "rvm1_variables.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#if defined _WIN32 || defined __CYGWIN__
#define RVM1_API __declspec(dllexport)
#else
#define RVM1_API __attribute__((visibility("default")))
#endif

/* ------------------------------------------------------------------ model terms */

RVM1_API size_t rvm1_params_size(void) { return sizeof(Rvm1Params); }

RVM1_API int rvm1_n_variables(void) { return RVM1_N_VARIABLES; }

/* Build the parameters p from values (RVM1_N_VARIABLES entries by value reference). */
RVM1_API int rvm1_params_init(Rvm1Params *p, const double *values, char *msg, size_t len)
{
    return model_params(p, values, msg, len);
}

/* G at n configurations q (n x 5, row-major) into G (n x 5). */
RVM1_API void rvm1_gravity(const Rvm1Params *p, long n, const double *q, double *G)
{
    long k;
    for (k = 0; k < n; k++) model_gravity(p, q + k * RVM1_NJ, G + k * RVM1_NJ);
}

/* M at n configurations into M (n x 5 x 5). */
RVM1_API void rvm1_mass_matrix(const Rvm1Params *p, long n, const double *q, double *M)
{
    long k;
    for (k = 0; k < n; k++) model_mass_matrix(p, q + k * RVM1_NJ, M + k * RVM1_NJ * RVM1_NJ);
}

/* Inverse dynamics at n states into tau (n x 5). */
RVM1_API void rvm1_inverse_dynamics(const Rvm1Params *p, long n, const double *q, const double *qd,
                                    const double *qdd, double *tau)
{
    long k;
    for (k = 0; k < n; k++)
        model_inverse_dynamics(p, q + k * RVM1_NJ, qd + k * RVM1_NJ, qdd + k * RVM1_NJ,
                               tau + k * RVM1_NJ);
}

/* One sample on fixed buffers (rvm1.native.NativeModel's per-step kernels). A single
 * pointer argument: each ctypes argument costs the interpreter about 40 ns, as much as a
 * third of G itself. */
typedef struct {
    const Rvm1Params *p;
    const double *q, *qd, *qdd;
    double *out;
} Rvm1OneSample;

RVM1_API void rvm1_gravity_one(const Rvm1OneSample *s) { model_gravity(s->p, s->q, s->out); }

RVM1_API void rvm1_inverse_dynamics_one(const Rvm1OneSample *s)
{
    model_inverse_dynamics(s->p, s->q, s->qd, s->qdd, s->out);
}

/* ------------------------------------------------------------------ closed loop */

/* Rvm1Loop (loop.h): rvm1_loop_size() bytes, caller-allocated. */
RVM1_API size_t rvm1_loop_size(void) { return sizeof(Rvm1Loop); }

/* The plant: the FMU instance of exchange (an Rvm1Fmi2Exchange for fmi_version 2, an
 * Rvm1Fmi3Exchange for 3) whose outputs hold q, qd and G from columns q_col, qd_col,
 * g_col (g_col < 0: no G). Returns 0, or -1 for another FMI version. */
RVM1_API int rvm1_loop_set_plant(Rvm1Loop *L, int fmi_version, void *exchange, int q_col,
                                 int qd_col, int g_col)
{
    if (fmi_version == 2)
        rvm1_fmi2_plant(&L->plant, exchange);
    else if (fmi_version == 3)
        rvm1_fmi3_plant(&L->plant, exchange);
    else
        return -1;
    L->plant.q_col = q_col;
    L->plant.qd_col = qd_col;
    L->plant.g_col = g_col;
    return 0;
}

RVM1_API void rvm1_loop_set_lti(Rvm1Loop *L, int nx, int nv, int ny, const double *A, const double *B,
                                const double *C, const double *D, const int *in_index,
                                const int *out_index, double *x, double *work)
{
    Rvm1Lti *c = &L->ctrl.c.lti;
    L->ctrl.kind = RVM1_CTRL_LTI;
    c->nx = nx;
    c->nv = nv;
    c->ny = ny;
    c->A = A;
    c->B = B;
    c->C = C;
    c->D = D;
    c->in_index = in_index;
    c->out_index = out_index;
    c->x = x;
    c->work = work;
}

/* A law with a gain vector (rvm1_controllers.h: RVM1_GAIN_*, n_gains = RVM1_GAINS_<law>):
 * integral, gravity, model and h as the law's struct takes them (model caller-owned).
 * Returns 0, -1 for a kind without a gain vector, -2 for a gain vector of another size. */
RVM1_API int rvm1_loop_set_gains(Rvm1Loop *L, int kind, const double *gains, int n_gains, int integral,
                                 int gravity, const Rvm1Params *model, double h)
{
    Rvm1Controller *c = &L->ctrl;
    int i, j;
    switch (kind) {
    case RVM1_CTRL_PID_GRAVITY:
        if (n_gains != RVM1_GAINS_PID_GRAVITY) return -2;
        memcpy(c->c.pid.Kp, gains + RVM1_GAIN_PID_GRAVITY_KP, sizeof c->c.pid.Kp);
        memcpy(c->c.pid.Ki, gains + RVM1_GAIN_PID_GRAVITY_KI, sizeof c->c.pid.Ki);
        memcpy(c->c.pid.Kd, gains + RVM1_GAIN_PID_GRAVITY_KD, sizeof c->c.pid.Kd);
        memcpy(c->c.pid.limit, gains + RVM1_GAIN_PID_GRAVITY_LIMIT, sizeof c->c.pid.limit);
        c->c.pid.integral = integral;
        c->c.pid.gravity = (Rvm1GravitySource)gravity;
        c->c.pid.model = model;
        c->c.pid.h = h;
        memset(c->c.pid.z, 0, sizeof c->c.pid.z);
        break;
    case RVM1_CTRL_COMPUTED_TORQUE:
        if (n_gains != RVM1_GAINS_COMPUTED_TORQUE) return -2;
        memcpy(c->c.ct.Kp, gains + RVM1_GAIN_COMPUTED_TORQUE_KP, sizeof c->c.ct.Kp);
        memcpy(c->c.ct.Kd, gains + RVM1_GAIN_COMPUTED_TORQUE_KD, sizeof c->c.ct.Kd);
        c->c.ct.model = model;
        break;
    case RVM1_CTRL_STATE_FEEDBACK:
        if (n_gains != RVM1_GAINS_STATE_FEEDBACK) return -2;
        for (i = 0; i < RVM1_NJ; i++)
            for (j = 0; j < 2 * RVM1_NJ; j++)
                c->c.sf.K[i][j] = gains[RVM1_GAIN_STATE_FEEDBACK_K + i * 2 * RVM1_NJ + j];
        c->c.sf.gravity = (Rvm1GravitySource)gravity;
        c->c.sf.model = model;
        break;
    default:
        return -1;
    }
    c->kind = (Rvm1CtrlKind)kind;
    return 0;
}

/* Run samples k_begin .. k_end - 1 of a loop of n steps of h [s] (k_begin a multiple of
 * block, the samples per divergence check; k_end <= n + 1; the last sample k = n is
 * recorded without a step).
 * ref: (n+1) x RVM1_REF_COLS; Y: (n+1) x n_out, the plant's outputs (the FMU's vr_out);
 * TAU: (n+1) x 5; stop: 3 entries. Returns 0 (samples done), 1 (diverged at stop[0..1] =
 * (sample, joint), |error| in *stop_err), 2 (diverged, then the plant failed), -1 (the
 * plant failed, no divergence), -2 (bad arguments or controller: msg). After a plant
 * failure (2, -1) *plant_rc says which call failed, msg says how, and the samples before
 * stop[2] are recorded. */
RVM1_API int rvm1_loop_run(Rvm1Loop *L, const double *ref, long n, long k_begin, long k_end, long block, double h,
                           double limit, int n_out, double *Y, double *TAU, long *stop, double *stop_err,
                           int *plant_rc, char *msg, size_t len)
{
    const Rvm1LoopPlant *P = &L->plant;
    long k;
    if (block < 1 || k_begin < 0 || k_end > n + 1 || k_begin % block) {
        snprintf(msg, len, "rvm1_loop_run: bad arguments (k_begin %ld, k_end %ld, n %ld, block %ld)",
                 k_begin, k_end, n, block);
        return -2;
    }
    for (k = k_begin; k < k_end; k++) {
        int rc = rvm1_loop_sample(&L->ctrl, P, ref + k * RVM1_REF_COLS, (double)k * h, h, k == n,
                                  Y + k * n_out, TAU + k * RVM1_NJ, plant_rc, msg, len);
        if (rc == RVM1_LOOP_BAD_CONTROLLER) return -2;
        if (rc != RVM1_LOOP_OK) {
            /* a blown-up state can make the plant fail: report it as divergence if it is one */
            long lo = (k / block) * block;
            long hi = rc == RVM1_LOOP_READ_FAILED ? k : k + 1;
            stop[2] = hi;
            if (rvm1_loop_divergence(ref, Y, TAU, n_out, P->q_col, P->qd_col, lo, hi, limit, stop,
                                     stop_err))
                return 2;
            stop[0] = stop[2] = hi;
            return -1;
        }
        if (k % block == block - 1 &&
            rvm1_loop_divergence(ref, Y, TAU, n_out, P->q_col, P->qd_col, k - block + 1,
                                 k + 1, limit, stop, stop_err))
            return 1;
    }
    if (k_end == n + 1 &&
        rvm1_loop_divergence(ref, Y, TAU, n_out, P->q_col, P->qd_col, (n / block) * block,
                             n + 1, limit, stop, stop_err))
        return 1;
    return 0;
}
